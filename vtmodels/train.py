"""Training an affordance model on one fold: plain functions over ``model.loss`` (DESIGN 8).

* :func:`train_one_epoch` and :func:`evaluate_loss` are the loop; :func:`train` runs a whole fold
  (episodes, touch statistics, Adam, checkpoints, curve) and :func:`train_from_files` is the same
  from file paths (what ``vt train`` calls).
* Optimiser and recipe: Adam with L2 weight decay (``torch.optim.Adam``). A **training recipe**
  (:data:`RECIPES`) names the learning rate, weight decay, schedule and the model fields that go
  with them: ``paper`` is section III-A literally (lr 5e-4, weight decay 2e-4, constant, no
  normalisation), ``fast`` is what the CPU budgets and ``vt train`` use by default, chosen by
  measured time to quality (``bench/learn.py``; the figures are in :data:`RECIPES`). The recipe's
  name and values are recorded in every checkpoint (``checkpoint.json``: ``recipe``), and so in
  every results file that scores it.
* Deterministic: every random draw is a function of ``seed`` and the epoch number: weights are
  initialised from ``torch.Generator().manual_seed(seed)``, supports and flips from
  ``(seed, epoch)`` (:meth:`vtdata.episodes.EpisodeDataset.set_epoch`), the episode order from
  ``(seed, epoch)`` (:class:`vtdata.episodes.EpisodeSampler`); the model has no dropout. The same
  command on the same machine and thread count gives the same weights, bit for bit.
* Checkpoints: after every epoch (and when ``max_steps`` stops a run inside one), a folder
  ``RUN/checkpoints/epoch_NNNN/`` with ``model.safetensors`` + ``checkpoint.json``
  (:mod:`vtmodels.checkpoint`), ``optimizer.safetensors`` (Adam's moments and step counts) and
  ``trainer.json`` (epoch, step within the epoch, history, partial sums). Because the random
  state is the epoch number, those files are the whole state: ``resume=True`` continues from the
  newest folder to the same final weights as an uninterrupted run. ``RUN/model.safetensors`` and
  ``RUN/checkpoint.json`` are the newest checkpoint (hard links), ``RUN/curve.png`` the
  training curve and ``RUN/history.json`` its numbers. Nothing is pickled.
* ``precision="bf16"``: autocast to bfloat16 on CPU (AMX) and CUDA; the maps, the attention and
  the loss are computed in fp32 (the models cast their logits). Weights and images are laid out
  channels-last (NHWC) at every precision.
* Distributed: under ``torchrun`` (``WORLD_SIZE`` > 1 in the environment) the same code runs
  DistributedDataParallel, gloo on CPU and nccl on CUDA; ``batch_size`` is per process, rank
  ``r`` takes every ``world_size``-th episode of the epoch's order, and rank 0 writes every file.
  At each checkpoint the ranks' weight digests are compared; a difference is an error.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import os
import shutil
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from safetensors import SafetensorError
from safetensors.torch import load_file
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader

from vtdata import __version__
from vtdata.atomic import atomic_path
from vtdata.episodes import (
    MODALITIES,
    EpisodeDataset,
    TouchStats,
    episode_loader,
    make_eval_episodes,
)
from vtdata.errors import VtError
from vtdata.schema import AFFORDANCES
from vtdata.splits import SETTINGS, Splits, load_splits, make_splits, splits_from_dict, write_splits
from vtdata.store import Dataset, file_sha256, load_dataset
from vtmodels.agn import table_margin
from vtmodels.checkpoint import (
    CHECKPOINTS_DIR,
    epoch_folders,
    load_checkpoint,
    publish_checkpoint,
    save_checkpoint,
    write_json_atomic,
)
from vtmodels.recipes import DEFAULT_RECIPE, TrainingRecipe, training_recipe
from vtmodels.registry import (
    AffordanceModel,
    ModelConfig,
    canonical_name,
    config_to_dict,
    model_entry,
    replace_config,
)
from vtmodels.results import git_commit, utc_now

log = logging.getLogger(__name__)

Batch = dict[str, torch.Tensor]
Progress = Callable[[int, int], None]
PRECISIONS = ("fp32", "bf16")
OPTIMIZER_FILE = "optimizer"  # optimizer.safetensors
TRAINER_FILE = "trainer"  # trainer.json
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
    k: int = 5  # supports per episode
    epochs: int = 1000  # the paper's figure; see vt eval's budgets for what fits a laptop
    max_steps: int | None = None  # stop after this many optimiser steps in all (None: no cap)
    max_steps_per_epoch: int | None = None  # at most this many batches per epoch (None: all)
    batch_size: int = 32  # episodes per step and process
    recipe: str = DEFAULT_RECIPE  # training recipe (RECIPES): optimiser, schedule, model fields
    lr: float | None = None  # None: the recipe's
    weight_decay: float | None = None  # None: the recipe's
    seed: int = 0
    augment: bool = True  # horizontal and vertical flips (paper III-A)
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


# --------------------------------------------------------------------------------------------
# The loop


def to_device(batch: Batch, device: torch.device, channels_last: bool = False) -> Batch:
    """The batch on ``device``; with ``channels_last`` the images are laid out NHWC, the support
    images so that their (B·K, 3, H, W) view inside the model is channels-last too."""
    out = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
    if channels_last:
        out["query_image"] = out["query_image"].contiguous(memory_format=torch.channels_last)
        s = out["support_image"]  # (B, K, 3, H, W) stored as (B, K, H, W, 3)
        out["support_image"] = s.permute(0, 1, 3, 4, 2).contiguous().permute(0, 1, 4, 2, 3)
    return out


def autocast(device: torch.device, precision: str) -> contextlib.AbstractContextManager[Any]:
    """bf16 autocast for ``precision="bf16"``, else nothing."""
    if precision == "bf16":
        return torch.autocast(device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def is_channels_last(model: torch.nn.Module) -> bool:
    """Whether the model's convolution weights are laid out channels-last (NHWC): its first
    spatial kernel with more than one input channel tells."""
    for p in model.parameters():
        if p.dim() == 4 and p.shape[1] > 1 and p.shape[2] * p.shape[3] > 1:
            return p.is_contiguous(memory_format=torch.channels_last) and not p.is_contiguous()
    return False


@dataclass
class MetricSums:
    """Running sums of per-batch metrics weighted by batch size (a mean over episodes)."""

    sums: dict[str, float] = dataclasses.field(default_factory=dict)
    count: int = 0

    def add(self, metrics: dict[str, float], n: int) -> None:
        for k, v in metrics.items():
            self.sums[k] = self.sums.get(k, 0.0) + v * n
        self.count += n

    def means(self) -> dict[str, float]:
        return {k: v / self.count for k, v in self.sums.items()} if self.count else {}

    def all_reduced(self) -> MetricSums:
        """The sums over every process (identity outside torch.distributed)."""
        if not (dist.is_available() and dist.is_initialized()) or not self.sums:
            return self
        keys = sorted(self.sums)
        t = torch.tensor([self.sums[k] for k in keys] + [float(self.count)], dtype=torch.float64)
        dist.all_reduce(t)
        return MetricSums({k: float(v) for k, v in zip(keys, t[:-1], strict=True)}, int(t[-1]))


def train_one_epoch(
    model: AffordanceModel,
    loader: Iterable[Batch],
    optimizer: torch.optim.Optimizer,
    *,
    device: torch.device,
    precision: str = "fp32",
    trainee: torch.nn.Module | None = None,
    start: int = 0,
    stop: int | None = None,
    sums: MetricSums | None = None,
    on_step: Callable[[dict[str, float]], None] | None = None,
    lr_at: Callable[[int], float] | None = None,
    first_step: int = 0,
) -> MetricSums:
    """Optimise on batches ``start .. stop - 1`` of ``loader`` (all by default); returns the
    running metric sums (added to ``sums`` when given).

    One step: ``loss = model.loss_from_outputs(trainee(batch), batch)``, backward, optimiser
    step. ``trainee`` is the module called for the forward pass (a DistributedDataParallel
    wrapper of ``model``, so that gradients are averaged across processes), else ``model``.
    ``lr_at(step)`` sets every group's learning rate before each step, ``step`` counting from
    ``first_step`` (the run's optimiser steps before this call).
    """
    trainee = trainee if trainee is not None else model
    sums = sums if sums is not None else MetricSums()
    channels_last = is_channels_last(model)  # lay the batch out as the weights are
    model.train()
    for i, batch in enumerate(loader):
        if stop is not None and i >= stop:
            break
        if i < start:
            continue
        if lr_at is not None:
            lr = lr_at(first_step + i - start)
            for group in optimizer.param_groups:
                group["lr"] = lr
        batch = to_device(batch, device, channels_last)
        with autocast(device, precision):
            out = trainee(batch)
        loss, metrics = model.loss_from_outputs(out, batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        sums.add(metrics, int(batch["label"].shape[0]))
        if on_step is not None:
            on_step(metrics)
    return sums


@torch.no_grad()
def evaluate_loss(
    model: AffordanceModel,
    loader: Iterable[Batch],
    *,
    device: torch.device,
    precision: str = "fp32",
) -> dict[str, float]:
    """Mean loss terms over every episode of ``loader`` (eval mode, no gradient)."""
    model.eval()
    sums = MetricSums()
    for batch in loader:
        batch = to_device(batch, device, is_channels_last(model))
        with autocast(device, precision):
            out = model(batch)
        _, metrics = model.loss_from_outputs(out, batch)
        sums.add(metrics, int(batch["label"].shape[0]))
    return sums.means()


# --------------------------------------------------------------------------------------------
# Optimiser state as safetensors + JSON


def optimizer_state(optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    """``optimizer.state_dict()`` split into tensors (``state.{param}.{key}``) and JSON."""
    sd = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, Any] = {}
    for idx, entry in sd["state"].items():
        for key, value in entry.items():
            if torch.is_tensor(value):
                tensors[f"state.{idx}.{key}"] = value
            else:
                scalars[f"state.{idx}.{key}"] = value
    groups = [
        {k: list(v) if isinstance(v, tuple) else v for k, v in g.items()}
        for g in sd["param_groups"]
    ]
    return tensors, {"param_groups": groups, "scalars": scalars}


def load_optimizer_state(
    optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], meta: dict[str, Any]
) -> None:
    """Inverse of :func:`optimizer_state`; VtError when a moment does not fit its parameter."""
    params = [p for g in optimizer.param_groups for p in g["params"]]
    state: dict[int, dict[str, Any]] = {}
    for name, value in [*tensors.items(), *meta["scalars"].items()]:
        _, idx, key = name.split(".", 2)
        i = int(idx)
        if not 0 <= i < len(params) or (
            key.startswith("exp_avg") and tuple(value.shape) != tuple(params[i].shape)
        ):
            raise VtError(
                f"optimizer state {name} does not fit the model's parameters: the checkpoint is "
                "not from this run; start a new run"
            )
        state.setdefault(i, {})[key] = value
    groups = [
        {k: tuple(v) if k == "betas" else v for k, v in g.items()} for g in meta["param_groups"]
    ]
    optimizer.load_state_dict({"state": state, "param_groups": groups})


def weights_digest(model: torch.nn.Module) -> str:
    """sha256 over the model's parameters (names, shapes and fp32 bytes, in order)."""
    h = hashlib.sha256()
    for name, t in model.state_dict().items():
        h.update(name.encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.detach().to("cpu", torch.float32).contiguous().numpy().tobytes())
    return h.hexdigest()


# --------------------------------------------------------------------------------------------
# A whole run


@dataclass
class TrainerState:
    """Where a run stands: ``epoch`` epochs complete, ``step_in_epoch`` batches of the next."""

    epoch: int = 0
    step_in_epoch: int = 0
    global_step: int = 0
    train_s: float = 0.0
    history: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    partial: dict[str, Any] = dataclasses.field(default_factory=dict)  # MetricSums of the epoch

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _distributed(device: str) -> tuple[int, int, torch.device, bool]:
    """(rank, world size, device, whether this call started the process group)."""
    started = False
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device == "cuda" else "gloo")
        started = True
    rank, world = (dist.get_rank(), dist.get_world_size()) if dist.is_initialized() else (0, 1)
    if device == "cuda":
        if not torch.cuda.is_available():
            raise VtError("--device cuda: no CUDA device is available; use --device cpu")
        local = int(os.environ.get("LOCAL_RANK", rank % torch.cuda.device_count()))
        torch.cuda.set_device(local)
        return rank, world, torch.device("cuda", local), started
    return rank, world, torch.device("cpu"), started


def resolve_model(
    cfg: TrainConfig, seed: int | None = None
) -> tuple[str, ModelConfig, AffordanceModel]:
    """(canonical name, config, freshly initialised model) for ``cfg``.

    The config is the registered one (at its tiny size with ``cfg.tiny``), then the recipe's
    model fields, then ``cfg``'s own (modality, affordance, ``model_overrides``), which win. The
    name is the registry name of the config without the recipe's fields: ``agn`` with
    ``modality="ft+tactile"`` is ``agn-t`` under any recipe.
    """
    cls, config = model_entry(cfg.model)
    config = config.tiny() if cfg.tiny else config
    overrides = dict(cfg.model_overrides)
    if cfg.modality is not None:
        overrides["modality"] = cfg.modality
    if hasattr(config, "affordance") and cfg.affordances is not None:
        if len(cfg.affordances) != 1:
            raise VtError(
                f"model {cfg.model!r} answers one affordance at a time, got "
                f"{', '.join(cfg.affordances)}: pass one --affordance"
            )
        overrides["affordance"] = cfg.affordances[0]
    name = canonical_name(cfg.model, replace_config(config, overrides))
    recipe_fields = dict(cfg.training_recipe.model_overrides)
    config = replace_config(config, {**recipe_fields, **overrides})
    generator = torch.Generator().manual_seed(cfg.seed if seed is None else seed)
    return name, config, cls(config, generator=generator)  # type: ignore[arg-type]


def make_optimizer(model: torch.nn.Module, recipe: TrainingRecipe) -> torch.optim.Adam:
    """Adam over every parameter with the recipe's learning rate (at step 0) and L2 decay."""
    return torch.optim.Adam(
        model.parameters(), lr=recipe.lr_at(0), weight_decay=recipe.weight_decay
    )


def _affordances(model: AffordanceModel, cfg: TrainConfig, ds: Dataset) -> list[str]:
    own = model.affordances
    chosen = list(own) if own is not None else list(cfg.affordances or ds.affordances)
    missing = [a for a in chosen if a not in ds.affordances]
    if missing:
        raise VtError(
            f"dataset {ds.name!r} has no samples for affordance {missing[0]!r} (it has "
            f"{', '.join(ds.affordances)}): choose another --affordance"
        )
    return chosen


def _identity(cfg: TrainConfig, splits: Splits, world: int) -> dict[str, Any]:
    """What must be equal for a run to be resumed."""
    train = {k: v for k, v in cfg.to_dict().items() if k not in RESUMABLE_CHANGES}
    return {
        "train": train,
        "dataset_sha256": splits.dataset_sha256,
        "split_sha256": splits.sha256,
        "world_size": world,
    }


def _read_trainer(folder: Path) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    try:
        trainer = json.loads((folder / f"{TRAINER_FILE}.json").read_text(encoding="utf-8"))
        tensors = load_file(str(folder / f"{OPTIMIZER_FILE}.safetensors"))
    except (OSError, ValueError, SafetensorError) as e:
        raise VtError(
            f"{folder}: cannot resume from this checkpoint ({e}); delete the folder to resume "
            "from the one before, or start a new run"
        ) from None
    return trainer, tensors


def _plot_curve(history: list[dict[str, Any]], path: Path, title: str) -> None:
    """Training and test loss per epoch as a PNG (matplotlib, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    epochs = [h["epoch"] for h in history]
    for key, style in (
        ("train_loss", "-"),
        ("test_loss", "-"),
        ("train_bce", ":"),
        ("test_bce", ":"),
    ):
        pts = [(e, h[key]) for e, h in zip(epochs, history, strict=True) if h.get(key) is not None]
        if pts:
            ax.plot(*zip(*pts, strict=True), style, label=key.replace("_", " "), marker=".")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def _planned_steps(cfg: TrainConfig, n_batches: int) -> int:
    per_epoch = min(n_batches, cfg.max_steps_per_epoch or n_batches)
    total = per_epoch * cfg.epochs
    return min(total, cfg.max_steps) if cfg.max_steps is not None else total


def train(
    ds: Dataset,
    splits: Splits,
    cfg: TrainConfig,
    out_dir: str | os.PathLike[str],
    progress: Progress | None = None,
    *,
    on_metrics: Callable[[dict[str, float]], None] | None = None,
) -> Path:
    """Train ``cfg.model`` on the training part of (``cfg.setting``, ``cfg.fold``) of ``splits``
    and write the run to ``out_dir`` (see the module docstring); returns ``out_dir``.

    ``progress(done, total)`` counts optimiser steps; ``on_metrics`` gets each step's loss terms
    and ``epoch``, ``step``. Both are called on rank 0 only. ``cfg.resume`` continues the run in
    ``out_dir`` (a run already complete returns at once); without it, a folder that already holds
    a run is refused.
    """
    rank, world, device, started = _distributed(cfg.device)
    try:
        return _train(ds, splits, cfg, Path(out_dir), progress, on_metrics, rank, world, device)
    finally:
        if started:
            dist.destroy_process_group()


def _train(
    ds: Dataset,
    splits: Splits,
    cfg: TrainConfig,
    out: Path,
    progress: Progress | None,
    on_metrics: Callable[[dict[str, float]], None] | None,
    rank: int,
    world: int,
    device: torch.device,
) -> Path:
    writer = rank == 0
    splits.check_dataset(ds)
    train_index = splits.sample_index(ds, cfg.setting, cfg.fold, "train")
    test_index = splits.sample_index(ds, cfg.setting, cfg.fold, "test")
    name, config, model = resolve_model(cfg)
    affordances = _affordances(model, cfg, ds)
    stats = TouchStats.fit(ds, train_index, config.modality)
    train_set = EpisodeDataset(
        ds,
        train_index,
        k=cfg.k,
        modality=config.modality,
        stats=stats,
        affordances=affordances,
        augment=cfg.augment,
        seed=cfg.seed,
        table_margin=table_margin(config),
    )
    test_loader = _test_loader(ds, test_index, cfg, config.modality, stats, affordances)

    # Channels-last for every precision: what AMX / tensor-core kernels want, and on this CPU
    # 1.4x faster than NCHW at fp32 too (bench/train.py). It changes no value, only the layout.
    model = model.to(device).to(memory_format=torch.channels_last)
    recipe = cfg.training_recipe
    optimizer = make_optimizer(model, recipe)
    identity = _identity(cfg, splits, world)
    state = _start_or_resume(out, cfg, identity, model, optimizer, device)
    trainee: torch.nn.Module = model
    if world > 1:
        trainee = DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None
        )

    base_meta = {
        "model": name,
        "config": config_to_dict(config),
        "modality": config.modality,
        "k": cfg.k,
        "affordances": affordances,
        "touch_stats": stats.to_dict(),
        "dataset": ds.name,
        "dataset_sha256": splits.dataset_sha256,
        "split_sha256": splits.sha256,
        "fold": cfg.fold,
        "setting": cfg.setting,
        "seed": cfg.seed,
        "epochs": cfg.epochs,
        "max_steps_per_epoch": cfg.max_steps_per_epoch,
        "precision": cfg.precision,
        "recipe": recipe.to_dict(),
        "device": device.type,
        "world_size": world,
        "train": cfg.to_dict(),
        "vt_version": __version__,
        "git_commit": git_commit(),
        "torch_version": torch.__version__,
    }
    n_batches = len(
        episode_loader(train_set, cfg.batch_size, True, cfg.seed, 0, rank=rank, world_size=world)
    )
    total = _planned_steps(cfg, n_batches)
    if writer and progress is not None:
        progress(min(state.global_step, total), total)

    while state.epoch < cfg.epochs and (cfg.max_steps is None or state.global_step < cfg.max_steps):
        epoch = state.epoch  # 0-based index of the epoch being trained
        train_set.set_epoch(epoch)
        loader = episode_loader(
            train_set, cfg.batch_size, True, cfg.seed, cfg.num_workers, rank=rank, world_size=world
        )
        stop = min(n_batches, cfg.max_steps_per_epoch or n_batches)
        if cfg.max_steps is not None:
            stop = min(stop, state.step_in_epoch + cfg.max_steps - state.global_step)
        sums = MetricSums(dict(state.partial.get("sums", {})), int(state.partial.get("count", 0)))
        t0 = time.perf_counter()

        def on_step(metrics: dict[str, float], _epoch: int = epoch) -> None:
            state.global_step += 1
            if writer and progress is not None:
                progress(min(state.global_step, total), total)
            if writer and on_metrics is not None:
                on_metrics({**metrics, "epoch": _epoch + 1, "step": state.global_step})

        train_one_epoch(
            model,
            loader,
            optimizer,
            device=device,
            precision=cfg.precision,
            trainee=trainee,
            start=state.step_in_epoch,
            stop=stop,
            sums=sums,
            on_step=on_step,
            lr_at=recipe.lr_at,
            first_step=state.global_step,
        )
        state.train_s += time.perf_counter() - t0
        complete = stop >= min(n_batches, cfg.max_steps_per_epoch or n_batches)
        record: dict[str, Any] = {"epoch": epoch + 1, "step": state.global_step}
        if complete:
            record.update({f"train_{k}": v for k, v in sums.all_reduced().means().items()})
            if (
                writer  # the test loss is only written down, by rank 0
                and test_loader is not None
                and cfg.eval_every
                and ((epoch + 1) % cfg.eval_every == 0 or epoch + 1 == cfg.epochs)
            ):
                test = evaluate_loss(model, test_loader, device=device, precision=cfg.precision)
                record.update({f"test_{k}": v for k, v in test.items()})
            record["train_s"] = state.train_s
            state.history.append(record)
            state.epoch, state.step_in_epoch, state.partial = epoch + 1, 0, {}
            log.info("epoch %d: %s", epoch + 1, record)
        else:
            record.update({f"train_{k}": v for k, v in sums.all_reduced().means().items()})
            state.step_in_epoch = stop
            state.partial = {"sums": sums.sums, "count": sums.count}
        _share_buffers(model, world)
        digests = _rank_digests(model, world)
        if writer:
            _write_checkpoint(
                out, model, optimizer, state, base_meta, record, identity, digests, cfg
            )
        if world > 1:
            dist.barrier()
        if not complete:
            break
    return out


def _test_loader(
    ds: Dataset,
    test_index: np.ndarray,
    cfg: TrainConfig,
    modality: str,
    stats: TouchStats,
    affordances: Sequence[str],
) -> DataLoader[Batch] | None:
    """Fixed episodes of the fold's test part (supports from the test part, as evaluated), for
    the test loss on the curve; None when the part cannot give episodes with this k."""
    if not cfg.eval_every or test_index.size == 0:
        return None
    try:
        episodes = make_eval_episodes(
            ds, test_index, k=cfg.k, affordances=affordances, seed=cfg.seed
        )
        if len(episodes) == 0:
            return None
        data = EpisodeDataset(
            ds,
            test_index,
            k=cfg.k,
            modality=modality,
            stats=stats,
            affordances=affordances,
            episodes=episodes,
        )
    except VtError as e:
        log.warning("no test loss on the curve: %s", e)
        return None
    return episode_loader(data, cfg.batch_size, False, cfg.seed)


def _start_or_resume(
    out: Path,
    cfg: TrainConfig,
    identity: dict[str, Any],
    model: AffordanceModel,
    optimizer: torch.optim.Optimizer,
    device: torch.device,
) -> TrainerState:
    folders = epoch_folders(out)
    if not folders:
        return TrainerState()
    if not cfg.resume:
        raise VtError(
            f"{out}: already holds a training run ({CHECKPOINTS_DIR}/{folders[-1].name}): pass "
            "--resume to continue it, or choose another output folder"
        )
    folder = folders[-1]
    # Validated like any checkpoint: registered model, config, weights sha256, tensor shapes.
    saved, _ = load_checkpoint(folder)
    trainer, tensors = _read_trainer(folder)
    if trainer.get("identity") != identity:
        before, now = trainer.get("identity", {}), identity
        diffs = [
            f"{k}={before.get('train', {}).get(k)!r} (now {v!r})"
            for k, v in now["train"].items()
            if before.get("train", {}).get(k) != v
        ] + [
            f"{k} differs"
            for k in ("dataset_sha256", "split_sha256", "world_size")
            if before.get(k) != now[k]
        ]
        raise VtError(
            f"{folder}: this run was trained with other settings ({'; '.join(diffs) or 'format'}):"
            " resume with the same options, or choose another output folder"
        )
    model.load_state_dict(saved.state_dict())
    load_optimizer_state(
        optimizer, {k: v.to(device) for k, v in tensors.items()}, trainer["optimizer"]
    )
    s = trainer["state"]
    log.info("resuming %s at epoch %d, step %d", out, s["epoch"], s["global_step"])
    return TrainerState(**s)


def _share_buffers(model: torch.nn.Module, world: int) -> None:
    """Rank 0's buffers (batch-norm running statistics) on every rank. DistributedDataParallel
    broadcasts them before each forward pass, but the last pass updates each rank's own from its
    own batch; the checkpoint keeps rank 0's, as the next forward pass would."""
    if world > 1:
        for buffer in model.buffers():
            dist.broadcast(buffer.data, src=0)


def _rank_digests(model: torch.nn.Module, world: int) -> list[str]:
    """Every rank's :func:`weights_digest` (all ranks must call it)."""
    mine = weights_digest(model)
    if world == 1:
        return [mine]
    gathered: list[Any] = [None] * world
    dist.all_gather_object(gathered, mine)
    if len(set(gathered)) != 1:
        raise RuntimeError(f"data-parallel ranks hold different weights: {gathered}")
    return [str(g) for g in gathered]


def _write_checkpoint(
    out: Path,
    model: AffordanceModel,
    optimizer: torch.optim.Optimizer,
    state: TrainerState,
    base_meta: dict[str, Any],
    record: dict[str, Any],
    identity: dict[str, Any],
    digests: list[str],
    cfg: TrainConfig,
) -> None:
    out.mkdir(parents=True, exist_ok=True)
    tensors, opt_meta = optimizer_state(optimizer)
    complete = state.step_in_epoch == 0
    label = state.epoch if complete else state.epoch + 1
    folder = out / CHECKPOINTS_DIR / f"epoch_{label:04d}"
    meta = {
        **base_meta,
        "epoch": state.epoch,
        "epoch_complete": complete,
        "step": state.global_step,
        "metrics": {k: v for k, v in record.items() if k not in ("epoch", "step")},
        "train_s": state.train_s,
        "rank_weights_sha256": digests,
        "created_utc": utc_now(),
    }
    trainer = {"identity": identity, "state": state.to_dict(), "optimizer": opt_meta}
    save_checkpoint(
        folder,
        model,
        meta,
        extra_tensors={OPTIMIZER_FILE: tensors},
        extra_json={TRAINER_FILE: trainer},
    )
    publish_checkpoint(folder, out)
    write_json_atomic(out / "history.json", state.history)
    if state.history:
        _plot_curve(
            state.history, out / "curve.png", f"{base_meta['model']} {cfg.setting} fold {cfg.fold}"
        )
    if cfg.keep_checkpoints:
        for old in epoch_folders(out)[: -cfg.keep_checkpoints]:
            shutil.rmtree(old, ignore_errors=True)


# --------------------------------------------------------------------------------------------
# From files (what `vt train` calls)


def train_from_files(
    data_path: str | os.PathLike[str],
    splits_path: str | os.PathLike[str] | None,
    cfg: TrainConfig,
    out_dir: str | os.PathLike[str],
    progress: Progress | None = None,
    *,
    on_metrics: Callable[[dict[str, float]], None] | None = None,
    n_folds: int = 5,
) -> Path:
    """Load the dataset and the split file (or, without one, make the ``n_folds`` split of
    ``cfg.setting`` from ``cfg.seed`` and record it as ``out_dir/splits.json``), check that the
    split was made for this file, and :func:`train`."""
    ds = load_dataset(data_path)
    sha = file_sha256(data_path)
    out = Path(out_dir)
    if splits_path is not None:
        splits = load_splits(splits_path, ds, sha)
    else:
        doc = make_splits(
            ds, n_folds=n_folds, seed=cfg.seed, dataset_sha256=sha, settings=(cfg.setting,)
        )
        recorded = out / "splits.json"
        if int(os.environ.get("RANK", "0")) == 0:
            write_splits(doc, recorded)
        splits = splits_from_dict(doc, source=str(recorded))
    return train(ds, splits, cfg, out, progress, on_metrics=on_metrics)
