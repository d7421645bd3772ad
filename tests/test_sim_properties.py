"""Property tests of the simulator's geometry and mechanics over random polyominoes."""

from __future__ import annotations

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from vtdata.sim import grasp as G
from vtdata.sim.objects import (
    build_polyomino,
    mass_model,
    ray_first_contact,
    sample_area_points,
    sample_boundary_points,
)
from vtdata.sim.profiles import DUPLO_2X2, ObjectSpec
from vtdata.sim.push import (
    contact_twist,
    limit_surface,
    rectangle_distance_integral,
    simulate_push,
)

UNIT = st.floats(0.0, 1.0, exclude_max=True)  # what Generator.random() returns
SQUARE_MEAN = (np.sqrt(2) + np.log(1 + np.sqrt(2))) / 6  # mean |r| over a unit square / side


@st.composite
def polyominoes(draw, max_cells: int = 7):
    """A random edge-connected set of cells grown from (0, 0), shifted to non-negative."""
    n = draw(st.integers(1, max_cells))
    cells = [(0, 0)]
    while len(cells) < n:
        base = cells[draw(st.integers(0, len(cells) - 1))]
        dc, dr = draw(st.sampled_from([(1, 0), (-1, 0), (0, 1), (0, -1)]))
        new = (base[0] + dc, base[1] + dr)
        if new not in cells:
            cells.append(new)
    c0 = min(c for c, _ in cells)
    r0 = min(r for _, r in cells)
    spec = ObjectSpec("rand", tuple((c - c0, r - r0) for c, r in cells), (100, 100, 100))
    return build_polyomino(spec, DUPLO_2X2)


@st.composite
def weighted(draw):
    poly = draw(polyominoes())
    k = poly.n_cells
    cells = draw(st.lists(st.integers(0, k - 1), unique=True, max_size=k))
    w = draw(st.floats(0.0, 0.3))
    brick = draw(st.floats(0.001, 0.05))
    return poly, mass_model(poly, brick, tuple(cells), w), brick, w, len(cells)


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """Monotone chain, counter-clockwise in a y-up sense, without collinear points."""
    pts = sorted(map(tuple, np.round(points, 12)))
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


@settings(max_examples=60, deadline=None)
@given(weighted())
def test_mass_is_conserved_and_the_com_lies_in_the_hull(case):
    poly, mass, brick, w, n_w = case
    assert np.isclose(mass.mass_kg, poly.n_cells * brick + n_w * w, rtol=1e-12)
    assert np.isclose(mass.cell_mass_kg.sum(), mass.mass_kg, rtol=1e-12)
    hull = _convex_hull(poly.centres_m)
    if len(hull) >= 3:
        edges = np.roll(hull, -1, axis=0) - hull
        rel = mass.com_m - hull
        assert (edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0] >= -1e-12).all()
    # the CoM of a uniform object is its visual centre (the object frame's origin)
    uniform = mass_model(poly, brick, (), w)
    assert np.allclose(uniform.com_m, 0.0, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-0.05, 0.05),
    st.floats(-0.05, 0.05),
    st.floats(0.001, 0.06),
    st.floats(0.001, 0.06),
    st.floats(-0.08, 0.08),
    st.floats(-0.08, 0.08),
)
@example(0.0, 0.0, 0.03125, 0.03125, 0.0, 2.225073858507e-311)  # a subnormal offset: was NaN
def test_rectangle_distance_integral_matches_quadrature(x0, y0, w, h, qx, qy):
    lo = np.array([x0, y0])
    hi = lo + np.array([w, h])
    exact = rectangle_distance_integral(lo[None], hi[None], np.array([[qx, qy]]))[0]
    n = 300
    xs = x0 + (np.arange(n) + 0.5) / n * w
    ys = y0 + (np.arange(n) + 0.5) / n * h
    numeric = np.hypot(xs[:, None] - qx, ys[None, :] - qy).mean() * w * h
    assert np.isclose(exact, numeric, rtol=2e-3, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(weighted(), st.floats(0.1, 1.0))
def test_limit_surface_moment_is_bounded_cell_by_cell(case, mu):
    poly, mass, *_ = case
    if mass.mass_kg <= 0:
        return
    ls = limit_surface(poly, mass, mu, 9.81)
    assert np.isclose(ls.f_max_n, mu * mass.mass_kg * 9.81)
    s = poly.cell_size_m
    dist = np.linalg.norm(poly.centres_m - mass.com_m, axis=1)
    # the mean distance from a square is smallest about its centre (0.3826 s) and is at least
    # the distance to the centre (Jensen); it is at most that distance plus 0.3826 s
    lower = np.maximum(dist, SQUARE_MEAN * s)
    upper = dist + SQUARE_MEAN * s
    share = mass.cell_mass_kg * mu * 9.81
    assert (share * lower).sum() * (1 - 1e-9) <= ls.m_max_nm <= (share * upper).sum() * (1 + 1e-9)
    # rho = m_max / f_max does not depend on the friction coefficient
    assert np.isclose(limit_surface(poly, mass, 0.5 * mu, 9.81).rho_m, ls.rho_m, rtol=1e-12)


@settings(max_examples=80, deadline=None)
@given(
    st.floats(-0.08, 0.08),
    st.floats(-0.08, -0.001),
    st.floats(-1.2, 1.2),
    st.floats(0.01, 0.08),
    st.floats(0.05, 1.5),
)
def test_point_push_twist_obeys_the_motion_cone(cx, cy, push_angle, rho, mu):
    n = np.array([[0.0, 1.0]])
    c = np.array([[cx, cy]])
    v = np.array([[np.sin(push_angle), np.cos(push_angle)]])  # into the face: v . n > 0
    twist, f, stick = contact_twist(c, n, v, np.array([rho]), np.array([mu]))
    tw, fx = twist[0], f[0]
    # normality: V is parallel to H w with H = diag(1, 1, 1/rho^2)
    w = np.array([fx[0], fx[1], c[0, 0] * fx[1] - c[0, 1] * fx[0]])
    hw = w * np.array([1.0, 1.0, 1.0 / rho**2])
    assert np.allclose(np.cross(tw, hw), 0.0, atol=1e-9 * max(1.0, np.abs(hw).max() ** 2))
    v_c = tw[:2] + tw[2] * np.array([-c[0, 1], c[0, 0]])
    assert np.isclose(v_c @ n[0], v[0] @ n[0])  # the contact keeps pace along the normal
    tangential = abs(fx[0]) / fx[1]
    if stick[0]:
        assert np.allclose(v_c, v[0], atol=1e-9)  # sticking: moves with the pusher
        assert tangential <= mu + 1e-9
    else:
        assert np.isclose(tangential, mu)  # sliding: the force is on the cone's edge
        assert np.sign(fx[0]) == np.sign(v[0, 0] - v_c[0]) or np.isclose(v[0, 0], v_c[0])


@settings(max_examples=40, deadline=None)
@given(polyominoes(), UNIT, st.floats(0.1, 0.9), st.floats(-0.6, 0.6))
def test_push_motion_does_not_depend_on_table_friction(poly, u, mu_c, jitter):
    mass = mass_model(poly, 0.0066, (0,), 0.138)
    p, inward = sample_boundary_points(poly, np.array([u]))
    cj, sj = np.cos(jitter), np.sin(jitter)
    d = np.array([[cj * inward[0, 0] - sj * inward[0, 1], sj * inward[0, 0] + cj * inward[0, 1]]])
    start = p - 0.01 * d
    _, face, along = ray_first_contact(poly, start, d)
    if face[0] < 0 or poly.cell_at(start)[0] >= 0:
        return
    rho = limit_surface(poly, mass, 1.0, 9.81).rho_m
    runs = [
        simulate_push(
            poly,
            mass,
            rho,
            np.array([f]),
            mass.com_m[None],
            np.zeros(1),
            face,
            along,
            d,
            np.array([mu_c]),
            np.array([0.04]),
            40,
        )
        for f in (0.2, 2.0)
    ]
    assert np.allclose(runs[0].rotation_rad, runs[1].rotation_rad, atol=1e-12)
    assert np.allclose(runs[0].travel_m, runs[1].travel_m, atol=1e-12)
    assert np.allclose(runs[1].force_n, 10 * runs[0].force_n)
    # a pusher can only drive the object forwards: the CoM never moves against the push
    assert (runs[0].com_end_m - mass.com_m) @ d[0] >= -1e-12


@settings(max_examples=40, deadline=None)
@given(polyominoes(), UNIT, UNIT, UNIT, st.floats(-3.2, 3.2))
def test_strip_extent_matches_sampled_points(poly, u0, u1, u2, angle):
    point = sample_area_points(poly, np.array([[u0, u1, u2]]))
    axis = np.array([[np.cos(angle), np.sin(angle)]])
    half = 0.012
    s_lo, s_hi = G.strip_extent(poly, point, axis, half)
    # the clipped region's boundary: the squares' edges inside the strip and the strip's two
    # lines inside the object, sampled finely (the extremes of s lie on that boundary)
    g = np.linspace(0.0, 1.0, 2001)
    lo, size = poly.lo_m, poly.cell_size_m
    edges = [
        lo[:, None, :] + size * np.stack([g, np.zeros_like(g)], -1)[None],
        lo[:, None, :] + size * np.stack([g, np.ones_like(g)], -1)[None],
        lo[:, None, :] + size * np.stack([np.zeros_like(g), g], -1)[None],
        lo[:, None, :] + size * np.stack([np.ones_like(g), g], -1)[None],
    ]
    perp = np.array([-axis[0, 1], axis[0, 0]])
    along = np.linspace(-0.3, 0.3, 60001)
    lines = [point + along[:, None] * axis[0] + side * half * perp for side in (-1, 1)]
    on_lines = np.concatenate([ln[poly.cell_at(ln) >= 0] for ln in lines])
    pts = np.concatenate([e.reshape(-1, 2) for e in edges] + [on_lines])
    rel = pts - point
    s = rel @ axis[0]
    inside = np.abs(rel @ perp) <= half
    assert inside.any()  # the strip through a point on the object holds material
    tol = 2e-5
    assert abs(s[inside].min() - s_lo[0]) < tol
    assert abs(s[inside].max() - s_hi[0]) < tol


@settings(max_examples=40, deadline=None)
@given(st.floats(0.001, 0.1), st.floats(0.001, 0.2), st.floats(0.05, 0.6))
def test_soft_finger_load_grows_with_the_lever_arm(d1, extra, mu):
    # DESIGN 5: (f_t / (mu N))^2 + (tau / (mu N r_tau))^2 with tau = f_t d
    f_t, normal, r = np.array([0.5]), np.array([20.0]), np.array([0.005])
    a = G.soft_finger_load(f_t, f_t * d1, np.array([mu]), normal, r)
    b = G.soft_finger_load(f_t, f_t * (d1 + extra), np.array([mu]), normal, r)
    assert b > a
    # with no lever arm only the weight loads the contact: (f_t / (mu N))^2
    at_com = G.soft_finger_load(f_t, np.zeros(1), np.array([mu]), normal, r)
    assert np.isclose(at_com, (0.5 / (mu * 20.0)) ** 2)


@settings(max_examples=40, deadline=None)
@given(polyominoes(), UNIT, UNIT, UNIT)
def test_distance_inside_is_the_largest_disk_that_fits(poly, u0, u1, u2):
    p = sample_area_points(poly, np.array([[u0, u1, u2]]))[0]
    r = poly.distance_inside_m(p[None])[0]
    ang = np.linspace(0, 2 * np.pi, 256, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang)], 1)
    assert r <= 0.5 * poly.cell_size_m * np.sqrt(poly.n_cells)  # cannot exceed the object
    if r > 1e-9:  # (a point on the outline has r = 0 up to rounding)
        assert (poly.cell_at(p + 0.999 * r * ring) >= 0).all()  # a slightly smaller disk fits
    # and a slightly larger one pokes out (a corner of the outline, or a face). Where the
    # nearest outline point is a concave corner, the disk of radius r + eps pokes out only within
    # about eps / r rad of the corner's direction: the ring must be denser than that.
    eps = 1e-4
    n = max(256, int(np.ceil(8 * np.pi * r / eps)))
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang)], 1)
    assert (poly.cell_at(p + (r + eps) * ring) < 0).any()
