"""``vt quickstart [-o DIR]``: simulate a small built-in dataset, split it, cross-validate the
paper's three models on it with a small budget and print the leaderboard beside the paper's."""

from __future__ import annotations

import time
from pathlib import Path

import typer
from rich.console import Console

from vtmodels.budgets import (
    QUICKSTART_FOLDS,
    QUICKSTART_JOBS,
    QUICKSTART_MODELS,
    QUICKSTART_PROFILE,
    QUICKSTART_SCALE,
    QUICKSTART_SETTINGS,
)

from .evaluate import parse_ints, parse_names, print_summary
from .progress import progress_bar


def quickstart_command(
    output: Path = typer.Option(Path("vt-quickstart"), "-o", "--output", help="Working folder."),
    profile: str = typer.Option(QUICKSTART_PROFILE, "--profile", help="sim-vtgp or sim-ycbusr."),
    scale: float = typer.Option(
        QUICKSTART_SCALE, "--scale", help="Fraction of the profile's full sample count."
    ),
    models: str = typer.Option(",".join(QUICKSTART_MODELS), "--models", help="Models, comma list."),
    settings: str = typer.Option(
        ",".join(QUICKSTART_SETTINGS), "--settings", help="seen, unseen, or both."
    ),
    folds: str = typer.Option(
        ",".join(map(str, QUICKSTART_FOLDS)),
        "--folds",
        help="Folds of the 5-fold split to run, comma list, or 'all'.",
    ),
    k: str = typer.Option(
        "0,5",
        "--k",
        help="Supports per episode, comma list from 0 (the image alone); one model per fold"
        " serves every k.",
    ),
    budget: str = typer.Option(
        "quick", "--budget", help="Training budget (quick: 300 steps per fold; cpu; paper)."
    ),
    jobs: int = typer.Option(
        QUICKSTART_JOBS, "--jobs", help="Folds and models trained in parallel processes."
    ),
    precision: str = typer.Option(
        "auto",
        "--precision",
        help="fp32, bf16, or auto: bf16 where the CPU has bf16 kernels (AMX, AVX-512), else fp32.",
    ),
) -> None:
    """The chain on the built-in simulator in a few minutes on 2 CPU cores: simulate -> split
    (5 folds) -> train and score the models on the asked folds (default: baseline and AGN-T on
    fold 0 of the seen setting, 300 steps each) -> the leaderboard beside the chance, centroid
    and oracle rows of the same episodes and the paper's figures."""
    from vtmodels.evaluation.eval_config import EvalConfig
    from vtmodels.evaluation.evaluate import fastest_precision, quickstart

    console = Console()
    only = None if folds.strip() == "all" else parse_ints(folds, "--folds")
    cfg = EvalConfig(
        models=parse_names(models),
        settings=parse_names(settings),
        only_folds=only,
        ks=parse_ints(k, "--k"),
        budget=budget,
        jobs=jobs,
        precision=fastest_precision() if precision == "auto" else precision,
    )
    which = "all 5 folds" if only is None else f"fold {', '.join(map(str, only))} of 5"
    console.print(
        f"simulate {profile} (scale {scale}) -> split (5 folds) -> train and score"
        f" {', '.join(cfg.models)} on {which}, {', '.join(cfg.settings)}"
        f" ({cfg.budget} budget, {cfg.precision}) in {output}"
    )
    t0 = time.perf_counter()
    with progress_bar("train + score", "folds") as progress:
        summary = quickstart(output, profile=profile, scale=scale, config=cfg, progress=progress)
    print_summary(summary, console)
    console.print(
        f"{which}, {', '.join(cfg.settings)}: the sd over folds needs more than one fold"
        f" (--folds all); took {time.perf_counter() - t0:.0f} s"
    )


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    app.command("quickstart")(quickstart_command)
