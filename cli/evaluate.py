"""``vt eval --folds 5 DATA.h5 --models baseline,agn,agn-t -o RESULTS/``: cross-validated AUROC
(paper section IV-B), results files, leaderboard CSV and ROC curves."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.console import Console

from vtdata.errors import VtError
from vtmodels.budgets import BUDGETS
from vtmodels.training.recipes import recipes_help

from .leaderboard import print_leaderboard
from .options import parse_ints, parse_names
from .progress import progress_bar

_BUDGET_HELP = "; ".join(f"{b.name}: {b.description}" for b in BUDGETS.values())


if TYPE_CHECKING:
    from vtmodels.evaluation.evaluate import EvalSummary


def print_summary(summary: EvalSummary, console: Console) -> None:
    """The leaderboard of this evaluation beside the paper's figures for the same dataset."""
    import pandas as pd

    from vtmodels.evaluation.leaderboard import paper_dataset, reported_rows

    df = summary.leaderboard
    if df is not None and len(df):
        datasets = {paper_dataset(d) for d in df["dataset"]}
        paper = reported_rows()
        paper = paper[paper["dataset"].isin(datasets) & paper["model"].isin(set(df["model"]))]
        # Only the paper rows whose (affordance, k, setting) we measured: the table stays readable.
        measured = set(zip(df["affordance"], df["k"], df["setting"], strict=True))
        keep = [
            key in measured
            for key in zip(paper["affordance"], paper["k"], paper["setting"], strict=True)
        ]
        both = pd.concat([df, paper[keep]], ignore_index=True)
        print_leaderboard(both, console, compare=True)
    console.print(
        f"{len(summary.results)} results files in {summary.out_dir}"
        + (f" ({len(summary.skipped)} already finished, not recomputed)" if summary.skipped else "")
        + (
            f", and {len(summary.references)} of the reference rows ("
            + ", ".join(_reference_names(summary.references))
            + ") on the same episodes"
            if summary.references
            else ""
        )
    )
    if summary.missing:
        console.print(
            f"[yellow]{len(summary.missing)} planned results missing[/yellow]: "
            + ", ".join(summary.missing[:6])
            + (" ..." if len(summary.missing) > 6 else "")
        )
    if summary.undefined:
        console.print(
            f"{len(summary.undefined)} fold AUROCs undefined (the fold's episodes of that"
            " affordance are all successes or all failures): recorded as NaN, left out of the"
            " mean (n_folds says how many folds count)"
        )
    if summary.leaderboard_csv is not None:
        console.print(f"leaderboard -> {summary.leaderboard_csv}")
    for p in summary.plots:
        what = "AUROC against k" if p.name.startswith("auroc_k_") else "ROC curves"
        console.print(f"{what} -> {p}")


def _reference_names(paths: list[Path]) -> list[str]:
    """The reference rows' names in the order of the results files (``NAME_setting_foldF``)."""
    return list(dict.fromkeys(p.name.split("_")[0] for p in paths))


def eval_command(
    data: Path = typer.Argument(None, help="Dataset file (.h5); not needed with --collect."),
    output: Path = typer.Option(..., "-o", "--output", help="Results folder (made if absent)."),
    folds: int = typer.Option(5, "--folds", help="Number of cross-validation folds."),
    models: str = typer.Option(
        "baseline,agn,agn-t", "--models", help="Registered model names, comma list."
    ),
    settings: str = typer.Option("seen,unseen", "--settings", help="seen, unseen, or both."),
    k: str = typer.Option(
        "0,5",
        "--k",
        help="Supports (previous explorations) per episode, comma list from 0 (the image alone)"
        " to 5; one model trained once serves every k.",
    ),
    budget: str = typer.Option("cpu", "--budget", help=f"Named training budget. {_BUDGET_HELP}."),
    epochs: int = typer.Option(None, "--epochs", help="Training epochs (overrides the budget)."),
    max_steps_per_epoch: int = typer.Option(
        None,
        "--max-steps-per-epoch",
        help="Cap on optimiser steps per epoch (overrides the budget; 0: no cap).",
    ),
    max_steps: int = typer.Option(
        None,
        "--max-steps",
        help="Cap on optimiser steps per fold in all (overrides the budget; 0: no cap).",
    ),
    recipe: str = typer.Option(
        None,
        "--recipe",
        help=f"Training recipe: {recipes_help()}. Default: the budget's.",
    ),
    splits: Path = typer.Option(
        None, "--splits", help="Use this split file (default: RESULTS/splits.json, made if absent)."
    ),
    jobs: int = typer.Option(1, "--jobs", help="Folds trained in parallel processes."),
    emit: bool = typer.Option(
        False,
        "--emit-jobs",
        help="Print one 'vt train ... && vt score ...' line per (model, setting, fold) for a"
        " scheduler instead of running them; then run vt eval --collect -o RESULTS/.",
    ),
    collect_only: bool = typer.Option(
        False, "--collect", help="Assemble the results files in RESULTS/ (leaderboard, ROC)."
    ),
    precision: str = typer.Option("fp32", "--precision", help="fp32 or bf16 (autocast) training."),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda."),
    seed: int = typer.Option(0, "--seed", help="Training seed."),
    split_seed: int = typer.Option(0, "--split-seed", help="Seed of a split made here."),
    episode_seed: int = typer.Option(0, "--episode-seed", help="Seed of the evaluation episodes."),
    batch_size: int = typer.Option(32, "--batch-size", help="Training batch size (episodes)."),
    tiny: bool = typer.Option(
        False, "--tiny", help="The models' tiny sizes (a few channels): smoke tests, not results."
    ),
) -> None:
    """Cross-validate models: train each on every fold's training part, score the fold's fixed
    episodes (the same for every model), write one results file per (model, setting, fold),
    the leaderboard CSV (AUROC mean ± sd over folds, ddof = 1) and ROC curve PNGs."""
    from vtmodels.evaluation.eval_config import EvalConfig
    from vtmodels.evaluation.eval_jobs import emit_jobs
    from vtmodels.evaluation.evaluate import collect, evaluate

    console = Console()
    if collect_only:
        print_summary(collect(output), console)
        return
    if data is None:
        raise VtError("DATA.h5 is missing: vt eval DATA.h5 -o RESULTS/ (or --collect)")
    cfg = EvalConfig(
        models=parse_names(models),
        settings=parse_names(settings),
        ks=parse_ints(k, "--k"),
        n_folds=folds,
        budget=budget,
        epochs=epochs,
        max_steps_per_epoch=max_steps_per_epoch,
        max_steps=max_steps,
        recipe=recipe,
        precision=precision,
        device=device,
        seed=seed,
        split_seed=split_seed,
        episode_seed=episode_seed,
        batch_size=batch_size,
        jobs=jobs,
        tiny=tiny,
    )
    if emit:
        for train_cmd, score_cmd in emit_jobs(data, output, cfg, splits_path=splits):
            typer.echo(f"{train_cmd} && {score_cmd}")
        return
    t0 = time.perf_counter()
    with progress_bar("train + score", "folds") as progress:
        summary = evaluate(data, output, cfg, splits_path=splits, progress=progress)
    print_summary(summary, console)
    console.print(f"took {time.perf_counter() - t0:.0f} s with --jobs {cfg.jobs}")


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    app.command("eval")(eval_command)
