"""Cross-validated evaluation (paper section IV-B, DESIGN section 8): ``vt eval --folds 5``.

For every model, setting (``seen``, ``unseen``) and fold of a split file:

1. train the model on the fold's training part (:func:`vtmodels.train.train`, budget below);
2. score the fold's fixed evaluation episodes, the same list for every model
   (:func:`vtdata.episodes.make_eval_episodes` over the fold's test part, one list per k, saved
   under ``RESULTS/episodes/`` with its sha256): the score of an episode is the predicted map at
   the query's point (:func:`vtmodels.predict.predict_scores`, nearest pixel, forward pass in the
   training precision), its label the query's success for the queried affordance;
3. write one results file (:mod:`vtmodels.results`) with the AUROC per (affordance, k).

A model answers the affordances it was built for (``model.affordances``; the baseline answers one,
``grasp``, as in the paper's Tables I and II) and is scored on the episodes of those affordances.
Each model is trained once per fold, with ``train_k = max(k)`` supports per episode, and scored at
every requested k (the AGN and the baseline average supports per group, so any k is a valid
input; the paper's Table I scores k = 4 and 5).

The layout of a results folder::

    RESULTS/eval.json                          what was asked (data, split, models, budget)
    RESULTS/splits.json                        made here unless --splits names one
    RESULTS/episodes/seen_fold0_k5.json        the fixed evaluation episodes
    RESULTS/runs/agn-t/seen/fold0/             the training run (checkpoints, curve)
    RESULTS/agn-t_seen_fold0.result.json       the results file
    RESULTS/leaderboard.csv, RESULTS/roc_<dataset>_<setting>.png

Re-running the same command skips every (model, setting, fold) whose results file exists and was
made with the same data, split, episodes and budget (a finished fold is never recomputed); an
interrupted training resumes from its last checkpoint. A results file made with another budget is
an error, not silently mixed in.

**Budgets** (:data:`vtmodels.budgets.BUDGETS`): the paper trains 1000 epochs with Adam 5e-4
(section III-A). Each budget names its epochs, its step caps and its training recipe
(:data:`vtmodels.recipes.RECIPES`); all of them are recorded in every results file (``budget``,
``epochs``, ``max_steps_per_epoch``, ``max_steps``, ``recipe``):

* ``quick``, 1 epoch x 3 steps, fast recipe: shows the chain working (``vt quickstart``).
* ``cpu``, 800 optimiser steps per fold, fast recipe (batch norm, Adam 2e-3 after a 50-step
  warm-up). On the development machine a bf16 step of AGN at batch 32, k = 5 takes about 0.4 s
  on one core (``bench/learn.py``), so a fold trains in about 5 min and the 50 folds of
  baseline + AGN + AGN-T on sim-vtgp and baseline + AGN on sim-ycbusr, both settings, take about
  2.2 h with ``--jobs 2``: an estimate from the step time, not a measured run.
* ``paper``, 1000 full epochs with the paper's recipe: on full-size sim-vtgp one epoch is about
  300 steps, so about 300 000 steps per fold: days per fold on a CPU, a GPU budget.

**Parallel folds** (``jobs = N``): tasks run in N spawned processes, each with
``torch.set_num_threads(max(1, cores // N))``. Results are deterministic for a given ``jobs``
(CPU training is seeded); a different thread count can change the last float bits of training.
"""

from __future__ import annotations

import json
import logging
import os
import shlex
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vtdata import __version__
from vtdata.atomic import write_text_atomic
from vtdata.episodes import (
    EpisodeDataset,
    EpisodeList,
    TouchStats,
    episode_loader,
    make_eval_episodes,
    touch_vectors,
)
from vtdata.errors import VtError
from vtdata.schema import AFFORDANCES
from vtdata.splits import Splits, load_splits, make_splits, write_splits
from vtdata.store import Dataset, file_sha256, load_dataset
from vtmodels.budgets import (
    BUDGETS,
    CUSTOM_BUDGET,
    QUICKSTART_FOLDS,
    QUICKSTART_JOBS,
    QUICKSTART_MODELS,
    QUICKSTART_PROFILE,
    QUICKSTART_SCALE,
    QUICKSTART_SETTINGS,
)
from vtmodels.checkpoint import load_checkpoint
from vtmodels.leaderboard import rows_from_results, write_csv
from vtmodels.predict import predict_scores
from vtmodels.reference import REFERENCES, references_for, score_reference
from vtmodels.registry import model_entry
from vtmodels.results import (
    RESULTS_FORMAT,
    SETTINGS,
    VtResultsError,
    canonical_sha256,
    combined_episodes_sha256,
    episode_records,
    git_commit,
    load_result,
    metrics_from_episodes,
    result_file_name,
    utc_now,
    write_result,
)
from vtmodels.roc import plot_roc_curves
from vtmodels.train import TrainConfig, train

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]
EVAL_FORMAT = 1
PLAN_FILE = "eval.json"
SPLITS_FILE = "splits.json"
LEADERBOARD_FILE = "leaderboard.csv"


# --------------------------------------------------------------------------------------------
# Budgets and configuration


@dataclass(frozen=True)
class EvalConfig:
    """What ``vt eval`` runs. ``epochs`` / ``max_steps_per_epoch`` / ``max_steps`` / ``recipe``
    left None take the budget's; setting any to another value makes the recorded budget
    ``custom``."""

    models: tuple[str, ...] = ("baseline", "agn", "agn-t")
    settings: tuple[str, ...] = SETTINGS
    ks: tuple[int, ...] = (5,)
    n_folds: int = 5
    only_folds: tuple[int, ...] | None = None  # run these folds of the split only (None: all)
    budget: str = "cpu"
    epochs: int | None = None
    max_steps_per_epoch: int | None = None
    max_steps: int | None = None
    recipe: str | None = None
    precision: str = "fp32"
    device: str = "cpu"
    seed: int = 0  # training seed (weights, episode draws, flips)
    split_seed: int = 0  # used when the split file is made here
    episode_seed: int = 0  # evaluation episodes
    batch_size: int = 32
    eval_batch_size: int = 64
    jobs: int = 1
    tiny: bool = False  # the models' tiny() sizes (a few channels): smoke tests only

    def __post_init__(self) -> None:
        if self.budget not in BUDGETS and self.budget != CUSTOM_BUDGET:
            raise VtError(
                f"budget {self.budget!r} is unknown: expected one of {', '.join(BUDGETS)}"
            )
        if not self.models:
            raise VtError("no model selected: expected e.g. --models baseline,agn,agn-t")
        for m in self.models:
            model_entry(m)
        for s in self.settings:
            if s not in SETTINGS:
                raise VtError(f"setting {s!r} is unknown: expected seen or unseen")
        if not self.settings:
            raise VtError("no setting selected: expected seen, unseen or both")
        if not self.ks or min(self.ks) < 1:
            raise VtError(f"--k {','.join(map(str, self.ks))}: expected one or more k >= 1")
        if self.jobs < 1:
            raise VtError(f"--jobs {self.jobs}: expected at least 1")
        if self.only_folds is not None and not (
            self.only_folds and all(0 <= f < self.n_folds for f in self.only_folds)
        ):
            raise VtError(
                f"folds {list(self.only_folds)}: expected indices in 0..{self.n_folds - 1}"
            )
        if self.epochs is not None and self.epochs < 1:
            raise VtError(f"--epochs {self.epochs}: expected at least 1")
        if self.max_steps_per_epoch is not None and self.max_steps_per_epoch < 0:
            raise VtError(
                f"--max-steps-per-epoch {self.max_steps_per_epoch}: expected 0 (no cap) or more"
            )

    def resolved(self) -> EvalConfig:
        """Epochs and step cap filled in from the budget (a cap of 0 means none); the budget
        becomes ``custom`` when they differ from the named budget's."""
        steps = None if self.max_steps_per_epoch == 0 else self.max_steps_per_epoch
        total = None if self.max_steps == 0 else self.max_steps
        if self.budget == CUSTOM_BUDGET:
            if self.epochs is None:
                raise VtError("a custom budget needs --epochs")
            return replace(
                self, max_steps_per_epoch=steps, max_steps=total, recipe=self.recipe or "fast"
            )
        b = BUDGETS[self.budget]
        epochs = b.epochs if self.epochs is None else self.epochs
        steps = b.max_steps_per_epoch if self.max_steps_per_epoch is None else steps
        total = b.max_steps if self.max_steps is None else total
        recipe = b.recipe if self.recipe is None else self.recipe
        custom = (epochs, steps, total, recipe) != (
            b.epochs,
            b.max_steps_per_epoch,
            b.max_steps,
            b.recipe,
        )
        return replace(
            self,
            budget=CUSTOM_BUDGET if custom else b.name,
            epochs=epochs,
            max_steps_per_epoch=steps,
            max_steps=total,
            recipe=recipe,
        )

    @property
    def train_k(self) -> int:
        return max(self.ks)

    @property
    def fold_ids(self) -> tuple[int, ...]:
        """The folds this evaluation runs: ``only_folds``, else every fold of the split."""
        return self.only_folds if self.only_folds is not None else tuple(range(self.n_folds))


# --------------------------------------------------------------------------------------------
# Paths


def run_dir_for(out_dir: Path, model: str, setting: str, fold: int) -> Path:
    return out_dir / "runs" / model / setting / f"fold{fold}"


def episodes_path(out_dir: Path, setting: str, fold: int, k: int) -> Path:
    return out_dir / "episodes" / f"{setting}_fold{fold}_k{k}.json"


def episode_seed(base_seed: int, setting: str, fold: int, k: int) -> int:
    """The seed of one fixed episode list: a function of (base seed, setting, fold, k) only, so
    every model, process and re-run draws the same list."""
    ss = np.random.SeedSequence([int(base_seed), SETTINGS.index(setting), int(fold), int(k)])
    return int(ss.generate_state(1)[0])


# --------------------------------------------------------------------------------------------
# Episodes


def eval_episodes(
    ds: Dataset,
    splits: Splits,
    setting: str,
    fold: int,
    k: int,
    *,
    seed: int = 0,
    out_dir: Path | None = None,
) -> EpisodeList:
    """The fixed evaluation episodes of (setting, fold, k): loaded from ``out_dir/episodes`` when
    saved there (and checked against the split), else drawn and, with ``out_dir``, saved."""
    path = episodes_path(out_dir, setting, fold, k) if out_dir is not None else None
    if path is not None and path.exists():
        episodes = EpisodeList.load(path)
        if episodes.meta.get("split_sha256") != splits.sha256:
            raise VtError(
                f"{path}: was drawn for split {episodes.meta.get('split_sha256')}, this run uses"
                f" {splits.sha256}: use another -o folder"
            )
        return episodes
    index = splits.sample_index(ds, setting, fold, "test")
    meta = {
        "dataset": ds.name,
        "dataset_sha256": splits.dataset_sha256,
        "split_sha256": splits.sha256,
        "setting": setting,
        "fold": fold,
        "part": "test",
    }
    episodes = make_eval_episodes(
        ds, index, k=k, seed=episode_seed(seed, setting, fold, k), meta=meta
    )
    if path is not None:
        episodes.save(path)
    return episodes


def _only(episodes: EpisodeList, affordances: Sequence[str] | None) -> EpisodeList:
    if affordances is None:
        return episodes
    kept = [e for e in episodes.episodes if e["affordance"] in affordances]
    return EpisodeList(episodes=kept, k=episodes.k, seed=episodes.seed, meta=episodes.meta)


# --------------------------------------------------------------------------------------------
# Scoring one run


def score_run(
    run_dir: str | os.PathLike[str],
    ds: Dataset,
    splits: Splits,
    fold: int,
    setting: str,
    k: int | Sequence[int],
    *,
    episodes: dict[int, EpisodeList] | None = None,
    out_dir: str | os.PathLike[str] | None = None,
    episode_base_seed: int = 0,
    batch_size: int = 64,
    device: str = "cpu",
    precision: str | None = None,
    run_info: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Score a trained run on the fixed episodes of (setting, fold) at each ``k``; returns the
    results dict (:mod:`vtmodels.results`). Nothing is written here.

    ``episodes`` gives the lists by k; else they are taken from (or drawn into) ``out_dir``.
    ``precision`` of the forward pass (fp32 or bf16 autocast) defaults to the one the run was
    trained in. Epochs, step cap, seed, precision and timings come from the checkpoint;
    ``run_info`` adds keys (``budget``: the budget's name, default ``custom``; ``train_wall_s``).
    """
    run_dir = Path(run_dir)
    ks = [int(k)] if isinstance(k, int) else sorted({int(x) for x in k})
    model, meta = load_checkpoint(run_dir, device=device)
    for key, want in (("split_sha256", splits.sha256), ("fold", fold), ("setting", setting)):
        if meta.get(key) != want:
            raise VtError(
                f"{run_dir}: checkpoint.json has {key} = {meta.get(key)!r}, but this run scores"
                f" {key} = {want!r}: score it with the split, fold and setting it was trained on"
            )
    model.eval()
    eval_precision = precision or str(meta.get("precision", "fp32"))
    # channels-last, as vt train lays the network out (faster convolutions on CPU and GPU)
    model = model.to(memory_format=torch.channels_last)
    affordances = getattr(model, "affordances", None)
    stats = TouchStats.from_dict(meta["touch_stats"])
    modality = str(meta["modality"])
    index = splits.sample_index(ds, setting, fold, "test")
    out = Path(out_dir) if out_dir is not None else None
    records: list[dict[str, Any]] = []
    sha_by_k: dict[int, str] = {}
    lists = []
    t0 = time.perf_counter()
    for kk in ks:
        full = (episodes or {}).get(kk) or eval_episodes(
            ds, splits, setting, fold, kk, seed=episode_base_seed, out_dir=out
        )
        sha_by_k[kk] = full.sha256
        lists.append(
            {
                "k": kk,
                "sha256": full.sha256,
                "n": len(full),
                "file": (
                    str(episodes_path(out, setting, fold, kk).relative_to(out))
                    if out is not None
                    else None
                ),
            }
        )
        mine = _only(full, affordances)
        if len(mine) == 0:
            raise VtError(
                f"{run_dir}: the evaluation episodes of {setting} fold {fold} hold no episode of"
                f" the affordances this model answers ({', '.join(affordances or ())})"
            )
        data = EpisodeDataset(
            ds, index, k=kk, modality=modality, stats=stats, affordances=affordances, episodes=mine
        )
        loader = episode_loader(data, batch_size=batch_size, shuffle=False, seed=0)
        # the map at the query's point, nearest pixel (the training loss's rule)
        scores, labels = predict_scores(model, loader, precision=eval_precision)
        records += episode_records(
            [e["affordance"] for e in mine.episodes],
            [kk] * len(mine),
            scores,
            labels.astype(np.int64),
            [e["query"] for e in mine.episodes],
        )
    eval_s = time.perf_counter() - t0
    info = dict(run_info or {})
    train = dict(meta.get("train") or {})  # the TrainConfig the run was trained with
    checkpoint = dict(meta)  # holds weights_sha256, the training config and its provenance
    checkpoint["run_dir"] = str(run_dir)
    result: dict[str, Any] = {
        "vt_results": RESULTS_FORMAT,
        "model": str(meta["model"]),
        "dataset": ds.name,
        "dataset_sha256": str(meta.get("dataset_sha256") or splits.dataset_sha256),
        "split_sha256": splits.sha256,
        "setting": setting,
        "fold": int(fold),
        "n_folds": splits.n_folds,
        "episodes_sha256": combined_episodes_sha256(sha_by_k),
        "episodes": lists,
        "affordances": sorted({r["affordance"] for r in records}, key=AFFORDANCES.index),
        "per_episode": records,
        "metrics": metrics_from_episodes(records),
        "train_s": float(meta.get("train_s", float("nan"))),  # the training loop's seconds
        "eval_s": eval_s,
        "checkpoint": checkpoint,
        "budget": str(info.pop("budget", CUSTOM_BUDGET)),
        "epochs": int(train.get("epochs", meta.get("epochs", 0))),
        "max_steps_per_epoch": train.get("max_steps_per_epoch"),
        "max_steps": train.get("max_steps"),
        "recipe": str((meta.get("recipe") or {}).get("name", train.get("recipe", "paper"))),
        "epochs_trained": int(meta.get("epoch", 0)),
        "steps": int(meta.get("step", 0)),
        "train_k": int(meta.get("k", max(ks))),
        "batch_size": train.get("batch_size"),
        "tiny": bool(train.get("tiny", False)),
        "seed": int(meta.get("seed", 0)),
        "precision": str(meta.get("precision", "fp32")),
        "eval_precision": eval_precision,
        "device": str(meta.get("device", device)),
        "torch_version": torch.__version__,
        "vt_version": __version__,
        "git_commit": git_commit(),
        "config_sha256": canonical_sha256({"model": meta["model"], "config": meta.get("config")}),
        "timestamp_utc": utc_now(),
    }
    result.update(info)
    return result


# --------------------------------------------------------------------------------------------
# Training one (model, setting, fold)


def _train_config(cfg: EvalConfig, model: str, setting: str, fold: int) -> TrainConfig:
    """The :class:`vtmodels.train.TrainConfig` of one fold under ``cfg`` (resolved). The test
    loss on the training curve is skipped except for the paper budget: scoring is the test."""
    return TrainConfig(
        model=model,
        setting=setting,
        fold=fold,
        k=cfg.train_k,
        epochs=int(cfg.epochs or 1),
        max_steps_per_epoch=cfg.max_steps_per_epoch,
        max_steps=cfg.max_steps,
        recipe=cfg.recipe or "fast",
        batch_size=cfg.batch_size,
        seed=cfg.seed,
        device=cfg.device,
        precision=cfg.precision,
        eval_every=_curve_every(cfg),
        tiny=cfg.tiny,
        resume=True,
    )


def _curve_every(cfg: EvalConfig) -> int:
    return BUDGETS[cfg.budget].curve_every if cfg.budget in BUDGETS else 0


def _run_info(cfg: EvalConfig, train_wall_s: float) -> dict[str, Any]:
    return {"budget": cfg.budget, "train_wall_s": train_wall_s}


def _budget_matches(result: dict[str, Any], cfg: EvalConfig) -> list[str]:
    """The budget keys in which ``result`` differs from ``cfg`` (resolved)."""
    want = {
        "budget": cfg.budget,
        "epochs": cfg.epochs,
        "max_steps_per_epoch": cfg.max_steps_per_epoch,
        "max_steps": cfg.max_steps,
        "recipe": cfg.recipe,
        "train_k": cfg.train_k,
        "seed": cfg.seed,
        "precision": cfg.precision,
        "batch_size": cfg.batch_size,
        "tiny": cfg.tiny,
    }
    return [f"{k}={result.get(k)!r} (asked {v!r})" for k, v in want.items() if result.get(k) != v]


@dataclass(frozen=True)
class FoldTask:
    """One (model, setting, fold) of an evaluation: everything a worker process needs."""

    data_path: str
    splits_path: str
    out_dir: str
    model: str
    setting: str
    fold: int
    config: EvalConfig

    @property
    def result_path(self) -> Path:
        return Path(self.out_dir) / result_file_name(self.model, self.setting, self.fold)


def finished(task: FoldTask, splits: Splits, episodes_sha: str) -> bool:
    """Whether ``task``'s results file exists and was made with this split, these episodes and
    this budget. A file of another split or budget raises: it must not be mixed into this
    evaluation. A file scored on other episodes (another set of k) is not finished: the fold is
    scored again from its trained run, without training again."""
    path = task.result_path
    if not path.exists():
        return False
    r = load_result(path)
    problems = _budget_matches(r, task.config)
    if r["split_sha256"] != splits.sha256:
        problems.append(f"split_sha256={r['split_sha256'][:12]} (asked {splits.sha256[:12]})")
    if problems:
        raise VtResultsError(
            f"{path}: was made with {'; '.join(problems)}: evaluate into another -o folder,"
            " or delete that file to recompute it"
        )
    return bool(r["episodes_sha256"] == episodes_sha)


def run_task(task: FoldTask, ds: Dataset | None = None, splits: Splits | None = None) -> Path:
    """Train (resuming any interrupted run) and score one (model, setting, fold); write its
    results file. Returns the file's path."""
    ds = ds if ds is not None else _cached_dataset(task.data_path)
    splits = splits if splits is not None else load_splits(task.splits_path, ds)
    cfg = task.config
    out = Path(task.out_dir)
    run_dir = run_dir_for(out, task.model, task.setting, task.fold)
    t0 = time.perf_counter()
    trained = train(ds, splits, _train_config(cfg, task.model, task.setting, task.fold), run_dir)
    train_wall_s = time.perf_counter() - t0
    result = score_run(
        trained,
        ds,
        splits,
        task.fold,
        task.setting,
        cfg.ks,
        out_dir=out,
        episode_base_seed=cfg.episode_seed,
        batch_size=cfg.eval_batch_size,
        device=cfg.device,
        precision=cfg.precision,
        run_info=_run_info(cfg, train_wall_s),
    )
    return write_result(result, task.result_path)


_DATASETS: dict[str, Dataset] = {}


def _cached_dataset(path: str) -> Dataset:
    # A worker process runs several tasks on the same file: load it once per process.
    if path not in _DATASETS:
        _DATASETS[path] = load_dataset(path)
    return _DATASETS[path]


def _init_worker(n_threads: int) -> None:
    torch.set_num_threads(n_threads)


# --------------------------------------------------------------------------------------------
# The whole evaluation


@dataclass
class EvalSummary:
    """What an evaluation produced (or, for :func:`collect`, found)."""

    out_dir: Path
    results: list[Path]
    missing: list[str]
    skipped: list[str] = field(default_factory=list)
    references: list[Path] = field(default_factory=list)  # the reference rows' results files
    leaderboard: Any = None  # pandas.DataFrame of the vt rows
    leaderboard_csv: Path | None = None
    plots: list[Path] = field(default_factory=list)
    # (model, setting, fold, affordance, k) whose AUROC is undefined: one class in the episodes
    undefined: list[tuple[str, str, int, str, int]] = field(default_factory=list)


def _prepare(
    data_path: Path,
    out_dir: Path,
    cfg: EvalConfig,
    splits_path: Path | None,
    progress: Progress | None = None,
) -> tuple[Dataset, Splits, Path, list[FoldTask], dict[tuple[str, int], str]]:
    """Load the data, make or take the split, draw and save every episode list, write the plan;
    returns the tasks and the episodes sha256 of each (setting, fold)."""
    ds = load_dataset(data_path)
    for m in cfg.models:  # a model whose touch input the data lacks fails now, not mid-way
        modality = model_entry(m)[1].modality
        try:
            touch_vectors(ds, np.arange(ds.n_samples), modality)
        except VtError as e:
            raise VtError(f"--models {m}: {e}") from None
    sha = file_sha256(data_path)
    out_dir.mkdir(parents=True, exist_ok=True)
    if splits_path is None:
        splits_path = out_dir / SPLITS_FILE
        if not splits_path.exists():
            write_splits(
                make_splits(ds, n_folds=cfg.n_folds, seed=cfg.split_seed, dataset_sha256=sha),
                splits_path,
            )
    splits = load_splits(splits_path, ds, dataset_sha256=sha)
    if splits.n_folds != cfg.n_folds:
        raise VtError(
            f"{splits_path}: has {splits.n_folds} folds, --folds asks {cfg.n_folds}: make a new"
            " split or pass --folds " + str(splits.n_folds)
        )
    for s in cfg.settings:
        splits.fold(s, 0)  # the split file must have every asked setting
    _write_plan(out_dir, data_path, ds, sha, splits_path, splits, cfg)
    episodes_sha: dict[tuple[str, int], str] = {}
    pairs = [(s, f) for s in cfg.settings for f in cfg.fold_ids]
    for i, (s, f) in enumerate(pairs):
        lists = {
            k: eval_episodes(ds, splits, s, f, k, seed=cfg.episode_seed, out_dir=out_dir)
            for k in cfg.ks
        }
        episodes_sha[(s, f)] = combined_episodes_sha256({k: e.sha256 for k, e in lists.items()})
        _write_references(ds, splits, s, f, lists, out_dir, episodes_sha[(s, f)])
        if progress is not None:
            progress(i + 1, len(pairs))
    tasks = [
        FoldTask(
            data_path=str(data_path),
            splits_path=str(splits_path),
            out_dir=str(out_dir),
            model=m,
            setting=s,
            fold=f,
            config=cfg,
        )
        for s in cfg.settings
        for f in cfg.fold_ids
        for m in cfg.models
    ]
    return ds, splits, splits_path, tasks, episodes_sha


def _write_references(
    ds: Dataset,
    splits: Splits,
    setting: str,
    fold: int,
    lists: dict[int, EpisodeList],
    out_dir: Path,
    episodes_sha: str,
) -> None:
    """The reference rows (:mod:`vtmodels.reference`) of one (setting, fold), on its episodes;
    a file already there for the same split and episodes is kept."""
    for name in references_for(ds):
        path = out_dir / result_file_name(name, setting, fold)
        if path.exists():
            try:
                old = load_result(path)
            except VtError:
                old = {}
            if (old.get("split_sha256"), old.get("episodes_sha256")) == (
                splits.sha256,
                episodes_sha,
            ):
                continue
        write_result(score_reference(name, ds, splits, fold, setting, lists), path)


def _write_plan(
    out_dir: Path,
    data_path: Path,
    ds: Dataset,
    sha: str,
    splits_path: Path,
    splits: Splits,
    cfg: EvalConfig,
) -> None:
    path = out_dir / PLAN_FILE
    plan = {
        "vt_eval": EVAL_FORMAT,
        "data": str(data_path),
        "dataset": ds.name,
        "dataset_sha256": sha,
        "splits": str(splits_path),
        "split_sha256": splits.sha256,
        "config": asdict(cfg),
    }
    if path.exists():
        old = json.loads(path.read_text(encoding="utf-8"))
        for key in ("dataset_sha256", "split_sha256"):
            if old.get(key) != plan[key]:
                raise VtError(
                    f"{path}: this folder holds an evaluation of {key} {str(old.get(key))[:12]},"
                    f" this run has {str(plan[key])[:12]}: use another -o folder"
                )
    write_text_atomic(path, json.dumps(plan, indent=1) + "\n")


def evaluate(
    data_path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    config: EvalConfig,
    *,
    splits_path: str | os.PathLike[str] | None = None,
    progress: Progress | None = None,
) -> EvalSummary:
    """Cross-validate ``config.models`` on ``data_path`` into ``out_dir`` (see module doc):
    train, score, write results files, then the leaderboard CSV and ROC PNGs.

    ``progress(done, total)`` counts (model, setting, fold) tasks, finished ones included.
    """
    cfg = config.resolved()
    out = Path(out_dir)
    ds, splits, _, tasks, episodes_sha = _prepare(
        Path(data_path), out, cfg, None if splits_path is None else Path(splits_path)
    )
    todo = [t for t in tasks if not finished(t, splits, episodes_sha[(t.setting, t.fold)])]
    skipped = [t.result_path.name for t in tasks if t not in todo]
    if skipped:
        log.info("%d of %d folds already finished, not recomputed", len(skipped), len(tasks))
    done = len(skipped)
    if progress is not None:
        progress(done, len(tasks))
    if cfg.jobs == 1 or len(todo) <= 1:
        for t in todo:
            run_task(t, ds, splits)
            done += 1
            if progress is not None:
                progress(done, len(tasks))
    else:
        n_threads = max(1, (os.cpu_count() or 1) // cfg.jobs)
        with ProcessPoolExecutor(
            max_workers=cfg.jobs,
            mp_context=get_context("spawn"),
            initializer=_init_worker,
            initargs=(n_threads,),
        ) as pool:
            futures = [pool.submit(run_task, t) for t in todo]
            for fut in as_completed(futures):
                fut.result()
                done += 1
                if progress is not None:
                    progress(done, len(tasks))
    summary = collect(out)
    summary.skipped = skipped
    return summary


def collect(out_dir: str | os.PathLike[str]) -> EvalSummary:
    """Assemble a results folder: list the planned (model, setting, fold) results that are
    missing, write ``leaderboard.csv`` and the ROC PNGs from those that exist."""
    out = Path(out_dir)
    plan_path = out / PLAN_FILE
    if not plan_path.exists():
        raise VtError(
            f"{plan_path}: no such file: run vt eval (or vt eval --emit-jobs) there first"
        )
    plan = json.loads(plan_path.read_text(encoding="utf-8"))
    cfg = plan["config"]
    folds = cfg.get("only_folds") or range(int(cfg["n_folds"]))
    expected = [
        result_file_name(m, s, f) for s in cfg["settings"] for f in folds for m in cfg["models"]
    ]
    present = [out / name for name in expected if (out / name).exists()]
    missing = [name for name in expected if not (out / name).exists()]
    if not present:
        raise VtResultsError(f"{out}: none of the {len(expected)} planned results files exist yet")
    references = [  # the reference rows, on the same episodes
        out / name
        for s in cfg["settings"]
        for f in folds
        for name in (result_file_name(r, s, f) for r in REFERENCES)
        if (out / name).exists()
    ]
    results = [load_result(p) for p in [*present, *references]]
    df = rows_from_results(results)
    csv_path = out / LEADERBOARD_FILE
    write_csv(df, csv_path)
    plots = plot_roc_curves(results, out)
    undefined = [
        (r["model"], r["setting"], int(r["fold"]), m["affordance"], int(m["k"]))
        for r in results
        for m in r["metrics"]
        if m["value"] != m["value"]  # NaN
    ]
    return EvalSummary(
        out_dir=out,
        results=present,
        references=references,
        missing=missing,
        leaderboard=df,
        leaderboard_csv=csv_path,
        plots=plots,
        undefined=undefined,
    )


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
        str(_curve_every(cfg)),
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
    _, splits, sp, tasks, episodes_sha = _prepare(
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


# --------------------------------------------------------------------------------------------
# One run scored into a results folder (vt score), and the quickstart


def score_to_file(
    run_dir: str | os.PathLike[str],
    data_path: str | os.PathLike[str],
    splits_path: str | os.PathLike[str],
    *,
    fold: int,
    setting: str,
    ks: Sequence[int],
    out_dir: str | os.PathLike[str],
    budget: str | None = None,
    episode_seed: int = 0,
    batch_size: int = 64,
    device: str = "cpu",
    precision: str | None = None,
) -> Path:
    """:func:`score_run` on files, writing ``out_dir/<model>_<setting>_fold<F>.result.json``.
    Budget keys not given come from the run's checkpoint. ``run_dir`` may also name a reference
    scorer (:data:`vtmodels.reference.REFERENCES`, when no such folder exists): it is scored on
    the same fixed episodes and written like a model's results."""
    ds = load_dataset(data_path)
    splits = load_splits(splits_path, ds, dataset_sha256=file_sha256(data_path))
    if str(run_dir) in REFERENCES and not Path(run_dir).exists():
        out = Path(out_dir)
        lists = {
            int(k): eval_episodes(ds, splits, setting, fold, int(k), seed=episode_seed, out_dir=out)
            for k in ks
        }
        result = score_reference(str(run_dir), ds, splits, fold, setting, lists)
        return write_result(result, out / result_file_name(result["model"], setting, fold))
    info: dict[str, Any] = {} if budget is None else {"budget": budget}
    result = score_run(
        run_dir,
        ds,
        splits,
        fold,
        setting,
        ks,
        out_dir=out_dir,
        episode_base_seed=episode_seed,
        batch_size=batch_size,
        device=device,
        precision=precision,
        run_info=info,
    )
    return write_result(result, Path(out_dir) / result_file_name(result["model"], setting, fold))


def fastest_precision(device: str = "cpu") -> str:
    """``bf16`` where it is the fast path (CUDA; a CPU whose oneDNN has bf16 kernels, e.g. AMX
    or AVX-512), else ``fp32``. On the development machine (AMX) an AGN-T training step ran
    5.6x faster in bf16 than in fp32 (bench/train.py measures it)."""
    if device == "cuda":
        return "bf16"
    try:
        return "bf16" if torch.ops.mkldnn._is_mkldnn_bf16_supported() else "fp32"
    except (AttributeError, RuntimeError):
        return "fp32"


def quickstart(
    out_dir: str | os.PathLike[str],
    *,
    profile: str = QUICKSTART_PROFILE,
    scale: float = QUICKSTART_SCALE,
    seed: int = 0,
    config: EvalConfig | None = None,
    progress: Progress | None = None,
) -> EvalSummary:
    """Simulate ``profile`` at ``scale`` into ``out_dir/<profile>.h5`` (kept when it exists and
    was made with the same profile, seed and scale), then :func:`evaluate` it into
    ``out_dir/results`` (default: :data:`vtmodels.budgets.QUICKSTART_MODELS` on
    ``QUICKSTART_FOLDS`` of ``QUICKSTART_SETTINGS``, k = 5, budget quick, two processes)."""
    from vtdata.sim import simulate
    from vtdata.store import write_dataset

    out = Path(out_dir)
    data = out / f"{profile}.h5"
    if data.exists():
        prov = load_dataset(data).provenance
        made = (prov.get("profile"), prov.get("seed"), prov.get("scale"))
        if made != (profile, seed, scale):
            raise VtError(
                f"{data}: was simulated with profile, seed, scale = {made}, this quickstart asks"
                f" {(profile, seed, scale)}: use another -o folder"
            )
    else:
        write_dataset(simulate(profile, seed=seed, scale=scale), data)
    cfg = config or EvalConfig(
        models=QUICKSTART_MODELS,
        settings=QUICKSTART_SETTINGS,
        only_folds=QUICKSTART_FOLDS,
        budget="quick",
        jobs=QUICKSTART_JOBS,
    )
    return evaluate(data, out / "results", cfg, progress=progress)
