"""Polyomino objects: cell geometry in the object frame, boundary faces, and mass models.

An object is a set of square cells (col, row) of edge ``s`` (the brick pitch). The object frame
has its origin at the cells' area centroid (the visual centre) and its axes along the columns
(x) and rows (y). A mass configuration adds one hidden weight to some cells; the support
pressure under a cell is taken proportional to that cell's mass (rigid object on a flat table,
each brick standing on its own footprint), which fixes the centre of mass, the centre of
pressure (the same point) and the friction limit surface (:mod:`vtdata.sim.push`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vtdata.errors import VtDataError
from vtdata.sim.profiles import BrickSpec, ConfigSpec, ObjectSpec

# (dcol, drow) of the four neighbours and the outward normal of the shared face
_SIDES = ((1, 0), (-1, 0), (0, 1), (0, -1))


@dataclass(frozen=True, eq=False)
class BoundaryFaces:
    """Maximal straight runs of the object's outline, object frame [m].

    ``start``/``end`` [F, 2] run along ``tangent`` [F, 2]; ``inward`` [F, 2] is the unit normal
    pointing into the object; ``length`` [F]. ``concave_start``/``concave_end`` [F] say whether
    the outline turns into the object at that end (an inner corner, where a sliding pusher jams)
    rather than away from it (an outer corner, where it slides off).
    """

    start: np.ndarray
    end: np.ndarray
    tangent: np.ndarray
    inward: np.ndarray
    length: np.ndarray
    concave_start: np.ndarray
    concave_end: np.ndarray


@dataclass(frozen=True, eq=False)
class Polyomino:
    """An object's cells in the object frame. Arrays are float64, metres."""

    name: str
    cells: np.ndarray  # int [K, 2] (col, row)
    cell_size_m: float
    origin_m: np.ndarray  # [2] area centroid in grid metres (grid frame = cells * s)
    lo_m: np.ndarray  # [K, 2] lower corner of each cell, object frame
    hi_m: np.ndarray  # [K, 2] upper corner
    faces: BoundaryFaces
    index_grid: np.ndarray  # int16 [rows, cols]: cell index at (row, col), -1 empty
    radius_m: float  # farthest cell corner from the origin
    joints_m: np.ndarray  # [E, 2, 2] faces shared by two cells (the visible brick joints)

    @property
    def n_cells(self) -> int:
        return int(self.cells.shape[0])

    @property
    def centres_m(self) -> np.ndarray:
        """Cell centres [K, 2], object frame."""
        return 0.5 * (self.lo_m + self.hi_m)

    @property
    def area_m2(self) -> float:
        return self.n_cells * self.cell_size_m**2

    def cell_at(self, points_m: np.ndarray) -> np.ndarray:
        """Index of the cell under each object-frame point [..., 2], -1 outside. int [...]."""
        g = (np.asarray(points_m) + self.origin_m) / self.cell_size_m
        col = np.floor(g[..., 0]).astype(np.int64)
        row = np.floor(g[..., 1]).astype(np.int64)
        rows, cols = self.index_grid.shape
        inside = (col >= 0) & (col < cols) & (row >= 0) & (row < rows)
        out = np.full(col.shape, -1, dtype=np.int64)
        out[inside] = self.index_grid[row[inside], col[inside]]
        return out

    def distance_inside_m(self, points_m: np.ndarray) -> np.ndarray:
        """Distance from each object-frame point [..., 2] to the outside of the object
        (0 for a point outside). The object is a union of squares, so a disk of radius r
        centred at the point lies on the object exactly when this is >= r."""
        p = np.asarray(points_m, dtype=np.float64)
        inside = self.cell_at(p) >= 0
        # distance to the nearest face segment of the outline
        a = self.faces.start
        t = self.faces.tangent
        rel = p[..., None, :] - a  # [..., F, 2]
        along = np.clip(np.einsum("...fk,fk->...f", rel, t), 0.0, self.faces.length)
        nearest = a + along[..., None] * t
        d = np.linalg.norm(p[..., None, :] - nearest, axis=-1).min(axis=-1)
        return np.where(inside, d, 0.0)


def _check_connected(spec: ObjectSpec) -> None:
    cells = set(spec.cells)
    if len(cells) != len(spec.cells) or not cells:
        raise VtDataError(f"object {spec.name}: cells must be distinct and non-empty")
    seen = {spec.cells[0]}
    todo = [spec.cells[0]]
    while todo:
        c, r = todo.pop()
        for dc, dr in _SIDES:
            n = (c + dc, r + dr)
            if n in cells and n not in seen:
                seen.add(n)
                todo.append(n)
    if seen != cells:
        raise VtDataError(f"object {spec.name}: cells are not edge-connected")


def _boundary_faces(cells: np.ndarray, s: float, origin: np.ndarray) -> BoundaryFaces:
    """Unit boundary edges of the cell set, merged into maximal straight runs."""
    occupied = {(int(c), int(r)) for c, r in cells}
    # unit edges keyed by (outward normal, fixed coordinate) -> list of ranges along the edge
    runs: dict[tuple[int, int, int], list[int]] = {}
    for c, r in occupied:
        for dc, dr in _SIDES:
            if (c + dc, r + dr) in occupied:
                continue
            if dc != 0:  # vertical face at x = c + (dc > 0), spanning rows r..r+1
                key = (dc, 0, c + (1 if dc > 0 else 0))
                runs.setdefault(key, []).append(r)
            else:  # horizontal face at y = r + (dr > 0), spanning cols c..c+1
                key = (0, dr, r + (1 if dr > 0 else 0))
                runs.setdefault(key, []).append(c)
    starts, ends, tangents, inwards, concave_s, concave_e = [], [], [], [], [], []
    for (nx, ny, fixed), units in sorted(runs.items()):
        units = sorted(units)
        groups: list[list[int]] = [[units[0]]]
        for u in units[1:]:
            if u == groups[-1][-1] + 1:
                groups[-1].append(u)
            else:
                groups.append([u])
        for g in groups:
            lo, hi = g[0], g[-1] + 1
            if nx != 0:
                p0, p1, tan = (fixed, lo), (fixed, hi), (0.0, 1.0)
                # beyond an end, on the outward side: the cell there makes an inner corner
                out_col = fixed if nx > 0 else fixed - 1
                before = (out_col, lo - 1) in occupied
                after = (out_col, hi) in occupied
            else:
                p0, p1, tan = (lo, fixed), (hi, fixed), (1.0, 0.0)
                out_row = fixed if ny > 0 else fixed - 1
                before = (lo - 1, out_row) in occupied
                after = (hi, out_row) in occupied
            starts.append(np.array(p0, dtype=np.float64) * s - origin)
            ends.append(np.array(p1, dtype=np.float64) * s - origin)
            tangents.append(tan)
            inwards.append((-float(nx), -float(ny)))
            concave_s.append(before)
            concave_e.append(after)
    start = np.array(starts)
    end = np.array(ends)
    return BoundaryFaces(
        start=start,
        end=end,
        tangent=np.array(tangents),
        inward=np.array(inwards),
        length=np.linalg.norm(end - start, axis=1),
        concave_start=np.array(concave_s, dtype=bool),
        concave_end=np.array(concave_e, dtype=bool),
    )


def build_polyomino(spec: ObjectSpec, brick: BrickSpec) -> Polyomino:
    """The geometry of ``spec`` built from ``brick`` cells."""
    _check_connected(spec)
    cells = np.array(spec.cells, dtype=np.int64)
    if (cells < 0).any():
        raise VtDataError(f"object {spec.name}: cell coordinates must be >= 0")
    s = float(brick.pitch_m)
    origin = (cells.astype(np.float64) + 0.5).mean(axis=0) * s
    lo = cells.astype(np.float64) * s - origin
    hi = lo + s
    grid = np.full((int(cells[:, 1].max()) + 1, int(cells[:, 0].max()) + 1), -1, dtype=np.int16)
    grid[cells[:, 1], cells[:, 0]] = np.arange(len(cells), dtype=np.int16)
    corners = np.concatenate(
        [lo, hi, np.column_stack([lo[:, 0], hi[:, 1]]), np.column_stack([hi[:, 0], lo[:, 1]])]
    )
    occupied = {(int(c), int(r)) for c, r in cells}
    joints = []
    for c, r in sorted(occupied):
        if (c + 1, r) in occupied:  # shared vertical face at x = c + 1
            joints.append(((c + 1, r), (c + 1, r + 1)))
        if (c, r + 1) in occupied:  # shared horizontal face at y = r + 1
            joints.append(((c, r + 1), (c + 1, r + 1)))
    joints_m = np.array(joints, dtype=np.float64).reshape(-1, 2, 2) * s - origin
    return Polyomino(
        name=spec.name,
        cells=cells,
        cell_size_m=s,
        origin_m=origin,
        lo_m=lo,
        hi_m=hi,
        faces=_boundary_faces(cells, s, origin),
        index_grid=grid,
        radius_m=float(np.linalg.norm(corners, axis=1).max()),
        joints_m=joints_m,
    )


@dataclass(frozen=True, eq=False)
class MassModel:
    """Masses of one configuration: per cell [K] kg, total kg, centre of mass [2] m (object
    frame)."""

    cell_mass_kg: np.ndarray
    mass_kg: float
    com_m: np.ndarray


def mass_model(
    poly: Polyomino, brick_mass_kg: float, weight_cells: tuple[int, ...], weight_kg: float
) -> MassModel:
    """Brick masses plus one hidden weight (centred in its cell) per listed cell.

    ``m = K m_brick + n_w m_w``; ``com = sum_k m_k c_k / m`` with ``c_k`` the cell centres.
    """
    k = poly.n_cells
    for w in weight_cells:
        if not 0 <= w < k:
            raise VtDataError(f"object {poly.name}: weight cell {w} is outside 0..{k - 1}")
    cell_mass = np.full(k, float(brick_mass_kg))
    for w in weight_cells:
        cell_mass[w] += float(weight_kg)
    total = float(cell_mass.sum())
    com = (cell_mass[:, None] * poly.centres_m).sum(axis=0) / total
    return MassModel(cell_mass_kg=cell_mass, mass_kg=total, com_m=com)


def config_mass_model(
    poly: Polyomino, config: ConfigSpec, brick: BrickSpec, weight_kg: float
) -> MassModel:
    return mass_model(poly, brick.mass_kg, config.weight_cells, weight_kg)


def sample_area_points(poly: Polyomino, u: np.ndarray) -> np.ndarray:
    """Points distributed uniformly over the object's area, from uniforms ``u`` [n, 3] in [0, 1):
    u[:, 0] picks the cell (all cells have the same area), u[:, 1:] the place inside it. [n, 2]."""
    u = np.atleast_2d(u)
    k = np.minimum((u[:, 0] * poly.n_cells).astype(np.int64), poly.n_cells - 1)
    return poly.lo_m[k] + u[:, 1:3] * poly.cell_size_m


def sample_boundary_points(poly: Polyomino, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points distributed uniformly along the outline, from uniforms ``u`` [n]: (points [n, 2],
    inward normals [n, 2])."""
    f = poly.faces
    cum = np.concatenate([[0.0], np.cumsum(f.length)])
    at = np.asarray(u, dtype=np.float64).reshape(-1) * cum[-1]
    i = np.clip(np.searchsorted(cum, at, side="right") - 1, 0, len(f.length) - 1)
    along = at - cum[i]
    return f.start[i] + along[:, None] * f.tangent[i], f.inward[i]


def nearest_face(poly: Polyomino, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The outline face nearest each point [n, 2] m (object frame): (face index [n], distance
    [n] m). Ties (a point at a corner) go to the lower face index."""
    f = poly.faces
    rel = np.asarray(points_m, dtype=np.float64)[:, None, :] - f.start[None]  # [n, F, 2]
    along = np.clip(np.einsum("nfk,fk->nf", rel, f.tangent), 0.0, f.length[None])
    gap = rel - along[..., None] * f.tangent[None]
    dist = np.sqrt((gap**2).sum(-1))  # [n, F]
    face = np.argmin(dist, axis=1)
    return face, dist[np.arange(face.size), face]


def ray_first_contact(
    poly: Polyomino, origin_m: np.ndarray, direction: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where rays ``origin + t direction`` (t >= 0) first enter the object, object frame.

    origin [n, 2], direction [n, 2] unit. Returns (t [n] m, np.inf when missed; face index [n],
    -1 when missed; position along that face [n] m from its start). Only faces the ray enters
    (direction . inward > 0) count.
    """
    f = poly.faces
    o = np.asarray(origin_m, dtype=np.float64)[:, None, :]  # [n, 1, 2]
    d = np.asarray(direction, dtype=np.float64)[:, None, :]
    den = (d * f.inward[None]).sum(-1)  # [n, F]
    rel = f.start[None] - o
    entering = den > 1e-12
    t = (rel * f.inward[None]).sum(-1) / np.where(entering, den, 1.0)
    t = np.where(entering, t, 0.0)
    hit = o + t[..., None] * d
    along = ((hit - f.start[None]) * f.tangent[None]).sum(-1)
    tol = 1e-9
    ok = entering & (t >= -tol) & (along >= -tol) & (along <= f.length[None] + tol)
    t = np.where(ok, t, np.inf)
    best = np.argmin(t, axis=1)
    rows = np.arange(t.shape[0])
    t_best = t[rows, best]
    missed = ~np.isfinite(t_best)
    face = np.where(missed, -1, best)
    return t_best, face, np.clip(along[rows, best], 0.0, f.length[best])
