"""``vt score RUN/ DATA.h5 --splits SPLITS.json --fold F --setting S --k 5 -o RESULTS/``: score
one trained run on its fold's fixed evaluation episodes and write its results file."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from .options import parse_ints

# vtmodels.evaluation.reference.REFERENCES, spelt here so that `vt score --help` imports no torch
REFERENCE_NAMES = ("chance", "centroid", "supports", "taught-oracle", "visible-oracle", "oracle")
_REFERENCE_HELP = ", ".join(REFERENCE_NAMES)


def score(
    run: Path = typer.Argument(
        ...,
        help="Training run folder (model.safetensors + checkpoint.json), or a reference scorer:"
        f" {_REFERENCE_HELP} (oracle: simulated data only).",
    ),
    data: Path = typer.Argument(..., help="The dataset file the run was trained on (.h5)."),
    splits: Path = typer.Option(..., "--splits", help="The split file the run was trained with."),
    fold: int = typer.Option(..., "--fold", help="Fold index, 0-based."),
    setting: str = typer.Option(..., "--setting", help="seen or unseen."),
    k: str = typer.Option(
        "0,5", "--k", help="Supports per episode, comma list from 0 (the image alone), e.g. 0,1,5."
    ),
    output: Path = typer.Option(
        ...,
        "-o",
        "--output",
        help="Results folder: the file <model>_<setting>_fold<F>.result.json goes here; the"
        " episode lists are read from (or drawn into) its episodes/ folder.",
    ),
    budget: str = typer.Option(
        "",
        "--budget",
        help="Budget name to record (quick, cpu, paper, custom); default: from the checkpoint.",
    ),
    episode_seed: int = typer.Option(0, "--episode-seed", help="Seed of the evaluation episodes."),
    batch_size: int = typer.Option(64, "--batch-size", help="Episodes per forward pass."),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda."),
    precision: str = typer.Option(
        "", "--precision", help="fp32 or bf16 forward pass; default: the run's training precision."
    ),
) -> None:
    """Score a run: AUROC per affordance and k from the map value at each query's point."""
    from vtmodels.evaluation.scoring import score_to_file

    path = score_to_file(
        run,
        data,
        splits,
        fold=fold,
        setting=setting,
        ks=parse_ints(k, "--k"),
        out_dir=output,
        budget=budget or None,
        episode_seed=episode_seed,
        batch_size=batch_size,
        device=device,
        precision=precision or None,
    )
    Console(stderr=True).print(f"-> {path}")


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    app.command("score")(score)
