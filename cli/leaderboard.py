"""``vt leaderboard export|show RESULTS/``: the results folder as one row per (model, dataset,
setting, affordance, k, metric), optionally beside the paper's Tables I-III."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.console import Console
from rich.table import Table

from vtdata.errors import VtError

if TYPE_CHECKING:
    import pandas as pd

_TEXT_COLUMNS = ("model", "dataset", "source", "setting", "affordance")


def rich_table(df: pd.DataFrame, title: str = "") -> Table:
    """``df`` as a rich table; numbers right-aligned, paper rows dimmed."""
    import pandas as pd

    view = df.map(lambda v: "" if pd.isna(v) else str(v))
    table = Table(title=title or None)
    for col in view.columns:
        left = col in _TEXT_COLUMNS
        table.add_column(str(col), justify="left" if left else "right")
    source = df["source"].tolist() if "source" in df.columns else [""] * len(df)
    for row, src in zip(view.itertuples(index=False), source, strict=True):
        table.add_row(*row, style="dim" if src == "paper" else None)
    return table


def print_leaderboard(
    df: pd.DataFrame, console: Console, markdown: bool = False, compare: bool = False
) -> None:
    """Print the leaderboard view (``compare``: models side by side) as a table or Markdown."""
    from vtmodels.evaluation.leaderboard import show_frame, side_by_side, to_markdown

    view = side_by_side(df) if compare else show_frame(df)
    if markdown:
        typer.echo(to_markdown(view), nl=False)
        return
    table = rich_table(view, title="AUROC, mean ± sd over folds (ddof = 1)")
    # Wide enough for every cell on one line: a table of figures must not be truncated.
    needed = sum(max([len(str(c)), *(len(str(v)) for v in view[c])]) + 3 for c in view.columns)
    if console.width < needed:
        console.width = needed
    console.print(table)


def export_command(
    results: Path = typer.Argument(..., help="Results folder (searched recursively)."),
    output: Path = typer.Option(
        ..., "-o", "--output", help="CSV file to write (DESIGN section 8 columns, in order)."
    ),
    include_reported: bool = typer.Option(
        False, "--include-reported", help="Add the paper's Tables I-III rows (source=paper)."
    ),
) -> None:
    """Write the leaderboard CSV: one row per (model, dataset, setting, affordance, k, metric),
    per-fold AUROC in fold_0..fold_4, mean and sample sd (ddof = 1) over the defined folds."""
    from vtmodels.evaluation.leaderboard import export, write_csv

    if output.exists() and output.is_dir():
        raise VtError(f"{output}: is a folder, expected a CSV file name")
    df = export(results, include_reported=include_reported)
    write_csv(df, output)
    Console(stderr=True).print(f"{len(df)} rows -> {output}")


def show_command(
    results: Path = typer.Argument(..., help="Results folder (searched recursively)."),
    markdown: bool = typer.Option(False, "--markdown", help="Print a Markdown pipe table."),
    include_reported: bool = typer.Option(
        False, "--include-reported", help="Show the paper's Tables I-III rows too."
    ),
    compare: bool = typer.Option(
        False,
        "--compare",
        help="One row per (dataset, affordance, k, setting), models side by side; with"
        " --include-reported the paper's figure beside ours.",
    ),
) -> None:
    """Show the leaderboard of a results folder as a terminal table or as Markdown."""
    from vtmodels.evaluation.leaderboard import export

    df = export(results, include_reported=include_reported)
    print_leaderboard(df, Console(), markdown=markdown, compare=compare)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    groups["leaderboard"].command("export")(export_command)
    groups["leaderboard"].command("show")(show_command)
