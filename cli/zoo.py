"""``vt zoo list`` and ``vt zoo show NAME [--results DIR]``: the named model recipes."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.console import Console
from rich.table import Table

if TYPE_CHECKING:
    import pandas as pd

    from vtmodels.zoo import Recipe

# The columns a reader compares with the paper's; vtmodels.zoo.LOCAL_COLUMNS has the rest.
_LOCAL_VIEW = (
    "dataset",
    "setting",
    "affordance",
    "k",
    "metric",
    "display",
    "folds",
    "epochs",
    "budget",
)


def _cell(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def _frame_table(df: pd.DataFrame, title: str) -> Table:
    table = Table(title=title, title_justify="left")
    for col in df.columns:
        right = col in ("k", "mean", "folds", "epochs")
        table.add_column(str(col), justify="right" if right else "left", overflow="fold")
    for row in df.itertuples(index=False):
        table.add_row(*(_cell(v) for v in row))
    return table


def list_command(
    as_json: bool = typer.Option(
        False, "--json", help="Print the recipes as JSON (name, kind, description, config, ...)."
    ),
) -> None:
    """Every recipe in the zoo: the registered affordance models, the location classifier and
    the offline DQN per state, with the paper's name and section."""
    from vtmodels.rl.zoo import recipes

    found = recipes()
    if as_json:
        typer.echo(json.dumps([r.to_dict() for r in found.values()], indent=1))
        return
    table = Table(title="vt model zoo (vt zoo show NAME for config, figures, results)")
    table.add_column("name", no_wrap=True)
    table.add_column("kind", no_wrap=True)
    table.add_column("in the paper: section", ratio=1)
    table.add_column("description", ratio=2)
    for r in found.values():
        paper = f"{r.paper_name}: {r.section}" if r.paper_name else r.section
        table.add_row(r.name, r.kind, paper, r.description)
    Console().print(table)


def _summary_table(r: Recipe) -> Table:
    table = Table(title=f"recipe {r.name}", title_justify="left", show_header=False)
    table.add_column("field", style="bold", no_wrap=True)
    table.add_column("value")
    for field, value in (
        ("kind", r.kind),
        ("description", r.description),
        ("paper name", r.paper_name or "- (not in the paper)"),
        ("paper section", r.section),
        ("reference", r.reference),
        ("train", r.train),
    ):
        table.add_row(field, value)
    return table


def _config_table(r: Recipe) -> Table:
    table = Table(title="registered config (defaults)", title_justify="left")
    table.add_column("field", no_wrap=True)
    table.add_column("value")
    for key, value in r.config.items():
        table.add_row(key, json.dumps(value))
    return table


def show_command(
    name: str = typer.Argument(..., help="Recipe name (vt zoo list names them)."),
    results: Path | None = typer.Option(
        None,
        "--results",
        help="Results folder searched recursively for this model's *.result.json files (vt eval, "
        "vt score) and policy_results.json files (vt eval-policy); the best run per dataset, "
        "setting, affordance, k and metric is shown.",
    ),
) -> None:
    """One recipe: description, registered config, paper reference and section, the paper's
    reported figures, and the best local results found under --results."""
    from vtmodels.rl.zoo import local_results, recipe, reported_figures

    r = recipe(name)
    reported = reported_figures(name)
    local = local_results(name, results) if results is not None else None
    console = Console()
    console.print(_summary_table(r))
    console.print(_config_table(r))
    if len(reported):
        console.print(
            _frame_table(
                reported,
                "reported in the paper (auroc: mean ± sd over five folds; success_rate: share "
                "of attempts; k: previous explorations)",
            )
        )
    else:
        console.print("reported in the paper: no figures for this model")
    if local is None:
        console.print("local results: pass --results DIR to search a results folder")
    elif len(local):
        pairs = zip(local.n_folds, local.n_folds_split, strict=True)
        view = local.assign(folds=[f"{_cell(a)}/{_cell(b)}" for a, b in pairs])
        console.print(_frame_table(view[list(_LOCAL_VIEW)], f"best local results under {results}"))
    else:
        console.print(f"local results: no results files for {name} under {results}")


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    groups["zoo"].command("list")(list_command)
    groups["zoo"].command("show")(show_command)
