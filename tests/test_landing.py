"""The DQN's landing branch and its time-aware value: the landing features against the
environment's own move and map reading, the joint argmax against brute force where the three
branches alone would pick another action, the TD target's end of the budget, and a synthetic
bandit in which the landing branch learns to move to the best point of the map within a few
hundred updates."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from vtmodels.rl.dqn import BranchQ, DQNConfig, landing_features
from vtmodels.rl.dqn_train import DQNLearner, DQNTrainConfig
from vtmodels.rl.explore_env import N_MOVES, map_value_at, move


def object_maps() -> tuple[np.ndarray, np.ndarray]:
    """A rectangle object (columns 20..46, rows 30..50, label 1) and a map rising to the right."""
    loc = np.zeros((88, 88), np.uint8)
    loc[30:51, 20:47] = 1
    amap = np.tile(np.arange(88, dtype=np.uint8), (88, 1))
    return loc, amap


def test_landing_features_match_the_environment_move_and_map() -> None:
    loc, amap = object_maps()
    centre = np.array([(20 + 46) / 2, (30 + 50) / 2])
    for position in (np.array([40.0, 40.0]), np.array([86.0, 31.0])):
        feats = landing_features(
            torch.tensor(position[None], dtype=torch.float32),
            torch.from_numpy(loc[None]),
            torch.from_numpy(amap[None]),
        )[0].numpy()
        assert feats.shape == (N_MOVES, 5)
        land = np.stack([move(position.astype(np.float32), a) for a in range(N_MOVES)])
        np.testing.assert_allclose(feats[:, 0], map_value_at(amap, land) / 255.0, atol=1e-6)
        np.testing.assert_array_equal(feats[:, 1], map_value_at(loc, land) > 0)
        dist = np.linalg.norm(land - centre, axis=1) / 44.0
        np.testing.assert_allclose(feats[:, 2], dist, atol=1e-5)
        moves = np.stack([move(np.zeros(2, np.float32) + 44, a) - 44 for a in range(N_MOVES)])
        np.testing.assert_allclose(feats[:, 3:], moves / 30.0, atol=1e-5)
    # By hand: from (40, 40), right by 6 px lands at (46, 40), on the object, 13 px from its
    # centroid (33, 40); right by 30 px at (70, 40), off it, map 70 / 255.
    f = landing_features(
        torch.tensor([[40.0, 40.0]]), torch.from_numpy(loc[None]), torch.from_numpy(amap[None])
    )[0]
    right_6, right_30 = 1 * 5 + 1, 1 * 5 + 4
    np.testing.assert_allclose(f[right_6].numpy(), [46 / 255, 1.0, 13 / 44, 0.2, 0], atol=1e-6)
    np.testing.assert_allclose(f[right_30].numpy(), [70 / 255, 0.0, 37 / 44, 1, 0], atol=1e-6)
    # Without a map (state t) the features are the last two; no object: the image centre.
    f = landing_features(torch.tensor([[40.0, 40.0]]), torch.zeros(1, 88, 88), None)[0]
    assert f.shape == (N_MOVES, 4) and float(f[:, 0].sum()) == 0.0
    np.testing.assert_allclose(float(f[right_6, 1]), np.hypot(46 - 43.5, 40 - 43.5) / 44, atol=1e-6)


def test_joint_argmax_with_a_landing_branch_is_over_the_joint_table() -> None:
    direction = torch.tensor([[1.0, 0.0, 0, 0, 0, 0, 0, -1.0]])
    step = torch.tensor([[0.5, 0.0, 0.0, 0.0, -0.5]])
    landing = torch.zeros(1, N_MOVES)
    landing[0, 7 * 5 + 4] = 4.0  # the separable branches' worst pair, lifted by its landing
    q = BranchQ(torch.tensor([0.2]), direction, step, landing)
    table = q.joint()[0]
    brute = torch.tensor(
        [
            0.2 + direction[0, d] + step[0, m] + landing[0, d * 5 + m]
            for d in range(8)
            for m in range(5)
        ]
    )
    torch.testing.assert_close(table, brute)
    assert int(q.greedy_joint()[0]) == 7 * 5 + 4 == int(brute.argmax())
    assert float(q.max()[0]) == float(brute.max())
    d, m = q.greedy()
    assert (int(d[0]), int(m[0])) == (7, 4)
    assert float(q.at(torch.tensor([7]), torch.tensor([4]))[0]) == float(brute[39])
    # Without it the factorised argmax stands: direction 0, step 0.
    plain = BranchQ(torch.tensor([0.2]), direction, step)
    assert int(plain.greedy_joint()[0]) == 0


def test_time_aware_value_ends_at_the_budget() -> None:
    batch = {"terminals": torch.tensor([0.0, 1.0, 0.0]), "timeouts": torch.tensor([1.0, 0.0, 0.0])}
    aware = DQNLearner(DQNConfig.tiny(horizon=5), DQNTrainConfig())
    plain = DQNLearner(DQNConfig.tiny(), DQNTrainConfig())
    assert aware.ends(batch).tolist() == [1.0, 1.0, 0.0]
    assert plain.ends(batch).tolist() == [0.0, 1.0, 0.0]
    # The share of the budget spent is the last entry of the state vector.
    assert DQNConfig.tiny(horizon=5).vector_dim == DQNConfig.tiny().vector_dim + 1


def bandit_batch(n: int, rng: np.random.Generator) -> dict[str, Any]:
    """One-step episodes: a disk of high map value somewhere on a plain object, the agent at a
    random object point, a uniformly random action, reward 1.27 when it lands in the disk."""
    loc = np.zeros((n, 88, 88), np.uint8)
    loc[:, 14:74, 14:74] = 1
    yy, xx = np.mgrid[0:88, 0:88]
    amap = np.zeros((n, 88, 88), np.uint8)
    pos = rng.uniform(24, 64, size=(n, 2)).astype(np.float32)
    actions = rng.integers(N_MOVES, size=n)
    rewards = np.zeros(n, np.float32)
    for i in range(n):
        target = move(pos[i], int(rng.integers(N_MOVES)))  # a reachable disk
        amap[i] = 255 * (np.hypot(xx - target[0], yy - target[1]) <= 4)
        landed = move(pos[i], int(actions[i]))
        rewards[i] = 1.27 * float(np.hypot(*(landed - target)) <= 4)
    obs = {
        "location_map": torch.from_numpy(loc),
        "affordance_map": torch.from_numpy(amap),
        "position": torch.from_numpy(pos),
        "touch": torch.zeros(n, 6),
        "affordance": torch.eye(4)[torch.zeros(n, dtype=torch.long)],
        "attempts": torch.zeros(n),
    }
    return {
        "observations": obs,
        "next_observations": obs,
        "action": torch.from_numpy(actions),
        "rewards": torch.from_numpy(rewards),
        "terminals": torch.ones(n),
        "timeouts": torch.zeros(n),
    }


def test_the_landing_branch_learns_to_move_onto_the_map_peak() -> None:
    """From a uniformly random log the greedy move lands on the map's peak in most test states
    after 300 CQL updates; the paper's three branches alone, the same network otherwise, rarely
    (it has to relate the peak's offset to a direction and a step through its CNN)."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    train = bandit_batch(1024, rng)
    test = bandit_batch(200, np.random.default_rng(1))
    rates: dict[bool, float] = {}
    for use_landing in (True, False):
        cfg = DQNConfig.tiny(has_affordance_map=True, touch_dim=6, landing_branch=use_landing)
        learner = DQNLearner(cfg, DQNTrainConfig(lr=3e-3, cql_alpha=1.0, seed=0))
        order = np.random.default_rng(2)
        for _ in range(300):
            rows = torch.from_numpy(order.integers(0, 1024, size=64))
            learner.update(
                {
                    k: ({kk: vv[rows] for kk, vv in v.items()} if isinstance(v, dict) else v[rows])
                    for k, v in train.items()
                }
            )
        greedy = learner.act(test["observations"]).numpy()
        amap = test["observations"]["affordance_map"].numpy()
        pos = test["observations"]["position"].numpy()
        hits = [
            amap[i][tuple(np.rint(move(pos[i], int(a)))[::-1].astype(int))] > 0
            for i, a in enumerate(greedy)
        ]
        rates[use_landing] = float(np.mean(hits))
    landing, three = rates[True], rates[False]
    print(f"greedy move on the peak: landing branch {landing:.2f}, three branches {three:.2f}")
    assert rates[True] >= 0.8, rates
    assert rates[True] >= rates[False] + 0.3, rates


def test_bounded_values_lie_below_the_next_success_reward() -> None:
    from vtmodels.rl.explore_env import success_reward

    cfg = DQNConfig.tiny(
        has_affordance_map=True, touch_dim=6, landing_branch=True, horizon=5, bounded=True
    )
    net = DQNLearner(cfg, DQNTrainConfig()).online
    loc, amap = object_maps()
    n = 3
    obs = {
        "location_map": torch.from_numpy(np.stack([loc] * n)),
        "affordance_map": torch.from_numpy(np.stack([amap] * n)),
        "position": torch.tensor([[30.0, 40.0]] * n),
        "touch": torch.zeros(n, 6),
        "affordance": torch.eye(4)[[0, 1, 1]],
        "attempts": torch.tensor([0.0, 1.0, 4.0]),
    }
    q = net(obs)
    cap = torch.from_numpy(success_reward(np.array([1.0, 2.0, 5.0]))).float()
    torch.testing.assert_close(q.cap, cap)
    assert bool((q.joint() > 0).all()) and bool((q.joint() < cap[:, None]).all())
    # sigmoid is monotone: the argmax is that of the unbounded sum of the branches.
    plain = q._replace(cap=None)
    assert torch.equal(q.greedy_joint(), plain.greedy_joint())
    torch.testing.assert_close(q.max(), cap * torch.sigmoid(plain.max()))


def test_the_map_prior_starts_at_the_best_landing_point_on_the_object() -> None:
    from vtmodels.rl.rollouts import MapGreedyPolicy

    loc, _ = object_maps()  # the object ends at column 46
    amap = np.zeros((88, 88), np.uint8)
    amap[:, 45:] = 255  # the map is high from column 45 on
    cfg = DQNConfig.tiny(
        has_affordance_map=True,
        touch_dim=6,
        landing_branch=True,
        map_prior=True,
        map_encoder="landing",
        touch_input=False,
    )
    net = DQNLearner(cfg, DQNTrainConfig(seed=3)).online
    # Silence the learnt terms so that only the prior ranks: the untrained network's greedy
    # move is then the map-greedy behaviour's (the prior's centroid term only breaks ties).
    with torch.no_grad():
        heads: list[Any] = [net.landing_head[-1], net.direction_head, net.step_head]
        for head in heads:
            assert isinstance(head, nn.Linear)
            head.weight.zero_()
            head.bias.zero_()
    position = np.array([40.0, 40.0], np.float32)
    obs = {
        "location_map": torch.from_numpy(loc[None]),
        "affordance_map": torch.from_numpy(amap[None]),
        "position": torch.from_numpy(position[None]),
        "touch": torch.zeros(1, 6),
        "affordance": torch.eye(4)[[0]],
    }
    greedy = int(net(obs).greedy_joint()[0])
    expected = MapGreedyPolicy()(
        {"position": position, "affordance_map": amap, "location_map": loc},
        np.random.default_rng(0),
    )
    assert greedy == expected == 1 * 5 + 1  # right by 6 px, to column 46, the only high point
    assert cfg.vector_dim == 2 + 4  # no touch, no time: position and affordance


def test_transitions_with_other_step_sizes_are_refused(tmp_path) -> None:
    import h5py
    import pytest

    from tests.test_transitions import write_log
    from vtdata.errors import VtDataError
    from vtmodels.rl.transitions import load_transitions

    path = write_log(tmp_path, "t", n_poses=1)
    assert load_transitions(path).budget is not None
    with h5py.File(path, "r+") as h:
        h.attrs["step_sizes_px"] = "[3.0, 6.0, 9.0, 12.0, 15.0]"
    with pytest.raises(VtDataError, match="step_sizes_px"):
        load_transitions(path)
