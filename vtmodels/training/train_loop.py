"""The training loop of the affordance models: :func:`train_one_epoch` and :func:`evaluate_loss`
over ``model.loss(batch)``, with the batch on the device, channels-last and autocast precision
(see :mod:`vtmodels.training.train` for a whole run).
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist

from vtmodels.registry import (
    AffordanceModel,
)

Batch = dict[str, torch.Tensor]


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
