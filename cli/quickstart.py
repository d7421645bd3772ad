"""``vt quickstart [-o DIR]``: simulate a small built-in dataset, split it, cross-validate the
paper's three models on it with a small budget and print the leaderboard beside the paper's."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from vtmodels.budgets import QUICKSTART_PROFILE, QUICKSTART_SCALE

from .evaluate import parse_ints, parse_names, print_summary
from .progress import progress_bar


def quickstart_command(
    output: Path = typer.Option(Path("vt-quickstart"), "-o", "--output", help="Working folder."),
    profile: str = typer.Option(QUICKSTART_PROFILE, "--profile", help="sim-vtgp or sim-ycbusr."),
    scale: float = typer.Option(
        QUICKSTART_SCALE, "--scale", help="Fraction of the profile's full sample count."
    ),
    models: str = typer.Option("baseline,agn,agn-t", "--models", help="Models, comma list."),
    k: str = typer.Option("5", "--k", help="Supports per episode, comma list."),
    budget: str = typer.Option("quick", "--budget", help="Training budget (quick, cpu, paper)."),
    jobs: int = typer.Option(1, "--jobs", help="Folds trained in parallel processes."),
    precision: str = typer.Option(
        "auto",
        "--precision",
        help="fp32, bf16, or auto: bf16 where the CPU has bf16 kernels (AMX, AVX-512), else fp32.",
    ),
) -> None:
    """The whole chain on the built-in simulator in a few minutes on 2 CPU cores: simulate ->
    split (5 folds, seen and unseen) -> train and score baseline, AGN, AGN-T -> leaderboard.
    The quick budget only shows the chain working; its AUROC is not a benchmark figure."""
    from vtmodels.evaluate import EvalConfig, fastest_precision, quickstart

    console = Console()
    cfg = EvalConfig(
        models=parse_names(models),
        ks=parse_ints(k, "--k"),
        budget=budget,
        jobs=jobs,
        precision=fastest_precision() if precision == "auto" else precision,
    )
    console.print(
        f"simulate {profile} (scale {scale}) -> split (5 folds) -> train and score"
        f" {', '.join(cfg.models)} ({cfg.budget} budget, {cfg.precision}) in {output}"
    )
    with progress_bar("train + score", "folds") as progress:
        summary = quickstart(output, profile=profile, scale=scale, config=cfg, progress=progress)
    print_summary(summary, console)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    app.command("quickstart")(quickstart_command)
