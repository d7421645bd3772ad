"""Simulator physics against values computed by hand (DESIGN section 5, issue 3)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from vtdata.errors import VtError
from vtdata.sim import Simulator
from vtdata.sim import grasp as G
from vtdata.sim import push as P
from vtdata.sim.profiles import SIM_VTGP, SIM_YCBUSR, ConfigSpec
from vtdata.sim.push import contact_twist
from vtdata.sim.simulator import TrialNoise

G0 = 9.81
S = 0.0318  # DUPLO pitch [m]
M_BRICK = 0.0066
M_WEIGHT = 0.138
M_PX = 0.0025  # sim-vtgp camera [m/px]
CENTRE = np.array([44.0, 44.0, 0.0])  # pose: object frame = image frame, centred


def _sim() -> Simulator:
    """sim-vtgp plus a uniform stick, so that symmetric cases exist."""
    extra = (ConfigSpec("I/uniform", "I", ()),)
    return Simulator(dataclasses.replace(SIM_VTGP, configs=SIM_VTGP.configs + extra))


def _px(x_m: float, y_m: float) -> np.ndarray:
    """Object-frame metres -> image px at the CENTRE pose."""
    return CENTRE[:2] + np.array([x_m, y_m]) / M_PX


def _try(sim: Simulator, config: str, action: int, point_px, angle, noise=None):
    c = sim.config_names.index(config)
    noise = TrialNoise.zeros(1) if noise is None else noise
    return sim.try_batch(
        c, action, CENTRE[None], np.asarray(point_px, float)[None], np.array([angle]), noise
    )


def _rect_mean_distance_numeric(w: float, h: float, n: int = 800) -> float:
    """Mean |r| over a w x h rectangle about its centre, by the midpoint rule."""
    xs = (np.arange(n) + 0.5) / n * w - w / 2
    ys = (np.arange(n) + 0.5) / n * h - h / 2
    return float(np.hypot(xs[:, None], ys[None, :]).mean())


# ------------------------------------------------------------------------------------------
# Pushing


def test_uniform_stick_pushed_through_its_com_translates_without_rotation():
    sim = _sim()
    # the stick lies along x; its top face is at y = -S/2; push straight down (+y) at x = 0
    b = _try(sim, "I/uniform", 1, _px(0.0, -S / 2), math.pi / 2)
    assert abs(b.info["rotation_rad"][0]) < 1e-12
    assert b.info["travel_m"][0] == pytest.approx(0.040, abs=1e-9)  # sticks: moves with d
    assert b.outcome[0] == 1  # translate
    # quasi-static sliding needs f = f_max = mu_s m g, felt by the tool as -f along its x axis
    mu_s = 0.5 * (0.25 + 0.40)
    f = mu_s * 5 * M_BRICK * G0
    assert b.ft[0, 0] == pytest.approx(-f, rel=1e-4)
    assert b.ft[0, 1] == pytest.approx(0.0, abs=1e-7)
    # the load acts 0.20 m below the sensor: T = r x F = (-L Fy, L Fx, 0)
    assert b.ft[0, 4] == pytest.approx(0.20 * -f, rel=1e-4)


def test_a_unit_force_that_cannot_advance_the_contact_moves_nothing():
    """Where the contact force's unit solution gives the contact point no speed into the face
    (n . B f <= 0: a pusher leaving a jammed face, mu 1e6, with a long lever arm), the twist is
    zero and finite, not the division by that speed (which was inf at 0, and became the NaN
    readings of a rollout once multiplied by the lost contact)."""
    one = lambda v: np.array([v], dtype=float)  # noqa: E731
    cx, cy, rho2 = 0.01, 0.05, 1e-4
    wx, wy, om, fx, fy, _ = P._twist(
        one(cx), one(cy), one(0.0), one(1.0), one(1.0), one(-0.1), one(rho2), one(1e6)
    )
    kx, ky = -cy, cx
    kf = (kx * fx + ky * fy) / rho2
    pace = fy + ky * kf  # n . B f with n = (0, 1)
    assert pace[0] < 0
    assert (wx[0], wy[0], om[0]) == (0.0, 0.0, 0.0)
    # A push into the face still moves the object, by the same formula as before.
    wx, wy, om, *_ = P._twist(
        one(cx), one(cy), one(0.0), one(1.0), one(1.0), one(0.1), one(rho2), one(1e6)
    )
    assert np.isfinite([wx[0], wy[0], om[0]]).all() and om[0] != 0.0


@pytest.mark.parametrize("a_m", [0.03, 0.06])
def test_off_centre_push_rotates_the_way_the_voting_theorem_says(a_m):
    sim = _sim()
    mu_c = 0.5 * (0.30 + 0.70)
    h = S / 2
    c = np.array([a_m, -h])  # contact on the top face, relative to the CoM
    v = np.array([0.0, 1.0])  # push direction, also the inward normal
    t = np.array([-1.0, 0.0])
    votes = [c[0] * u[1] - c[1] * u[0] for u in (v, v + mu_c * t, v - mu_c * t)]
    expected = np.sign(sum(np.sign(votes)))  # majority of the three moment signs
    assert expected > 0  # all three rays pass to the left of the CoM -> positive = cw in image
    for side in (1.0, -1.0):
        b = _try(sim, "I/uniform", 1, _px(side * a_m, -h), math.pi / 2)
        assert np.sign(b.info["rotation_rad"][0]) == side * expected
        assert abs(b.info["rotation_rad"][0]) > math.radians(5)
    # far out the CoM hardly moves: the paper's rotation label, cw on the right, ccw on the left
    if a_m == 0.06:
        right = _try(sim, "I/uniform", 1, _px(a_m, -h), math.pi / 2)
        left = _try(sim, "I/uniform", 1, _px(-a_m, -h), math.pi / 2)
        assert right.outcome[0] == 2 and left.outcome[0] == 3


def test_sticking_push_rotation_rate_matches_the_hand_formula():
    # Perpendicular push at (a, -h) on a uniform L x W rectangle, sticking: with
    # H = diag(1, 1, 1/rho^2), f = (f_x, 1), V = (f_x, 1, (a + h f_x) / rho^2), and v_c || (0, 1)
    # gives f_x = -h a / (rho^2 + h^2), omega per unit push = a / (rho^2 + h^2 + a^2).
    length, width = 5 * S, S
    rho = _rect_mean_distance_numeric(length, width)  # m_max / f_max for uniform pressure
    a, h = 0.05, width / 2
    twist, f, stick = contact_twist(
        np.array([[a, -h]]),
        np.array([[0.0, 1.0]]),
        np.array([[0.0, 1.0]]),
        np.array([rho]),
        np.array([1.0]),
    )
    assert stick[0]
    assert f[0, 0] == pytest.approx(-h * a / (rho**2 + h**2), rel=1e-9)
    assert twist[0, 2] == pytest.approx(a / (rho**2 + h**2 + a**2), rel=1e-9)
    # with a low pusher friction the same push slides: the force sits on the cone edge
    _, f_slide, stick_lo = contact_twist(
        np.array([[a, -h]]),
        np.array([[0.0, 1.0]]),
        np.array([[0.0, 1.0]]),
        np.array([rho]),
        np.array([0.1]),
    )
    assert not stick_lo[0]
    assert f_slide[0] == pytest.approx([-0.1, 1.0])  # the side the stick force leans to


# ------------------------------------------------------------------------------------------
# Two-finger grasps


def _pad_torsion_radius() -> float:
    """Pad patch: 18.8 mm wide (XR1944) x (19.2 mm brick - 8 mm clearance) high."""
    return _rect_mean_distance_numeric(0.0188, 0.0192 - 0.008)


def test_stable_grasp_ft_torque_equals_m_g_d():
    sim = _sim()
    mass = 5 * M_BRICK + 2 * M_WEIGHT  # I/w0+4: both ends weighted, CoM at the centre
    d = 0.015
    # close across the stick (image y) at x = d: tool x = +y, tool y = -x, CoM at +d on tool y
    point = _px(d, 0.0)
    b = _try(sim, "I/w0+4", 0, point, math.pi / 2)
    assert b.outcome[0] == 1
    assert b.ft[0, 2] == pytest.approx(mass * G0, rel=1e-5)  # Fz: the weight
    assert b.ft[0, 3] == pytest.approx(mass * G0 * d, rel=1e-4)  # Tx = m g d
    assert b.ft[0, 4] == pytest.approx(0.0, abs=1e-6)  # CoM on the tool's closing line
    # with the FT 300's noise, the mean of 200 readings is m g d within 4 sd / sqrt(n)
    rng = np.random.default_rng(3)
    noise = TrialNoise.concat([TrialNoise.draw(rng) for _ in range(200)])
    noise = dataclasses.replace(noise, uniform=np.full((200, 4), 0.5))
    c = sim.config_names.index("I/w0+4")
    nb = sim.try_batch(
        c,
        0,
        np.repeat(CENTRE[None], 200, 0),
        np.repeat(point[None], 200, 0),
        np.full(200, math.pi / 2),
        noise,
    )
    assert (nb.outcome == 1).all()
    tx = nb.ft[:, 3].astype(np.float64)
    assert abs(tx.mean() - mass * G0 * d) < 4 * 0.004 / math.sqrt(200)
    assert 0.5 * 0.004 < tx.std() < 2 * 0.004


def test_heavy_stick_holds_at_its_com_and_slips_at_its_end():
    sim = _sim()
    mass = 5 * M_BRICK + M_WEIGHT  # I/w0: 138 g in cell 0, centred at x = -2 S
    com_x = M_WEIGHT * (-2 * S) / mass
    mu, grip = 0.5 * (0.28 + 0.42), 0.5 * (20.0 + 22.0)  # TrialNoise.zeros: mid-range
    r_tau = _pad_torsion_radius()
    weight = mass * G0

    def load(d: float) -> float:  # DESIGN 5, per finger
        return (weight / 2 / (mu * grip)) ** 2 + (weight * d / 2 / (mu * grip * r_tau)) ** 2

    end_x = 2.5 * S - 0.0188 / 2  # the far end, pad still fully on the stick
    assert load(0.0) < 1 < load(end_x - com_x)
    at_com = _try(sim, "I/w0", 0, _px(com_x, 0.0), math.pi / 2)
    at_end = _try(sim, "I/w0", 0, _px(end_x, 0.0), math.pi / 2)
    assert at_com.outcome[0] == 1
    assert at_end.outcome[0] == 0 and at_end.info["mode"][0] == G.MODE_TORSION
    assert at_end.info["load_a"][0] == pytest.approx(load(end_x - com_x), rel=1e-3)
    # slipping, the stick pivots onto the table, which takes part of the weight
    assert 0 < at_end.ft[0, 2] < weight


def test_grasp_along_a_stick_does_not_fit_the_85_mm_stroke():
    sim = _sim()
    b = _try(sim, "i/w1", 0, _px(0.0, 0.0), 0.0)  # i is 3 x 31.8 = 95.4 mm long
    assert b.outcome[0] == 0 and b.info["mode"][0] == G.MODE_STROKE
    assert b.ft[0, 2] == pytest.approx(-5.0)  # the finger lands on it and the arm stops
    across = _try(sim, "i/w1", 0, _px(0.0, 0.0), math.pi / 2)
    assert across.outcome[0] == 1


def test_tactile_frames_show_the_grip_then_the_weight():
    sim = _sim()
    b = _try(sim, "I/w0+4", 0, _px(0.0, 0.0), math.pi / 2)
    tac = b.tactile[0].reshape(3, 16, 3)
    mass = 5 * M_BRICK + 2 * M_WEIGHT
    # contact frame: normal load only; the coupling leaks a few % of it into shear
    z = tac[0, :, 2].sum()
    assert 0.75 * 21.0 < z < 21.0  # grip force, less what the blur spreads off the pad
    assert abs(tac[0, :, 1].sum()) < 0.1 * z
    # mid frame: half the weight pulls the pad down (+y), within the coupling and blur
    dy = tac[1, :, 1].sum() - tac[0, :, 1].sum()
    assert dy == pytest.approx(0.5 * mass * G0, rel=0.2)
    # the patch sits on the pad's lower rows (brick top 19.2 mm, pad from 8 to 26.8 mm)
    rows = tac[0, :, 2].reshape(4, 4).sum(1)
    assert rows[0] < 0.1 * rows[3]


# ------------------------------------------------------------------------------------------
# Suction


def test_suction_seal_and_peel_moment():
    sim = Simulator(SIM_YCBUSR)
    m_px = 0.0035
    cell, m_cube = 0.05, 0.034

    def at(config: str, x: float, y: float):
        c = sim.config_names.index(config)
        pt = CENTRE[:2] + np.array([x, y]) / m_px
        return sim.try_batch(c, 0, CENTRE[None], pt[None], np.zeros(1), TrialNoise.zeros(1))

    # square 2x2 cubes, uniform: the cup in the middle seals and holds, F/T sees the weight
    b = at("square/uniform", 0.0, 0.0)
    assert b.outcome[0] == 1 and b.ft[0, 2] == pytest.approx(4 * m_cube * G0, rel=1e-5)
    # a 20 mm cup 5 mm from the edge hangs over it: no seal
    edge = at("square/uniform", cell - 0.005, 0.0)
    assert edge.outcome[0] == 0 and edge.info["mode"][0] == G.MODE_NO_SEAL
    # the peel moment m g d against k (F_vac - m g) r, by hand (uniforms 0.5: 72.5 kPa)
    mass = 4 * m_cube + 2 * 0.100  # square/w0+1: weights in the two upper cells
    com = np.array([0.0, -0.100 * cell / 2 * 2 / mass])
    f_vac = 72.5e3 * math.pi * 0.010**2
    capacity = 0.9 * (f_vac - mass * G0) * 0.010
    for x, y, holds in ((0.0, -0.03, True), (0.035, 0.035, False)):
        d = math.hypot(x - com[0], y - com[1])
        b = at("square/w0+1", x, y)
        assert b.info["peel_moment_nm"][0] == pytest.approx(mass * G0 * d, rel=1e-6)
        assert b.info["capacity_nm"][0] == pytest.approx(capacity, rel=1e-9)
        assert (mass * G0 * d <= capacity) == holds
        assert b.outcome[0] == int(holds)


def test_push_is_refused_where_the_profile_has_no_pusher():
    sim = Simulator(SIM_YCBUSR)
    with pytest.raises(VtError, match="cannot try action 1"):
        sim.try_action("square/uniform", CENTRE, 1, CENTRE[:2], 0.0, np.random.default_rng(0))
