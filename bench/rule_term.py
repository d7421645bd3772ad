"""How much of a registered AGN's push maps is its rule term? ``python bench/rule_term.py RUN DATA``

    .venv/bin/python bench/rule_term.py RUN DATA.h5 --splits SPLITS.json [--k 0,5]

``RUN`` is a trained ``agn`` or ``agn-t`` run (``vt train``, or ``RESULTS/runs/MODEL/SETTING/
foldF`` of ``vt eval``), scored on its fold's fixed episodes as ``vt score`` does, three ways:

* ``model``: the map as trained;
* ``rule``: the push maps' learnt head set to zero, so that they are the ``centroid`` rule about
  the pathway's mass estimate, along each pixel's face normal (``vtmodels.nets.mass_belief``,
  steps 4-5), times its learnt weight;
* ``rule, recorded angle``: the same with every pixel's push direction replaced by the query's
  recorded one, which a map cannot know (it has one value per pixel); the gap to ``rule`` is
  what reading the push direction from the mask costs.

It also prints how often the face normal at a push's point is off the recorded direction. Prints
one line per (k, affordance).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import torch

import vtmodels.evaluation.scoring as scoring
import vtmodels.nets.mass_belief as mass_belief
from vtdata.segment import object_mask
from vtdata.splits import load_splits
from vtdata.store import load_dataset


class _NoHead(torch.nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.zeros(x.shape[0], 3, *x.shape[2:], dtype=x.dtype, device=x.device)


def _score(
    run: Path, ds, splits, place: tuple[int, str], ks: list[int], *, head: bool, recorded: bool
) -> dict:
    load = scoring.load_checkpoint
    forward = mass_belief.MassBelief.forward
    pairs = mass_belief.face_normal_pairs

    def load_without_head(*a, **kw):
        model, meta = load(*a, **kw)
        if getattr(model, "push_head", None) is None:
            raise SystemExit(f"{run}: not a registered AGN with a geometry push head")
        if not head:
            model.push_head = _NoHead()
        return model, meta

    def forward_with_angle(self, batch, touch, grid):
        angle = batch["query_angle"].float()[:, None, None]

        def constant(masks: torch.Tensor) -> mass_belief.FaceNormals:
            one = angle.expand(masks.shape).contiguous()
            return mass_belief.FaceNormals(one, one, torch.ones_like(one))

        mass_belief.face_normal_pairs = constant
        try:
            return forward(self, batch, touch, grid)
        finally:
            mass_belief.face_normal_pairs = pairs

    scoring.load_checkpoint = load_without_head
    if recorded:
        mass_belief.MassBelief.forward = forward_with_angle
    try:
        result = scoring.score_run(run, ds, splits, *place, ks)
    finally:
        scoring.load_checkpoint = load
        mass_belief.MassBelief.forward = forward
    return {(m["affordance"], m["k"]): m["value"] for m in result["metrics"]}


def normal_errors(ds) -> tuple[int, int]:
    """(pushes whose face normal is more than 0.5 rad off the recorded direction, pushes)."""
    push = np.flatnonzero(ds.action == 1)
    masks = torch.from_numpy(np.stack([object_mask(ds.image[i]) for i in push]).astype(np.float32))
    normals = mass_belief.face_normals(masks).numpy()
    ij = np.clip(np.round(ds.point[push]).astype(int), 0, normals.shape[-1] - 1)
    got = normals[np.arange(len(push)), ij[:, 1], ij[:, 0]]
    off = np.abs((got - ds.angle[push] + math.pi) % (2 * math.pi) - math.pi)
    return int((off > 0.5).sum()), len(push)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("run", type=Path)
    p.add_argument("data", type=Path)
    p.add_argument("--splits", type=Path, required=True)
    p.add_argument("--k", default="0,5")
    args = p.parse_args()
    torch.set_num_threads(1)
    ds = load_dataset(args.data)
    splits = load_splits(args.splits, ds)
    ks = [int(k) for k in args.k.split(",")]
    meta = scoring.load_checkpoint(args.run)[1]
    place = (int(meta["fold"]), str(meta["setting"]))
    rows = {
        "model": _score(args.run, ds, splits, place, ks, head=True, recorded=False),
        "rule": _score(args.run, ds, splits, place, ks, head=False, recorded=False),
        "rule, recorded angle": _score(args.run, ds, splits, place, ks, head=False, recorded=True),
    }
    wrong, n = normal_errors(ds)
    print(f"face normal more than 0.5 rad off the recorded push direction: {wrong} of {n} pushes")
    print(f"{'k':>2}  {'affordance':<15}" + "".join(f"{name:>22}" for name in rows))
    for key in sorted(rows["model"], key=lambda a: (a[1], a[0])):
        values = "".join(f"{rows[name][key]:>22.3f}" for name in rows)
        print(f"{key[1]:>2}  {key[0]:<15}{values}")


if __name__ == "__main__":
    main()
