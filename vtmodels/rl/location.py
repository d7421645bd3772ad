"""The location classifier (paper section III): AlexNet labelling image positions by object region.

The paper trains AlexNet (Krizhevsky et al. 2012) "on manually labeled image-position pairs" so
that it "divides the object into several labelled regions based on visual information"; its map
over the image gives the motion planner a discrete view of where on the object it stands.

**Regions.** The simulator knows the brick cell under every pixel (``Simulator.cell_map``). A
cell's index is not visible (a symmetric object such as the I stick looks the same turned by
180 degrees, and an unseen object's numbering is arbitrary), so the label is the cell's
*structural type*, which the image does show and which transfers to unseen shapes:

==========  ================================================================
background  no object under the pixel
end         a cell with at most one edge-neighbour (stick ends, T and X arms)
straight    two neighbours on opposite sides (the middle of a stick)
corner      two neighbours on adjacent sides (the knee of an L, a square's cells)
junction    three neighbours (the middle of the T's bar)
cross       four neighbours (the centre of the X)
==========  ================================================================

Neighbours are cells whose pixels touch along an edge in the cell map at pose angle 0.

**Input.** A pair (image, position) becomes one 88x88 crop *centred at the position* and
covering ``window_px`` = 44 image pixels (a 2x zoom, bilinear; outside the image is zero). The
classifier then labels the crop's centre pixel; centring gives translation equivariance for
free, and keeps AlexNet's three RGB input channels. A 44 px window still shows every cell
edge-neighbour of the position (cells are about 13 px), and the zoom halves the stride of
AlexNet's first layer (4 px) relative to the image, where region boundaries are decided.

**Network.** ``torchvision.models.alexnet(weights=None)``'s ``features`` unchanged (untrained
weights; nothing is downloaded). On an 88x88 input they end in a 256x1x1 map (21 -> 10 -> 4 -> 1
px), where AlexNet's 6x6 adaptive pool would only copy that one vector 36 times into its
9216-wide first fc layer (37.7 M weights that repeat one input). The head is therefore a global
average pool and two fc layers of ``hidden`` units with dropout, as in AlexNet's classifier but
sized for the 256-value feature.

**Training pairs.** ``n_poses`` fresh renders per object, ``n_points`` positions each: half on
the object, a quarter on the background within 8 px of it (where the outline is decided), the
rest anywhere. Each crop is turned by a random angle and mirrored with probability 1/2 (a
region's type is invariant to both; the renders' light direction is not, which the crop then
varies too). Adam with cosine decay of the learning rate to 0.

**Location map.** The classifier is run at the centres of a grid of ``grid_px`` = 4 spacing;
each pixel takes the label of its nearest grid centre. Blocks whose label differs from one of
their 8 neighbours' are then classified again on a ``refine_px`` = 2 grid: with true labels at
the grid points this lifts the map's mean IoU from 0.79 (4 px grid) to 0.88, the same as a
uniform 2 px grid, at 1.7 rather than 4 times the 484 crops of the 4 px grid (sim-vtgp, 32
poses). The map is uint8 [88, 88], 0 background.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Protocol

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vtdata import schema as S
from vtdata.errors import VtError

MODEL_NAME = "location"
REGIONS = ("background", "end", "straight", "corner", "junction", "cross")
N_REGIONS = len(REGIONS)
CROP = S.IMAGE_SIZE  # crop side, px
_HALF = CROP // 2


class RenderingSimulator(Protocol):
    """The part of :class:`vtdata.sim.Simulator` the classifier needs."""

    object_names: list[str]

    def render(
        self, object_name: str, pose: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray: ...

    def cell_map(self, object_name: str, pose: np.ndarray) -> np.ndarray: ...

    def sample_pose(self, rng: np.random.Generator) -> np.ndarray: ...


# --------------------------------------------------------------------------------------------
# Region labels from the simulator's cell map


def cell_region_types(cells: np.ndarray) -> dict[int, int]:
    """Region class (index into :data:`REGIONS`) of every cell in a cell map [H, W] (-1 empty).

    Two cells are neighbours when a pixel of one has a pixel of the other directly to its right
    or below; straight vs corner compares the directions to the two neighbours' centroids.
    """
    cells = np.asarray(cells)
    ids = [int(i) for i in np.unique(cells) if i >= 0]
    grid = np.indices(cells.shape)
    rows, cols = grid[0], grid[1]
    centroid = {i: np.array([cols[cells == i].mean(), rows[cells == i].mean()]) for i in ids}
    neighbours: dict[int, set[int]] = {i: set() for i in ids}
    for a, b in ((cells[:, :-1], cells[:, 1:]), (cells[:-1, :], cells[1:, :])):
        touch = (a >= 0) & (b >= 0) & (a != b)
        for i, j in set(zip(a[touch].tolist(), b[touch].tolist(), strict=True)):
            neighbours[i].add(j)
            neighbours[j].add(i)
    types = {}
    for i in ids:
        n = sorted(neighbours[i])
        if len(n) <= 1:
            types[i] = REGIONS.index("end")
        elif len(n) == 2:
            u, v = (centroid[j] - centroid[i] for j in n)
            cos = float(u @ v / (np.linalg.norm(u) * np.linalg.norm(v)))
            types[i] = REGIONS.index("straight" if cos < -0.5 else "corner")
        elif len(n) == 3:
            types[i] = REGIONS.index("junction")
        else:
            types[i] = REGIONS.index("cross")
    return types


class RegionLabeler:
    """Region maps of a simulator's objects at any pose (the classifier's ground truth)."""

    def __init__(self, sim: RenderingSimulator) -> None:
        self.sim = sim
        self._types: dict[str, np.ndarray] = {}

    def lookup(self, object_name: str) -> np.ndarray:
        """Region class per cell index, int64 [n_cells] (from the cell map at angle 0)."""
        if object_name not in self._types:
            centre = np.array([_HALF, _HALF, 0.0], dtype=np.float32)
            types = cell_region_types(self.sim.cell_map(object_name, centre))
            lut = np.zeros(max(types) + 1 if types else 1, dtype=np.int64)
            for i, t in types.items():
                lut[i] = t
            self._types[object_name] = lut
        return self._types[object_name]

    def region_map(self, object_name: str, pose: np.ndarray) -> np.ndarray:
        """uint8 [88, 88]: 0 background, else the region class of the cell under the pixel."""
        cells = np.asarray(self.sim.cell_map(object_name, pose)).astype(np.int64)
        lut = self.lookup(object_name)
        inside = cells >= 0
        if inside.any() and cells.max() >= lut.size:
            raise VtError(
                f"object {object_name}: cell map has cell {cells.max()} at this pose but "
                f"only {lut.size} at angle 0"
            )
        return np.where(inside, lut[np.where(inside, cells, 0)], 0).astype(np.uint8)


# --------------------------------------------------------------------------------------------
# Crops


def centred_crops(
    image: np.ndarray,
    points: np.ndarray,
    window_px: float = CROP,
    angles: np.ndarray | None = None,
    flips: np.ndarray | None = None,
) -> torch.Tensor:
    """88x88 crops of one ``image`` (uint8 [88, 88, 3]) centred at ``points`` [n, 2] (x, y px,
    pixel centres at integers): float32 [n, 3, 88, 88] in [0, 1], outside the image zero.
    See :func:`crops_at` for ``window_px``, ``angles`` and ``flips``."""
    n = np.asarray(points).reshape(-1, 2).shape[0]
    img = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float() / 255.0
    return _sample(img.expand(n, -1, -1, -1), points, window_px, angles, flips)


def crops_at(
    images: np.ndarray,
    points: np.ndarray,
    window_px: float = CROP,
    angles: np.ndarray | None = None,
    flips: np.ndarray | None = None,
) -> torch.Tensor:
    """Crop ``i`` of ``images`` (uint8 [n, 88, 88, 3]) centred at ``points[i]`` (x, y px):
    float32 [n, 3, 88, 88] in [0, 1], outside the image zero.

    Crop pixel (44, 44) is the point itself. The crop covers a square of ``window_px`` image
    pixels (88: one crop pixel per image pixel; 44: each image pixel spans two, bilinear),
    turned by ``angles`` [n] rad about the point and, where ``flips`` [n] is true, mirrored
    left-right first (the augmentations of training; a region's type does not change under
    either). Crop pixel (r, c) samples image point ``p + R(angle) F (c - 44, r - 44) s`` with
    ``F = diag(-1, 1)`` for a flip and ``s = window_px / 88``.
    """
    imgs = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float() / 255.0
    return _sample(imgs, points, window_px, angles, flips)


def _sample(
    imgs: torch.Tensor,
    points: np.ndarray,
    window_px: float,
    angles: np.ndarray | None,
    flips: np.ndarray | None,
) -> torch.Tensor:
    """:func:`crops_at` on images float32 [n, 3, 88, 88] in [0, 1]."""
    pts = torch.as_tensor(np.asarray(points, dtype=np.float32)).reshape(-1, 2)
    n = pts.shape[0]
    scale = float(window_px) / CROP
    ang = torch.zeros(n) if angles is None else torch.as_tensor(angles, dtype=torch.float32)
    mirror = torch.ones(n)
    if flips is not None:
        mirror = 1.0 - 2.0 * torch.as_tensor(np.asarray(flips), dtype=torch.float32)
    cos, sin = torch.cos(ang) * scale, torch.sin(ang) * scale
    theta = torch.empty(n, 2, 3)
    theta[:, 0, 0], theta[:, 0, 1] = cos * mirror, -sin
    theta[:, 1, 0], theta[:, 1, 1] = sin * mirror, cos
    # grid_sample reads image x_px at (2 x_px + 1) / 88 - 1 and writes crop pixel j at
    # u = (2 j + 1) / 88 - 1 (align_corners=False), so j - 44 = 44 (u - h) with h = 1/88 and
    # the offset is 2 p / 88 - 1 + h - A h for A = R(angle) F s.
    half = torch.full((n, 2, 1), 1.0 / CROP)
    theta[:, :, 2:] = (2.0 * pts / CROP - 1.0).unsqueeze(2) + half - theta[:, :, :2] @ half
    grid = F.affine_grid(theta, [n, 3, CROP, CROP], align_corners=False)
    return F.grid_sample(imgs, grid, mode="bilinear", padding_mode="zeros", align_corners=False)


def grid_axis(grid_px: int) -> np.ndarray:
    """Grid centre coordinates along one image axis for spacing ``grid_px``: float64 [g]."""
    if grid_px < 1:
        raise VtError(f"location grid spacing {grid_px} px must be >= 1")
    return np.arange(grid_px / 2 - 0.5, S.IMAGE_SIZE, grid_px)


def grid_centres(grid_px: int) -> np.ndarray:
    """Centres of a ``grid_px`` grid over the image: float32 [g*g, 2] (x, y px), row-major."""
    c = grid_axis(grid_px)
    xs, ys = np.meshgrid(c, c)
    return np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float32)


# --------------------------------------------------------------------------------------------
# Network


@dataclass(frozen=True)
class LocationConfig:
    """The classifier: AlexNet features + a head of ``hidden`` units (see module docstring)."""

    hidden: int = 512
    # AlexNet used 0.5 against overfitting 1.2 M photos; here every pair is a fresh render and
    # dropout only slowed training from scratch (8 epochs reached 95 % vs 45 % train accuracy
    # on a small two-object set), so it is off by default.
    dropout: float = 0.0
    n_classes: int = N_REGIONS
    window_px: int = 44  # image pixels across the 88 px input crop: 2x zoom
    refine_px: int = 2  # location map: finer grid on the coarse grid's region boundaries

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class LocationClassifier(nn.Module):
    """crops float32 [B, 3, 88, 88] in [0, 1] -> region logits [B, n_classes]."""

    def __init__(self, config: LocationConfig = LocationConfig()) -> None:
        super().__init__()
        from torchvision.models import alexnet

        self.config = config
        self.features = alexnet(weights=None).features  # untrained; (B, 256, 1, 1) at 88 px
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Dropout(config.dropout),
            nn.Linear(256, config.hidden),
            nn.ReLU(inplace=True),
            nn.Dropout(config.dropout),
            nn.Linear(config.hidden, config.hidden),
            nn.ReLU(inplace=True),
            nn.Linear(config.hidden, config.n_classes),
        )

    def forward(self, crops: torch.Tensor) -> torch.Tensor:
        x = self.features(crops - 0.5)  # centred input; AlexNet's ImageNet statistics do not apply
        return self.head(F.adaptive_avg_pool2d(x, 1))

    @torch.no_grad()
    def classify(self, image: np.ndarray, points: np.ndarray, batch_size: int = 256) -> np.ndarray:
        """Region class at each of ``points`` [n, 2] in ``image``: int64 [n]."""
        self.eval()
        device = next(self.parameters()).device
        out = []
        for i in range(0, len(points), batch_size):
            crops = centred_crops(image, points[i : i + batch_size], self.config.window_px)
            crops = crops.to(device)
            out.append(self(crops).argmax(dim=1).cpu())
        return torch.cat(out).numpy() if out else np.zeros(0, dtype=np.int64)

    def location_map(
        self, image: np.ndarray, grid_px: int = 4, refine_px: int | None = None
    ) -> np.ndarray:
        """The location map of an image: uint8 [88, 88] region labels, 0 background.

        Every pixel takes the label of its nearest centre on a ``grid_px`` grid; then every
        block whose label differs from one of its 8 neighbours' is classified again on a
        ``refine_px`` grid inside it (``refine_px`` None: the config's; 0 or >= ``grid_px``:
        no refinement). Region boundaries are where the coarse grid errs, and they are a
        small part of the image, so this costs a fraction of a ``refine_px`` grid.
        """
        refine = self.config.refine_px if refine_px is None else refine_px
        centres = grid_centres(grid_px)
        labels = self.classify(image, centres)
        g = grid_axis(grid_px).size
        grid = labels.reshape(g, g)  # (rows, columns)
        idx = np.minimum(np.arange(S.IMAGE_SIZE) // grid_px, g - 1)
        out = grid[idx[:, None], idx[None, :]].astype(np.uint8)
        if not 0 < refine < grid_px:
            return out
        pad = np.pad(grid, 1, mode="edge")
        mixed = np.zeros_like(grid, dtype=bool)
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                mixed |= pad[1 + dy : 1 + dy + g, 1 + dx : 1 + dx + g] != grid
        blocks, points = [], []
        for r, c in np.argwhere(mixed):
            y0, x0 = r * grid_px, c * grid_px
            y1 = S.IMAGE_SIZE if r == g - 1 else y0 + grid_px
            x1 = S.IMAGE_SIZE if c == g - 1 else x0 + grid_px
            ys = np.arange(y0 + refine / 2 - 0.5, y1, refine)
            xs = np.arange(x0 + refine / 2 - 0.5, x1, refine)
            blocks.append((y0, y1, x0, x1, ys.size, xs.size))
            gx, gy = np.meshgrid(xs, ys)
            points.append(np.stack([gx.ravel(), gy.ravel()], axis=1))
        if not points:
            return out
        fine = self.classify(image, np.concatenate(points).astype(np.float32))
        k = 0
        for y0, y1, x0, x1, ny, nx in blocks:
            sub = fine[k : k + ny * nx].reshape(ny, nx)
            k += ny * nx
            iy = np.minimum((np.arange(y0, y1) - y0) // refine, ny - 1)
            ix = np.minimum((np.arange(x0, x1) - x0) // refine, nx - 1)
            out[y0:y1, x0:x1] = sub[iy[:, None], ix[None, :]]
        return out


def build_classifier(config: LocationConfig, seed: int) -> LocationClassifier:
    """A classifier initialised from ``seed`` (the global RNG is left untouched)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return LocationClassifier(config)


class ClassifierLocationMap:
    """A location-map source for the environment, cached per (object, pose): the map depends
    only on the image, and every episode at a pose shares its image's objects and pose."""

    def __init__(self, model: LocationClassifier, grid_px: int = 4) -> None:
        self.model = model
        self.grid_px = grid_px
        self._cache: dict[tuple[str, bytes], np.ndarray] = {}

    def __call__(self, image: np.ndarray, object_name: str, pose: np.ndarray) -> np.ndarray:
        key = (object_name, np.asarray(pose, dtype=np.float32).tobytes())
        if key not in self._cache:
            self._cache[key] = self.model.location_map(image, self.grid_px)
        return self._cache[key]
