"""``bench/mass_rules.py``: the centre of mass read back from a lifted grasp's F/T and from the
sides of push lines, against the simulator's true CoM and a hand-computed moment."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from tests.bench_support import load_bench
from vtdata import schema as S
from vtdata.sim.grasp import MODE_STABLE
from vtdata.sim.simulate import simulate
from vtdata.sim.simulator import Simulator, TrialNoise


@pytest.mark.parametrize("profile", ["sim-ycbusr", "sim-vtgp"])
def test_a_lifted_grasp_measures_the_true_centre_of_mass(profile: str) -> None:
    mr = load_bench("mass_rules")
    ds = simulate(profile, seed=0, scale=0.05)
    sim = Simulator.from_dataset(ds)
    m_per_px = sim.profile.camera.m_per_px
    checked = 0
    for c in np.unique(ds.config):
        rows = np.flatnonzero((ds.config == c) & (ds.action == S.ACTION_GRASP))
        batch = sim.try_batch(
            int(c),
            S.ACTION_GRASP,
            ds.pose[rows],
            ds.point[rows],
            ds.angle[rows],
            TrialNoise.zeros(rows.size),
        )
        held = np.flatnonzero(batch.info["mode"] == MODE_STABLE)  # the weight hangs free
        fake = SimpleNamespace(
            ft=batch.ft,
            angle=ds.angle[rows],
            pose=ds.pose[rows],
            point=ds.point[rows],
            config=ds.config[rows],
        )
        for i in held[:3]:
            est = mr.grasp_estimate(fake, np.array([i]), m_per_px, sim)
            np.testing.assert_allclose(est, sim.config_com()[c], atol=2e-4)
            checked += 1
    assert checked >= 5


def test_push_sides_locate_the_centre_of_mass() -> None:
    mr = load_bench("mass_rules")
    rng = np.random.default_rng(3)
    m_per_px, n = 0.0025, 80
    com = np.array([0.006, -0.004])  # object frame, m
    pose = np.column_stack([rng.uniform(30, 58, n), rng.uniform(30, 58, n), rng.uniform(-3, 3, n)])
    point = pose[:, :2] + rng.uniform(-12, 12, (n, 2))
    angle = rng.uniform(-np.pi, np.pi, n)
    # the CoM in the image, by hand: x0 + (cos t x - sin t y) / m, y0 + (sin t x + cos t y) / m
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    centre = (
        pose[:, :2] + np.column_stack([c * com[0] - s * com[1], s * com[0] + c * com[1]]) / m_per_px
    )
    rel = (point - centre) * m_per_px
    tau = rel[:, 0] * np.sin(angle) - rel[:, 1] * np.cos(angle)
    outcome = np.where(
        np.abs(tau) < 0.002,
        S.PUSH_OUTCOMES.index("translate"),
        np.where(tau > 0, S.PUSH_OUTCOMES.index("cw"), S.PUSH_OUTCOMES.index("ccw")),
    )
    fake = SimpleNamespace(outcome=outcome, pose=pose, point=point, angle=angle)
    est = mr.push_estimate(fake, np.arange(n), m_per_px)
    assert est is not None
    assert np.hypot(*(est - com)) < 0.0015
    # no informative push: no estimate
    mixed = SimpleNamespace(
        outcome=np.zeros(n, dtype=np.int64), pose=pose, point=point, angle=angle
    )
    assert mr.push_estimate(mixed, np.arange(n), m_per_px) is None


def _pushes(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses [n, 3] (px, px, rad), push points [n, 2] px and directions [n] of random pushes, each
    along an object face's inward normal (the object frame's axes, turned with the pose)."""
    pose = np.column_stack([rng.uniform(30, 58, n), rng.uniform(30, 58, n), rng.uniform(-3, 3, n)])
    point = pose[:, :2] + rng.uniform(-12, 12, (n, 2))
    angle = pose[:, 2] + rng.integers(0, 4, n) * np.pi / 2
    return pose, point, angle


def test_a_push_lines_normal_gives_the_moment_arm_of_an_offset_centre_of_mass() -> None:
    mr = load_bench("mass_rules")
    rng = np.random.default_rng(5)
    m_per_px, n = 0.0025, 40
    pose, point, angle = _pushes(rng, n)
    com = rng.uniform(-0.02, 0.02, (n, 2))  # object frame, m
    fake = SimpleNamespace(
        pose=pose, point=point, angle=angle, outcome=np.zeros(n, np.int64), ft=np.zeros((n, 6))
    )
    x, normal = mr.push_features(fake, np.arange(n), m_per_px)
    # by hand: the CoM in the image, then its moment arm about each push line
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    centre = (
        pose[:, :2]
        + np.column_stack([c * com[:, 0] - s * com[:, 1], s * com[:, 0] + c * com[:, 1]]) / m_per_px
    )
    rel = (point - centre) * m_per_px
    arm = rel[:, 0] * np.sin(angle) - rel[:, 1] * np.cos(angle)
    np.testing.assert_allclose(x[:, 0] + (normal * com).sum(1), arm, atol=1e-12)
    np.testing.assert_allclose(np.abs(normal).max(1), 1.0, atol=1e-12)  # axis-aligned faces


def test_least_squares_offset_solves_measured_axes_and_keeps_an_unmeasured_one_at_zero() -> None:
    mr = load_bench("mass_rules")
    com = np.array([0.007, -0.012])
    normal = np.array([[1.0, 0.0], [0.0, -1.0], [-1.0, 0.0], [0.6, 0.8]])
    np.testing.assert_allclose(mr.least_squares_offset(normal, normal @ com), com, atol=1e-5)
    # pushes on parallel faces only; float32 poses leave the normals off the axis by ~1e-8
    parallel = np.array([[1.0, 3e-8], [-1.0, 2e-8], [1.0, -4e-8]])
    est = mr.least_squares_offset(parallel, parallel @ com)
    assert abs(est[0] - com[0]) < 1e-5 and abs(est[1]) < 1e-6


def test_the_ft_reader_learns_a_component_that_the_wrench_carries() -> None:
    mr = load_bench("mass_rules")
    rng = np.random.default_rng(7)
    m_per_px, configs, per_config = 0.0025, 40, 100
    coms = rng.uniform(-0.02, 0.02, (configs, 2))
    coms[-1] = [0.012, -0.009]  # held out: 15 mm from the centroid
    config = np.repeat(np.arange(configs), per_config)
    n = config.size
    pose, point, angle = _pushes(rng, n)
    fake = SimpleNamespace(
        action=np.full(n, S.ACTION_PUSH),
        config=config,
        pose=pose,
        point=point,
        angle=angle,
        outcome=rng.integers(0, 4, n),
        ft=rng.normal(size=(n, 6)),
    )
    _, normal = mr.push_features(fake, np.arange(n), m_per_px)
    fake.ft[:, 1] = 100.0 * (normal * coms[config]).sum(1)  # the wrench carries the component
    train = np.flatnonzero(config < configs - 1)
    reader = mr.fit_push_reader(fake, train, m_per_px, coms)
    supports = np.flatnonzero(config == configs - 1)[:5]  # a configuration it has not seen
    x, normal = mr.push_features(fake, supports, m_per_px)
    est = mr.least_squares_offset(normal, reader.predict(x))
    assert np.hypot(*(est - coms[-1])) < 0.003  # the centroid (0, 0) is 15 mm off
    assert mr.fit_push_reader(fake, train[:0], m_per_px, coms) is None


def test_quarter_turns_of_shapes_worked_by_hand() -> None:
    sym = load_bench("symmetry")

    def shape(cells: list[tuple[int, int]]) -> SimpleNamespace:
        centres = np.array(cells, dtype=np.float64) * 0.032
        return SimpleNamespace(centres_m=centres - centres.mean(0), cell_size_m=0.032)

    assert sym.quarter_turns(shape([(0, 0), (1, 0), (2, 0), (3, 0), (4, 0)])) == [0, 2]  # stick
    assert sym.quarter_turns(shape([(1, 0), (0, 1), (1, 1), (2, 1), (1, 2)])) == [0, 1, 2, 3]
    assert sym.quarter_turns(shape([(0, 0), (1, 0), (0, 1), (1, 1)])) == [0, 1, 2, 3]  # square
    assert sym.quarter_turns(shape([(0, 0), (1, 0), (1, 1), (2, 1)])) == [0, 2]  # Z
    # a mirror is not a pose: the T and the L map onto themselves under no turn
    assert sym.quarter_turns(shape([(0, 0), (1, 0), (2, 0), (1, 1), (1, 2)])) == [0]
    assert sym.quarter_turns(shape([(0, 0), (0, 1), (0, 2), (1, 2)])) == [0]


def test_a_half_turn_symmetry_leaves_the_sides_of_a_push_line_to_the_centroid() -> None:
    mr = load_bench("mass_rules")
    from vtmodels.evaluation.reference import centroid_scores

    rng = np.random.default_rng(11)
    m_per_px, n = 0.0025, 30
    pose, point, angle = _pushes(rng, n)
    com = np.tile([0.03, 0.0], (n, 1))  # one end of a stick
    half = np.array([0.0, np.pi])
    for affordance in ("push_cw", "push_ccw"):
        aff = [affordance] * n
        # the moment arms about c and -c average to the arm about the centroid (0)
        np.testing.assert_allclose(
            mr.orbit_scores(point, angle, com, pose, half, aff, m_per_px),
            centroid_scores(point, angle, pose[:, :2], aff),
            atol=1e-9,
        )
    # translate: minus the mean distance of the line from the two candidate centres
    aff = ["push_translate"] * n
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    arms = []
    for sign in (1.0, -1.0):
        centre = pose[:, :2] + sign * np.column_stack([c * 0.03, s * 0.03]) / m_per_px
        rel = point - centre
        arms.append(np.abs(rel[:, 0] * np.sin(angle) - rel[:, 1] * np.cos(angle)))
    np.testing.assert_allclose(
        mr.orbit_scores(point, angle, com, pose, half, aff, m_per_px),
        -0.5 * (arms[0] + arms[1]),
        atol=1e-9,
    )
