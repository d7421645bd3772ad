"""Cross-validated evaluation (paper section IV-B, DESIGN section 8): ``vt eval --folds 5``.

For every model, setting (``seen``, ``unseen``) and fold of a split file:

1. train the model on the fold's training part (:func:`vtmodels.training.train.train`, budget
   below);
2. score the fold's fixed evaluation episodes, the same list for every model
   (:func:`vtdata.fewshot.episodes.make_eval_episodes` over the fold's test part, one list per k,
   saved under ``RESULTS/episodes/`` with its sha256): the score of an episode is the predicted map
   at the query's point (:func:`vtmodels.prediction.predict.predict_scores`, nearest pixel, forward
   pass in the training precision), its label the query's success for the queried affordance;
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
    RESULTS/leaderboard.csv, RESULTS/roc_<dataset>_<setting>.png,
    RESULTS/auroc_k_<dataset>_<setting>.png (AUROC against k)

Re-running the same command skips every (model, setting, fold) whose results file exists and was
made with the same data, split, episodes and budget (a finished fold is never recomputed); an
interrupted training resumes from its last checkpoint. A results file made with another budget is
an error, not silently mixed in.

**Budgets** (:data:`vtmodels.budgets.BUDGETS`): the paper trains 1000 epochs with Adam 5e-4
(section III-A). Each budget names its epochs, its step caps and its training recipe
(:data:`vtmodels.training.recipes.RECIPES`); all of them are recorded in every results file
(``budget``, ``epochs``, ``max_steps_per_epoch``, ``max_steps``, ``recipe``):

* ``quick``, 300 optimiser steps per fold, narrow recipe: the chain working on real figures
  (``vt quickstart``).
* ``cpu``, 600 optimiser steps per fold, narrow recipe (:data:`vtmodels.training.recipes.RECIPES`:
  batch norm, Adam 2e-3 after a 50-step warm-up, CNN widths 8, 16, 32). An AGN-T step at batch 32,
  k = 5 takes about 0.5 s in fp32 on one AVX2 core (``bench/learn.py``), so the 50 folds of
  baseline + AGN + AGN-T on sim-vtgp and baseline + AGN on sim-ycbusr, both settings, train in
  about 50 x 600 x 0.5 s / 2 jobs = 2.1 h with ``--jobs 2``, before scoring.
* ``paper``, 1000 full epochs with the paper's recipe: on full-size sim-vtgp one epoch is about
  300 steps, so about 300 000 steps per fold: days per fold on a CPU, a GPU budget.

**Parallel folds** (``jobs = N``): tasks run in N spawned processes, each with
``torch.set_num_threads(max(1, cores // N))``. Results are deterministic for a given ``jobs``
(CPU training is seeded); a different thread count can change the last float bits of training.

The parts beside this module: :mod:`vtmodels.evaluation.eval_config` (what runs and where each part
is written), :mod:`vtmodels.evaluation.scoring` (one trained run scored on the fixed episodes;
``vt score``) and :mod:`vtmodels.evaluation.eval_jobs` (the same folds as shell commands for a
cluster scheduler).
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vtdata.atomic import write_text_atomic
from vtdata.errors import VtError
from vtdata.fewshot.episodes import EpisodeList
from vtdata.fewshot.touch import touch_vectors
from vtdata.splits import Splits, load_splits, make_splits, write_splits
from vtdata.store import Dataset, file_sha256, load_dataset
from vtmodels.budgets import (
    BUDGETS,
    QUICKSTART_FOLDS,
    QUICKSTART_JOBS,
    QUICKSTART_MODELS,
    QUICKSTART_PROFILE,
    QUICKSTART_SCALE,
    QUICKSTART_SETTINGS,
)
from vtmodels.evaluation.eval_config import EvalConfig, run_dir_for
from vtmodels.evaluation.leaderboard import rows_from_results, write_csv
from vtmodels.evaluation.reference import REFERENCES, references_for, score_reference
from vtmodels.evaluation.roc import plot_k_curves, plot_roc_curves
from vtmodels.evaluation.scoring import eval_episodes, score_run
from vtmodels.registry import model_entry
from vtmodels.results import (
    VtResultsError,
    combined_episodes_sha256,
    load_result,
    result_file_name,
    write_result,
)
from vtmodels.training.train import train
from vtmodels.training.train_config import TrainConfig

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]
EVAL_FORMAT = 1
PLAN_FILE = "eval.json"
SPLITS_FILE = "splits.json"
LEADERBOARD_FILE = "leaderboard.csv"


# --------------------------------------------------------------------------------------------
# Training one (model, setting, fold)


def _train_config(cfg: EvalConfig, model: str, setting: str, fold: int) -> TrainConfig:
    """The :class:`vtmodels.training.train_config.TrainConfig` of one fold under ``cfg``
    (resolved). The test loss on the training curve is skipped except for the paper budget:
    scoring is the test."""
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
        eval_every=curve_every(cfg),
        tiny=cfg.tiny,
        resume=True,
    )


def curve_every(cfg: EvalConfig) -> int:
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


def prepare(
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
    """The reference rows (:mod:`vtmodels.evaluation.reference`) of one (setting, fold), on its
    episodes; a file already there for the same split and episodes is kept."""
    for name in references_for(ds, setting):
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
    ds, splits, _, tasks, episodes_sha = prepare(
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
    plots = plot_roc_curves(results, out) + plot_k_curves(results, out)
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
# The quickstart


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
