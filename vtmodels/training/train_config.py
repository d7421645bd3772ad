"""What one training run is asked (:class:`TrainConfig`: model, fold, k, epochs, step caps,
recipe, batch, seed, device, precision, checkpoints); :func:`vtmodels.training.train.train` runs it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from vtdata.errors import VtError
from vtdata.fewshot.touch import MODALITIES
from vtdata.schema import AFFORDANCES
from vtdata.splits import SETTINGS
from vtmodels.training.recipes import DEFAULT_RECIPE, TrainingRecipe, training_recipe

PRECISIONS = ("fp32", "bf16")
# TrainConfig fields that do not change the weights a run produces: a run may be resumed with
# other values of these (a longer schedule, another device or worker count).
RESUMABLE_CHANGES = ("epochs", "max_steps", "device", "num_workers", "eval_every", "resume")


@dataclass(frozen=True)
class TrainConfig:
    """One training run on one fold. Defaults: the paper's optimiser (section III-A)."""

    model: str = "agn"  # registry name (vtmodels.registry.MODELS)
    modality: str | None = None  # replaces the model's modality (agn + ft+tactile = agn-t)
    affordances: tuple[str, ...] | None = None  # None: every affordance the data has
    setting: str = "seen"  # seen | unseen
    fold: int = 0
    k: int = 5  # supports per episode (at most; see k_min)
    k_min: int = 0  # each training episode keeps k_min..k supports, drawn per episode, so one
    # model serves every k from k_min to k (k = 0: the image alone)
    epochs: int = 1000  # the paper's figure; see vt eval's budgets for what fits a laptop
    max_steps: int | None = None  # stop after this many optimiser steps in all (None: no cap)
    max_steps_per_epoch: int | None = None  # at most this many batches per epoch (None: all)
    batch_size: int = 32  # episodes per step and process
    recipe: str = DEFAULT_RECIPE  # training recipe (RECIPES): optimiser, schedule, model fields
    lr: float | None = None  # None: the recipe's
    weight_decay: float | None = None  # None: the recipe's
    seed: int = 0
    augment: bool = True  # flips (paper III-A), and quarter turns of push episodes
    device: str = "cpu"  # cpu | cuda
    precision: str = "fp32"  # fp32 | bf16
    num_workers: int = 0  # DataLoader worker processes
    eval_every: int = 1  # loss on the fold's test episodes every N epochs (0: never)
    keep_checkpoints: int = 2  # newest epoch folders kept (0: keep all)
    tiny: bool = False  # the model's tiny() size (tests)
    model_overrides: tuple[tuple[str, Any], ...] = ()  # extra config fields, (name, value) pairs
    resume: bool = False  # continue the run in the output folder

    def __post_init__(self) -> None:
        if self.setting not in SETTINGS:
            raise VtError(f"setting {self.setting!r} is not one of {', '.join(SETTINGS)}")
        if self.modality is not None and self.modality not in MODALITIES:
            raise VtError(f"modality {self.modality!r} is not one of {', '.join(MODALITIES)}")
        if self.precision not in PRECISIONS:
            raise VtError(f"precision {self.precision!r} is not one of {', '.join(PRECISIONS)}")
        if self.device not in ("cpu", "cuda"):
            raise VtError(f"device {self.device!r} is not one of cpu, cuda")
        for name in ("epochs", "batch_size", "k"):
            if getattr(self, name) < 1:
                raise VtError(f"{name} = {getattr(self, name)}: expected at least 1")
        if not 0 <= self.k_min <= self.k:
            raise VtError(f"k_min = {self.k_min}: expected 0 to k = {self.k}")
        for name in ("max_steps", "max_steps_per_epoch"):
            v = getattr(self, name)
            if v is not None and v < 1:
                raise VtError(f"{name} = {v}: expected at least 1 (or none)")
        for a in self.affordances or ():
            if a not in AFFORDANCES:
                raise VtError(f"affordance {a!r} is not one of {', '.join(AFFORDANCES)}")
        training_recipe(self.recipe)

    @property
    def training_recipe(self) -> TrainingRecipe:
        """The recipe with this run's ``lr`` / ``weight_decay`` where they are given."""
        r = training_recipe(self.recipe)
        lr = r.lr if self.lr is None else self.lr
        weight_decay = r.weight_decay if self.weight_decay is None else self.weight_decay
        return dataclasses.replace(r, lr=lr, weight_decay=weight_decay)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["affordances"] = None if self.affordances is None else list(self.affordances)
        d["model_overrides"] = {k: v for k, v in self.model_overrides}
        return d
