"""Named training budgets of ``vt eval`` and ``vt quickstart``
(see :mod:`vtmodels.evaluation.evaluate`).

Plain data without torch, so that ``vt eval --help`` and ``vt quickstart --help`` can list the
budgets without importing the training code.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Budget:
    """A named training budget: ``epochs`` over the fold's training episodes, at most
    ``max_steps_per_epoch`` optimiser steps (batch 32) per epoch and ``max_steps`` in all (None:
    no cap), trained with ``recipe`` (:data:`vtmodels.training.recipes.RECIPES`: ``fast`` or
    ``paper``)."""

    name: str
    epochs: int
    max_steps_per_epoch: int | None
    description: str
    curve_every: int = 0  # test loss on the training curve every N epochs (0: never)
    max_steps: int | None = None
    recipe: str = "fast"


BUDGETS: dict[str, Budget] = {
    "quick": Budget(
        "quick",
        epochs=1000,
        max_steps_per_epoch=None,
        max_steps=300,
        description="the quickstart's: 300 optimiser steps per fold with the narrow recipe (about"
        " 3.5 CPU-minutes per AGN-T fold in fp32 on one AVX2 core)",
        recipe="narrow",
    ),
    "cpu": Budget(
        "cpu",
        epochs=1000,
        max_steps_per_epoch=None,
        max_steps=400,
        description="400 optimiser steps per fold with the narrow recipe (the fast recipe's batch"
        " norm and Adam 2e-3 after a warm-up, at half the widths): 5 to 7 min of training per"
        " model and fold in fp32 on one AVX2 core",
        recipe="narrow",
    ),
    "paper": Budget(
        "paper",
        epochs=1000,
        max_steps_per_epoch=None,
        description="the paper's protocol (section III-A): 1000 full epochs with its recipe (Adam"
        " 5e-4, no normalisation); days per fold on a CPU, needs a GPU",
        curve_every=10,
        recipe="paper",
    ),
}
CUSTOM_BUDGET = "custom"


@dataclass(frozen=True)
class PolicyBudget:
    """A named budget of ``vt plan`` (the whole Table IV run, :mod:`vtmodels.rl.plan`): the
    training budget of the affordance models when they are trained there (:data:`BUDGETS`),
    ``transition_poses`` random poses per configuration logged for each DQN by the
    ``behaviour`` policy (``random``, or ``eps-greedy``: a uniform action with probability
    ``epsilon``, else the peak action, the attempt at the state's map's highest object pixel, and
    for state ``t``, which has no map, at its own peak, the ``centroid`` rule's pixel; or, where
    ``t_behaviour_model`` names an affordance model, the landing point (the peak's among them)
    that its map rates highest, which the state does not show), the DQN's
    ``dqn_updates`` (None: ``dqn_epochs`` passes over the transitions) at ``input_pool`` with the
    learner ``algo`` (``cql`` with ``cql_alpha`` and ``cql_temperature``, or ``dqn``), and at
    least ``min_episodes`` attempts per (framework, affordance, explorations) cell."""

    name: str
    affordance_budget: str
    transition_poses: int
    dqn_updates: int | None
    dqn_epochs: int
    input_pool: int
    min_episodes: int
    description: str
    behaviour: str = "eps-greedy"
    epsilon: float = 0.3
    t_behaviour_model: str | None = None
    algo: str = "cql"
    cql_alpha: float = 1.0
    cql_temperature: float = 1.0

    def to_dict(self) -> dict[str, object]:
        return dict(self.__dict__)


POLICY_BUDGETS: dict[str, PolicyBudget] = {
    "cpu": PolicyBudget(
        "cpu",
        affordance_budget="cpu",
        transition_poses=40,
        dqn_updates=3000,
        dqn_epochs=20,
        input_pool=2,
        min_episodes=300,
        description="the affordance models at the cpu budget, 40 poses per configuration logged"
        " eps-greedy (0.3) on the maps, 3000 CQL updates (alpha 1) on 44x44 maps, 300 attempts"
        " per cell",
    ),
    "paper": PolicyBudget(
        "paper",
        affordance_budget="paper",
        transition_poses=100,
        dqn_updates=None,
        dqn_epochs=20,
        input_pool=1,
        min_episodes=300,
        description="the affordance models at the paper budget (needs a GPU); the paper gives no"
        " DQN budget, so vt train dqn's defaults (20 epochs of CQL on 88x88 maps) on 100 poses"
        " per configuration logged eps-greedy (0.3) on the maps, 300 attempts per cell",
    ),
}

# vt quickstart: the full-size sim-vtgp, baseline and AGN-T, fold 0 of the seen setting, trained
# side by side (two processes), the quick budget: a few minutes on 2 cores.
QUICKSTART_PROFILE = "sim-vtgp"
QUICKSTART_SCALE = 1.0
QUICKSTART_MODELS = ("baseline", "agn-t")
QUICKSTART_SETTINGS = ("seen",)
QUICKSTART_FOLDS = (0,)
QUICKSTART_JOBS = 2

__all__ = [
    "BUDGETS",
    "CUSTOM_BUDGET",
    "POLICY_BUDGETS",
    "QUICKSTART_FOLDS",
    "QUICKSTART_JOBS",
    "QUICKSTART_MODELS",
    "QUICKSTART_PROFILE",
    "QUICKSTART_SCALE",
    "QUICKSTART_SETTINGS",
    "Budget",
    "PolicyBudget",
]
