"""Grasp stability: two-finger soft contacts (Robotiq 2F-85) and a single suction cup.

Two fingers (per finger i, soft-finger contact with an elliptic limit surface, DESIGN 5):

    (f_t / (mu N))^2 + (tau / (mu N r_tau,i))^2 <= 1,   f_t = m g / 2,   tau = m g d / 2,

N the grip force [N], d the lever arm [m] from the grasp axis (the line through the two contact
patch centres, along the closing direction) to the CoM, r_tau,i the mean distance of the
finger's contact patch from its centre (uniform pressure over a rectangle: the overlap of the
pad with the object's face). The grasp fails too when the object does not fit the stroke within
the pads' strip (a descending finger lands on it) or a pad touches less than a minimum of a face.

Closing is modelled as a squeeze (Goldberg 1993): the parallel jaws, closing at the commanded
angle, turn the object to the nearest face-aligned orientation (the local minimum of a
rectangle's width function), about the grasp point; the self-centring 2F-85 then centres the
contact faces on the tool axis.

Suction cup (YCBUSR): the seal holds while the cup lies fully on the object (the disk of the
cup radius fits inside the cells) and the peel moment m g d stays below the cup's capacity
``k_lip (F_vac - m g) r_cup`` with F_vac = Delta p pi r_cup^2 (rigid-rim tipping about the lip
reduced by the lip's compliance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vtdata.sim.objects import MassModel, Polyomino
from vtdata.sim.push import mean_distance_rectangle_m

# Failure modes (Trial.info["mode"])
MODE_STABLE = 0
MODE_MISS = 1  # no object between the pads, or a pad barely touches a face
MODE_STROKE = 2  # the object does not fit the stroke: a descending finger lands on it
MODE_TORSION = 3  # rotational slip about the grasp axis
MODE_DROP = 4  # translational slip (the weight beats the friction)
MODE_NO_SEAL = 5  # suction: the cup does not lie fully on the object
MODE_PEEL = 6  # suction: the peel moment beats the cup
MODE_NAMES = ("stable", "miss", "stroke", "torsion", "drop", "no_seal", "peel")


def soft_finger_load(
    f_t_n: np.ndarray, tau_nm: np.ndarray, mu: np.ndarray, normal_n: np.ndarray, r_tau_m: np.ndarray
) -> np.ndarray:
    """(f_t/(mu N))^2 + (tau/(mu N r_tau))^2: <= 1 holds, > 1 slips (inf for r_tau = 0 with
    tau != 0)."""
    cap = np.asarray(mu) * np.asarray(normal_n)
    with np.errstate(divide="ignore", invalid="ignore"):
        torsion = np.where(
            np.asarray(tau_nm) == 0, 0.0, np.asarray(tau_nm) / (cap * np.asarray(r_tau_m))
        )
    return (np.asarray(f_t_n) / cap) ** 2 + torsion**2


def strip_extent(
    poly: Polyomino, point_m: np.ndarray, axis: np.ndarray, half_width_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Extent of the object along ``axis`` inside the strip |(q - p) . axis_perp| <= half_width.

    point_m [n, 2], axis [n, 2] unit (any angle). Returns (s_min [n], s_max [n]) in m relative
    to the point, +-inf-free: (inf, -inf) when the strip holds no material. Exact: the extremes
    of a linear function over a square clipped to a strip lie at the square's corners inside
    the strip or where its edges cross the strip's lines.
    """
    lo, hi = poly.lo_m, poly.hi_m
    corners = np.stack(
        [lo, np.column_stack([hi[:, 0], lo[:, 1]]), hi, np.column_stack([lo[:, 0], hi[:, 1]])],
        axis=1,
    )  # [K, 4, 2], in order round the square
    perp = np.stack([-axis[:, 1], axis[:, 0]], axis=1)
    rel = corners[None] - point_m[:, None, None, :]  # [n, K, 4, 2]
    s = np.einsum("nkcj,nj->nkc", rel, axis)
    u = np.einsum("nkcj,nj->nkc", rel, perp)
    inside = np.abs(u) <= half_width_m + 1e-12
    s_lo = np.where(inside, s, np.inf).min(axis=(1, 2))
    s_hi = np.where(inside, s, -np.inf).max(axis=(1, 2))
    s0, s1 = s, np.roll(s, -1, axis=2)
    u0, u1 = u, np.roll(u, -1, axis=2)
    for line in (-half_width_m, half_width_m):
        den = u1 - u0
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (line - u0) / den
        ok = (np.abs(den) > 1e-15) & (t >= 0) & (t <= 1)
        sx = s0 + t * (s1 - s0)
        s_lo = np.minimum(s_lo, np.where(ok, sx, np.inf).min(axis=(1, 2)))
        s_hi = np.maximum(s_hi, np.where(ok, sx, -np.inf).max(axis=(1, 2)))
    return s_lo, s_hi


@dataclass(frozen=True, eq=False)
class FingerContacts:
    """Where the two pads touch after the squeeze, in the aligned grasp frame: s along the
    closing axis e (tool x), u along e_perp (tool y), both relative to the grasp point [m]."""

    axis: np.ndarray  # [n, 2] e, an object axis (+-x or +-y)
    s_min: np.ndarray  # [n] face touched by finger B (tool -x)
    s_max: np.ndarray  # [n] face touched by finger A (tool +x, the one with the tactile pad)
    width_a: np.ndarray  # [n] contact width of pad A along u
    width_b: np.ndarray
    centre_a: np.ndarray  # [n] u of pad A's contact centre
    centre_b: np.ndarray
    lo_a: np.ndarray  # [n] u-range of pad A's contact (first to last covered point)
    hi_a: np.ndarray


def snapped_axis(alpha: np.ndarray) -> np.ndarray:
    """Nearest object axis to the closing direction alpha (object frame) [n, 2]: the squeeze."""
    k = np.mod(np.rint(np.asarray(alpha) / (np.pi / 2)).astype(np.int64), 4)
    table = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    return table[k]


def aligned_contacts(
    poly: Polyomino, point_m: np.ndarray, axis: np.ndarray, half_width_m: float
) -> FingerContacts:
    """Pad contacts for a closing axis along an object axis (after the squeeze)."""
    perp = np.stack([-axis[:, 1], axis[:, 0]], axis=1)
    lo, hi = poly.lo_m, poly.hi_m
    # cell ranges along s and u for each trial [n, K]
    a_lo = np.einsum("kj,nj->nk", lo, axis) - (point_m * axis).sum(1)[:, None]
    a_hi = np.einsum("kj,nj->nk", hi, axis) - (point_m * axis).sum(1)[:, None]
    s_lo, s_hi = np.minimum(a_lo, a_hi), np.maximum(a_lo, a_hi)
    b_lo = np.einsum("kj,nj->nk", lo, perp) - (point_m * perp).sum(1)[:, None]
    b_hi = np.einsum("kj,nj->nk", hi, perp) - (point_m * perp).sum(1)[:, None]
    u_lo, u_hi = np.minimum(b_lo, b_hi), np.maximum(b_lo, b_hi)
    ov_lo = np.maximum(u_lo, -half_width_m)
    ov_hi = np.minimum(u_hi, half_width_m)
    overlap = np.maximum(ov_hi - ov_lo, 0.0)
    in_strip = overlap > 0
    s_max = np.where(in_strip, s_hi, -np.inf).max(1)
    s_min = np.where(in_strip, s_lo, np.inf).min(1)
    tol = 1e-9

    def pad(face_cells: np.ndarray) -> tuple[np.ndarray, ...]:
        w = np.where(face_cells, overlap, 0.0)
        width = w.sum(1)
        mid = 0.5 * (ov_lo + ov_hi)
        with np.errstate(invalid="ignore", divide="ignore"):
            centre = np.where(width > 0, (w * mid).sum(1) / width, 0.0)
        first = np.where(face_cells & in_strip, ov_lo, np.inf).min(1)
        last = np.where(face_cells & in_strip, ov_hi, -np.inf).max(1)
        return width, centre, first, last

    wa, ca, la, ha = pad(in_strip & (np.abs(s_hi - s_max[:, None]) < tol))
    wb, cb, _, _ = pad(in_strip & (np.abs(s_lo - s_min[:, None]) < tol))
    return FingerContacts(
        axis=axis,
        s_min=s_min,
        s_max=s_max,
        width_a=wa,
        width_b=wb,
        centre_a=ca,
        centre_b=cb,
        lo_a=np.where(np.isfinite(la), la, 0.0),
        hi_a=np.where(np.isfinite(ha), ha, 0.0),
    )


@dataclass(frozen=True, eq=False)
class TwoFingerResult:
    """A batch of two-finger grasps. Offsets are in the tool frame (x closing axis, y = z x x)."""

    mode: np.ndarray  # int [n], MODE_*
    contacts: FingerContacts
    lever_arm_m: np.ndarray  # [n] signed CoM offset from the grasp axis along tool y
    com_tool_m: np.ndarray  # [n, 2] CoM relative to the tool axis after centring (x, y)
    load_a: np.ndarray  # [n] limit-surface value of pad A (<= 1 holds)
    load_b: np.ndarray
    r_tau_a_m: np.ndarray
    r_tau_b_m: np.ndarray
    contact_height_m: float
    collided_side: np.ndarray  # [n] +1 finger A landed on the object, -1 finger B, 0 none or both
    far_end_m: np.ndarray  # [n] farthest object point from the grasp axis on the CoM side


def two_finger_grasp(
    poly: Polyomino,
    mass: MassModel,
    point_m: np.ndarray,
    alpha: np.ndarray,
    grip_force_n: np.ndarray,
    mu: np.ndarray,
    *,
    stroke_m: float,
    pad_width_m: float,
    finger_width_m: float,
    pad_height_m: float,
    pad_clearance_m: float,
    brick_height_m: float,
    min_contact_m: float,
    gravity: float,
) -> TwoFingerResult:
    """Evaluate a batch of grasps at object-frame points [n, 2] with closing directions alpha
    [n] (object frame, rad)."""
    n = point_m.shape[0]
    half = 0.5 * pad_width_m
    e_cmd = np.stack([np.cos(alpha), np.sin(alpha)], axis=1)
    # descending with the jaws open: the material in the fingers' strip must fit the stroke
    a_lo, a_hi = strip_extent(poly, point_m, e_cmd, 0.5 * finger_width_m)
    empty = ~np.isfinite(a_hi)
    over_a = a_hi > 0.5 * stroke_m
    over_b = a_lo < -0.5 * stroke_m
    # +1 finger A lands, -1 finger B, 0 neither or both (then the stop load sits on the axis)
    landed = (over_a | over_b) & ~empty
    collided = (over_a.astype(np.int64) - over_b.astype(np.int64)) * ~empty
    axis = snapped_axis(alpha)
    con = aligned_contacts(poly, point_m, axis, half)
    too_wide = (con.s_max - con.s_min) > stroke_m
    perp = np.stack([-axis[:, 1], axis[:, 0]], axis=1)
    rel = mass.com_m[None, :] - point_m
    com_s = (rel * axis).sum(1)
    com_u = (rel * perp).sum(1)
    axis_u = 0.5 * (con.centre_a + con.centre_b)
    lever = com_u - axis_u
    with np.errstate(invalid="ignore"):  # no contact: s_max = -inf, s_min = +inf -> NaN, masked
        s_centre = 0.5 * (con.s_max + con.s_min)
    com_tool = np.stack([com_s - np.where(np.isfinite(s_centre), s_centre, 0.0), com_u], axis=1)
    h_c = max(0.0, min(brick_height_m, pad_clearance_m + pad_height_m) - pad_clearance_m)
    r_a = mean_distance_rectangle_m(con.width_a, np.full(n, h_c))
    r_b = mean_distance_rectangle_m(con.width_b, np.full(n, h_c))
    weight = mass.mass_kg * gravity
    f_t = np.full(n, 0.5 * weight)
    tau = 0.5 * weight * np.abs(lever)
    load_a = soft_finger_load(f_t, tau, mu, grip_force_n, r_a)
    load_b = soft_finger_load(f_t, tau, mu, grip_force_n, r_b)
    drop = f_t > mu * grip_force_n
    # farthest point of the object from the grasp axis on the CoM's side (it pivots onto it)
    side = np.where(lever >= 0, 1.0, -1.0)
    corners_u = np.concatenate([poly.lo_m, poly.hi_m])  # any corner set spans the extremes
    corner_u = np.einsum("kj,nj->nk", corners_u, perp) - (point_m * perp).sum(1)[:, None]
    far = ((corner_u - axis_u[:, None]) * side[:, None]).max(1)

    mode = np.full(n, MODE_STABLE, dtype=np.int64)
    mode[(load_a > 1) | (load_b > 1)] = MODE_TORSION
    mode[drop] = MODE_DROP
    miss = empty | (con.width_a < min_contact_m) | (con.width_b < min_contact_m)
    mode[miss] = MODE_MISS
    mode[landed | too_wide] = MODE_STROKE
    return TwoFingerResult(
        mode=mode,
        contacts=con,
        lever_arm_m=lever,
        com_tool_m=com_tool,
        load_a=load_a,
        load_b=load_b,
        r_tau_a_m=r_a,
        r_tau_b_m=r_b,
        contact_height_m=h_c,
        collided_side=collided,
        far_end_m=np.maximum(far, np.abs(lever)),
    )


@dataclass(frozen=True, eq=False)
class SuctionResult:
    mode: np.ndarray  # int [n], MODE_STABLE / MODE_NO_SEAL / MODE_PEEL
    lever_arm_m: np.ndarray  # [n] |CoM - cup centre|
    com_offset_m: np.ndarray  # [n, 2] CoM - cup centre, object frame
    peel_moment_nm: np.ndarray  # [n] m g d
    capacity_nm: np.ndarray  # [n]
    vacuum_force_n: np.ndarray  # [n]


def suction_grasp(
    poly: Polyomino,
    mass: MassModel,
    point_m: np.ndarray,
    vacuum_pa: np.ndarray,
    *,
    cup_radius_m: float,
    lip_factor: float,
    gravity: float,
) -> SuctionResult:
    """Seal when the cup's disk lies on the object; hold while m g d <= k (F_vac - m g) r."""
    sealed = poly.distance_inside_m(point_m) >= cup_radius_m
    offset = mass.com_m[None, :] - point_m
    d = np.linalg.norm(offset, axis=1)
    weight = mass.mass_kg * gravity
    f_vac = np.asarray(vacuum_pa) * np.pi * cup_radius_m**2
    capacity = lip_factor * np.maximum(f_vac - weight, 0.0) * cup_radius_m
    peel = weight * d
    mode = np.where(~sealed, MODE_NO_SEAL, np.where(peel > capacity, MODE_PEEL, MODE_STABLE))
    return SuctionResult(
        mode=mode.astype(np.int64),
        lever_arm_m=d,
        com_offset_m=offset,
        peel_moment_nm=peel,
        capacity_nm=capacity,
        vacuum_force_n=f_vac,
    )
