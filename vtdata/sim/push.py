"""Quasi-static planar pushing with an ellipsoidal limit surface and a point pusher.

Limit surface (Lee & Cutkosky 1991; Lynch, Maekawa & Tanie 1992), about the centre of mass,
which is also the centre of pressure under gravity:

    w^T H w = 1,   H = diag(1/f_max^2, 1/f_max^2, 1/m_max^2),
    f_max = mu_s m g,   m_max = mu_s g sum_k (m_k / A_k) ∫_cell_k |r - r_com| dA,

for a wrench w = (f_x, f_y, tau) [N, N, N·m] applied to the object. The object's twist
V = (v_x, v_y, omega) is normal to the surface: V ∝ H w.

Point pusher (Mason 1986; Lynch et al. 1992): a contact at c (object frame, relative to the
CoM) with inward normal n, friction mu_c, and pusher velocity v_p. With J = [[1, 0, -c_y],
[0, 1, c_x]], the contact point's velocity for a contact force f is v_c = B f, B = J H J^T.
Sticking when f = B^-1 v_p lies in the friction cone (the motion-cone rule); otherwise the force
lies on the cone edge the pusher slides towards, f = n ± mu_c t, scaled so that v_c . n = v_p . n.
The motion does not depend on mu_s (it scales H uniformly); the force does.

The push is integrated over its distance d in the world (image) frame. The contact point slides
along the face; past an outer corner the pusher slips off (the object stops), at an inner corner
it jams and sticks. Labels follow the paper (section II, beta rule): translate when the rotation
stays under a tolerance and the CoM travels at least beta d; cw/ccw when it rotates and the CoM
travels less than beta d; mixed otherwise (including a push that never moves the object).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vtdata.sim.objects import MassModel, Polyomino

OUTCOME_MIXED, OUTCOME_TRANSLATE, OUTCOME_CW, OUTCOME_CCW = 0, 1, 2, 3


def _corner_integral(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """F(a, b) = ∫_0^a ∫_0^b sqrt(x^2 + y^2) dy dx for a, b >= 0 [m^3]:
    (2 a b d + a^3 ln((b + d)/a) + b^3 ln((a + d)/b)) / 6 with d = sqrt(a^2 + b^2)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ok = (a > 0) & (b > 0)  # F vanishes on the axes
    a1 = np.where(ok, a, 1.0)
    b1 = np.where(ok, b, 1.0)
    d = np.hypot(a1, b1)
    logs = a1**3 * _log_ratio(b1 + d, a1) + b1**3 * _log_ratio(a1 + d, b1)
    value = (2.0 * a1 * b1 * d + logs) / 6
    return np.where(ok, value, 0.0)


def _log_ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """ln(num / den) for num, den > 0; where the quotient overflows (den subnormal, as a corner
    a hair from the axis), ln(num) - ln(den), so that den^3 ln(num / den) is 0, not 0 * inf."""
    with np.errstate(over="ignore"):
        ratio = np.log(num / den)
    return np.where(np.isfinite(ratio), ratio, np.log(num) - np.log(den))


def _signed_corner(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """∫_0^x ∫_0^y |r| dy dx for signed x, y (the integrand is even in both)."""
    return np.sign(x) * np.sign(y) * _corner_integral(np.abs(x), np.abs(y))


def rectangle_distance_integral(lo: np.ndarray, hi: np.ndarray, q: np.ndarray) -> np.ndarray:
    """∫_rect |r - q| dA over the axis-aligned rectangles [lo, hi] [..., 2] about points q
    [..., 2], in m^3 (closed form, exact)."""
    x0 = lo[..., 0] - q[..., 0]
    x1 = hi[..., 0] - q[..., 0]
    y0 = lo[..., 1] - q[..., 1]
    y1 = hi[..., 1] - q[..., 1]
    return (
        _signed_corner(x1, y1)
        - _signed_corner(x0, y1)
        - _signed_corner(x1, y0)
        + _signed_corner(x0, y0)
    )


def mean_distance_rectangle_m(width_m: np.ndarray, height_m: np.ndarray) -> np.ndarray:
    """Mean distance of a width x height rectangle's points from its centre [m]
    (0.3826 x the side for a square). Zero for an empty rectangle."""
    w = np.asarray(width_m, dtype=np.float64)
    h = np.asarray(height_m, dtype=np.float64)
    area = w * h
    with np.errstate(divide="ignore", invalid="ignore"):
        r = 4.0 * _corner_integral(w / 2, h / 2) / np.where(area > 0, area, 1.0)
    return np.where(area > 0, r, 0.0)


@dataclass(frozen=True)
class LimitSurface:
    """Ellipsoidal limit surface of one object on the table: f_max [N], m_max [N·m]."""

    f_max_n: float
    m_max_nm: float

    @property
    def rho_m(self) -> float:
        """m_max / f_max: the friction 'radius of gyration' [m], independent of mu_s."""
        return self.m_max_nm / self.f_max_n


def limit_surface(
    poly: Polyomino, mass: MassModel, mu_table: float, gravity: float
) -> LimitSurface:
    """f_max = mu m g; m_max = mu g sum_k (m_k / s^2) ∫_cell_k |r - r_com| dA."""
    integrals = rectangle_distance_integral(poly.lo_m, poly.hi_m, mass.com_m[None, :])
    m_max = mu_table * gravity * float((mass.cell_mass_kg / poly.cell_size_m**2 * integrals).sum())
    return LimitSurface(f_max_n=mu_table * mass.mass_kg * gravity, m_max_nm=m_max)


def _twist(
    cx: np.ndarray,
    cy: np.ndarray,
    nx: np.ndarray,
    ny: np.ndarray,
    vx: np.ndarray,
    vy: np.ndarray,
    rho2: np.ndarray,
    mu: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """:func:`contact_twist` on components [n]: (v_x, v_y, omega, f_x, f_y, sticking)."""
    # B = J H J^T with H = diag(1, 1, 1/rho^2): B = I + k k^T / rho^2, k = (-c_y, c_x);
    # Sherman-Morrison: B^-1 = I - k k^T / (rho^2 + |k|^2)
    kx, ky = -cy, cx
    g = (kx * vx + ky * vy) / (rho2 + kx * kx + ky * ky)
    fsx, fsy = vx - kx * g, vy - ky * g
    tnx, tny = -ny, nx
    fn = fsx * nx + fsy * ny
    ft = fsx * tnx + fsy * tny
    sticking = (fn > 0) & (np.abs(ft) <= mu * fn)
    side_mu = np.sign(ft) * mu
    safe_fn = np.where(fn > 0, fn, 1.0)
    fx = np.where(sticking, fsx / safe_fn, nx + side_mu * tnx)
    fy = np.where(sticking, fsy / safe_fn, ny + side_mu * tny)
    omega = (cx * fy - cy * fx) / rho2
    kf = (kx * fx + ky * fy) / rho2
    vcx, vcy = fx + kx * kf, fy + ky * kf  # B f, the contact point's velocity
    # scale so that the contact point keeps pace with the pusher along the normal; where the
    # unit force would not move the contact point into the face at all (n . B f <= 0, a sliding
    # mode with a long lever arm and high friction) the push does not move the object
    pace = vcx * nx + vcy * ny
    moves = pace > 1e-9
    scale = np.where(moves, (vx * nx + vy * ny) / np.where(moves, pace, 1.0), 0.0)
    return fx * scale, fy * scale, omega * scale, fx, fy, sticking


def contact_twist(
    c: np.ndarray,
    n: np.ndarray,
    v_p: np.ndarray,
    rho_m: np.ndarray,
    mu_c: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Object twist for a point push, per unit pusher displacement, object frame.

    c [n, 2] contact point relative to the CoM, n [n, 2] inward unit normal, v_p [n, 2] unit
    pusher direction (v_p . n > 0), rho_m [n] = m_max / f_max, mu_c [n] pusher friction.
    H is used up to scale as diag(1, 1, 1/rho^2). Returns (twist [n, 3] = (v_x, v_y, omega) in
    m/m and rad/m, contact force direction [n, 2] (on the object, unit normal component),
    sticking [n] bool).
    """
    c = np.asarray(c, dtype=np.float64)
    n = np.asarray(n, dtype=np.float64)
    v = np.asarray(v_p, dtype=np.float64)
    rho2 = np.asarray(rho_m, dtype=np.float64) ** 2
    tx, ty, w, fx, fy, stick = _twist(
        c[:, 0], c[:, 1], n[:, 0], n[:, 1], v[:, 0], v[:, 1], rho2, np.asarray(mu_c, np.float64)
    )
    return np.stack([tx, ty, w], axis=1), np.stack([fx, fy], axis=1), stick


@dataclass(frozen=True, eq=False)
class PushResult:
    """A batch of integrated pushes (world = image frame, metres)."""

    rotation_rad: np.ndarray  # [n] total rotation (positive = clockwise in the image)
    travel_m: np.ndarray  # [n] CoM displacement
    com_end_m: np.ndarray  # [n, 2] final CoM, world
    theta_end_rad: np.ndarray  # [n]
    force_n: np.ndarray  # [n, 3, 2] contact force on the object at contact/mid/end, world
    contact: np.ndarray  # [n, 3] bool: in contact at contact/mid/end
    sliding: np.ndarray  # [n, 3] bool: sliding at contact/mid/end
    slip_m: np.ndarray  # [n] how far the contact slid along the face
    touched: np.ndarray  # [n] bool: the pusher reached the object


def simulate_push(
    poly: Polyomino,
    mass: MassModel,
    lsurf_rho_m: float,
    f_max_n: np.ndarray,
    com0_w: np.ndarray,
    theta0: np.ndarray,
    face: np.ndarray,
    along0_m: np.ndarray,
    direction_w: np.ndarray,
    mu_c: np.ndarray,
    distance_m: np.ndarray,
    n_steps: int,
) -> PushResult:
    """Integrate a batch of pushes of one object/configuration over ``distance_m``.

    com0_w [n, 2] CoM in the world (image frame, metres), theta0 [n] orientation, face [n] the
    contacted face (-1 = the pusher misses), along0_m [n] contact position along that face,
    direction_w [n, 2] unit push direction (world), mu_c [n], f_max_n [n] = mu_s m g,
    distance_m [n] how far the pusher travels after touching. Explicit midpoint integration in
    ``n_steps`` equal steps of the pusher.
    """
    nb = com0_w.shape[0]
    fc = poly.faces
    touched = face >= 0
    fi = np.where(touched, face, 0)
    start = fc.start[fi] - mass.com_m  # face geometry relative to the CoM, object frame
    sx, sy = start[:, 0], start[:, 1]
    tx, ty = fc.tangent[fi, 0], fc.tangent[fi, 1]
    nx, ny = fc.inward[fi, 0], fc.inward[fi, 1]
    length = fc.length[fi]
    conc_s = fc.concave_start[fi]
    conc_e = fc.concave_end[fi]
    rho2 = np.full(nb, float(lsurf_rho_m) ** 2)
    dx, dy = direction_w[:, 0].astype(np.float64), direction_w[:, 1].astype(np.float64)

    com_x = com0_w[:, 0].astype(np.float64).copy()
    com_y = com0_w[:, 1].astype(np.float64).copy()
    theta = theta0.astype(np.float64).copy()
    along = along0_m.astype(np.float64).copy()
    in_contact = touched.copy()
    jammed = np.zeros(nb, dtype=bool)
    ds = np.asarray(distance_m, dtype=np.float64) / n_steps
    frame_steps = (0, n_steps // 2, n_steps - 1)
    force = np.zeros((nb, 3, 2))
    contact_at = np.zeros((nb, 3), dtype=bool)
    sliding_at = np.zeros((nb, 3), dtype=bool)
    slip = np.zeros(nb)
    mu_jam = np.where(jammed, 1e6, mu_c)

    def rates(th: np.ndarray, al: np.ndarray) -> tuple[np.ndarray, ...]:
        c, s = np.cos(th), np.sin(th)
        cx, cy = sx + al * tx, sy + al * ty
        vx, vy = c * dx + s * dy, -s * dx + c * dy  # pusher direction, object frame
        wx, wy, om, fx, fy, stick = _twist(cx, cy, nx, ny, vx, vy, rho2, mu_jam)
        # the contact is lost when the pusher no longer moves into the face
        active = in_contact & (vx * nx + vy * ny > 1e-9)
        wx, wy, om = (np.where(active, w, 0.0) for w in (wx, wy, om))
        # the pusher's slip along the face, relative to the object, per unit push
        slide = ((vx - wx + om * cy) * tx + (vy - wy - om * cx) * ty) * (active & ~stick)
        return c * wx - s * wy, s * wx + c * wy, om, slide, fx, fy, cx, cy, stick, active

    for step in range(n_steps):
        vwx, vwy, om, slide, fx, fy, cx, cy, stick, active = rates(theta, along)
        if step in frame_steps:
            j = frame_steps.index(step)
            # force on the limit surface: w^T H w = 1 with H = diag(1/f^2, 1/f^2, 1/m^2)
            tau = cx * fy - cy * fx
            scale = f_max_n / np.sqrt(fx * fx + fy * fy + tau * tau / rho2) * active
            c, s = np.cos(theta), np.sin(theta)
            force[:, j, 0] = (c * fx - s * fy) * scale
            force[:, j, 1] = (s * fx + c * fy) * scale
            contact_at[:, j] = active
            sliding_at[:, j] = active & ~stick
        half = 0.5 * ds
        vwx, vwy, om, slide, *_ = rates(theta + half * om, along + half * slide)
        com_x += ds * vwx
        com_y += ds * vwy
        theta += ds * om
        new_along = along + ds * slide
        slip += np.abs(ds * slide)
        off_lo = new_along < 0.0
        off_hi = new_along > length
        # outer corner: the pusher slides off; inner corner: it jams and sticks there
        lost = (off_lo & ~conc_s) | (off_hi & ~conc_e)
        jam = (off_lo & conc_s) | (off_hi & conc_e)
        in_contact &= ~lost
        if jam.any():
            jammed |= jam
            mu_jam = np.where(jammed, 1e6, mu_c)
        along = np.clip(new_along, 0.0, length)

    com = np.stack([com_x, com_y], axis=1)
    return PushResult(
        rotation_rad=theta - theta0,
        travel_m=np.linalg.norm(com - com0_w, axis=1),
        com_end_m=com,
        theta_end_rad=theta,
        force_n=force,
        contact=contact_at,
        sliding=sliding_at,
        slip_m=slip,
        touched=touched,
    )


def push_outcome(
    rotation_rad: np.ndarray,
    travel_m: np.ndarray,
    distance_m: float | np.ndarray,
    rotation_tol_rad: float,
    beta: float,
) -> np.ndarray:
    """Paper section II (beta rule) for pushes of distance d = ``distance_m``, int8 [n]:
    1 translate (|rotation| < tol and the CoM travels >= beta d), 2 cw / 3 ccw (|rotation| >=
    tol and the CoM travels < beta d; positive rotation is clockwise in the image), 0 mixed
    otherwise."""
    rot = np.asarray(rotation_rad)
    travel = np.asarray(travel_m)
    small_rot = np.abs(rot) < rotation_tol_rad
    far = travel >= beta * distance_m
    out = np.full(rot.shape, OUTCOME_MIXED, dtype=np.int8)
    out[small_rot & far] = OUTCOME_TRANSLATE
    rotating = ~small_rot & ~far
    out[rotating & (rot > 0)] = OUTCOME_CW
    out[rotating & (rot < 0)] = OUTCOME_CCW
    return out
