"""Cross-validation as jobs for a cluster scheduler (``vt eval --emit-jobs``): one
``vt train`` and one ``vt score`` shell command per unfinished (model, setting, fold) of an
evaluation folder prepared by :mod:`vtmodels.evaluation.evaluate`, then ``vt eval --collect``.
"""

from __future__ import annotations

import os
import shlex
from pathlib import Path

from vtdata.errors import VtError
from vtmodels.evaluation.eval_config import EvalConfig, run_dir_for
from vtmodels.evaluation.evaluate import FoldTask, curve_every, finished, prepare

# --------------------------------------------------------------------------------------------
# Jobs for a cluster scheduler


def _train_command(task: FoldTask, data: str, splits: str) -> list[str]:
    """``vt train MODEL ...`` with the options :func:`_train_config` sets."""
    cfg = task.config
    if cfg.tiny:
        raise VtError("--emit-jobs cannot express tiny models (vt train has no such option)")
    argv = [
        "vt",
        "train",
        task.model,
        data,
        "--splits",
        splits,
        "--fold",
        str(task.fold),
        "--setting",
        task.setting,
        "--k",
        str(cfg.train_k),
        "--epochs",
        str(cfg.epochs),
    ]
    if cfg.max_steps_per_epoch is not None:
        argv += ["--max-steps-per-epoch", str(cfg.max_steps_per_epoch)]
    if cfg.max_steps is not None:
        argv += ["--max-steps", str(cfg.max_steps)]
    argv += [
        "--recipe",
        cfg.recipe or "fast",
        "--batch-size",
        str(cfg.batch_size),
        "--seed",
        str(cfg.seed),
        "--precision",
        cfg.precision,
        "--device",
        cfg.device,
        "--eval-every",
        str(curve_every(cfg)),
        "--resume",
        "-o",
        str(run_dir_for(Path(task.out_dir), task.model, task.setting, task.fold)),
    ]
    return argv


def _score_command(task: FoldTask, data: str, splits: str) -> list[str]:
    cfg = task.config
    return [
        "vt",
        "score",
        str(run_dir_for(Path(task.out_dir), task.model, task.setting, task.fold)),
        data,
        "--splits",
        splits,
        "--fold",
        str(task.fold),
        "--setting",
        task.setting,
        "--k",
        ",".join(str(k) for k in cfg.ks),
        "--budget",
        cfg.budget,
        "--episode-seed",
        str(cfg.episode_seed),
        "--batch-size",
        str(cfg.eval_batch_size),
        "--device",
        cfg.device,
        "--precision",
        cfg.precision,
        "-o",
        task.out_dir,
    ]


def emit_jobs(
    data_path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    config: EvalConfig,
    *,
    splits_path: str | os.PathLike[str] | None = None,
) -> list[tuple[str, str]]:
    """Prepare ``out_dir`` (split file, episode lists, plan) and return one (``vt train``,
    ``vt score``) shell command pair per unfinished (model, setting, fold); run each pair in
    order (a scheduler may run pairs in parallel), then :func:`collect`."""
    cfg = config.resolved()
    out = Path(out_dir)
    _, splits, sp, tasks, episodes_sha = prepare(
        Path(data_path), out, cfg, None if splits_path is None else Path(splits_path)
    )
    pairs = []
    for t in tasks:
        if finished(t, splits, episodes_sha[(t.setting, t.fold)]):
            continue
        pairs.append(
            (
                shlex.join(_train_command(t, str(data_path), str(sp))),
                shlex.join(_score_command(t, str(data_path), str(sp))),
            )
        )
    return pairs
