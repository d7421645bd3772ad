"""One fold of one model variant, scored against k: ``python bench/variants.py DATA.h5 --splits S``

    .venv/bin/python bench/variants.py DATA.h5 --splits SPLITS.json [--model agn-t] [--fold 0]
        [--setting seen] [--steps 400] [--recipe narrow] [--k 0,1,2,5] [--set field=value ...]
        [--vote-start 2.0] [--rule-start 0,1,1,1] [-o RUN/]

It trains the model as ``vt train`` does (``vtmodels.training.train.train``: k drawn per episode
from 0 to 5, fp32, one thread), with model config fields replaced by ``--set`` (JSON values, e.g.
``--set push_head='"image"'``), then scores the run as ``vt score`` does on the fold's fixed
episodes at each k, and prints one line per (k, affordance). ``--vote-start`` and
``--rule-start`` replace the registered support pathway's starting vote weight and rule weights
(:data:`vtmodels.nets.mass_belief.VOTE_START`, :data:`vtmodels.nets.mass_belief.RULE_START`), a
diagnostic of its initialisation. ``docs/explorations.md`` lists the variants measured so.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch

import vtmodels.nets.mass_belief as mass_belief
from vtdata.splits import load_splits
from vtdata.store import load_dataset
from vtmodels.evaluation.scoring import score_run
from vtmodels.training.train import train
from vtmodels.training.train_config import TrainConfig


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("data", type=Path)
    p.add_argument("--splits", type=Path, required=True)
    p.add_argument("--model", default="agn-t")
    p.add_argument("--fold", type=int, default=0)
    p.add_argument("--setting", default="seen")
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--recipe", default="narrow")
    p.add_argument("--k", default="0,1,2,5")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    p.add_argument("--vote-start", type=float)
    p.add_argument("--rule-start", help="four weights, grasp,translate,cw,ccw")
    p.add_argument("-o", "--out", type=Path, help="run folder (default: a temporary one)")
    args = p.parse_args()
    torch.set_num_threads(1)
    if args.vote_start is not None:
        mass_belief.VOTE_START = args.vote_start
    if args.rule_start:
        mass_belief.RULE_START = tuple(float(x) for x in args.rule_start.split(","))
    overrides = tuple(
        (key, json.loads(value)) for key, _, value in (s.partition("=") for s in args.set)
    )
    ds = load_dataset(args.data)
    splits = load_splits(args.splits, ds)
    cfg = TrainConfig(
        model=args.model,
        recipe=args.recipe,
        max_steps=args.steps,
        epochs=1000,
        setting=args.setting,
        fold=args.fold,
        eval_every=0,
        model_overrides=overrides,
    )
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp) / "run"
        t0 = time.process_time()
        train(ds, splits, cfg, out)
        print(f"{args.model} {args.setting} fold {args.fold}: {args.steps} steps in "
              f"{time.process_time() - t0:.0f} CPU-s; {dict(overrides)}")  # fmt: skip
        ks = [int(k) for k in args.k.split(",")]
        result = score_run(out, ds, splits, args.fold, args.setting, ks)
    for m in sorted(result["metrics"], key=lambda m: (m["affordance"], m["k"])):
        print(f"k = {m['k']}  {m['affordance']:<15} {m['value']:.3f}")


if __name__ == "__main__":
    main()
