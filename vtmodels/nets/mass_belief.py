"""The registered support pathway: the explorations carried through the object's frame into the
query's, as a belief over where the hidden mass lies, and the geometry the physics turns on.

A support is another pose of the same object, and what it tells is about the hidden mass, not
about the pixel it touched. Averaging support vectors by outcome and tiling them (the paper's
literal PEB) leaves the map unmoved by them on our data. This pathway reads them the way the
physics does (DESIGN section 7; Push-Net's centre-of-mass estimate, Li, Hsu and Lee 2018):

1. **Register.** Each support's object mask is registered to the query's
   (:func:`vtdata.registration.register`: centroids, and every rotation within 3 % of the best
   overlap, so a stick keeps two and a cross four). The support's point ``p`` and direction
   ``d`` (push direction, or the gripper's closing axis) go into the query's frame under each
   rotation ``r``, with weight ``w_r``.
2. **Evidence.** For every cell ``x`` of the query's 44 x 44 grid (a candidate place of the
   mass), ``tau_r(x) = (p_r - x)_x d_r,y - (p_r - x)_y d_r,x`` is the moment arm of the support's
   line about ``x`` (px; positive turns the object clockwise in the image, as the ``centroid``
   reference). The support's evidence for ``x`` is

       e(x) = sum_r w_r [ beta * vote(outcome, tau_r(x)) + sum_j c_j(z) phi_j(tau_r(x)) ]

   ``vote`` is the support-reading rule's (:mod:`vtmodels.evaluation.support_rule`): a push
   that turned cw says ``tau > 0``, ccw ``tau < 0``, translate ``|tau| <= 2.5 px``, a stable
   grasp ``|tau| <= 5 px`` from its closing axis; ``beta`` is learned (from 2). ``phi_j`` are
   fixed functions of the moment arm (``tanh(tau / s)`` and ``tanh(|tau| / s)``, ``s`` = 2, 6,
   16 px, and ``tau / 16 px`` and its square) and their coefficients ``c(z)`` an MLP of the
   support's outcome and its touch embedding ``z`` (the AGN's touch MLP): how far from its line
   a push's torque says the mass lies. The last layer starts near zero, so an untrained pathway
   is the rule.
3. **Belief.** ``b = softmax_x(sum_supports valid * e(x) + log o(x))`` over the query's object
   cells ``o``, and the mass estimate ``m = sum_x b(x) x``. With no supports (k = 0) ``b`` is
   uniform over the object and ``m`` its centroid ``c``.
4. **Geometry for the head.** At every cell ``p`` the face normal ``n(p)`` of the query's mask
   (:func:`face_normals`: the mask's blurred gradient snapped to the object's four face
   directions) is a push's direction there, and the map's head gains, for each of ``m`` and
   ``c``, the moment arm ``tau = (p - q)_x n_y - (p - q)_y n_x``, ``|tau|``, ``(p - q)`` and its
   absolute values (all / 10 px): what a push's and a grasp's outcome turn on. Near a corner
   the gradient lies between two faces and a push there may go along either
   (:func:`face_normal_pairs`): ``tau`` and ``|tau|`` are then the weighted means over the two.
   A per-cell head reads "which side of the push line the mass lies" as a linear function of a
   channel instead of a rule learnt anew at every pixel.
5. **The rule as the head's start.** Each affordance's map gains ``alpha_a * r_a`` on the
   pixels within :data:`NEAR_PX` of the object, computed at the image's own pixels (where the
   map is read), ``r`` the ``centroid`` rule's score about the mass estimate (``-|tau|``
   translate, ``tau`` cw, ``-tau`` ccw, / 10 px; for grasp minus the estimate's lever arm about
   the closing axis through the pixel, the ``d`` of the grasp's physics, with ``grasp_rule =
   "axis"``, or minus its distance, ``"distance"``) and ``alpha`` learned per affordance,
   starting at 1 for the pushes, whose outcome the rule describes, and 0 for grasp, whose
   outcome also turns on the stroke and the fingers' contact (the ``centroid`` rule scores 0.71
   there). The map's layers learn what the rule misses; the table farther away is theirs alone.
6. **Push maps from the geometry** (``AGNConfig.push_head = "geometry"``, the ``agn`` and
   ``agn-t`` entries). In the ``seen`` setting a held-out configuration looks like the
   training configurations of its object, whose hidden weights are elsewhere: what the
   training labels teach about an image is worse than the ``centroid`` rule on the pushes (the
   ``taught-oracle`` reference row). So the push maps are drawn by a per-cell MLP over
   geometry channels alone, and only the grasp map reads the image's features. Which channels
   is ``AGNConfig.push_inputs``: ``"mass"`` (the default entries) reads the six about the mass
   estimate and the near-object and object cells, ``"all"`` the centroid's six too, through
   which the head can learn where the training configurations' masses lay relative to the
   centroid: a prior the held-out configurations do not share. Measured on folds 0, 3 and 4
   (``docs/explorations.md``).
7. **Each support checks the others** (training). The belief from every support but ``i``
   gives a mass estimate ``m_-i``, and support ``i``'s own outcome is predicted from its moment
   arm about it, ``t = sum_r w_r tau_r(m_-i)``: logits ``s_a t`` for cw, ``-s_a t`` for ccw and
   ``-s_a |t| + b_a`` for translate and grasp, ``s, b`` learned. The BCE of those predictions
   against the supports' recorded outcomes (``support_consistency``, weight
   ``AGNConfig.consistency_weight``) teaches the evidence what a push's outcome and touch say
   about the mass directly, from the explorations alone, where the query's BCE reaches it only
   through the map's head.

Nothing here needs a training signal that a real dataset lacks: masks come from the images,
outcomes and touch from the explorations.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from vtdata.registration import mask_centroids, register, to_query_frame
from vtdata.schema import AFFORDANCES

BASIS_SCALES_PX = (2.0, 6.0, 16.0)
QUADRATIC_SCALE_PX = 16.0
N_BASIS = 2 * len(BASIS_SCALES_PX) + 2
TRANSLATE_TOLERANCE_PX = 2.5  # a push that translated passes within this of the mass
GRASP_TOLERANCE_PX = 5.0  # a stable grasp's closing axis passes within this of the mass
GEOMETRY_SCALE_PX = 10.0
N_GEOMETRY = 14  # six channels for each of the mass estimate and the centroid, near, object
NORMAL_BLUR_PX = 1.5
CORNER_BAND_RAD = 0.35  # face_normal_pairs: how far from halfway two faces share a pixel
NEAR_PX = 6  # the rule's term covers the cells this close to the object (a push's fingertip)
VOTE_START = 2.0  # beta at initialisation: the belief starts near the most-voted cells
RULE_START = (0.0, 1.0, 1.0, 1.0)  # alpha at initialisation, in AFFORDANCES order
GRASP, TRANSLATE, CW, CCW = (AFFORDANCES.index(a) for a in AFFORDANCES)
# the grasp map's rule term: minus the cell's distance from the mass estimate, or minus the mass
# estimate's lever arm about the closing axis through the cell (the d of the grasp's physics)
GRASP_RULES = ("distance", "axis")


def grid_centres(grid: int, size: int, device: torch.device) -> torch.Tensor:
    """The px coordinates of a ``grid`` x ``grid`` map's cell centres over a ``size`` image:
    cell ``j`` at ``(j + 0.5) size / grid - 0.5``; (grid,)."""
    return (torch.arange(grid, dtype=torch.float32, device=device) + 0.5) * size / grid - 0.5


def moment_arm(rx: torch.Tensor, ry: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """``tau = r_x d_y - r_y d_x`` for ``r = p - m`` (a point ``p`` of a line along ``d = (cos
    angle, sin angle)``, a mass at ``m``): the line's moment arm about the mass, px, positive
    turning +x towards +y (clockwise in the image); the arguments broadcast."""
    return rx * torch.sin(angle) - ry * torch.cos(angle)


def moment_arms(points: torch.Tensor, angles: torch.Tensor, xs: torch.Tensor) -> torch.Tensor:
    """:func:`moment_arm` of lines through points (..., 2) along angles (...,) about every grid
    cell (xs along both axes): (..., G, G), rows are y."""
    rx = points[..., 0, None, None] - xs[None, :]  # (..., 1, G)
    ry = points[..., 1, None, None] - xs[:, None]  # (..., G, 1)
    return moment_arm(rx, ry, angles[..., None, None])


def rule_votes(labels: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """The support-reading rule's vote (module docstring) of supports with labels (..., 4) (1, 0,
    or -1 where the affordance is not the support's action) at moment arms (..., G, G)."""
    on = (labels == 1).float()[..., None, None]  # (..., 4, 1, 1) broadcast below
    return (
        on[..., CW, :, :] * (tau > 0).float()
        + on[..., CCW, :, :] * (tau < 0).float()
        + on[..., TRANSLATE, :, :] * (tau.abs() <= TRANSLATE_TOLERANCE_PX).float()
        + on[..., GRASP, :, :] * (tau.abs() <= GRASP_TOLERANCE_PX).float()
    )


def basis(tau: torch.Tensor) -> torch.Tensor:
    """``phi_j(tau)``: tanh(tau / s) then tanh(|tau| / s) for each scale, then ``u`` and ``u^2``
    with ``u = tau / 16 px`` (so that a touch reading can say "the moment arm is about v":
    ``-(u - v)^2 / s^2`` is a combination of them); (..., N_BASIS, G, G)."""
    parts = [torch.tanh(tau / s) for s in BASIS_SCALES_PX]
    parts += [torch.tanh(tau.abs() / s) for s in BASIS_SCALES_PX]
    u = tau / QUADRATIC_SCALE_PX
    parts += [u, u * u]
    return torch.stack(parts, -3)


def _gradient_angles(masks: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The angles (B, H, W) of the blurred masks' gradients (the object's face direction ``psi``
    where the mask is flat) and ``psi`` (B,): see :func:`face_normals`."""
    r = int(3 * NORMAL_BLUR_PX)
    # in float64, and 0 where the mask is flat: the normals do not depend on the batch's size
    x = torch.arange(-r, r + 1, dtype=torch.float64, device=masks.device)
    g = torch.exp(-(x**2) / (2 * NORMAL_BLUR_PX**2))
    g = g / g.sum()
    m = masks.double()[:, None]
    m = F.conv2d(F.pad(m, (r, r, 0, 0)), g.view(1, 1, 1, -1))
    m = F.conv2d(F.pad(m, (0, 0, r, r)), g.view(1, 1, -1, 1))[:, 0]  # (B, H, W)
    gx = F.pad((m[:, :, 2:] - m[:, :, :-2]) / 2, (1, 1, 0, 0))
    gy = F.pad((m[:, 2:, :] - m[:, :-2, :]) / 2, (0, 0, 1, 1))
    mag = torch.hypot(gx, gy)
    flat = mag < 1e-6
    alpha = torch.where(flat, torch.zeros_like(mag), torch.atan2(gy, gx))
    mag = torch.where(flat, torch.zeros_like(mag), mag)
    psi = (
        torch.atan2(
            (mag * torch.sin(4 * alpha)).sum((1, 2)), (mag * torch.cos(4 * alpha)).sum((1, 2))
        )
        / 4
    )  # (B,)
    return torch.where(flat, psi[:, None, None], alpha), psi


def face_normals(masks: torch.Tensor) -> torch.Tensor:
    """Inward face normals of object masks (B, H, W) as angles (B, H, W) rad.

    The mask blurred by a Gaussian (sigma :data:`NORMAL_BLUR_PX`) has a gradient that points
    into the object across each face; the object's face directions ``psi + k pi / 2`` come from
    the 4-fold circular mean of the gradient angles weighted by their magnitude (a polyomino's
    faces are axis-aligned in its own frame), and each pixel's angle is snapped to the nearest
    one. On sim-vtgp's pushes this is the recorded push direction to within 0.1 rad at 98 % of
    the points; the rest, at corners, are a quarter turn off (:func:`face_normal_pairs`).
    """
    return face_normal_pairs(masks).nearest


def face_normal_pairs(masks: torch.Tensor) -> FaceNormals:
    """:func:`face_normals` with the face a pixel may touch instead: near a corner the blurred
    gradient lies between two faces' normals, and a push there may go along either. Returns the
    nearest face direction, the other face direction next to the gradient, and the nearest's
    weight ``w``: 1 while the gradient is within ``pi / 4 -`` :data:`CORNER_BAND_RAD` of it,
    falling linearly to 1/2 where the gradient lies halfway between the two (B, H, W each).
    On sim-vtgp's pushes the points a quarter turn off lie 0.64-0.78 rad from the nearest
    direction (10th-90th percentile), the others within 0.41 rad at the 90th."""
    alpha, psi = _gradient_angles(masks)
    quarter = torch.round((alpha - psi[:, None, None]) / (math.pi / 2))
    nearest = psi[:, None, None] + quarter * (math.pi / 2)
    offset = alpha - nearest  # in [-pi/4, pi/4]
    other = nearest + torch.where(offset >= 0, 1.0, -1.0) * (math.pi / 2)
    weight = (0.5 + (math.pi / 4 - offset.abs()) / (2 * CORNER_BAND_RAD)).clamp(0.5, 1.0)
    return FaceNormals(nearest.float(), other.float(), weight.float())


class FaceNormals(NamedTuple):
    """Two candidate push directions per pixel and the first's weight
    (:func:`face_normal_pairs`)."""

    nearest: torch.Tensor
    other: torch.Tensor
    weight: torch.Tensor

    def resized(self, size: int) -> FaceNormals:
        """The same at ``size`` x ``size`` cells (nearest pixel)."""
        return FaceNormals(
            *(F.interpolate(t[:, None], size=(size, size), mode="nearest")[:, 0] for t in self)
        )


def geometry_channels(
    centres: torch.Tensor, normals: FaceNormals, xs: torch.Tensor
) -> torch.Tensor:
    """For centres (B, 2) px and normals (B, G, G) at cells xs: ``tau``, ``|tau|``, ``dx``,
    ``dy``, ``|dx|``, ``|dy|`` of every cell about the centre, / :data:`GEOMETRY_SCALE_PX`;
    ``tau`` and ``|tau|`` are averages over the two candidate normals by their weights;
    (B, 6, G, G)."""
    dx = xs[None, None, :] - centres[:, 0, None, None]  # (B, 1, G)
    dy = xs[None, :, None] - centres[:, 1, None, None]  # (B, G, 1)
    dx, dy = torch.broadcast_tensors(dx, dy)
    first = moment_arm(dx, dy, normals.nearest)
    second = moment_arm(dx, dy, normals.other)
    w = normals.weight
    tau = w * first + (1 - w) * second
    size = w * first.abs() + (1 - w) * second.abs()
    out = torch.stack([tau, size, dx, dy, dx.abs(), dy.abs()], 1)
    return out / GEOMETRY_SCALE_PX


class MassBelief(nn.Module):
    """Steps 1-5 and 7 of the module docstring: a batch's supports -> the head's geometry
    channels (B, :data:`N_GEOMETRY`, G, G), the rule's term, the mass estimate (B, 2) px and
    the consistency loss.

    ``touch_dim`` is the width of the supports' touch embedding (0: none).
    """

    def __init__(self, touch_dim: int, hidden: int, grasp_rule: str = "distance") -> None:
        super().__init__()
        if grasp_rule not in GRASP_RULES:
            raise ValueError(f"grasp_rule {grasp_rule!r} is not one of {', '.join(GRASP_RULES)}")
        self.grasp_rule = grasp_rule
        n_in = 2 * len(AFFORDANCES) + touch_dim
        self.coefficients = nn.Sequential(
            nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, N_BASIS)
        )
        self.vote_weight = nn.Parameter(torch.tensor(VOTE_START))  # beta
        self.rule_weight = nn.Parameter(
            torch.tensor(RULE_START, dtype=torch.float32)
        )  # alpha, one per affordance
        self.check_scale = nn.Parameter(torch.ones(len(AFFORDANCES)))  # s of step 7
        self.check_bias = nn.Parameter(torch.zeros(len(AFFORDANCES)))  # b of step 7

    def reset_last(self) -> None:
        """Shrink the coefficients' last layer to a hundredth of its initial weights, bias 0: an
        untrained pathway is the rule, and every layer still has a gradient (call after the
        network's own seeded initialisation)."""
        last = self.coefficients[-1]
        assert isinstance(last, nn.Linear)
        with torch.no_grad():
            last.weight.mul_(0.01)
            last.bias.zero_()

    def forward(
        self, batch: dict[str, torch.Tensor], touch: torch.Tensor | None, grid: int
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Returns the geometry channels (B, 14, G, G), the rule's logits ``alpha_a r_a`` (B, 4,
        H, W: the image's pixels), the mass estimate (B, 2) px and the supports' consistency
        BCE (step 7; None without supports)."""
        query_object = batch["query_object"].float()  # (B, H, W)
        b, _, w = query_object.shape
        device = query_object.device
        xs = grid_centres(grid, w, device)  # (G,)
        cells = F.adaptive_avg_pool2d(query_object[:, None], grid)[:, 0]  # (B, G, G) in [0, 1]
        log_object = torch.log(cells + 1e-4)
        support_object = batch["support_object"]  # (B, K, H, W)
        k = support_object.shape[1]
        evidence = torch.zeros_like(cells)
        consistency = None
        if k:
            labels = batch["support_labels"].float()  # (B, K, 4)
            valid = batch.get("support_valid")
            valid = torch.ones(b, k, device=device) if valid is None else valid.float()
            registration = register(query_object, support_object.float())
            weight = registration.weight  # (B, K, R)
            points, angles = to_query_frame(
                batch["support_point"].float(), batch["support_angle"].float(), registration
            )  # (B, K, R, 2), (B, K, R)
            tau = moment_arms(points, angles, xs)  # (B, K, R, G, G)
            votes = rule_votes(labels[:, :, None], tau)  # (B, K, R, G, G)
            z = [(labels == 1).float(), (labels == 0).float()]
            if touch is not None:
                z.append(touch.float())
            c = self.coefficients(torch.cat(z, -1))  # (B, K, N_BASIS)
            learned = (c[:, :, None, :, None, None] * basis(tau)).sum(3)  # (B, K, R, G, G)
            per_rotation = self.vote_weight * votes + learned
            per_support = (weight[..., None, None] * per_rotation).sum(2)  # (B, K, G, G)
            mine = valid[:, :, None, None] * per_support  # (B, K, G, G)
            evidence = mine.sum(1)  # (B, G, G)
            others = _centres(evidence[:, None] - mine + log_object[:, None], xs)  # (B, K, 2)
            consistency = self._consistency(points, angles, weight, others, labels, valid)
        mass = _centres((evidence + log_object)[:, None], xs)[:, 0]  # (B, 2) px
        centroid = mask_centroids(cells)  # in cells: convert to px below
        centroid = (centroid + 0.5) * w / grid - 0.5
        full_normals = face_normal_pairs(query_object)  # (B, H, W) each
        normals = full_normals.resized(grid)
        about_mass = geometry_channels(mass, normals, xs)  # (B, 6, G, G)
        reach = round(NEAR_PX * grid / w)  # cells
        near = (F.max_pool2d(cells[:, None], 2 * reach + 1, 1, reach) > 0).float()  # (B, 1, G, G)
        rule = self._rule(batch, mass, full_normals, query_object)
        channels = torch.cat(
            [about_mass, geometry_channels(centroid, normals, xs), near, cells[:, None]], 1
        )  # (B, 14, G, G)
        return channels, rule, mass, consistency

    def _rule(
        self,
        batch: dict[str, torch.Tensor],
        mass: torch.Tensor,
        normals: FaceNormals,
        query_object: torch.Tensor,
    ) -> torch.Tensor:
        """Step 5 at the image's own pixels, where the map is read: ``alpha_a r_a`` (B, 4, H,
        W) about the mass estimate (B, 2) px, along the face normals (B, H, W each), on the pixels
        within :data:`NEAR_PX` of the object (B, H, W)."""
        size = query_object.shape[-1]
        about = geometry_channels(mass, normals, grid_centres(size, size, mass.device))
        tau, arm = about[:, 0], about[:, 1]  # (B, H, W) each
        if self.grasp_rule == "axis":  # the closing axis is the query's angle on grasp episodes
            closing = batch["query_angle"].float()[:, None, None]
            distance = moment_arm(about[:, 2], about[:, 3], closing).abs()
        else:
            distance = torch.hypot(about[:, 2], about[:, 3])
        rule = torch.stack([-distance, -arm, tau, -tau], 1)  # (B, 4, H, W)
        near = F.max_pool2d(query_object[:, None], 2 * NEAR_PX + 1, 1, NEAR_PX) > 0
        return rule * near.float() * self.rule_weight[None, :, None, None]

    def _consistency(
        self,
        points: torch.Tensor,
        angles: torch.Tensor,
        weight: torch.Tensor,
        others: torch.Tensor,
        labels: torch.Tensor,
        valid: torch.Tensor,
    ) -> torch.Tensor:
        """Step 7: the BCE of each valid support's outcome predicted from its moment arm about
        the others' mass estimate. points (B, K, R, 2), angles and weight (B, K, R), others (B,
        K, 2), labels (B, K, 4), valid (B, K)."""
        rel = points - others[:, :, None]  # (B, K, R, 2)
        tau = moment_arm(rel[..., 0], rel[..., 1], angles)
        t = (weight * tau).sum(-1) / GEOMETRY_SCALE_PX  # (B, K)
        shape = torch.stack([-t.abs(), -t.abs(), t, -t], -1)  # (B, K, 4) as AFFORDANCES
        logits = self.check_scale * shape + self.check_bias
        known = (labels >= 0).float() * valid[..., None]
        bce = F.binary_cross_entropy_with_logits(
            logits, labels.clamp(min=0), weight=known, reduction="none"
        )  # (B, K, 4)
        # a mean per episode, then over the batch: the loss of a batch split over processes
        # (DistributedDataParallel) averages to the loss of the whole batch
        per_episode = bce.sum((1, 2)) / known.sum((1, 2)).clamp(min=1.0)
        return per_episode.mean()


def _centres(logits: torch.Tensor, xs: torch.Tensor) -> torch.Tensor:
    """The mean cell (x, y) px of ``softmax`` over each map of logits (B, n, G, G): (B, n, 2)."""
    b, n, g, _ = logits.shape
    belief = logits.flatten(2).softmax(-1).view(b, n, g, g)
    return torch.stack([(belief.sum(2) * xs).sum(-1), (belief.sum(3) * xs).sum(-1)], -1)


__all__ = [
    "N_GEOMETRY",
    "MassBelief",
    "basis",
    "face_normal_pairs",
    "face_normals",
    "geometry_channels",
    "grid_centres",
    "moment_arm",
    "moment_arms",
    "rule_votes",
]
