"""``vt train MODEL DATA.h5 ...``: train an affordance model (AGN, AGN-T, baseline) on one fold.

One sub-command per registered model (:data:`vtmodels.catalogue.MODALITIES`, the names of
:data:`vtmodels.registry.MODELS`): ``vt train agn``,
``vt train agn-t``, ``vt train baseline``, ... ``vt train agn --modality ft+tactile`` is AGN-T and
is recorded as ``agn-t``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from vtmodels.catalogue import DESCRIPTIONS, MODALITIES
from vtmodels.training.recipes import DEFAULT_RECIPE, recipes_help


def _make_command(name: str) -> Any:
    default_modality = MODALITIES[name]

    def command(
        data: Path = typer.Argument(..., help="A vt dataset file (.h5)."),
        output: Path = typer.Option(
            ..., "-o", "--output", help="Run folder: checkpoints, curve.png, history.json."
        ),
        modality: str = typer.Option(
            default_modality,
            "--modality",
            help=f"Touch input of the supports: none, ft, tactile, ft+tactile (default "
            f"{default_modality}).",
        ),
        splits: Path | None = typer.Option(
            None,
            "--splits",
            help="Split file from `vt split`. Default: make the 5-fold split from --seed and "
            "record it as RUN/splits.json.",
        ),
        fold: int = typer.Option(0, "--fold", help="Fold whose training part is used (default 0)."),
        setting: str = typer.Option(
            "seen", "--setting", help="seen (held-out configurations) or unseen (held-out objects)."
        ),
        k: int = typer.Option(
            5, "--k", help="Previous explorations (supports) per training episode, at most."
        ),
        k_min: int = typer.Option(
            0,
            "--k-min",
            help="Fewest supports per training episode: each episode keeps a number drawn"
            " uniformly from k-min..k, so one model serves every k in that range (default 0:"
            " also the map before the first exploration).",
        ),
        epochs: int = typer.Option(
            1000,
            "--epochs",
            help="Epochs (default 1000, the paper's; an epoch is one episode per training "
            "sample and affordance).",
        ),
        max_steps: int | None = typer.Option(
            None, "--max-steps", help="Stop after this many optimiser steps in all."
        ),
        max_steps_per_epoch: int | None = typer.Option(
            None, "--max-steps-per-epoch", help="At most this many batches per epoch."
        ),
        affordance: str | None = typer.Option(
            None,
            "--affordance",
            help="Comma-separated affordances to train on (grasp, push_translate, push_cw, "
            "push_ccw). Default: all the data has; the baseline takes one (default grasp).",
        ),
        batch_size: int = typer.Option(
            32, "--batch-size", help="Episodes per step (per process under torchrun)."
        ),
        recipe: str = typer.Option(
            DEFAULT_RECIPE,
            "--recipe",
            help=f"Training recipe: {recipes_help()}. Default {DEFAULT_RECIPE}.",
        ),
        lr: float | None = typer.Option(
            None, "--lr", help="Adam learning rate (default: the recipe's; paper: 5e-4)."
        ),
        weight_decay: float | None = typer.Option(
            None, "--weight-decay", help="Adam L2 weight decay (default: the recipe's; 2e-4)."
        ),
        seed: int = typer.Option(0, "--seed", help="Seed of weights, supports, flips, order."),
        augment: bool = typer.Option(
            True, "--augment/--no-augment", help="Random horizontal and vertical flips."
        ),
        device: str = typer.Option("cpu", "--device", help="cpu or cuda."),
        precision: str = typer.Option(
            "fp32", "--precision", help="fp32, or bf16 (autocast + channels-last; loss in fp32)."
        ),
        workers: int = typer.Option(0, "--workers", help="DataLoader worker processes."),
        eval_every: int = typer.Option(
            1, "--eval-every", help="Test-part loss on the curve every N epochs (0: never)."
        ),
        keep_checkpoints: int = typer.Option(
            2, "--keep-checkpoints", help="Newest epoch checkpoints kept (0: all)."
        ),
        resume: bool = typer.Option(
            False, "--resume", help="Continue the run in the output folder (same options)."
        ),
    ) -> None:
        from vtmodels.training.train import train_from_files
        from vtmodels.training.train_config import TrainConfig

        cfg = TrainConfig(
            model=name,
            modality=modality,
            affordances=(
                tuple(a.strip() for a in affordance.split(",") if a.strip()) if affordance else None
            ),
            setting=setting,
            fold=fold,
            k=k,
            k_min=k_min,
            epochs=epochs,
            max_steps=max_steps,
            max_steps_per_epoch=max_steps_per_epoch,
            batch_size=batch_size,
            recipe=recipe,
            lr=lr,
            weight_decay=weight_decay,
            seed=seed,
            augment=augment,
            device=device,
            precision=precision,
            num_workers=workers,
            eval_every=eval_every,
            keep_checkpoints=keep_checkpoints,
            resume=resume,
        )
        console = Console(stderr=True)
        writer = int(os.environ.get("RANK", "0")) == 0
        bar = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("loss {task.fields[loss]}"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=console,
            disable=not writer,
        )
        task = bar.add_task(f"train {name}", total=None, loss="-")

        def on_progress(done: int, total: int) -> None:
            if not bar.live.is_started:  # drawn once the inputs are checked and training starts
                bar.start()
            bar.update(task, completed=done, total=total)

        def on_metrics(m: dict[str, float]) -> None:
            bar.update(task, loss=f"{m['loss']:.4f}", description=f"epoch {m['epoch']:g}")

        try:
            run = train_from_files(data, splits, cfg, output, on_progress, on_metrics=on_metrics)
        finally:
            if bar.live.is_started:
                bar.stop()
        if writer:
            meta = json.loads((run / "checkpoint.json").read_text(encoding="utf-8"))
            metrics = ", ".join(f"{k} {v:.4f}" for k, v in meta["metrics"].items() if "loss" in k)
            files = [run / n for n in ("checkpoint.json", "model.safetensors", "curve.png")]
            Console().print(
                f"{meta['model']}: step {meta['step']}, {meta['epoch']}/{meta['epochs']} epochs "
                f"complete: {metrics}\nwrote {', '.join(str(f) for f in files if f.exists())}",
                soft_wrap=True,
            )

    command.__doc__ = (
        f"{DESCRIPTIONS[name]}.\n\nTrains on the training part of one fold with Adam and writes a "
        "checkpoint folder every epoch (safetensors + JSON). Runs under torchrun "
        "(DistributedDataParallel) unchanged."
    )
    return command


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    for name in MODALITIES:
        groups["train"].command(name)(_make_command(name))
