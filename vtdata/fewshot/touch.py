"""Touch vectors of the samples and their standardisation (paper section III-A, DESIGN 6).

A sample's touch vector for a modality (:data:`MODALITIES`): the 6-D wrist F/T, the 48-D tactile
frame (the mid frame: holding after the lift, or mid-push) or both; :class:`TouchStats` holds
the mean and standard deviation of the fold's training part, stored with every checkpoint.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vtdata import schema as S
from vtdata.errors import VtError
from vtdata.store import Dataset

MODALITIES = ("none", "ft", "tactile", "ft+tactile")
TOUCH_DIM = {"none": 0, "ft": 6, "tactile": S.TACTILE_DIM, "ft+tactile": 6 + S.TACTILE_DIM}
# The tactile vector is the mid frame (holding after the lift / mid-push): the paper's
# "48-dimensional tactile data" is one frame of 16 taxels x (x, y, z).
TACTILE_FRAME = S.TACTILE_FRAMES.index("mid")
# Components whose training std is below this (N or N·m) carry no information; they are scaled by 1
# instead of by ~0 (as sklearn's StandardScaler does for zero variance), so standardisation never
# divides by zero and a constant component stays in its own unit.
STD_FLOOR = 1e-6
# --------------------------------------------------------------------------------------------
# Touch vectors and their statistics


def check_modality(modality: str) -> None:
    if modality not in MODALITIES:
        raise VtError(f"modality {modality!r} is unknown: expected one of {', '.join(MODALITIES)}")


def as_index(ds: Dataset, index: np.ndarray | Sequence[int]) -> np.ndarray:
    """``index`` as unique int64 sample indices of ``ds`` (order kept), or a VtError."""
    idx = np.asarray(index)
    if idx.ndim != 1 or (idx.size and idx.dtype.kind not in "iu"):
        raise VtError(f"sample index has shape {idx.shape} and dtype {idx.dtype}, expected int [n]")
    idx = idx.astype(np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= ds.n_samples):
        raise VtError(
            f"dataset {ds.name!r}: sample index holds values outside [0, {ds.n_samples}):"
            " was the split made for another dataset?"
        )
    if np.unique(idx).size != idx.size:
        raise VtError(f"dataset {ds.name!r}: sample index holds repeated samples")
    return idx


def _recorded(
    ds: Dataset, idx: np.ndarray, field_path: str, values: np.ndarray, modality: str
) -> np.ndarray:
    """``values`` as float32, or a VtError when a sample's reading was not recorded (NaN)."""
    values = np.asarray(values, dtype=np.float32)
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        others = "none" if field_path == S.FT.path else "ft or none"
        raise VtError(
            f"dataset {ds.name!r}: {field_path} is not recorded (NaN) for {int(bad.sum())} of"
            f" {idx.size} samples (first: sample {int(idx[np.argmax(bad)])}), but modality"
            f" {modality!r} needs it: choose modality {others}"
        )
    return values


def touch_vectors(ds: Dataset, index: np.ndarray | Sequence[int], modality: str) -> np.ndarray:
    """Raw touch vectors of the samples at ``index``, float32 ``[n, TOUCH_DIM[modality]]``.

    ``ft``: ``/samples/ft`` (Fx Fy Fz in N, Tx Ty Tz in N·m). ``tactile``: the mid frame of
    ``/samples/tactile`` (16 taxels x (x, y, z), N). ``ft+tactile``: their concatenation, F/T
    first. ``none``: an empty vector. Raises :class:`VtError` when a requested reading is NaN
    (not recorded, e.g. tactile on YCBUSR).
    """
    check_modality(modality)
    idx = as_index(ds, index)
    parts: list[np.ndarray] = []
    if modality in ("ft", "ft+tactile"):
        parts.append(_recorded(ds, idx, S.FT.path, ds.ft[idx], modality))
    if modality in ("tactile", "ft+tactile"):
        parts.append(_recorded(ds, idx, S.TACTILE.path, ds.tactile[idx, TACTILE_FRAME], modality))
    if not parts:
        return np.zeros((idx.size, 0), dtype=np.float32)
    return np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0]


@dataclass(frozen=True)
class TouchStats:
    """Per-component mean and scale of the touch vector, fitted on a fold's training part only.

    ``standardize(x) = (x - mean) / std`` with ``std`` the population standard deviation (ddof 0)
    of the training samples, replaced by 1 where it is below :data:`STD_FLOOR`. Shapes ``[D]``,
    float32, units of the components (N, N·m). Stored with every checkpoint (:meth:`to_dict`).
    """

    mean: np.ndarray  # float32 [D]
    std: np.ndarray  # float32 [D]

    @property
    def dim(self) -> int:
        return int(self.mean.shape[0])

    @classmethod
    def fit(cls, ds: Dataset, train_index: np.ndarray | Sequence[int], modality: str) -> TouchStats:
        """Statistics of :func:`touch_vectors` over ``train_index`` (the fold's training part)."""
        x = touch_vectors(ds, train_index, modality).astype(np.float64)
        if x.shape[0] == 0:
            raise VtError(
                f"dataset {ds.name!r}: the training part is empty, cannot fit touch stats"
            )
        mean = x.mean(axis=0)
        std = x.std(axis=0)
        std = np.where(std < STD_FLOOR, 1.0, std)
        return cls(mean=mean.astype(np.float32), std=std.astype(np.float32))

    def standardize(self, x: np.ndarray) -> np.ndarray:
        """``(x - mean) / std``, float32 ``[n, D]``."""
        x = np.asarray(x, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != self.dim:
            raise VtError(
                f"touch vectors have shape {x.shape}, these statistics expect [n, {self.dim}]"
            )
        return ((x - self.mean) / self.std).astype(np.float32)

    def to_dict(self) -> dict[str, list[float]]:
        """JSON-able form; :meth:`from_dict` restores the float32 values exactly."""
        return {
            "mean": self.mean.astype(np.float32).tolist(),
            "std": self.std.astype(np.float32).tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TouchStats:
        try:
            mean = np.asarray(d["mean"], dtype=np.float32).reshape(-1)
            std = np.asarray(d["std"], dtype=np.float32).reshape(-1)
        except (KeyError, TypeError, ValueError) as e:
            raise VtError(
                f"touch statistics: expected {{'mean': [...], 'std': [...]}} ({e})"
            ) from None
        if mean.shape != std.shape:
            raise VtError(f"touch statistics: mean has {mean.size} values, std {std.size}")
        if not (np.isfinite(mean).all() and np.isfinite(std).all() and (std > 0).all()):
            raise VtError("touch statistics: mean and std must be finite and std positive")
        return cls(mean=mean, std=std)
