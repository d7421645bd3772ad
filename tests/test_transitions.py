"""Logged transitions: the file layout (plain h5py), d3rlpy's MDPDataset layout, the episode
segmentation d3rlpy would derive, bad files, and the exploration environment's mechanics."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from vtdata import schema as S
from vtdata.errors import VtDataError, VtError
from vtmodels.rl.explore_env import (
    N_MOVES,
    EnvConfig,
    EpisodeStart,
    ExplorationEnv,
    joint_index,
    move,
    oracle_location_map,
    reward,
)
from vtmodels.rl.rollouts import MapGreedyPolicy, RandomPolicy, episode_starts, roll_transitions
from vtmodels.rl.transitions import (
    d3rlpy_arrays,
    load_transitions,
    observation_keys,
    write_transitions,
)


class FakeTrial:
    def __init__(self, outcome: int, ft: np.ndarray, tactile: np.ndarray) -> None:
        self.outcome = outcome
        self.ft = ft
        self.tactile = tactile


class FakeSimulator:
    """A bar of 4 cells (10 x 10 px each, axis-aligned at the pose). Configuration ``bar/wK``
    succeeds (grasp stable, or push translate) only inside cell K. The tactile frames grow with
    the signed x offset from the point to cell K's centre, so their temporal difference tells the
    agent which way to go, as the torque of a real lift does. Deterministic given the rng."""

    CELL = 10

    def __init__(self, targets: tuple[int, ...] = (0, 1, 2, 3)) -> None:
        self.object_names = ["bar"]
        self.config_names = [f"bar/w{t}" for t in targets]
        self.config_object = [0] * len(targets)
        self.targets = targets

    def _origin(self, pose: np.ndarray) -> tuple[float, float]:
        return float(pose[0]) - 2 * self.CELL, float(pose[1]) - self.CELL / 2

    def cell_map(self, object_name: str, pose: np.ndarray) -> np.ndarray:
        x0, y0 = self._origin(pose)
        cols = np.arange(S.IMAGE_SIZE)[None, :]
        rows = np.arange(S.IMAGE_SIZE)[:, None]
        inside = (cols >= x0) & (cols < x0 + 4 * self.CELL) & (rows >= y0) & (rows < y0 + self.CELL)
        cell = np.floor((cols - x0) / self.CELL).astype(np.int16)
        return np.where(inside, np.broadcast_to(cell, inside.shape), -1).astype(np.int16)

    def render(self, object_name: str, pose: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        img = np.full((S.IMAGE_SIZE, S.IMAGE_SIZE, 3), 40, dtype=np.uint8)
        img[self.cell_map(object_name, pose) >= 0] = (200, 160, 60)
        return img

    def try_action(
        self,
        config_name: str,
        pose: np.ndarray,
        action: int,
        point_px: np.ndarray,
        angle_rad: float,
        rng: np.random.Generator,
    ) -> FakeTrial:
        target = self.targets[self.config_names.index(config_name)]
        cells = self.cell_map("bar", pose)
        col, row = (int(np.clip(round(float(v)), 0, S.IMAGE_SIZE - 1)) for v in point_px)
        cell = int(cells[row, col])
        ok = cell == target
        x0, _ = self._origin(pose)
        offset = (x0 + (target + 0.5) * self.CELL - float(point_px[0])) / self.CELL
        tactile = np.zeros((3, S.TACTILE_DIM), dtype=np.float32)
        if cell >= 0:
            tactile[1] = offset + rng.normal(0, 0.01, S.TACTILE_DIM)
            tactile[2] = 2 * offset + rng.normal(0, 0.01, S.TACTILE_DIM)
        ft = np.array([0, 0, -1.0 if cell >= 0 else 0.0, offset, 0, 0], dtype=np.float32)
        return FakeTrial(int(ok), ft, tactile)

    def sample_pose(self, rng: np.random.Generator) -> np.ndarray:
        return np.array([rng.uniform(30, 58), rng.uniform(20, 68), 0.0], dtype=np.float32)

    def sample_exploration(
        self, object_name: str, pose: np.ndarray, action: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, float]:
        x0, y0 = self._origin(pose)
        point = np.array([x0 + rng.uniform(0.5, 39.5), y0 + rng.uniform(1, 9)], dtype=np.float32)
        return point, 0.0

    def action_angle(
        self, object_name: str, pose: np.ndarray, action: int, point_px: np.ndarray
    ) -> float:
        return 0.0


def constant_map(image: np.ndarray, explorations: Any, affordance: str) -> np.ndarray:
    """An affordance map source for tests: brighter to the right, independent of inputs."""
    return np.tile(np.linspace(0, 1, S.IMAGE_SIZE, dtype=np.float32), (S.IMAGE_SIZE, 1))


def make_log(
    state: str = "t",
    n_poses: int = 3,
    seed: int = 0,
    policy: Any = None,
    peak_action: bool = False,
) -> Any:
    sim = FakeSimulator()
    env = ExplorationEnv(
        sim,
        state,
        oracle_location_map(sim),
        affordance_map=None if state == "t" else constant_map,
        config=EnvConfig(budget=4, peak_action=peak_action),
    )
    starts = episode_starts(sim.config_names, sim.sample_pose, ["grasp"], n_poses, [1, 2], seed)
    return sim, roll_transitions(env, starts, policy or RandomPolicy())


def write_log(tmp_path: Path, state: str = "t", **kw: Any) -> Path:
    sim, log = make_log(state, **kw)
    return write_transitions(
        log,
        tmp_path / f"{state}.h5",
        config_names=sim.config_names,
        test_configs=["bar/w3"],
        policy="random",
        n_location_classes=5,
        provenance={"simulator": "fake"},
    )


# --------------------------------------------------------------------------------------------
# Environment mechanics


def test_move_and_reward_in_the_environment() -> None:
    sim = FakeSimulator()
    env = ExplorationEnv(sim, "t", oracle_location_map(sim), config=EnvConfig(budget=2))
    pose = np.array([44.0, 44.0, 0.0], dtype=np.float32)
    # Cell 0 spans columns 24..33, cell 3 columns 54..63; rows 39..48. Start in cell 1 (x = 38).
    start_point = np.array([38.0, 44.0], dtype=np.float32)
    first = sim.try_action("bar/w3", pose, 0, start_point, 0.0, np.random.default_rng(0))
    from vtmodels.rl.explore_env import Exploration

    expl = Exploration(start_point, 0.0, 0, first.outcome, first.ft, first.tactile, False)
    obs = env.reset(EpisodeStart("bar/w3", pose, "grasp", seed=1), explorations=[expl])
    assert obs["position"].tolist() == [38.0, 44.0]
    assert "affordance_map" not in obs
    # Location map = cell + 1 (0 background): the start lies in cell 1 -> label 2.
    assert obs["location_map"][44, 38] == 2 and obs["location_map"][0, 0] == 0
    right, step_12 = 1, 2  # "right" by 12 px: x 38 -> 50, still cell 2 (columns 44..53)
    obs, r, terminal, timeout, info = env.step(joint_index(right, step_12))
    assert info["point"].tolist() == [50.0, 44.0] and info["p"] == 1
    assert (r, terminal, timeout) == (0.0, False, False)
    obs, r, terminal, timeout, info = env.step(joint_index(right, 1))  # x 50 -> 56, cell 3
    assert terminal and not timeout and info["p"] == 2
    assert r == pytest.approx(1 + 1 / (1 + np.exp(2)))
    with pytest.raises(VtError, match="ended"):
        env.step(0)


def test_timeout_after_budget_and_tactile_differences() -> None:
    sim = FakeSimulator()
    env = ExplorationEnv(sim, "agn-t", oracle_location_map(sim), constant_map, EnvConfig(budget=3))
    pose = np.array([44.0, 44.0, 0.0], dtype=np.float32)
    env.reset(EpisodeStart("bar/w3", pose, "grasp", seed=2, n_explorations=2))
    assert len(env.initial_explorations()) == 2
    ends = []
    for _ in range(3):
        obs, _r, terminal, timeout, _ = env.step(joint_index(0, 0))  # 3 px left each time
        ends.append((terminal, timeout))
    last = env.episode.explorations[-1]  # type: ignore[union-attr]
    assert ends[-1] == (False, True) and ends[0] == (False, False)
    expected = np.concatenate(
        [last.tactile[1] - last.tactile[0], last.tactile[2] - last.tactile[1]]
    )
    np.testing.assert_allclose(obs["touch"], expected)
    assert obs["touch"].shape == (96,)
    assert obs["affordance_map"].dtype == np.uint8 and obs["affordance_map"][0, -1] == 255


def test_move_stays_inside_the_image() -> None:
    corner = np.array([1.0, 1.0], dtype=np.float32)
    assert move(corner, joint_index(4, 4)).tolist() == [0.0, 0.0]  # left-up by 30 px, clipped
    assert move(np.array([86.0, 40.0]), joint_index(1, 4)).tolist() == [87.0, 40.0]


def test_agn_state_requires_a_map_and_tactile_state_rejects_nan() -> None:
    sim = FakeSimulator()
    with pytest.raises(VtError, match="affordance model"):
        ExplorationEnv(sim, "agn-t", oracle_location_map(sim))
    from vtmodels.rl.explore_env import Exploration, touch_vector

    nan = Exploration(
        np.zeros(2, np.float32),
        0.0,
        0,
        0,
        np.zeros(6, np.float32),
        np.full((3, 48), np.nan, np.float32),
        False,
    )
    with pytest.raises(VtError, match="tactile"):
        touch_vector("t", nan)
    assert touch_vector("agn", nan).shape == (6,)


# --------------------------------------------------------------------------------------------
# The file


def test_file_opens_with_plain_h5py_and_matches_the_log(tmp_path: Path) -> None:
    sim, log = make_log("agn-t", n_poses=2)
    path = write_transitions(
        log,
        tmp_path / "t.h5",
        config_names=sim.config_names,
        test_configs=["bar/w3"],
        policy="random",
        n_location_classes=5,
        provenance={"simulator": "fake"},
    )
    n = log.n_rows
    with h5py.File(path, "r") as h:
        assert h.attrs["vt_transitions"] == 1 and h.attrs["state"] == "agn-t"
        assert h["observations/affordance_map"].shape == (n, 88, 88)
        assert h["observations/affordance_map"].dtype == np.uint8
        assert h["observations/touch"].shape == (n, 96)
        assert h["actions"].dtype == np.int64 and h["actions"].shape == (n,)
        pair = h["action_pair"][()]
        np.testing.assert_array_equal(pair[:, 0] * 5 + pair[:, 1], h["actions"][()])
        np.testing.assert_array_equal(h["actions"][()], log.actions)
        np.testing.assert_allclose(h["rewards"][()], log.rewards)
        # Every row's reward follows eq. 5 from its step and success.
        steps = h["infos/step"][()]
        want = [reward(bool(t), int(s) + 1) for t, s in zip(h["terminals"][()], steps, strict=True)]
        np.testing.assert_allclose(h["rewards"][()], want, rtol=1e-6)
        # Terminal rows have zero next observations (d3rlpy's padding).
        term = h["terminals"][()] > 0
        assert not h["next_observations/touch"][()][term].any()
        # Episodes split by configuration: test = bar/w3 (config index 3).
        ep_config = h["episodes/config"][()]
        assert set(ep_config[h["mask/test"][()]]) == {3}
        assert set(ep_config[h["mask/train"][()]]) == {0, 1, 2}
        ids = h["episode_ids"][()]
    # The next observation of a non-final row is the observation of the row after it.
    same = (ids[1:] == ids[:-1]) & ~term[:-1]
    with h5py.File(path, "r") as h:
        nxt = h["next_observations/position"][()][:-1][same]
        cur = h["observations/position"][()][1:][same]
    np.testing.assert_array_equal(nxt, cur)


def test_d3rlpy_layout_and_episode_segmentation(tmp_path: Path) -> None:
    path = write_log(tmp_path, "t", n_poses=3)
    kw = d3rlpy_arrays(path)
    obs = kw["observations"]
    assert [o.shape[1:] for o in obs] == [(88, 88), (2,), (96,), (4,)]
    assert [o.dtype for o in obs] == [np.uint8, np.float32, np.float32, np.float32]
    n = obs[0].shape[0]
    assert kw["actions"].shape == (n, 1) and kw["actions"].dtype == np.int64
    assert np.all(kw["actions"] == np.rint(kw["actions"]))  # discrete for d3rlpy's detection
    assert kw["rewards"].shape == (n, 1) and kw["rewards"].dtype == np.float32
    assert kw["terminals"].shape == (n,) and kw["timeouts"].shape == (n,)
    # d3rlpy's EpisodeGenerator: terminals and timeouts never both set, and cutting the rows at
    # every terminal-or-timeout gives exactly the file's episodes, in order.
    t, o = kw["terminals"] > 0, kw["timeouts"] > 0
    assert not np.any(t & o)
    ends = np.flatnonzero(t | o)
    assert ends[-1] == n - 1
    with h5py.File(path, "r") as h:
        ids = h["episode_ids"][()]
    starts = np.concatenate([[0], ends[:-1] + 1])
    for i, (a, b) in enumerate(zip(starts, ends, strict=True)):
        assert np.all(ids[a : b + 1] == i)
    try:
        import d3rlpy  # optional: not a dependency
    except ImportError:
        return
    ds = d3rlpy.dataset.MDPDataset(**kw)
    assert len(ds.episodes) == ends.size


def test_load_and_batch(tmp_path: Path) -> None:
    path = write_log(tmp_path, "agn", n_poses=2)
    data = load_transitions(path)
    assert data.state == "agn" and data.touch.shape[1] == 6
    assert set(data.observations) == set(observation_keys("agn"))
    rows = data.rows("test")
    assert rows.size and np.all(np.isin(data.episode_ids[rows], data.masks["test"]))
    b = data.batch(rows[:3])
    assert b["observations"]["affordance_map"].shape == (3, 88, 88)
    assert b["action"].tolist() == data.actions[rows[:3]].tolist()
    assert not data.peak_action and data.n_actions == 40
    assert len(data.sha256) == 64


def test_rollouts_are_deterministic(tmp_path: Path) -> None:
    a = write_log(tmp_path / "a", "t", n_poses=2, seed=3)
    b = write_log(tmp_path / "b", "t", n_poses=2, seed=3)
    with h5py.File(a) as ha, h5py.File(b) as hb:
        for key in ("actions", "rewards", "observations/touch", "observations/location_map"):
            np.testing.assert_array_equal(ha[key][()], hb[key][()])


def test_map_greedy_policy_follows_the_map() -> None:
    obs: dict[str, np.ndarray] = {
        "position": np.array([40.0, 40.0], dtype=np.float32),
        "affordance_map": np.tile(np.arange(88, dtype=np.uint8), (88, 1)),  # rises to the right
        "location_map": np.zeros((88, 88), np.uint8),
    }
    a = MapGreedyPolicy()(obs, np.random.default_rng(0))
    d, m = divmod(a, 5)
    assert (d, m) == (1, 4)  # right by 30 px reaches the highest column
    assert 0 <= RandomPolicy()(obs, np.random.default_rng(0)) < N_MOVES
    # With an object that ends at column 46, the best landing point on it is right by 6 px
    # (right by 12 px lands at 52, a diagonal 12 px move at 48.5, both off the object).
    obs["location_map"][:, :47] = 1
    assert divmod(MapGreedyPolicy()(obs, np.random.default_rng(0)), 5) == (1, 1)
    # State t has no map in its observation: a map from outside guides it (here falling to
    # the right, so the move is left by 30 px, still on the object).
    del obs["affordance_map"]
    falling = np.tile(np.arange(88, 0, -1, dtype=np.float64), (88, 1))
    assert divmod(MapGreedyPolicy(lambda: falling)(obs, np.random.default_rng(0)), 5) == (0, 4)


def test_the_behaviour_epsilon_is_a_file_attribute(tmp_path: Path) -> None:
    sim, log = make_log("t", n_poses=1)
    kw = dict(config_names=sim.config_names, test_configs=["bar/w3"], n_location_classes=5)
    path = write_transitions(
        log, tmp_path / "e.h5", policy="eps-greedy", provenance={}, epsilon=0.25, **kw
    )
    with h5py.File(path) as h:
        assert h.attrs["epsilon"] == 0.25 and h.attrs["policy"] == "eps-greedy"
    assert load_transitions(path).provenance()["epsilon"] == 0.25


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda h: h.attrs.__delitem__("vt_transitions"), "vt_transitions is missing"),
        (lambda h: h.__delitem__("observations/touch"), "/observations/touch is missing"),
        (lambda h: h.__delitem__("rewards"), "/rewards is missing"),
        (lambda h: h["actions"].__setitem__(0, 99), "outside 0..39"),
    ],
)
def test_bad_files_are_rejected_with_the_field(tmp_path: Path, mutate: Any, match: str) -> None:
    path = write_log(tmp_path, "t", n_poses=1)
    with h5py.File(path, "a") as h:
        mutate(h)
    with pytest.raises(VtDataError, match=match):
        load_transitions(path)


def test_not_a_transitions_file(tmp_path: Path) -> None:
    p = tmp_path / "x.h5"
    p.write_text("hello")
    with pytest.raises(VtDataError, match="not an HDF5"):
        load_transitions(p)
