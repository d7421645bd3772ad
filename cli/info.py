"""``vt info DATASET.h5``: counts, success rates, sensors, checksum and a validation verdict."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.2f} %"


def info(
    dataset: Path = typer.Argument(..., help="A vt dataset file (.h5)."),
) -> None:
    """Summarise and validate a dataset: counts per object, configuration, action and outcome,
    success rates, which sensors are present, the file's sha256."""
    from vtdata.summary import summarize

    s = summarize(dataset)
    con = Console()
    con.print(f"[bold]{s.path}[/bold]  name={s.name}  source={s.source}")
    con.print(f"sha256 {s.sha256}")
    h, w = s.image_size
    con.print(f"{s.n_samples} samples, images {h}x{w}")
    t = Table(title="objects")
    for col in ("object", "configs", "grasps", "pushes", "grasp success"):
        t.add_column(col, justify="right" if col != "object" else "left")
    for o in s.per_object:
        t.add_row(
            o["object"],
            str(o["n_configs"]),
            str(o["n_grasp"]),
            str(o["n_push"]),
            _pct(o["grasp_success"]),
        )
    con.print(t)
    t = Table(title="configurations")
    for col in ("config", "grasps", "grasp success", "pushes", "mixed/translate/cw/ccw"):
        t.add_column(col, justify="right" if col != "config" else "left")
    for c in s.per_config:
        po = c["push_outcomes"]
        t.add_row(
            c["config"],
            str(c["n_grasp"]),
            _pct(c["grasp_success"]),
            str(c["n_push"]),
            "/".join(str(po[k]) for k in ("mixed", "translate", "cw", "ccw"))
            if c["n_push"]
            else "-",
        )
    con.print(t)
    t = Table(title="actions and outcomes")
    t.add_column("action")
    t.add_column("outcomes")
    for action, outcomes in s.per_action.items():
        t.add_row(action, ", ".join(f"{k} {v}" for k, v in outcomes.items()))
    con.print(t)
    con.print("success rates: " + ", ".join(f"{k} {_pct(v)}" for k, v in s.success_rate.items()))
    con.print("sensors: " + ", ".join(f"{k} {v}" for k, v in s.sensors.items()))
    con.print(f"actions: {s.angles}")
    con.print(f"[green]{s.verdict}[/green]")


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    app.command("info")(info)
