"""Training recipes (:data:`RECIPES`): how an affordance model is optimised, by name.

Plain data without torch, so that ``vt train --help`` can list the recipes without importing the
training code (:mod:`vtmodels.training.train` uses them).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from vtdata.errors import VtError

SCHEDULES = ("constant", "warmup")


@dataclass(frozen=True)
class TrainingRecipe:
    """How a model is optimised: Adam's learning rate and L2 weight decay, the schedule, and the
    model config fields the recipe sets (e.g. ``norm="batch"``).

    Schedules (``step`` counts optimiser steps from 0): ``constant``, ``lr``; ``warmup``,
    ``lr * min(1, (step + 1) / warmup_steps)``, a linear ramp then constant. Neither depends on
    the planned length of the run, so a resumed run with a longer schedule is the same run.
    """

    name: str
    lr: float
    weight_decay: float
    schedule: str = "constant"
    warmup_steps: int = 0
    model_overrides: tuple[tuple[str, Any], ...] = ()  # (field, value) of the model config
    description: str = ""
    brief: str = ""  # a few words for --help (:func:`recipes_help`); not part of to_dict

    def __post_init__(self) -> None:
        if self.schedule not in SCHEDULES:
            raise VtError(f"schedule {self.schedule!r} is not one of {', '.join(SCHEDULES)}")
        if self.lr <= 0 or self.weight_decay < 0 or self.warmup_steps < 0:
            raise VtError(f"recipe {self.name!r}: lr > 0, weight_decay >= 0, warmup_steps >= 0")

    def lr_at(self, step: int) -> float:
        """The learning rate of optimiser step ``step`` (0-based)."""
        if self.schedule == "warmup" and self.warmup_steps:
            return self.lr * min(1.0, (step + 1) / self.warmup_steps)
        return self.lr

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["model_overrides"] = {k: v for k, v in self.model_overrides}
        del d["brief"]
        return d


# Time to quality on sim-ycbusr (full scale, seed 0), seen, fold 0, AGN, batch 32, k = 5, bf16,
# one thread, one seed each: test AUROC after 150 / 300 / 450 steps, and the training
# CPU-seconds of 450 steps (bench/learn.py --profiles sim-ycbusr --models agn --settings seen
# --eval-every 150 --steps 450 or 300, with the flags shown; on these episodes the centroid
# reference scores 0.802, the oracle 0.999):
#
#   paper (no norm, Adam 5e-4)            --recipe paper            0.463 / 0.611 / 0.668  146 s
#   no norm, Adam 2e-3                    --recipe paper --lr 2e-3  0.487 / 0.537
#   batch norm, Adam 5e-4, no warm-up     --recipe fast --lr 5e-4 --warmup 0  0.605 / 0.710
#   batch norm, Adam 2e-3, no warm-up     --recipe fast --warmup 0  0.593 / 0.785
#   fast: batch norm, Adam 2e-3, 50 warm  --recipe fast             0.690 / 0.811 / 0.838  174 s
#
# Without normalisation the attention map saturates to zero (its disk AUROC 0.05-0.08, see
# vtmodels.nets.agn) and a larger rate does not help; batch norm is what makes both the map and the
# attention train. It costs about 18 % per bf16 step here (0.38 against 0.32 s), with no slow
# start (0.40 s per step over the first 150 steps, 0.38 over the next 300). The widths are the
# paper's (not varied). On sim-vtgp (seen, fold 0) the fast recipe takes AGN-T's grasp to 0.794
# after 600 steps (centroid 0.706) while its pushes stay near chance, and the baseline's grasp
# to 0.888 after 300.
#
# The plain-table term (table_weight, vtmodels.nets.agn): without it a trained map is as high on the
# empty table as on the object and its maximum lies off the object. The baseline on sim-vtgp
# (seen, fold 0, bench/learn.py --models baseline --set table_weight=W, 150 / 300 steps):
#
#   W = 0     0.830 / 0.888        W = 0.3   0.801 / 0.853
#   W = 0.1   0.824 / 0.881        W = 1     0.617 / 0.849
#
# and AGN on sim-ycbusr with W = 1: 0.746 / 0.802 / 0.820 after 150 / 300 / 450 steps (0.690 /
# 0.811 / 0.838 without). A map of AGN-T after 300 steps (vt train agn-t --epochs 3
# --max-steps-per-epoch 100, the README's tour) has its maximum in the image corner (87, 0) at
# W = 0.1 and on the object at W = 1, so the recipe takes W = 1 and its cost of about 0.02-0.04
# AUROC at these short budgets.
# The narrow recipe: on a CPU without bf16 kernels (AVX2 only) a full-width AGN-T step in fp32
# takes 1.35-1.5 s on one core, at half the widths (CNN 8, 16, 32 channels) 0.46-0.60 s. Per
# step the two learn about alike (fp32, one thread, bench/learn.py --precision fp32 --set
# 'conv_channels=[8,16]' --set feature_dim=32, or without the two for full width):
#
#   sim-ycbusr AGN, seen, fold 0, test AUROC at 300 / 600 / 900 / 1200 / 1500 steps (centroid 0.802)
#     narrow                     0.818 / 0.823 / 0.890 / 0.893 / 0.898   813 CPU-s
#     full width (bf16, AMX)     0.811 at 300, 0.905 at 1000, 0.918 at 1500
#   sim-vtgp AGN-T, seen, fold 0, grasp / translate / cw / ccw at 400 and 800 steps
#     narrow       400: 0.803 / 0.651 / 0.547 / 0.476    800: 0.831 / 0.625 / 0.546 / 0.493
#     full width   400: 0.800 / 0.599 / 0.488 / 0.471    800: 0.849 / 0.510 / 0.541 / 0.591
#
# so at the same CPU time the narrow network has taken 2.5 times as many steps.
#
# Every map a query decides (label_all_maps, vtmodels.nets.agn): eq. 1 reads only the queried
# affordance's map at the query's point, but a push's outcome labels all three push maps there
# (a push that turned cw is a failure of translate and ccw). AGN-T on sim-vtgp (seen, fold 0,
# narrow, fp32, one thread, seed 0, bench/learn.py --train-auroc), grasp / translate / cw / ccw
# after 400 and 800 steps, test (training episodes):
#
#   queried map only  400: 0.845 / 0.655 / 0.793 / 0.725 (0.902 / 0.753 / 0.696 / 0.733)
#                     800: 0.902 / 0.799 / 0.861 / 0.857 (0.913 / 0.832 / 0.761 / 0.779)
#   every decided map 400: 0.859 / 0.785 / 0.855 / 0.825 (0.902 / 0.855 / 0.776 / 0.772)
#                     800: 0.906 / 0.834 / 0.864 / 0.859 (0.908 / 0.879 / 0.804 / 0.817)
#
# at the same cost per step (0.75 s): the pushes reach in 400 steps what they reached in 800.
# The push maps were under-fitting, not over-fitting (on training episodes cw and ccw score
# below the test figures): they were short of labels.
_FAST = TrainingRecipe(
    "fast",
    lr=2e-3,
    weight_decay=2e-4,
    schedule="warmup",
    warmup_steps=50,
    model_overrides=(("norm", "batch"), ("table_weight", 1.0), ("label_all_maps", True)),
    description="batch normalisation after every convolution, Adam lr 2e-3 after a 50-step"
    " linear warm-up, weight decay 2e-4, the plain table around the object supervised"
    " as failure, and every map that a query's outcome decides supervised at its point"
    " (bench/learn.py)",
    brief="batch norm, Adam 2e-3 after a warm-up, the plain table as failure, every decided map",
)
RECIPES: dict[str, TrainingRecipe] = {
    "paper": TrainingRecipe(
        "paper",
        lr=5e-4,
        weight_decay=2e-4,
        description="section III-A literally: Adam lr 5e-4, weight decay 2e-4, constant; no"
        " normalisation layers",
        brief="the paper's Adam 5e-4, weight decay 2e-4, no normalisation",
    ),
    "fast": _FAST,
    "narrow": dataclasses.replace(
        _FAST,
        name="narrow",
        model_overrides=(*_FAST.model_overrides, ("conv_channels", (8, 16)), ("feature_dim", 32)),
        description="fast at half the widths (CNN channels 8, 16, 32; 32-d features): a step"
        " about 2.5x cheaper in fp32, about as good per step (bench/learn.py)",
        brief="fast at half the CNN widths",
    ),
}
DEFAULT_RECIPE = "fast"


def recipes_help() -> str:
    """``name (brief); ...`` for every recipe, the list that ``--recipe`` help texts show."""
    return "; ".join(f"{r.name} ({r.brief})" for r in RECIPES.values())


def training_recipe(name: str) -> TrainingRecipe:
    """The recipe called ``name``; an unknown name raises VtError listing the known ones."""
    try:
        return RECIPES[name]
    except KeyError:
        raise VtError(f"unknown recipe {name!r}; known recipes: {', '.join(RECIPES)}") from None


__all__ = [
    "DEFAULT_RECIPE",
    "RECIPES",
    "SCHEDULES",
    "TrainingRecipe",
    "recipes_help",
    "training_recipe",
]
