"""Wall time of ``vt eval`` per fold and per model, for a named budget, with a reference rate.

    .venv/bin/python bench/eval.py [--profile sim-vtgp] [--scale 0.1] [--budget quick]
                                   [--models baseline,agn,agn-t] [--settings seen,unseen]
                                   [--folds 5] [--k 5] [--precision fp32] [--jobs 1]
                                   [-o DIR] [--data DATA.h5]

Simulates ``--profile`` at ``--scale`` (or takes ``--data``), runs
:func:`vtmodels.evaluation.evaluate.evaluate` into a fresh folder (``-o``, default a temporary one)
and prints, from the results files:

* per (model, setting, fold): training-loop seconds (``train_s``, from the checkpoint), the wall
  seconds of the whole training call (``train_wall_s``: data, episodes, checkpoints, curve),
  scoring seconds (``eval_s``), optimiser steps, training queries per second, scored episodes;
* per model: the totals and the mean per fold;
* the whole run's wall time, and as a reference measured in the same run the rate of a
  2048 x 2048 float32 matmul on this machine (these machines are shared and noisy: compare
  queries per second as a ratio to that rate across runs, not in absolute terms).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import torch

from vtdata.sim import simulate
from vtdata.store import write_dataset
from vtmodels.budgets import BUDGETS
from vtmodels.evaluation.eval_config import EvalConfig
from vtmodels.evaluation.evaluate import evaluate


def matmul_gflops(n: int = 2048, repeats: int = 5) -> float:
    """Median float32 GFLOP/s of an n x n matmul (2 n^3 FLOPs) on the CPU."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - t0)
    return 2 * n**3 / sorted(times)[len(times) // 2] / 1e9


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--profile", default="sim-vtgp")
    p.add_argument("--scale", type=float, default=0.1)
    p.add_argument("--data", type=Path, default=None, help="use this dataset instead")
    p.add_argument("--budget", default="quick", choices=sorted(BUDGETS))
    p.add_argument("--models", default="baseline,agn,agn-t")
    p.add_argument("--settings", default="seen,unseen")
    p.add_argument("--folds", type=int, default=5)
    p.add_argument("--k", default="5")
    p.add_argument("--precision", default="fp32")
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("-o", "--output", type=Path, default=None)
    args = p.parse_args()

    out = args.output or Path(tempfile.mkdtemp(prefix="vt-bench-eval-"))
    ref_before = matmul_gflops()
    t0 = time.perf_counter()
    data = args.data
    if data is None:
        data = out / f"{args.profile}.h5"
        if not data.exists():
            write_dataset(simulate(args.profile, seed=0, scale=args.scale), data)
    sim_s = time.perf_counter() - t0
    cfg = EvalConfig(
        models=tuple(args.models.split(",")),
        settings=tuple(args.settings.split(",")),
        ks=tuple(int(k) for k in args.k.split(",")),
        n_folds=args.folds,
        budget=args.budget,
        precision=args.precision,
        jobs=args.jobs,
    )
    t1 = time.perf_counter()
    summary = evaluate(data, out / "results", cfg)
    eval_wall = time.perf_counter() - t1
    ref_after = matmul_gflops()

    b = BUDGETS[args.budget]
    print(
        f"budget {b.name}: {b.epochs} epoch(s), at most {b.max_steps_per_epoch} steps per epoch,"
        f" batch {cfg.batch_size}; precision {cfg.precision}; jobs {cfg.jobs};"
        f" torch threads {torch.get_num_threads()}, {os.cpu_count()} cores"
    )
    print(f"data: {data} (simulated in {sim_s:.1f} s)")
    print(
        f"{'model':<10} {'setting':<7} {'fold':>4} {'train_s':>8} {'wall_s':>8} {'eval_s':>7}"
        f" {'steps':>6} {'q/s':>6} {'episodes':>8}"
    )
    per_model: dict[str, list[dict]] = defaultdict(list)
    for path in summary.results:
        r = json.loads(path.read_text())
        per_model[r["model"]].append(r)
        qps = r["steps"] * r["batch_size"] / r["train_s"] if r["train_s"] else float("nan")
        print(
            f"{r['model']:<10} {r['setting']:<7} {r['fold']:>4} {r['train_s']:>8.1f}"
            f" {r['train_wall_s']:>8.1f} {r['eval_s']:>7.1f} {r['steps']:>6} {qps:>6.1f}"
            f" {len(r['per_episode']):>8}"
        )
    print(f"{'model':<10} {'folds':>5} {'train+score s':>14} {'per fold s':>11}")
    for model, rs in per_model.items():
        total = sum(r["train_wall_s"] + r["eval_s"] for r in rs)
        print(f"{model:<10} {len(rs):>5} {total:>14.1f} {total / len(rs):>11.1f}")
    print(
        f"whole evaluation: {eval_wall:.1f} s wall for {len(summary.results)} folds;"
        f" reference fp32 matmul {ref_before:.0f} GFLOP/s before, {ref_after:.0f} after"
    )
    print(f"results in {out / 'results'}")


if __name__ == "__main__":
    main()
