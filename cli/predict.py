"""``vt predict RUN/ IMAGE --affordance grasp --explorations EXP.json -o MAP.png``."""

from __future__ import annotations

from pathlib import Path

import typer

from vtmodels.prediction.overlay import ALPHA


def predict(
    run: Path = typer.Argument(
        ..., help="Checkpoint of an affordance model: a vt train run folder or an epoch folder."
    ),
    image: Path = typer.Argument(
        ..., help="Query image of the object (any size; resized to 88 x 88, area interpolation)."
    ),
    explorations: Path | None = typer.Option(
        None,
        "--explorations",
        "-e",
        help="EXP.json: the previous explorations, each {image, point [x, y] px in that image, "
        "success true/false, ft [6] N and N·m, tactile [3, 48] or [48] N, angle rad (optional)}; "
        "relative image paths resolve against the file's folder. Without it: the map before the "
        "first exploration (k = 0, the image alone).",
    ),
    out: Path = typer.Option(
        ...,
        "-o",
        "--output",
        help="Overlay PNG to write; MAP.npy (raw float32 88 x 88 map) and MAP.explorations.png "
        "(the explorations as the model saw them) are written beside it.",
    ),
    affordance: str | None = typer.Option(
        None,
        "--affordance",
        "-a",
        help="grasp, push_translate, push_cw or push_ccw (default: the checkpoint's first).",
    ),
    scale: int = typer.Option(
        4, "--scale", help="Enlargement of the 88 x 88 map in the PNG (default 4: 352 x 352 px)."
    ),
    alpha: float = typer.Option(
        ALPHA, "--alpha", help="Weight of the heat map over the image, 0..1 (default 0.5)."
    ),
    normalize: bool = typer.Option(
        False,
        "--normalize/--no-normalize",
        help="Stretch the map's own min..max over the colour map (default: probability 0..1 "
        "is blue..red, comparable across images).",
    ),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda."),
) -> None:
    """Predict one affordance map and draw it as a JET overlay on the image (red high, blue low,
    as in the paper's figures): the argmax ringed in white, explorations made on this same view
    ringed green (success) or red (failure)."""
    from vtmodels.prediction.predict_map import predict_map, write_prediction

    pred = predict_map(run, image, explorations, affordance=affordance, device=device)
    files = write_prediction(pred, out, scale=scale, alpha=alpha, normalize=normalize)
    x, y = pred.argmax
    n_ok = sum(e.success for e in pred.explorations)
    typer.echo(
        f"{pred.model_name} ({pred.modality}), {pred.affordance}, "
        f"{len(pred.explorations)} explorations ({n_ok} successful): "
        f"argmax x={x} y={y} px of 88 x 88, p={pred.peak:.3f}; "
        f"map min {float(pred.map.min()):.3f}, mean {float(pred.map.mean()):.3f}"
    )
    for note in pred.notes:
        typer.echo(f"note: {note}")
    w, h = files.size
    shown = f", {files.supports}" if files.supports is not None else ""
    typer.echo(f"wrote {files.overlay} ({w}x{h} px), {files.raw_map}{shown}")


def explorations(
    dataset: Path = typer.Argument(..., help="A vt dataset file (.h5)."),
    config: str = typer.Option(..., "--config", help='Configuration name, e.g. "T/w2".'),
    out: Path = typer.Option(
        ..., "-o", "--output", help="Folder for query.png, exp.json and views/ (created)."
    ),
    affordance: str = typer.Option(
        "grasp", "--affordance", "-a", help="grasp, push_translate, push_cw or push_ccw."
    ),
    k: int = typer.Option(5, "--k", help="Number of explorations (default 5, the paper's)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the sample draw (default 0)."),
) -> None:
    """Write an example input for vt predict from a dataset: k + 1 samples of one configuration,
    the first as query.png, the others as the explorations of exp.json (point, success, F/T,
    tactile, angle); the query's true point and outcome are recorded under exp.json's source."""
    from vtdata.store import load_dataset
    from vtmodels.prediction.explorations import export_explorations

    files = export_explorations(
        load_dataset(dataset), config, out, affordance=affordance, k=k, seed=seed
    )
    typer.echo(
        f"wrote {files.explorations} ({len(files.exploration_samples)} explorations, "
        f"{files.n_successful} successful) and {files.query_image} (sample {files.query_sample})"
    )


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    app.command("predict")(predict)
    app.command("explorations")(explorations)
