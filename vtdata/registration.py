"""Register a support image to its query by the object's mask: which turns carry one onto the
other (DESIGN section 6, the support-reading rule and the AGN's registered support pathway).

The camera looks straight down on a plain table and does not turn, so two images of the same
object differ by a translation and a rotation in the image plane. The translation is the
difference of the masks' centroids; the rotation ``phi`` is found by trying ``n_angles`` turns
of the query mask about its centroid and keeping those whose overlap with the support mask is
within ``tolerance`` of the best. A shape that looks the same after a half turn (a stick) or a
quarter turn (a cross) keeps two or four rotations: no image tells those poses apart, so
every one of them is kept, with equal weight, up to ``max_rotations``.

Conventions (pixel centres at integer coordinates, x = column, y = row)::

    R(phi) = [[cos phi, -sin phi], [sin phi, cos phi]]   acting on (x, y) column vectors
    support pixel c_s + v  <->  query pixel c_q + R(phi) v
    a point p_s of the support   ->  c_q + R(phi) (p_s - c_s)
    a direction at angle a        ->  angle a + phi

``phi`` is chosen to maximise ``sum_u Q(c_q + u) S(c_s + R(-phi) u) = sum_v Q(c_q + R(phi) v)
S(c_s + v)``: the query mask sampled on a turned grid against the support's own grid.
Everything runs on (batches of) torch tensors, on the masks sampled on a grid of
:data:`CELL_PX` cells, without gradients.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F

N_ANGLES = 90  # 4 degree steps
TOLERANCE = 0.03  # rotations within 3 % of the best overlap are as good
MAX_ROTATIONS = 4  # a quarter-turn symmetric shape has four
SEPARATION_RAD = math.radians(20.0)  # peaks closer than this are one rotation
CROP_RADIUS_PX = 36.0  # the sim objects reach 33 px from their centroid
CELL_PX = 4.0  # registration grid cell


def mask_centroids(masks: torch.Tensor) -> torch.Tensor:
    """Centroids (x, y) px of masks (N, H, W) (0/1 or weights): (N, 2); an empty mask gives the
    image centre."""
    _, h, w = masks.shape
    m = masks.float()
    total = m.sum((1, 2))
    ys = torch.arange(h, dtype=torch.float32, device=masks.device)
    xs = torch.arange(w, dtype=torch.float32, device=masks.device)
    cx = (m.sum(1) * xs).sum(1) / total.clamp(min=1e-6)
    cy = (m.sum(2) * ys).sum(1) / total.clamp(min=1e-6)
    empty = total <= 0
    cx = torch.where(empty, torch.full_like(cx, (w - 1) / 2), cx)
    cy = torch.where(empty, torch.full_like(cy, (h - 1) / 2), cy)
    return torch.stack([cx, cy], -1)


def _offsets(device: torch.device) -> torch.Tensor:
    """The registration grid's offsets v from the centroid, (S, S, 2) px."""
    r = CROP_RADIUS_PX
    s = int(2 * r / CELL_PX)
    t = (torch.arange(s, dtype=torch.float32, device=device) + 0.5) * CELL_PX - r
    vy, vx = torch.meshgrid(t, t, indexing="ij")
    return torch.stack([vx, vy], -1)


def _sample(masks: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Samples of masks (N, H, W) at px points (N, P, Q, 2): (N, P, Q), 0 outside; the masks are
    first averaged over a box of about one grid cell (5 x 5 px), so that a thin part of the
    shape is not lost between the samples."""
    h, w = masks.shape[-2:]
    masks = F.avg_pool2d(masks.float()[:, None], 5, stride=1, padding=2)[:, 0]
    grid = torch.stack([(points[..., 0] + 0.5) * 2 / w - 1, (points[..., 1] + 0.5) * 2 / h - 1], -1)
    out = F.grid_sample(
        masks[:, None], grid, mode="bilinear", padding_mode="zeros", align_corners=False
    )
    return out[:, 0]


def rotation(phi: torch.Tensor) -> torch.Tensor:
    """R(phi) of the module docstring, (..., 2, 2)."""
    c, s = torch.cos(phi), torch.sin(phi)
    return torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)


@torch.no_grad()
def overlaps(
    query_masks: torch.Tensor,
    support_masks: torch.Tensor,
    query_centre: torch.Tensor,
    support_centre: torch.Tensor,
    n_angles: int = N_ANGLES,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Overlap of each support mask with its query's mask turned by each of ``n_angles``
    rotations ``phi_j = 2 pi j / n_angles`` about the masks' centroids, as a fraction of the
    larger mask's area.

    query_masks (B, H, W), support_masks (B, K, H, W) and their centroids (B, 2), (B, K, 2) px
    (:func:`mask_centroids`) -> (B, K, n_angles) overlaps and the angles (n_angles,) rad.
    """
    b, k = support_masks.shape[:2]
    device = query_masks.device
    phis = torch.arange(n_angles, dtype=torch.float32, device=device) * (2 * math.pi / n_angles)
    v = _offsets(device)  # (S, S, 2)
    s = v.shape[0]
    if k == 0:
        return query_masks.new_zeros(b, 0, n_angles), phis
    turned = torch.einsum("aij,pqj->apqi", rotation(phis), v)  # (A, S, S, 2)
    pts = query_centre[:, None, None, None] + turned[None]  # (B, A, S, S, 2)
    q = _sample(query_masks, pts.reshape(b, n_angles * s, s, 2)).reshape(b, n_angles, s * s)
    flat = support_masks.flatten(0, 1)  # (B·K, H, W)
    cs = support_centre.reshape(b * k, 2)
    sup = _sample(flat, (cs[:, None, None] + v[None]))  # (B·K, S, S)
    sup = sup.reshape(b, k, s * s)
    dots = torch.bmm(sup, q.transpose(1, 2))  # (B, K, A)
    area = torch.maximum(q[:, :1].sum(-1, keepdim=True), sup.sum(-1, keepdim=True))  # (B, K, 1)
    return dots / area.clamp(min=1e-6), phis


class Registration(NamedTuple):
    """What :func:`register` found: ``phi`` (B, K, R) rad and ``weight`` (B, K, R) of the kept
    rotations, and the centroids (x, y) px of the query masks (B, 2) and the support masks (B,
    K, 2) they turn about."""

    phi: torch.Tensor
    weight: torch.Tensor
    query_centre: torch.Tensor
    support_centre: torch.Tensor


@torch.no_grad()
def register(
    query_masks: torch.Tensor,
    support_masks: torch.Tensor,
    *,
    n_angles: int = N_ANGLES,
    tolerance: float = TOLERANCE,
    max_rotations: int = MAX_ROTATIONS,
) -> Registration:
    """The rotations that carry each support onto its query (module docstring).

    query_masks (B, H, W), support_masks (B, K, H, W) in {0, 1} -> a :class:`Registration`:
    ``phi`` (B, K, R) rad and ``weight`` (B, K, R), R = ``max_rotations``: the best rotation
    first, then each further peak of the overlap (at least :data:`SEPARATION_RAD` from the ones
    before) whose overlap is within ``tolerance`` of the best; the weights of the kept ones are
    equal and sum to 1, the others 0.
    """
    b, k = support_masks.shape[:2]
    query_centre = mask_centroids(query_masks)  # (B, 2)
    support_centre = mask_centroids(support_masks.flatten(0, 1)).reshape(b, k, 2)
    score, phis = overlaps(query_masks, support_masks, query_centre, support_centre, n_angles)
    a = score.shape[-1]
    best = score.amax(-1, keepdim=True)  # (B, K, 1)
    window = max(1, round(SEPARATION_RAD / (2 * math.pi / n_angles)))
    idx = torch.arange(a, device=score.device)
    left = score.clone()
    chosen, kept = [], []
    for r in range(max_rotations):
        j = left.argmax(-1)  # (B, K)
        value = left.gather(-1, j[..., None])[..., 0]
        ok = value >= (1.0 - tolerance) * best[..., 0]
        if r == 0:
            ok = torch.ones_like(ok)
        chosen.append(j)
        kept.append(ok & (value > -1))
        gap = (idx[None, None] - j[..., None]).abs()  # (B, K, A)
        gap = torch.minimum(gap, a - gap)
        left = left.masked_fill(gap <= window, -2.0)
    j = torch.stack(chosen, -1)  # (B, K, R)
    weight = torch.stack(kept, -1).float()
    weight = weight / weight.sum(-1, keepdim=True).clamp(min=1.0)
    return Registration(phis[j], weight, query_centre, support_centre)


def to_query_frame(
    points: torch.Tensor, angles: torch.Tensor, registration: Registration
) -> tuple[torch.Tensor, torch.Tensor]:
    """Support points (B, K, 2) px and angles (B, K) rad in the query's frame under each of the
    registration's rotations phi (B, K, R): ``c_q + R(phi) (p - c_s)`` (B, K, R, 2) and ``a +
    phi`` (B, K, R)."""
    phi = registration.phi
    rel = points - registration.support_centre  # (B, K, 2)
    turned = torch.einsum("bkrij,bkj->bkri", rotation(phi), rel)
    return registration.query_centre[:, None, None] + turned, angles[..., None] + phi


__all__ = [
    "CELL_PX",
    "CROP_RADIUS_PX",
    "MAX_ROTATIONS",
    "N_ANGLES",
    "TOLERANCE",
    "Registration",
    "mask_centroids",
    "overlaps",
    "register",
    "rotation",
    "to_query_frame",
]
