"""``vt show DATASET.h5 --config NAME -o SHEET.png``: look at a configuration's samples."""

from __future__ import annotations

from pathlib import Path

import typer

from vtdata.errors import VtError


def show(
    dataset: Path = typer.Argument(..., help="A vt dataset file (.h5)."),
    config: str = typer.Option(..., "--config", help='Configuration name, e.g. "T/w2".'),
    out: Path = typer.Option(Path("sheet.png"), "-o", "--out", help="Output PNG."),
    action: str = typer.Option("all", help="grasp, push or all."),
    max_samples: int = typer.Option(48, help="At most this many samples (first in file order)."),
    columns: int = typer.Option(8, help="Tiles per row."),
    zoom: int = typer.Option(3, help="Enlargement of each 88x88 image (nearest neighbour)."),
) -> None:
    """Write a contact sheet PNG of one configuration's samples, exploration points coloured by
    outcome: grasp green stable / red fail; push yellow translate, blue cw, grey ccw, red mixed."""
    import cv2

    from vtdata.atomic import write_bytes_atomic
    from vtdata.contact_sheet import contact_sheet
    from vtdata.store import load_dataset

    actions = {"all": None, "grasp": 0, "push": 1}
    if action not in actions:
        raise VtError(f"--action {action!r}: expected one of grasp, push, all")
    ds = load_dataset(dataset)
    sheet = contact_sheet(
        ds, config, action=actions[action], max_samples=max_samples, columns=columns, zoom=zoom
    )
    ok, png = cv2.imencode(".png", cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    if not ok:
        raise VtError(f"{out}: could not encode the PNG")
    write_bytes_atomic(out, png.tobytes())
    typer.echo(f"wrote {out} ({sheet.shape[1]}x{sheet.shape[0]} px)")


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    app.command("show")(show)
