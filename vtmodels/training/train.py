"""Training an affordance model on one fold: plain functions over ``model.loss`` (DESIGN 8).

* :func:`train_one_epoch` and :func:`evaluate_loss` are the loop
  (:mod:`vtmodels.training.train_loop`); :func:`train` runs a whole fold (episodes, touch
  statistics, Adam, checkpoints, curve) as its :class:`~vtmodels.training.train_config.TrainConfig`
  asks, and :func:`train_from_files` is the same from file paths (what ``vt train`` calls).
* Optimiser and recipe: Adam with L2 weight decay (``torch.optim.Adam``). A **training recipe**
  (:data:`RECIPES`) names the learning rate, weight decay, schedule and the model fields that go
  with them: ``paper`` is section III-A literally (lr 5e-4, weight decay 2e-4, constant, no
  normalisation), ``fast`` is what the CPU budgets and ``vt train`` use by default, chosen by
  measured time to quality (``bench/learn.py``; the figures are in :data:`RECIPES`). The recipe's
  name and values are recorded in every checkpoint (``checkpoint.json``: ``recipe``), and so in
  every results file that scores it.
* Deterministic: every random draw is a function of ``seed`` and the epoch number: weights are
  initialised from ``torch.Generator().manual_seed(seed)``, supports and flips from
  ``(seed, epoch)`` (:meth:`vtdata.fewshot.episodes.EpisodeDataset.set_epoch`), the episode order
  from ``(seed, epoch)`` (:class:`vtdata.fewshot.episodes.EpisodeSampler`); the model has no
  dropout. The same command on the same machine and thread count gives the same weights, bit for
  bit.
* Checkpoints: after every epoch (and when ``max_steps`` stops a run inside one), a folder
  ``RUN/checkpoints/epoch_NNNN/`` with ``model.safetensors`` + ``checkpoint.json``
  (:mod:`vtmodels.checkpoint`), ``optimizer.safetensors`` (Adam's moments and step counts) and
  ``trainer.json`` (epoch, step within the epoch, history, partial sums), written by
  :mod:`vtmodels.training.train_state`. Because the random state is the epoch number, those files
  are the whole state: ``resume=True`` continues from the newest folder to the same final weights as
  an uninterrupted run. ``RUN/model.safetensors`` and ``RUN/checkpoint.json`` are the newest
  checkpoint (hard links), ``RUN/curve.png`` the training curve and ``RUN/history.json`` its
  numbers. Nothing is pickled.
* ``precision="bf16"``: autocast to bfloat16 on CPU (AMX) and CUDA; the maps, the attention and
  the loss are computed in fp32 (the models cast their logits). Weights and images are laid out
  channels-last (NHWC) at every precision.
* Distributed: under ``torchrun`` (``WORLD_SIZE`` > 1 in the environment) the same code runs
  DistributedDataParallel, gloo on CPU and nccl on CUDA; ``batch_size`` is per process, rank
  ``r`` takes every ``world_size``-th episode of the epoch's order, and rank 0 writes every file.
  At each checkpoint the ranks' weight digests are compared; a difference is an error.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader

from vtdata import __version__
from vtdata.errors import VtError
from vtdata.fewshot.episodes import EpisodeDataset, episode_loader, make_eval_episodes
from vtdata.fewshot.touch import TouchStats
from vtdata.protocol import suction
from vtdata.splits import Splits, load_splits, make_splits, splits_from_dict, write_splits
from vtdata.store import Dataset, file_sha256, load_dataset
from vtmodels.nets.map_loss import table_margin
from vtmodels.registry import (
    AffordanceModel,
    ModelConfig,
    canonical_name,
    config_to_dict,
    model_entry,
    replace_config,
)
from vtmodels.results import git_commit
from vtmodels.training.recipes import TrainingRecipe
from vtmodels.training.train_config import RESUMABLE_CHANGES, TrainConfig
from vtmodels.training.train_loop import Batch, MetricSums, evaluate_loss, train_one_epoch
from vtmodels.training.train_state import start_or_resume, weights_digest, write_checkpoint

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]
# --------------------------------------------------------------------------------------------
# A whole run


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
    cfg: TrainConfig, seed: int | None = None, ds: Dataset | None = None
) -> tuple[str, ModelConfig, AffordanceModel]:
    """(canonical name, config, freshly initialised model) for ``cfg``.

    With ``ds``, a registered AGN whose grasp rule reads the closing axis reads the distance
    from the mass instead on a suction dataset (:func:`vtdata.protocol.suction`), unless
    ``cfg.model_overrides`` sets ``grasp_rule``.

    The config is the registered one (at its tiny size with ``cfg.tiny``), then the recipe's
    model fields that the model has (but not those ``tiny()`` sets, for a tiny model), then
    ``cfg``'s own (modality, affordance, ``model_overrides``), which win. The name is the
    registry name of the config without the recipe's fields: ``agn`` with
    ``modality="ft+tactile"`` is ``agn-t`` under any recipe.
    """
    cls, registered = model_entry(cfg.model)
    config = registered.tiny() if cfg.tiny else registered
    overrides = dict(cfg.model_overrides)
    if cfg.modality is not None:
        overrides["modality"] = cfg.modality
    if (
        ds is not None
        and getattr(config, "grasp_rule", None) == "axis"
        and "grasp_rule" not in overrides
        and suction(ds)
    ):
        overrides["grasp_rule"] = "distance"
    if hasattr(config, "affordance") and cfg.affordances is not None:
        if len(cfg.affordances) != 1:
            raise VtError(
                f"model {cfg.model!r} answers one affordance at a time, got "
                f"{', '.join(cfg.affordances)}: pass one --affordance"
            )
        overrides["affordance"] = cfg.affordances[0]
    name = canonical_name(cfg.model, replace_config(config, overrides))
    recipe_fields = {  # a field the recipe sets where the model has it (a baseline has one map)
        k: v for k, v in cfg.training_recipe.model_overrides if hasattr(config, k)
    }
    if cfg.tiny:  # a tiny model keeps the fields tiny() sets (its widths) under any recipe
        recipe_fields = {
            k: v for k, v in recipe_fields.items() if getattr(config, k) == getattr(registered, k)
        }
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
    name, config, model = resolve_model(cfg, ds=ds)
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
        turns=cfg.augment,
        k_min=cfg.k_min,
    )
    test_loader = _test_loader(
        ds, test_index, cfg, config.modality, stats, affordances, table_margin(config)
    )

    # Channels-last for every precision: what AMX / tensor-core kernels want, and on this CPU
    # 1.4x faster than NCHW at fp32 too (bench/train.py). It changes no value, only the layout.
    model = model.to(device).to(memory_format=torch.channels_last)
    recipe = cfg.training_recipe
    optimizer = make_optimizer(model, recipe)
    identity = _identity(cfg, splits, world)
    state = start_or_resume(out, cfg, identity, model, optimizer, device)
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
        "k_min": cfg.k_min,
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
            write_checkpoint(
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
    table_margin: int | None = None,
) -> DataLoader[Batch] | None:
    """Fixed episodes of the fold's test part (supports from the test part, as evaluated), for
    the test loss on the curve (the same terms as the training loss); None when the part cannot
    give episodes with this k."""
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
            table_margin=table_margin,
        )
    except VtError as e:
        log.warning("no test loss on the curve: %s", e)
        return None
    return episode_loader(data, cfg.batch_size, False, cfg.seed)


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
