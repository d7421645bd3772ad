"""Reference scorers: the floor and the ceiling beside every AUROC table (DESIGN section 6).

They score the same fixed evaluation episodes as the models, and write the same results files,
so the leaderboard shows them as rows of their own:

* ``chance``: a constant score (AUROC 0.5 by definition: every episode ties).
* ``centroid``: a vision prior from the query image alone. The object is segmented from the
  table (:func:`object_centroid`) and its centroid ``c`` found; with ``p`` the query's point and
  ``d = (cos a, sin a)`` its push direction,

      grasp           -|p - c|
      push_cw         tau = (p - c)_x d_y - (p - c)_y d_x   (the push's moment about c; positive
                      turns +x towards +y, clockwise in the image)
      push_ccw        -tau
      push_translate  -|tau|

  It knows where the object is but not where its mass is: what a model gains over it comes from
  the explorations.
* ``supports``: the support-reading rule (:mod:`vtmodels.evaluation.support_rule`): the ``centroid``
  rule read about a mass estimate that the explorations' outcomes vote for, each support
  registered to the query by its object mask. The floor for a map that reads its
  explorations; at k = 0 it is ``centroid``.
* ``oracle`` (simulated data only): the simulator's success probability at the query's point for
  the query's true configuration and pose, averaged over the trial noise
  (:func:`vtdata.sim.oracle.success_probability`): the best any model can do.
* ``visible-oracle`` (simulated data only): the oracle averaged over the poses that render the
  same image (:func:`vtdata.sim.visible.visible_oracle`; a stick's two ends, a cross's four
  arms): the ceiling for a model that reads its explorations perfectly.
* ``taught-oracle`` (simulated data, ``seen`` setting only): the visible oracle averaged over
  the fold's training configurations of the object (:func:`vtdata.sim.visible.taught_oracle`):
  what the training labels teach about an image, the ceiling for a model that ignores its
  explorations. Where it lies below ``centroid``, a model that beats that rule takes the
  difference from its explorations.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from vtdata import __version__
from vtdata import schema as S
from vtdata.errors import VtError
from vtdata.fewshot.episodes import EpisodeList
from vtdata.segment import object_mask
from vtdata.sim.oracle import success_probability
from vtdata.sim.simulator import Simulator
from vtdata.sim.visible import taught_oracle, visible_oracle
from vtdata.splits import Splits
from vtdata.store import Dataset, affordance_labels
from vtmodels.evaluation.support_rule import episode_centres
from vtmodels.results import (
    RESULTS_FORMAT,
    combined_episodes_sha256,
    episode_records,
    git_commit,
    metrics_from_episodes,
    utc_now,
)

REFERENCES = ("chance", "centroid", "supports", "taught-oracle", "visible-oracle", "oracle")
SIMULATED_ONLY = ("taught-oracle", "visible-oracle", "oracle")
REFERENCE_BUDGET = "reference"


def object_centroid(image: np.ndarray) -> np.ndarray:
    """Centroid (x = column, y = row) px of :func:`object_mask`, float64 [2]; the image centre
    when nothing stands out from the table."""
    mask = object_mask(image)
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        h, w = mask.shape
        return np.array([(w - 1) / 2, (h - 1) / 2])
    return np.array([cols.mean(), rows.mean()])


def centroid_scores(
    point: np.ndarray, angle: np.ndarray, centroid: np.ndarray, affordance: Sequence[str]
) -> np.ndarray:
    """The ``centroid`` rule (module docstring) for points [n, 2], angles [n], centroids [n, 2]."""
    rel = np.asarray(point, np.float64) - np.asarray(centroid, np.float64)
    dx, dy = np.cos(angle), np.sin(angle)
    tau = rel[:, 0] * dy - rel[:, 1] * dx
    rules = {
        "grasp": -np.hypot(rel[:, 0], rel[:, 1]),
        "push_cw": tau,
        "push_ccw": -tau,
        "push_translate": -np.abs(tau),
    }
    return np.array([rules[a][i] for i, a in enumerate(affordance)])


def reference_scores(
    name: str,
    ds: Dataset,
    queries: np.ndarray,
    affordance: Sequence[str],
    *,
    seed: int = 0,
    supports: np.ndarray | None = None,
    train_index: np.ndarray | None = None,
) -> np.ndarray:
    """Scores of reference ``name`` for query samples [n] asked for ``affordance`` [n], with
    the episodes' support samples [n, k] (``supports`` reads them; None: none) and the fold's
    training samples (``taught-oracle`` needs them)."""
    queries = np.asarray(queries, dtype=np.int64)
    if name == "supports":
        held = np.zeros((queries.size, 0), np.int64) if supports is None else supports
        centres = episode_centres(ds, queries, held)
        return centroid_scores(
            ds.point[queries], ds.angle[queries].astype(np.float64), centres, affordance
        )
    if name == "chance":
        return np.full(queries.size, 0.5)
    if name == "centroid":
        unique, inverse = np.unique(queries, return_inverse=True)
        centres = np.stack([object_centroid(ds.image[q]) for q in unique]).reshape(-1, 2)
        return centroid_scores(
            ds.point[queries], ds.angle[queries].astype(np.float64), centres[inverse], affordance
        )
    if name in SIMULATED_ONLY:
        sim = Simulator.from_dataset(ds)
        unique, inverse = np.unique(queries, return_inverse=True)
        if name == "oracle":
            prob = success_probability(sim, ds, unique, seed=seed)[inverse]
        elif name == "visible-oracle":
            prob = visible_oracle(sim, ds, unique)[inverse]
        else:
            if train_index is None:
                raise VtError("the taught oracle needs the fold's training samples")
            prob = taught_oracle(sim, ds, unique, np.asarray(train_index))[inverse]
        cols = np.array([S.AFFORDANCES.index(a) for a in affordance], dtype=np.int64)
        return prob[np.arange(queries.size), cols]
    raise VtError(f"unknown reference scorer {name!r}: expected one of {', '.join(REFERENCES)}")


def references_for(ds: Dataset, setting: str = "seen") -> tuple[str, ...]:
    """The reference scorers a dataset and setting support: the oracles on simulated data only,
    the taught oracle in the ``seen`` setting only."""
    out = (
        REFERENCES
        if ds.source == "sim"
        else tuple(r for r in REFERENCES if r not in SIMULATED_ONLY)
    )
    return tuple(r for r in out if r != "taught-oracle" or setting == "seen")


def score_reference(
    name: str,
    ds: Dataset,
    splits: Splits,
    fold: int,
    setting: str,
    episodes: dict[int, EpisodeList],
    *,
    seed: int = 0,
) -> dict[str, Any]:
    """The results dict (:mod:`vtmodels.results`) of reference ``name`` on the fixed episode
    lists ``episodes`` (by k) of (setting, fold)."""
    if name not in references_for(ds, setting):
        raise VtError(
            f"reference {name!r} needs a simulated dataset (and the taught oracle the seen"
            f" setting); {ds.name!r} is source {ds.source!r}, setting {setting!r}"
        )
    train_index = splits.sample_index(ds, setting, fold, "train")
    t0 = time.perf_counter()
    labels_all = affordance_labels(ds.action, ds.outcome)
    records: list[dict[str, Any]] = []
    lists = []
    for k in sorted(episodes):
        eps = episodes[k].episodes
        queries = np.array([e["query"] for e in eps], dtype=np.int64)
        affordance = [str(e["affordance"]) for e in eps]
        supports = np.array([e["supports"] for e in eps], dtype=np.int64).reshape(len(eps), k)
        scores = reference_scores(
            name, ds, queries, affordance, seed=seed, supports=supports, train_index=train_index
        )
        cols = np.array([S.AFFORDANCES.index(a) for a in affordance], dtype=np.int64)
        labels = labels_all[queries, cols].astype(np.int64)
        records += episode_records(affordance, [k] * len(eps), scores, labels, queries)
        lists.append({"k": k, "sha256": episodes[k].sha256, "n": len(eps), "file": None})
    return {
        "vt_results": RESULTS_FORMAT,
        "model": name,
        "dataset": ds.name,
        "dataset_sha256": splits.dataset_sha256,
        "split_sha256": splits.sha256,
        "setting": setting,
        "fold": int(fold),
        "n_folds": splits.n_folds,
        "episodes_sha256": combined_episodes_sha256({k: episodes[k].sha256 for k in episodes}),
        "episodes": lists,
        "affordances": sorted({r["affordance"] for r in records}, key=S.AFFORDANCES.index),
        "per_episode": records,
        "metrics": metrics_from_episodes(records),
        "train_s": 0.0,
        "eval_s": time.perf_counter() - t0,
        "checkpoint": {"reference": name},
        "budget": REFERENCE_BUDGET,
        "epochs": 0,
        "steps": 0,
        "seed": int(seed),
        "precision": "fp64",
        "device": "cpu",
        "torch_version": torch.__version__,
        "vt_version": __version__,
        "git_commit": git_commit(),
        "config_sha256": "",
        "timestamp_utc": utc_now(),
    }
