"""What ``vt eval`` runs (:class:`EvalConfig`: models, settings, folds, k, the budget and its
overrides) and where it writes each part in a results folder (see
:mod:`vtmodels.evaluation.evaluate`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from vtdata.errors import VtError
from vtmodels.budgets import (
    BUDGETS,
    CUSTOM_BUDGET,
)
from vtmodels.registry import model_entry
from vtmodels.results import (
    SETTINGS,
)

# --------------------------------------------------------------------------------------------
# Budgets and configuration


@dataclass(frozen=True)
class EvalConfig:
    """What ``vt eval`` runs. ``epochs`` / ``max_steps_per_epoch`` / ``max_steps`` / ``recipe``
    left None take the budget's; setting any to another value makes the recorded budget
    ``custom``."""

    models: tuple[str, ...] = ("baseline", "agn", "agn-t")
    settings: tuple[str, ...] = SETTINGS
    ks: tuple[int, ...] = (0, 5)
    n_folds: int = 5
    only_folds: tuple[int, ...] | None = None  # run these folds of the split only (None: all)
    budget: str = "cpu"
    epochs: int | None = None
    max_steps_per_epoch: int | None = None
    max_steps: int | None = None
    recipe: str | None = None
    precision: str = "fp32"
    device: str = "cpu"
    seed: int = 0  # training seed (weights, episode draws, flips)
    split_seed: int = 0  # used when the split file is made here
    episode_seed: int = 0  # evaluation episodes
    batch_size: int = 32
    eval_batch_size: int = 64
    jobs: int = 1
    tiny: bool = False  # the models' tiny() sizes (a few channels): smoke tests only

    def __post_init__(self) -> None:
        if self.budget not in BUDGETS and self.budget != CUSTOM_BUDGET:
            raise VtError(
                f"budget {self.budget!r} is unknown: expected one of {', '.join(BUDGETS)}"
            )
        if not self.models:
            raise VtError("no model selected: expected e.g. --models baseline,agn,agn-t")
        for m in self.models:
            model_entry(m)
        for s in self.settings:
            if s not in SETTINGS:
                raise VtError(f"setting {s!r} is unknown: expected seen or unseen")
        if not self.settings:
            raise VtError("no setting selected: expected seen, unseen or both")
        if not self.ks or min(self.ks) < 0:
            raise VtError(
                f"--k {','.join(map(str, self.ks))}: expected one or more k >= 0 (0: the image"
                " alone)"
            )
        if self.jobs < 1:
            raise VtError(f"--jobs {self.jobs}: expected at least 1")
        if self.only_folds is not None and not (
            self.only_folds and all(0 <= f < self.n_folds for f in self.only_folds)
        ):
            raise VtError(
                f"folds {list(self.only_folds)}: expected indices in 0..{self.n_folds - 1}"
            )
        if self.epochs is not None and self.epochs < 1:
            raise VtError(f"--epochs {self.epochs}: expected at least 1")
        if self.max_steps_per_epoch is not None and self.max_steps_per_epoch < 0:
            raise VtError(
                f"--max-steps-per-epoch {self.max_steps_per_epoch}: expected 0 (no cap) or more"
            )

    def resolved(self) -> EvalConfig:
        """Epochs and step cap filled in from the budget (a cap of 0 means none); the budget
        becomes ``custom`` when they differ from the named budget's."""
        steps = None if self.max_steps_per_epoch == 0 else self.max_steps_per_epoch
        total = None if self.max_steps == 0 else self.max_steps
        if self.budget == CUSTOM_BUDGET:
            if self.epochs is None:
                raise VtError("a custom budget needs --epochs")
            return replace(
                self, max_steps_per_epoch=steps, max_steps=total, recipe=self.recipe or "fast"
            )
        b = BUDGETS[self.budget]
        epochs = b.epochs if self.epochs is None else self.epochs
        steps = b.max_steps_per_epoch if self.max_steps_per_epoch is None else steps
        total = b.max_steps if self.max_steps is None else total
        recipe = b.recipe if self.recipe is None else self.recipe
        custom = (epochs, steps, total, recipe) != (
            b.epochs,
            b.max_steps_per_epoch,
            b.max_steps,
            b.recipe,
        )
        return replace(
            self,
            budget=CUSTOM_BUDGET if custom else b.name,
            epochs=epochs,
            max_steps_per_epoch=steps,
            max_steps=total,
            recipe=recipe,
        )

    @property
    def train_k(self) -> int:
        """Supports per training episode at most (each episode keeps 0..train_k of them)."""
        return max(1, *self.ks)

    @property
    def fold_ids(self) -> tuple[int, ...]:
        """The folds this evaluation runs: ``only_folds``, else every fold of the split."""
        return self.only_folds if self.only_folds is not None else tuple(range(self.n_folds))


# --------------------------------------------------------------------------------------------
# Paths


def run_dir_for(out_dir: Path, model: str, setting: str, fold: int) -> Path:
    return out_dir / "runs" / model / setting / f"fold{fold}"


def episodes_path(out_dir: Path, setting: str, fold: int, k: int) -> Path:
    return out_dir / "episodes" / f"{setting}_fold{fold}_k{k}.json"


def episode_seed(base_seed: int, setting: str, fold: int, k: int) -> int:
    """The seed of one fixed episode list: a function of (base seed, setting, fold, k) only, so
    every model, process and re-run draws the same list."""
    ss = np.random.SeedSequence([int(base_seed), SETTINGS.index(setting), int(fold), int(k)])
    return int(ss.generate_state(1)[0])
