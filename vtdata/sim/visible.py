"""What an image leaves open: the oracles a map can at best reach from what it is shown.

An object whose cells map onto themselves under a quarter or half turn (the sticks under a half
turn, the X under a quarter turn) looks the same at poses ``theta`` and ``theta + k pi / 2`` for
each such turn ``k``, but its hidden weights do not turn with the picture: at one of those poses
the heavy cell is at this end, at the other at that end. No model can tell them apart from the
image, nor from explorations made at other poses, which are just as ambiguous.

* **visible oracle**: the simulator's success probability (:func:`success_probability`)
  averaged over the poses that give the same image: the ceiling for a model that reads its
  explorations perfectly.
* **image oracle**: the visible oracle averaged, with equal weights, over the object's
  configurations: the best a map that takes nothing from the explorations can do if it knew the
  held-out configuration's physics.
* **taught oracle**: the visible oracle averaged over the configurations of the object that the
  fold's training part holds, weighted by their counts there: what the training labels teach
  about a query image, the ceiling for a model that ignores its explorations (the ``seen``
  setting only; ``unseen`` has no training configuration of the test objects).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from vtdata import schema as S
from vtdata.sim.objects import Polyomino
from vtdata.sim.oracle import success_probability
from vtdata.sim.simulator import Simulator
from vtdata.store import Dataset


def quarter_turns(poly: Polyomino) -> list[int]:
    """The k in 0..3 for which turning the cells by k quarter turns about the origin maps the
    object onto itself (0 always)."""
    centres = np.round(poly.centres_m / poly.cell_size_m * 2).astype(np.int64)  # half cells
    cells = {tuple(c) for c in centres}
    out = []
    for k in range(4):
        x, y = centres[:, 0], centres[:, 1]
        for _ in range(k):
            x, y = -y, x
        if {(int(a), int(b)) for a, b in zip(x, y, strict=True)} == cells:
            out.append(k)
    return out


def visible_oracle(sim: Simulator, ds: Dataset, index: np.ndarray) -> np.ndarray:
    """Success probability [n, 4] averaged over the poses that give each sample's image."""
    obj = ds.config_object[ds.config[index]]
    turns = [quarter_turns(poly) for poly in sim.polyominoes]  # per object
    total = np.zeros((index.size, len(S.AFFORDANCES)))
    count = np.zeros(index.size)
    for k in range(4):
        turned = ds.pose.copy()
        turned[:, 2] = (turned[:, 2] + k * np.pi / 2 + np.pi) % (2 * np.pi) - np.pi
        alt = dataclasses.replace(ds, pose=turned)
        rows = np.array([k in turns[o] for o in obj])
        if rows.any():
            total[rows] += success_probability(sim, alt, index[rows])
            count[rows] += 1
    return total / count[:, None]


def image_oracle(sim: Simulator, ds: Dataset, index: np.ndarray) -> np.ndarray:
    """:func:`visible_oracle` averaged, with equal weights, over every configuration of the
    sample's object: the best a map that takes nothing from the explorations can do."""
    obj = ds.config_object[ds.config[index]]
    total = np.zeros((index.size, len(S.AFFORDANCES)))
    count = np.zeros(index.size)
    for c in range(len(ds.config_names)):
        rows = obj == ds.config_object[c]
        if rows.any():
            config = ds.config.copy()
            config[index[rows]] = c
            alt = dataclasses.replace(ds, config=config)
            total[rows] += visible_oracle(sim, alt, index[rows])
            count[rows] += 1
    return total / count[:, None]


def taught_oracle(
    sim: Simulator, ds: Dataset, index: np.ndarray, train_index: np.ndarray
) -> np.ndarray:
    """:func:`visible_oracle` averaged over the configurations of each sample's object that have
    samples in ``train_index``, weighted by their counts there (NaN rows where there are none):
    the expected training label of the sample's image."""
    obj = ds.config_object[ds.config[index]]
    seen = np.bincount(ds.config[train_index], minlength=len(ds.config_names))
    total = np.zeros((index.size, len(S.AFFORDANCES)))
    weight = np.zeros(index.size)
    for c in np.nonzero(seen)[0]:
        rows = obj == ds.config_object[c]
        if rows.any():
            config = ds.config.copy()
            config[index[rows]] = c
            alt = dataclasses.replace(ds, config=config)
            total[rows] += seen[c] * visible_oracle(sim, alt, index[rows])
            weight[rows] += seen[c]
    with np.errstate(invalid="ignore"):
        return total / weight[:, None]


__all__ = ["image_oracle", "quarter_turns", "taught_oracle", "visible_oracle"]
