"""Learned keypoints of the query map, and every cell's offset from them (``AGNConfig.keypoints``).

A push's outcome turns on which side of the push line the object's centre of mass lies, so a
map pixel's label depends on where the pixel lies relative to the whole object, not only on
what it sees around it. Convolutions see a window; a spatial soft-argmax (Levine et al. 2016,
"End-to-end training of deep visuomotor policies") turns a feature map into a few image points
at once: for each keypoint ``k`` a 1x1 convolution gives logits ``a_k`` over the grid, and the
keypoint is the softmax-weighted mean of the cells' coordinates,

    kx_k = sum_ij softmax(a_k)_ij * x_j,    ky_k = sum_ij softmax(a_k)_ij * y_i,

with ``x, y`` in [-1, 1] across the grid (cell centres, ``align_corners=True`` style). The block
returns each cell's offset from each keypoint, ``(x_j - kx_k, y_i - ky_k)``: ``2 n`` channels that
the map's per-cell layers can read, so that "on this side of the object's centre" is a linear
function of a channel instead of a rule learnt separately at every place. Flipping the image
flips the logits, the keypoints and the offsets with it, so the flip augmentation stays a
symmetry. ``AGNConfig.keypoint_anchor = w`` adds to the training loss ``w`` times the squared
distance of the first keypoint from the centre of the query image's non-table pixels
(:func:`region_centre`; the plain-table mask the fast recipes' table term reads, so the term is
off without it), so that one point is the object's centre from the start.

Measured on sim-vtgp (AGN-T, seen, fold 0, narrow recipe, fp32, one thread, ``bench/learn.py
--models agn-t --set keypoints=4 --set keypoint_lines=8``), grasp / translate / cw / ccw. With
eq. 1's loss (the queried map only), after 400 steps seed 0 0.881 / 0.683 / 0.809 / 0.789, seed
1 0.882 / 0.630 / 0.803 / 0.729 (without keypoints: 0.845 / 0.655 / 0.793 / 0.725 and 0.881 /
0.542 / 0.786 / 0.773); after 800 steps 0.857 / 0.830 / 0.861 / 0.835 and 0.866 / 0.759 / 0.843
/ 0.826 (without: 0.902 / 0.799 / 0.861 / 0.857 and 0.888 / 0.779 / 0.861 / 0.827); offsets
alone (``keypoints=4``) after 400: 0.881 / 0.623 / 0.716 / 0.680 and 0.857 / 0.545 / 0.835 /
0.778. The pushes gained a little at 400 steps and nothing at 800. ``vt eval --models
agn-t-keypoints --folds 5 --budget cpu`` with that loss: unseen 0.857 / 0.623 / 0.784 / 0.806
(fold sd 0.086 / 0.083 / 0.020 / 0.050) against AGN-T's 0.860 / 0.564 / 0.739 / 0.744; seen
0.916 / 0.702 / 0.797 / 0.810 against 0.911 / 0.679 / 0.791 / 0.781.

With every decided map supervised (``label_all_maps``, the fast recipes), after 400 steps, seed
0 / seed 1: without keypoints 0.859 / 0.785 / 0.855 / 0.825 and 0.862 / 0.682 / 0.855 / 0.812;
keypoints and lines 0.859 / 0.735 / 0.854 / 0.841 (seed 0); keypoints, lines and the anchor
(``keypoint_anchor=1``, the ``agn-t-keypoints`` entry) 0.850 / 0.846 / 0.863 / 0.851 and 0.896 /
0.740 / 0.830 / 0.796 (with eq. 1's loss, seed 0: 0.878 / 0.697 / 0.860 / 0.804). Replacing
the first keypoint by the true region centre, at test time too
(a diagnostic, not kept), gave 0.871 / 0.654 / 0.834 / 0.782 (seed 0, queried map only):
knowing where the object's centre is does not by itself make the push maps. With the query's
true centre of mass as the first keypoint instead (``bench/learn.py --true-centre``, a ceiling:
no model knows the configuration), after 400 steps seed 0 / seed 1 scored 0.880 / 0.768 / 0.909
/ 0.882 and 0.880 / 0.783 / 0.912 / 0.900 (on an AVX-512 machine, where the entry without it
scores 0.878 / 0.816 / 0.870 / 0.822 and 0.879 / 0.717 / 0.843 / 0.813): the exact mass lifts
cw and ccw by 0.04-0.09 and still leaves them below what the mass alone gives the ``com``
rule of ``bench/mass_rules.py`` (0.948 / 0.956 on these episodes).

``vt eval vtgp.h5 --models agn-t-keypoints --settings seen,unseen --folds 5 --budget cpu --jobs
2`` of the entry as it is (every decided map supervised, the anchor on), mean ± fold sd: seen
0.905 ± 0.033 / 0.792 ± 0.051 / 0.839 ± 0.057 / 0.846 ± 0.065 against AGN-T's 0.905 / 0.751 /
0.832 / 0.840, unseen 0.848 ± 0.043 / 0.700 ± 0.042 / 0.831 ± 0.051 / 0.826 ± 0.048 against
0.815 / 0.631 / 0.791 / 0.798 (``centroid`` 0.847 / 0.888 / 0.891 seen and 0.854 / 0.892 /
0.897 unseen on the pushes).
"""

from __future__ import annotations

import torch
from torch import nn

from vtdata.errors import VtError

MAX_KEYPOINTS = 16
MAX_LINES = 64


class KeypointOffsets(nn.Module):
    """(B, C, H, W) features -> (B, 2 n, H, W): each cell's x offsets from the ``n`` keypoints,
    then its y offsets (see the module docstring). ``n = 0`` returns (B, 0, H, W)."""

    def __init__(self, channels: int, n: int) -> None:
        super().__init__()
        self.n = n
        self.to_logits = nn.Conv2d(channels, n, 1) if n else None

    def points(self, features: torch.Tensor) -> torch.Tensor:
        """The keypoints, (B, n, 2) as (x, y) in [-1, 1] (-1: the first column or row's centre)."""
        if self.to_logits is None:
            return features.new_zeros(features.shape[0], 0, 2)
        h, w = features.shape[-2:]
        return self._points(features, *_cell_coordinates(h, w, features.device))

    def _points(self, features: torch.Tensor, xs: torch.Tensor, ys: torch.Tensor) -> torch.Tensor:
        assert self.to_logits is not None
        weights = self.to_logits(features).float().flatten(2).softmax(-1)  # (B, n, H·W)
        return torch.stack([(weights * xs).sum(-1), (weights * ys).sum(-1)], -1)  # (B, n, 2)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.offsets_and_points(features)[0]

    def offsets_and_points(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The offsets (B, 2 n, H, W) of :meth:`forward` and the keypoints (B, n, 2) of
        :meth:`points`, computed once."""
        b, _, h, w = features.shape
        if self.to_logits is None:
            return features.new_zeros(b, 0, h, w), features.new_zeros(b, 0, 2)
        xs, ys = _cell_coordinates(h, w, features.device)
        points = self._points(features, xs, ys)  # (B, n, 2)
        return offsets_from_points(points, h, w).to(features.dtype), points


def offsets_from_points(points: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """Every cell's x offsets from keypoints (B, n, 2), then its y offsets: (B, 2 n, H, W)."""
    xs, ys = _cell_coordinates(h, w, points.device)
    dx = xs.view(1, 1, h, w) - points[:, :, 0, None, None]  # (B, n, H, W)
    dy = ys.view(1, 1, h, w) - points[:, :, 1, None, None]
    return torch.cat([dx, dy], 1)


def pixels_to_keypoints(points_px: torch.Tensor, grid: int, size: int) -> torch.Tensor:
    """Image coordinates in px (pixel centres at integers; points (..., 2) of a ``size`` x
    ``size`` image, or any one axis of ``size`` pixels) in the keypoints' coordinates on a
    ``grid`` x ``grid`` map: pixel ``c`` lies at cell ``(c + 0.5) grid / size - 0.5``, and cell
    ``j`` at ``2 j / (grid - 1) - 1``."""
    cell = (points_px.float() + 0.5) * grid / size - 0.5
    return 2.0 * cell / (grid - 1) - 1.0


def region_centre(table: torch.Tensor, grid: int) -> torch.Tensor:
    """The centroid of each image's pixels that are not plain table, (B, 2) as (x, y) in the
    keypoints' coordinates on a ``grid`` x ``grid`` map: table (B, H, W), 1 on plain table (as
    ``query_table``, :class:`vtdata.fewshot.episodes.EpisodeDataset`). Pixel ``c`` of ``W`` lies at
    cell ``(c + 0.5) grid / W - 0.5``, and cell ``j`` at ``2 j / (grid - 1) - 1``. An image that is
    all table gives the centre (0, 0)."""
    region = 1.0 - table.float()  # (B, H, W)
    h, w = region.shape[-2:]

    def coordinate(n: int) -> torch.Tensor:
        return pixels_to_keypoints(
            torch.arange(n, dtype=torch.float32, device=table.device), grid, n
        )

    total = region.sum((1, 2)).clamp(min=1.0)
    x = (region * coordinate(w)[None, None, :]).sum((1, 2)) / total
    y = (region * coordinate(h)[None, :, None]).sum((1, 2)) / total
    return torch.stack([x, y], -1)


def _cell_coordinates(h: int, w: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """x and y of every cell, row-major (H·W,) each, in [-1, 1]."""
    x = torch.linspace(-1.0, 1.0, w, device=device)
    y = torch.linspace(-1.0, 1.0, h, device=device)
    return x.repeat(h), y.repeat_interleave(w)


def check_keypoints(n: int, lines: int = 0, pathway: str = "dense", anchor: float = 0.0) -> None:
    """``n`` keypoints, ``lines`` lines through them and the ``anchor`` weight of the first are a
    valid config for ``pathway``."""
    if not 0 <= n <= MAX_KEYPOINTS:
        raise VtError(f"keypoints {n}: expected 0 to {MAX_KEYPOINTS}")
    if not 0 <= lines <= MAX_LINES:
        raise VtError(f"keypoint_lines {lines}: expected 0 to {MAX_LINES}")
    if lines and (not n or pathway != "dense"):
        raise VtError(
            f"keypoint_lines {lines} needs keypoints > 0 and the dense query pathway (got "
            f"keypoints {n}, query_pathway {pathway!r})"
        )
    if anchor < 0 or (anchor and not n):
        raise VtError(f"keypoint_anchor {anchor}: expected 0, or > 0 with keypoints > 0")


class KeypointLines(nn.Module):
    """``lines`` signed distances to lines through the keypoints, appended to a feature map.

    A 1x1 convolution of the features gives at every cell ``2 n`` coefficients per line, and line
    ``j``'s channel is their dot product with the cell's offsets from the ``n`` keypoints,
    ``z_j = sum_c A_jc(f) * offset_c``: where ``A`` reads the orientation of the face a pixel
    lies on, ``z_j`` is the pixel's signed distance from the line through a keypoint along that
    face's normal, the quantity a push's outcome turns on. The product is built in, so the
    per-cell layers after it need not learn to multiply. (B, C, H, W) features and (B, 2 n, H,
    W) offsets -> (B, C + lines, H, W); ``lines = 0`` returns the features.
    """

    def __init__(self, channels: int, n: int, lines: int) -> None:
        super().__init__()
        self.n, self.lines = n, lines if n else 0
        self.to_coefficients = nn.Conv2d(channels, self.lines * 2 * n, 1) if self.lines else None

    def forward(self, features: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
        if self.to_coefficients is None:
            return features
        b, _, h, w = features.shape
        coefficients = self.to_coefficients(features).view(b, self.lines, 2 * self.n, h, w)
        z = (coefficients * offsets[:, None]).sum(2)  # (B, lines, H, W)
        return torch.cat([features, z], 1)


__all__ = [
    "MAX_KEYPOINTS",
    "MAX_LINES",
    "KeypointLines",
    "KeypointOffsets",
    "check_keypoints",
    "offsets_from_points",
    "pixels_to_keypoints",
    "region_centre",
]
