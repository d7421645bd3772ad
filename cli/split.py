"""``vt split DATASET.h5 --folds 5 -o SPLITS.json [--seed S]``: seen and unseen folds."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from vtdata.errors import VtError


def split(
    dataset: Path = typer.Argument(..., help="A vt dataset file (.h5)."),
    output: Path = typer.Option(..., "-o", "--output", help="The split file to write (.json)."),
    folds: int = typer.Option(5, "--folds", help="Number of cross-validation folds (default 5)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the fold assignment (default 0)."),
    settings: str = typer.Option(
        "seen,unseen",
        "--settings",
        help="Comma-separated settings to make: seen (hold out mass configurations), unseen"
        " (hold out whole objects). Default both.",
    ),
) -> None:
    """Make cross-validation folds in both settings of the paper (IV-A): `seen` holds out whole
    mass configurations (every object stays in training), `unseen` holds out whole objects.
    Writes JSON with the dataset's sha256 and the file's own sha256. Refuses (exit 2) when a
    setting cannot be made, saying which and why."""
    from vtdata.splits import SETTINGS, make_splits, write_splits
    from vtdata.store import file_sha256, load_dataset

    chosen = [s.strip() for s in settings.split(",") if s.strip()]
    unknown = [s for s in chosen if s not in SETTINGS]
    if unknown:
        raise VtError(f"--settings {unknown[0]!r} is unknown: expected seen, unseen or both")
    ds = load_dataset(dataset)
    doc = make_splits(
        ds, n_folds=folds, seed=seed, dataset_sha256=file_sha256(dataset), settings=chosen
    )
    write_splits(doc, output)
    con = Console()
    for setting, entries in doc["settings"].items():
        t = Table(title=f"{setting}: {folds} folds")
        for col in ("fold", "test configurations", "test objects", "n_train", "n_test"):
            t.add_column(col, justify="right" if col.startswith(("n_", "fold")) else "left")
        for e in entries:
            t.add_row(
                str(e["fold"]),
                ", ".join(e["test_configs"]),
                ", ".join(e["test_objects"]),
                str(e["n_train"]),
                str(e["n_test"]),
            )
        con.print(t)
    con.print(f"wrote {output}  sha256 {doc['sha256']}", soft_wrap=True)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    app.command("split")(split)
