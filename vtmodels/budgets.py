"""Named training budgets of ``vt eval`` and ``vt quickstart`` (see :mod:`vtmodels.evaluate`).

Plain data without torch, so that ``vt eval --help`` and ``vt quickstart --help`` can list the
budgets without importing the training code.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Budget:
    """A named training budget: ``epochs`` over the fold's training episodes, at most
    ``max_steps_per_epoch`` optimiser steps (batch 32) per epoch (None: the whole epoch)."""

    name: str
    epochs: int
    max_steps_per_epoch: int | None
    description: str
    curve_every: int = 0  # test loss on the training curve every N epochs (0: never)


BUDGETS: dict[str, Budget] = {
    "quick": Budget(
        "quick",
        epochs=1,
        max_steps_per_epoch=3,
        description="smoke test: 1 epoch of 3 steps; the quickstart's (30 folds in ~80 s here)",
    ),
    "cpu": Budget(
        "cpu",
        epochs=2,
        max_steps_per_epoch=5,
        description="2 epochs of 5 steps (320 queries) per fold: 30 folds of sim-vtgp at scale"
        " 0.1 in ~8 min on 2 cores with --precision bf16; barely trained",
    ),
    "paper": Budget(
        "paper",
        epochs=1000,
        max_steps_per_epoch=None,
        description="the paper's protocol (section III-A): 1000 full epochs; days per fold on a"
        " CPU, needs a GPU",
        curve_every=10,
    ),
}
CUSTOM_BUDGET = "custom"

QUICKSTART_PROFILE = "sim-vtgp"
QUICKSTART_SCALE = 0.05

__all__ = ["BUDGETS", "CUSTOM_BUDGET", "QUICKSTART_PROFILE", "QUICKSTART_SCALE", "Budget"]
