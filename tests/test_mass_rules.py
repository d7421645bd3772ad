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
