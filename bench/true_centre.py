"""A map handed the exact mass: ``bench/learn.py --models agn-t-keypoints --true-centre``.

A ceiling, not a model (no model may read the configuration). The first keypoint of a keypoint
model (``agn-t-keypoints``, :mod:`vtmodels.nets.keypoints`) is replaced, in training and test,
by the query configuration's true centre of mass in the query image: the pose's origin plus the
configuration's CoM offset turned by the pose (``Simulator.config_com``, object frame, m, over
``m_per_px``), then flipped and turned with the episode's image. The keypoint lines then give
every pixel its signed distance from the mass along the face's normal, the quantity that
``bench/mass_rules.py``'s ``com`` rule scores. What the map then scores says how far the
explorations could take it if they gave the mass exactly, and how much of that the map's head
learns at a budget.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
import torch
from mass_rules import to_image_px  # bench/mass_rules.py, beside this script
from torch import nn

from vtdata.fewshot.flips import flip_points, turn_points
from vtdata.sim.simulator import Simulator
from vtmodels.nets.keypoints import KeypointOffsets, offsets_from_points, pixels_to_keypoints

CENTRE_KEY = "query_centre"


def centre_pixels(ds: Any, rows: np.ndarray) -> np.ndarray:
    """True centre of mass of samples ``rows`` in their images, (n, 2) px (x = column)."""
    sim = Simulator.from_dataset(ds)
    com = sim.config_com().astype(np.float64)[ds.config[rows].astype(np.int64)]  # (n, 2) m
    return to_image_px(com, ds.pose[rows].astype(np.float64), sim.profile.camera.m_per_px)


class TrueCentre:
    """Mixin for an :class:`vtdata.fewshot.episodes.EpisodeDataset`: its batches also hold
    ``query_centre`` (B, 2) float32 px, the query's true centre of mass after the episode's flips
    and quarter turns."""

    _centres: np.ndarray | None = None

    def assemble(self, ids: Any) -> dict[str, np.ndarray]:
        batch = super().assemble(ids)  # type: ignore[misc]
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        ep: Any = self
        if self._centres is None:  # every sample of the part, once
            self._centres = centre_pixels(ep.ds, ep.index)
        centre = self._centres[ep._query[ids]][:, None]  # (B, 1, 2)
        flips = ep._flips[ids]
        centre = flip_points(centre, flips[:, 0:1], flips[:, 1:2], ep.size).astype(np.float64)
        turns = ep._turns[ids]
        for k in (1, 2, 3):
            if (turns == k).any():
                centre[turns == k] = turn_points(centre[turns == k], k, ep.size)
        batch[CENTRE_KEY] = centre[:, 0].astype(np.float32)
        return batch


class GivenFirstKeypoint(nn.Module):
    """A :class:`KeypointOffsets` whose first keypoint is :attr:`centre` (B, 2) px when set."""

    def __init__(self, inner: KeypointOffsets, image_size: int) -> None:
        super().__init__()
        self.inner = inner
        self.image_size = image_size
        self.centre: torch.Tensor | None = None

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.offsets_and_points(features)[0]

    def offsets_and_points(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        offsets, points = self.inner.offsets_and_points(features)
        if self.centre is None or points.shape[1] == 0:
            return offsets, points
        h, w = features.shape[-2:]
        given = pixels_to_keypoints(self.centre.to(points.device), w, self.image_size)
        points = torch.cat([given[:, None], points[:, 1:]], 1)
        return offsets_from_points(points, h, w).to(features.dtype), points


def give_true_centre(model: nn.Module, image_size: int) -> None:
    """Make ``model``'s first keypoint the batch's ``query_centre`` (a forward pre-hook hands it
    over); a model without keypoints is refused."""
    keypoints = getattr(model, "keypoints", None)
    if not isinstance(keypoints, KeypointOffsets) or keypoints.n == 0:
        print("--true-centre needs a keypoint model (agn-t-keypoints)", file=sys.stderr)
        raise SystemExit(2)
    given = GivenFirstKeypoint(keypoints, image_size)
    model.keypoints = given

    def hand_over(module: nn.Module, args: tuple[Any, ...]) -> None:
        given.centre = args[0].get(CENTRE_KEY)

    model.register_forward_pre_hook(hand_over)
