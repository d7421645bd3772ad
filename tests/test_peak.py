"""The peak action: the point it goes to (by hand, and the planner without RL's own choice on the
same start), the Q network's 41st value against a hand sum, the behaviour policy that takes it,
and the transitions file that records it (plain h5py, and refusals)."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from tests.test_transitions import FakeSimulator, constant_map, write_log
from vtdata.errors import VtDataError, VtError
from vtmodels.rl.dqn import BranchQ, DQNConfig, build_network, landing_features, td_target
from vtmodels.rl.explore_env import (
    N_ACTIONS,
    N_MOVES,
    PEAK_ACTION,
    EnvConfig,
    EpisodeStart,
    ExplorationEnv,
    map_argmax,
    oracle_location_map,
)
from vtmodels.rl.rollouts import (
    EpsilonGreedyPolicy,
    MapGreedyPolicy,
    RandomPolicy,
)
from vtmodels.rl.transitions import load_transitions


def rectangle() -> np.ndarray:
    """Object pixels at columns 20..46, rows 30..50 (label 1)."""
    loc = np.zeros((88, 88), np.uint8)
    loc[30:51, 20:47] = 1
    return loc


def test_peak_point_by_hand() -> None:
    from vtmodels.rl.explore_env import peak_point

    loc = rectangle()
    rising = np.tile(np.arange(88, dtype=np.float64), (88, 1))  # highest in column 87
    # On the object the highest column is 46, first reached in row 30.
    assert peak_point(rising, loc).tolist() == [46.0, 30.0]
    # No object: the map's own maximum.
    assert peak_point(rising, np.zeros_like(loc)).tolist() == [87.0, 0.0]
    # Without a map: the centroid (33, 40) is an object pixel.
    assert peak_point(None, loc).tolist() == [33.0, 40.0]
    # Two blocks whose centroid (44, 20) lies in the gap between them: the nearest object
    # pixels are the inner edges at x = 39 and x = 49, 5 px away; the first in row order wins.
    two = np.zeros((88, 88), np.uint8)
    two[10:31, 30:40] = 1
    two[10:31, 49:59] = 1
    assert peak_point(None, two).tolist() == [39.0, 20.0]
    # Nothing at all: the image centre.
    assert peak_point(None, np.zeros_like(loc)).tolist() == [43.5, 43.5]


def peak_env(state: str = "agn", budget: int = 3) -> ExplorationEnv:
    sim = FakeSimulator()
    return ExplorationEnv(
        sim,
        state,
        oracle_location_map(sim),
        None if state == "t" else constant_map,
        EnvConfig(budget=budget, peak_action=True),
    )


def test_the_peak_action_tries_where_the_planner_without_rl_tries() -> None:
    env = peak_env("agn")
    start = EpisodeStart("bar/w3", np.array([44.0, 44.0, 0.0], np.float32), "grasp", seed=11)
    obs = env.reset(start)
    assert env.n_actions == N_ACTIONS == N_MOVES + 1
    # The bar spans columns 24..63 (pose x 44 - 20) and rows 39..48: the rising map peaks at its
    # right end, first row.
    assert obs["peak"].tolist() == [63.0, 39.0]
    ep = env.episode
    assert ep is not None
    on_object = ep.location_map > 0
    expected = map_argmax(np.where(on_object, constant_map(ep.image, [], "grasp"), -np.inf))
    np.testing.assert_array_equal(obs["peak"], expected)
    _, r, terminal, _, info = env.step(PEAK_ACTION)
    np.testing.assert_array_equal(info["point"], expected)
    assert terminal and r == pytest.approx(1 + 1 / (1 + np.e))  # cell 3 succeeds for bar/w3
    # The same start and the planner without RL's attempt: the same trial, drawn alike.
    other = peak_env("agn")
    other.reset(start)
    trial = other.try_at(expected)
    assert trial.success and trial.outcome == info["outcome"]
    # Out of range without the peak action.
    plain = ExplorationEnv(
        FakeSimulator(), "agn", oracle_location_map(FakeSimulator()), constant_map
    )
    obs = plain.reset(start)
    assert "peak" not in obs
    with pytest.raises(VtError, match=r"outside 0\.\.39"):
        plain.step(PEAK_ACTION)


def test_state_t_peaks_at_the_object_centroid() -> None:
    env = peak_env("t")
    obs = env.reset(EpisodeStart("bar/w1", np.array([44.0, 44.0, 0.0]), "grasp", seed=2))
    # Columns 24..63 and rows 39..48: centroid (43.5, 43.5); the nearest object pixels are the
    # four around it, the first in row order (43, 43).
    assert obs["peak"].tolist() == [43.0, 43.0]
    _, _, terminal, _, info = env.step(PEAK_ACTION)
    assert info["point"].tolist() == [43.0, 43.0] and terminal  # column 43 is cell 1
    # A push: the outline pixel whose push line passes nearest the centroid. The fake pushes
    # along +x everywhere, so the line's distance is |row - 43.5|: rows 43 and 44 at 0.5, and
    # the first outline pixel of row 43 is its left end, column 24.
    obs = env.reset(EpisodeStart("bar/w1", np.array([44.0, 44.0, 0.0]), "push_translate", seed=2))
    assert obs["peak"].tolist() == [24.0, 43.0]


def test_the_centroid_peak_of_a_push_is_on_the_outline_by_hand() -> None:
    from vtmodels.rl.explore_env import peak_point

    loc = rectangle()  # columns 20..46, rows 30..50, centroid (33, 40)
    # Pushing straight down (angle pi / 2): the line x = const passes through the centroid at
    # column 33; of the outline pixels there, the top edge (row 30) comes first.
    assert peak_point(None, loc, "push_translate", lambda p: np.pi / 2).tolist() == [33.0, 30.0]
    # Pushing right (angle 0): row 40, the left edge.
    assert peak_point(None, loc, "push_translate", lambda p: 0.0).tolist() == [20.0, 40.0]
    # push_cw along +x maximises tau = -(y - 40): the top row, first column.
    assert peak_point(None, loc, "push_cw", lambda p: 0.0).tolist() == [20.0, 30.0]


def test_q_of_the_peak_action_is_the_value_plus_its_terms() -> None:
    value = torch.tensor([0.5, -0.2])
    direction = torch.zeros(2, 8)
    direction[:, 3] = 0.4
    step = torch.zeros(2, 5)
    peak = torch.tensor([1.0, -1.0])
    q = BranchQ(value, direction, step, peak=peak)
    table = q.joint()
    assert table.shape == (2, 41)
    torch.testing.assert_close(table[:, 40], value + peak)
    torch.testing.assert_close(table[:, 3 * 5 + 2], value + 0.4)
    # State 0: the peak (1.5) beats every move (0.9); state 1: down (-0.2 + 0.4) beats the peak.
    assert q.greedy_joint().tolist() == [40, 15]
    torch.testing.assert_close(q.max(), torch.tensor([1.5, 0.2]))
    torch.testing.assert_close(q.at_joint(torch.tensor([40, 40])), torch.tensor([1.5, -1.2]))
    # The move-only argmax is still the best move.
    assert [int(v) for v in q.greedy()[0]] == [3, 3]
    # A landing term adds to every column, the peak's included.
    landing = torch.zeros(2, 41)
    landing[1, 40] = 2.0
    lq = BranchQ(value, direction, step, landing, peak=peak)
    assert lq.greedy_joint().tolist() == [40, 40]
    torch.testing.assert_close(lq.max(), torch.tensor([1.5, 0.8]))
    # Bounded: the cap times the sigmoid, the argmax unchanged.
    bq = BranchQ(value, direction, step, landing, cap=torch.tensor([1.2, 1.1]), peak=peak)
    torch.testing.assert_close(bq.max(), torch.tensor([1.2, 1.1]) * torch.sigmoid(lq.max()))
    # Double DQN's target bootstraps from the online argmax, the peak included.
    y = td_target(torch.zeros(2), torch.zeros(2), q, lq, gamma=0.5)
    torch.testing.assert_close(y, 0.5 * lq.at_joint(torch.tensor([40, 15])))


def test_landing_features_read_the_peak_as_row_40() -> None:
    loc = rectangle()
    amap = np.tile(np.arange(88, dtype=np.uint8), (88, 1))
    f = landing_features(
        torch.tensor([[40.0, 40.0]]),
        torch.from_numpy(loc[None]),
        torch.from_numpy(amap[None]),
        peak=torch.tensor([[46.0, 30.0]]),
    )[0]
    assert f.shape == (41, 5)
    # The peak (46, 30): map 46 / 255, on the object, hypot(13, 10) from the centroid (33, 40),
    # reached by a move of (6, -10) px, in units of the largest step (30 px).
    dist = np.hypot(13.0, 10.0) / 44.0
    np.testing.assert_allclose(f[40].numpy(), [46 / 255, 1.0, dist, 0.2, -1 / 3], atol=1e-6)
    plain = landing_features(
        torch.tensor([[40.0, 40.0]]), torch.from_numpy(loc[None]), torch.from_numpy(amap[None])
    )[0]
    torch.testing.assert_close(f[:40], plain)


def test_the_map_prior_starts_on_the_peak() -> None:
    cfg = DQNConfig.tiny(
        has_affordance_map=True,
        touch_dim=6,
        landing_branch=True,
        map_encoder="landing",
        touch_input=False,
        map_prior=True,
        peak_action=True,
    )
    assert cfg.n_actions == 41
    net = build_network(cfg, seed=0)
    loc = torch.from_numpy(rectangle()[None])
    edge = np.zeros((88, 88), np.uint8)
    edge[:, 46:] = 255  # the object's right edge, and off it to the right
    amap = torch.from_numpy(edge[None])
    obs = {
        "location_map": loc,
        "affordance_map": amap,
        "position": torch.tensor([[22.0, 48.0]]),
        "touch": torch.zeros(1, 6),
        "affordance": torch.eye(4)[:1],
        "peak": torch.tensor([[46.0, 30.0]]),
    }
    with torch.no_grad():
        q = net(obs)
    assert q.joint().shape == (1, 41) and int(q.greedy_joint()[0]) == PEAK_ACTION


def test_map_greedy_takes_the_peak_of_its_own_map() -> None:
    loc = rectangle()
    obs: dict[str, np.ndarray] = {
        "position": np.array([40.0, 40.0], np.float32),
        "affordance_map": np.tile(np.arange(88, dtype=np.uint8), (88, 1)),
        "location_map": loc,
        "peak": np.array([46.0, 30.0], np.float32),
    }
    rng = np.random.default_rng(0)
    # Right by 6 px reaches column 46 too: the tie goes to the peak.
    assert MapGreedyPolicy()(obs, rng) == PEAK_ACTION
    # A peak off the map's best (state t's centroid): the best landing point by the guide.
    obs["peak"] = np.array([33.0, 40.0], np.float32)
    assert divmod(MapGreedyPolicy()(obs, rng), 5) == (1, 1)
    # Uniform draws cover all 41 actions.
    draws = {RandomPolicy()(obs, rng) for _ in range(2000)}
    assert draws == set(range(41))
    eps = EpsilonGreedyPolicy(lambda o, r: 0, epsilon=1.0)
    assert max(eps(obs, rng) for _ in range(2000)) == PEAK_ACTION


def write_peak_log(tmp_path: Path) -> Path:
    """A log of state agn with the peak action, half its actions map-greedy (the peak)."""
    policy = EpsilonGreedyPolicy(MapGreedyPolicy(), 0.5)
    return write_log(tmp_path, "agn", policy=policy, peak_action=True)


def test_the_transitions_file_records_the_peak_action(tmp_path: Path) -> None:
    path = write_peak_log(tmp_path)
    with h5py.File(path) as h:
        assert int(h.attrs["peak_action"]) == 1
        actions = h["actions"][()]
        pair = h["action_pair"][()]
        peaks = h["observations/peak"][()]
        points = h["infos/point"][()]
    is_peak = actions == PEAK_ACTION
    assert is_peak.any() and (~is_peak).any()
    np.testing.assert_array_equal(pair[is_peak], -1)
    np.testing.assert_array_equal(pair[~is_peak, 0] * 5 + pair[~is_peak, 1], actions[~is_peak])
    # A peak row tried where its observation's peak is.
    np.testing.assert_array_equal(points[is_peak], peaks[is_peak])
    data = load_transitions(path)
    assert data.peak_action and data.n_actions == 41
    cfg = data.dqn_config()
    assert cfg.peak_action and cfg.n_actions == 41
    with pytest.raises(VtError, match="41 actions"):
        data.check_config(data.dqn_config(peak_action=False))
    # An action past the peak is refused.
    with h5py.File(path, "r+") as h:
        a = h["actions"][()]
        a[0] = 41
        h["actions"][...] = a
    with pytest.raises(VtDataError, match=r"outside 0\.\.40"):
        load_transitions(path)


def test_a_file_without_the_attribute_has_the_forty_moves(tmp_path: Path) -> None:
    path = write_peak_log(tmp_path)
    with h5py.File(path, "r+") as h:
        del h.attrs["peak_action"]
        a = h["actions"][()]
        h["actions"][...] = np.minimum(a, N_MOVES - 1)
    data = load_transitions(path)
    assert not data.peak_action and data.n_actions == 40 and "peak" not in data.observations
