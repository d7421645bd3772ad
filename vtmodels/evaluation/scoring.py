"""Scoring one trained run on its fold's fixed evaluation episodes (paper section IV-B):
the episode lists (drawn once per (setting, fold, k), saved and reloaded), the score of each
episode (the predicted map at the query's point), the results dict with the AUROC per
(affordance, k), and ``vt score`` (:func:`score_to_file`), which writes it into a results folder.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vtdata import __version__
from vtdata.errors import VtError
from vtdata.fewshot.episodes import EpisodeDataset, EpisodeList, episode_loader, make_eval_episodes
from vtdata.fewshot.touch import TouchStats
from vtdata.schema import AFFORDANCES
from vtdata.splits import Splits, load_splits
from vtdata.store import Dataset, file_sha256, load_dataset
from vtmodels.budgets import (
    CUSTOM_BUDGET,
)
from vtmodels.checkpoint import load_checkpoint
from vtmodels.evaluation.eval_config import episode_seed, episodes_path
from vtmodels.evaluation.reference import REFERENCES, score_reference
from vtmodels.prediction.predict import predict_scores
from vtmodels.results import (
    RESULTS_FORMAT,
    canonical_sha256,
    combined_episodes_sha256,
    episode_records,
    git_commit,
    metrics_from_episodes,
    result_file_name,
    utc_now,
    write_result,
)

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
# One run scored into a results folder (vt score)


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
    scorer (:data:`vtmodels.evaluation.reference.REFERENCES`, when no such folder exists): it is
    scored on the same fixed episodes and written like a model's results."""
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
