"""The reference rows (chance, centroid, oracle) of both built-in datasets, with their cost.

    .venv/bin/python bench/reference.py [--scale 1.0] [--seed 0] [--folds 5] [--k 5]

Simulates ``sim-ycbusr`` and ``sim-vtgp`` (seed, scale), makes the five-fold split of each, draws
every fold's fixed evaluation episodes as ``vt eval`` does and scores the reference scorers of
:mod:`vtmodels.evaluation.reference` on them. Prints AUROC mean ± sd over the folds (ddof 1) per
dataset, setting and affordance, and the seconds each scorer took.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

import numpy as np

from vtdata.sim import simulate
from vtdata.splits import make_splits, splits_from_dict
from vtmodels.evaluation.reference import REFERENCES, references_for, score_reference
from vtmodels.evaluation.scoring import eval_episodes
from vtmodels.metrics import format_mean_sd, summarize_folds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--k", type=int, default=5)
    args = ap.parse_args()
    print("dataset     setting  affordance      " + "  ".join(f"{r:>13}" for r in REFERENCES))
    for profile in ("sim-ycbusr", "sim-vtgp"):
        ds = simulate(profile, seed=args.seed, scale=args.scale)
        splits = splits_from_dict(make_splits(ds, n_folds=args.folds, seed=0))
        seconds: dict[str, float] = defaultdict(float)
        for setting in ("seen", "unseen"):
            values: dict[tuple[str, str], list[float]] = defaultdict(list)
            for fold in range(args.folds):
                lists = {args.k: eval_episodes(ds, splits, setting, fold, args.k)}
                for name in references_for(ds, setting):
                    t0 = time.perf_counter()
                    result = score_reference(name, ds, splits, fold, setting, lists)
                    seconds[name] += time.perf_counter() - t0
                    for m in result["metrics"]:
                        v = m["value"]
                        values[(m["affordance"], name)].append(np.nan if v is None else v)
            for aff in dict.fromkeys(a for a, _ in values):
                cells = []
                for name in REFERENCES:
                    if name not in references_for(ds, setting):
                        cells.append(f"{'':>13}")
                        continue
                    s = summarize_folds(values[(aff, name)])
                    cells.append(f"{format_mean_sd(s.mean, s.std):>13}")
                print(f"{profile:<11} {setting:<8} {aff:<15} " + "  ".join(cells))
        print(
            f"{profile}: {ds.n_samples} samples; scoring seconds "
            + ", ".join(f"{k} {v:.1f}" for k, v in seconds.items())
        )


if __name__ == "__main__":
    main()
