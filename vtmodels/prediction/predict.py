"""Affordance maps and episode scores of a trained model (paper section IV; DESIGN 8).

The score of an episode is the predicted map at the query's manipulation point (nearest pixel,
:func:`vtmodels.nets.map_loss.value_at_points`, the same rule as the training loss); its label is
the query's success for the queried affordance. AUROC over episodes is :mod:`vtmodels.metrics`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch.utils.data import DataLoader

from vtmodels.nets.map_loss import value_at_points
from vtmodels.registry import AffordanceModel
from vtmodels.training.train_loop import autocast, is_channels_last, to_device

Batch = dict[str, torch.Tensor]


@torch.no_grad()
def predict_batches(
    model: AffordanceModel,
    loader: DataLoader[Batch],
    *,
    precision: str = "fp32",
    progress: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Maps, scores and labels of every episode of ``loader`` in order: float32 [n, 88, 88],
    float32 [n] (map at the query's point), float32 [n]. Runs on the model's device."""
    model.eval()
    device = next(model.parameters()).device
    maps, scores, labels = [], [], []
    total = len(loader)
    for i, batch in enumerate(loader):
        batch = to_device(batch, device, is_channels_last(model))
        with autocast(device, precision):
            m = model(batch)["map"].float()  # (B, 1, 88, 88)
        maps.append(m[:, 0].cpu().numpy())
        scores.append(value_at_points(m, batch["query_point"]).cpu().numpy())
        labels.append(batch["label"].float().cpu().numpy())
        if progress is not None:
            progress(i + 1, total)
    if not maps:
        return (
            np.zeros((0, 88, 88), np.float32),
            np.zeros(0, np.float32),
            np.zeros(0, np.float32),
        )
    return (
        np.concatenate(maps).astype(np.float32),
        np.concatenate(scores).astype(np.float32),
        np.concatenate(labels).astype(np.float32),
    )


def predict_maps(
    model: AffordanceModel,
    loader: DataLoader[Batch],
    *,
    precision: str = "fp32",
    progress: Callable[[int, int], None] | None = None,
) -> np.ndarray:
    """The affordance map of every episode of ``loader``, float32 [n, 88, 88] in [0, 1]."""
    return predict_batches(model, loader, precision=precision, progress=progress)[0]


def predict_scores(
    model: AffordanceModel,
    loader: DataLoader[Batch],
    *,
    precision: str = "fp32",
    progress: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(score, label) of every episode of ``loader``, float32 [n] each: the map at the query's
    point, and the query's success for the queried affordance."""
    _, scores, labels = predict_batches(model, loader, precision=precision, progress=progress)
    return scores, labels
