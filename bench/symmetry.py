"""What the image leaves open: ``python bench/symmetry.py [--profiles P] [--fold 0[,1,...]]``

An object whose cells map onto themselves under a quarter or half turn (the sticks under a half
turn, the X under a quarter turn) looks the same at poses ``theta`` and ``theta + k pi / 2`` for
each such turn ``k``, but its hidden weights do not turn with the picture: at one of those poses
the heavy cell is at this end, at the other at that end. No model can tell them apart from the
image, nor from explorations made at other poses, which are just as ambiguous. The best any map
can do on such a query is the simulator's success probability averaged over the poses that give
the same image (the *visible oracle*; :mod:`vtdata.sim.visible` computes it, and ``vt eval`` and
``vt score`` write it as a reference row).

A map that takes nothing from the explorations knows even less: not which configuration it
faces. The best it can do is the visible oracle averaged over the object's configurations (the
*image oracle*, equal weights). What lies between the image oracle and the visible oracle is
what the explorations can add; what lies between ``centroid`` and the image oracle, the image
alone.

The image oracle still knows the held-out configuration's physics. In the ``seen`` setting a
model learns an object's look from its *training* configurations only, so what its training
labels teach about a query image is the visible oracle averaged over those (weighted by their
training samples): the *taught oracle*, the best a map that reads only the image can converge
to on the fold (``unseen`` has no training configuration of the test objects: not printed).
Where it lies below ``centroid`` the training labels alone cannot beat that rule, and a model
that does must take the difference from its explorations.

For the fold's evaluation episodes (k = 5, episode seed 0, both settings) this prints, per
affordance, the test AUROC of ``centroid``, the ``oracle`` reference row (the true pose), the
visible, image and (seen) taught oracles, and which objects are symmetric; with ``--fold
0,1,2,3,4`` every fold and then the mean over them.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from vtdata.fewshot.episodes import make_eval_episodes
from vtdata.schema import AFFORDANCES
from vtdata.sim import simulate
from vtdata.sim.oracle import success_probability
from vtdata.sim.simulator import Simulator
from vtdata.sim.visible import image_oracle, quarter_turns, taught_oracle, visible_oracle
from vtdata.splits import Splits, make_splits, splits_from_dict
from vtdata.store import Dataset, affordance_labels
from vtmodels.evaluation.reference import reference_scores
from vtmodels.metrics import auroc


def fold_scores(
    sim: Simulator, ds: Dataset, splits: Splits, setting: str, fold: int
) -> dict[str, dict[str, float]]:
    """AUROC per scorer and affordance on the fold's evaluation episodes (k = 5, seed 0)."""
    index = splits.sample_index(ds, setting, fold, "test")
    episodes = make_eval_episodes(ds, index, k=5, seed=0).episodes
    q = np.array([e["query"] for e in episodes])
    aff = np.array([e["affordance"] for e in episodes])
    col = np.array([AFFORDANCES.index(a) for a in aff])
    labels = affordance_labels(ds.action[q], ds.outcome[q])[np.arange(q.size), col]
    unique, inverse = np.unique(q, return_inverse=True)
    scores = {
        "centroid": reference_scores("centroid", ds, q, list(aff)),
        "oracle": success_probability(sim, ds, unique)[inverse, col],
        "visible oracle": visible_oracle(sim, ds, unique)[inverse, col],
        "image oracle": image_oracle(sim, ds, unique)[inverse, col],
    }
    if setting == "seen":
        train = splits.sample_index(ds, setting, fold, "train")
        scores["taught oracle"] = taught_oracle(sim, ds, unique, train)[inverse, col]
    return {
        name: {a: auroc(labels[aff == a], s[aff == a]) for a in sorted(set(aff))}
        for name, s in scores.items()
    }


def print_row(label: str, name: str, per: dict[str, float]) -> None:
    text = "  ".join(f"{a} {v:.3f}" for a, v in per.items())
    print(f"  {label}  {name:15s} {text}", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--profiles", default="sim-vtgp,sim-ycbusr")
    p.add_argument("--fold", default="0", help="a fold, or several (0,1,2,3,4): then also the mean")
    args = p.parse_args()
    folds = [int(f) for f in args.fold.split(",")]
    for profile in args.profiles.split(","):
        ds = simulate(profile, seed=0)
        sim = Simulator.from_dataset(ds)
        sym = {
            n: quarter_turns(poly) for n, poly in zip(ds.object_names, sim.polyominoes, strict=True)
        }
        print(f"{profile}: quarter turns that map each object onto itself: {sym}")
        splits = splits_from_dict(make_splits(ds, n_folds=5, seed=0))
        for setting in ("seen", "unseen"):
            runs = []
            for fold in folds:
                t0 = time.perf_counter()
                runs.append(fold_scores(sim, ds, splits, setting, fold))
                for name, per in runs[-1].items():
                    print_row(f"{setting:6s} fold {fold}", name, per)
                print(f"  ({time.perf_counter() - t0:.0f} s)")
            if len(runs) > 1:
                for name, per in runs[0].items():
                    mean = {a: float(np.mean([r[name][a] for r in runs])) for a in per}
                    print_row(f"{setting:6s} mean  ", name, mean)


if __name__ == "__main__":
    main()
