"""The three-branch DQN: factorised max/argmax against brute force, the TD target's terminal
masking and Double-DQN argmax, the reward of eq. 5 by hand, the joint index, checkpoints, and
offline training that beats the random behaviour policy."""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from tests.test_transitions import FakeSimulator, write_log
from vtdata.errors import VtError
from vtmodels.rl.dqn import BranchQ, DQNConfig, build_network, td_target
from vtmodels.rl.dqn_train import DQNTrainConfig, load_dqn, train_dqn
from vtmodels.rl.explore_env import (
    DIRECTION_VECTORS,
    DIRECTIONS,
    N_MOVES,
    STEP_SIZES_PX,
    EnvConfig,
    ExplorationEnv,
    joint_index,
    move,
    oracle_location_map,
    reward,
    split_joint_index,
    success_reward,
)
from vtmodels.rl.rollouts import RandomPolicy, episode_starts, roll_transitions, stack_observations
from vtmodels.rl.transitions import load_transitions


def random_observations(cfg: DQNConfig, n: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    obs = {
        "location_map": torch.randint(0, cfg.n_location_classes, (n, 88, 88), generator=g),
        "position": torch.rand(n, 2, generator=g) * 87,
        "touch": torch.randn(n, cfg.touch_dim, generator=g),
        "affordance": torch.eye(4)[torch.randint(0, 4, (n,), generator=g)],
    }
    if cfg.has_affordance_map:
        obs["affordance_map"] = torch.randint(0, 256, (n, 88, 88), generator=g, dtype=torch.uint8)
    return obs


# --------------------------------------------------------------------------------------------
# Factorised max / argmax


def test_factorised_max_and_argmax_equal_brute_force_over_40_actions() -> None:
    cfg = DQNConfig.tiny()
    net = build_network(cfg, seed=0)
    with torch.no_grad():
        bq = net(random_observations(cfg, 16))
    # Branches are centred: each sums to zero over its actions.
    assert torch.allclose(bq.direction.sum(1), torch.zeros(16), atol=1e-5)
    assert torch.allclose(bq.step.sum(1), torch.zeros(16), atol=1e-5)
    for b in range(16):
        table = {}
        for d, m in itertools.product(range(8), range(5)):
            table[(d, m)] = float(bq.value[b] + bq.direction[b, d] + bq.step[b, m])
        best = max(table, key=table.__getitem__)
        assert float(bq.max()[b]) == pytest.approx(table[best], abs=1e-5)
        d_star, m_star = (int(x[b]) for x in bq.greedy())
        assert (d_star, m_star) == best
        assert int(bq.greedy_joint()[b]) == joint_index(*best)
        joint = bq.joint()[b]
        for (d, m), q in table.items():
            assert float(joint[joint_index(d, m)]) == pytest.approx(q, abs=1e-5)
        # The state value is the mean of Q over all 40 joint actions.
        assert float(bq.value[b]) == pytest.approx(np.mean(list(table.values())), abs=1e-5)


def test_factorised_argmax_on_hand_made_branches() -> None:
    bq = BranchQ(
        value=torch.tensor([0.5]),
        direction=torch.tensor([[0.1, -0.3, 0.9, 0.0, -0.2, -0.1, -0.3, -0.1]]),
        step=torch.tensor([[-0.5, 0.25, 0.0, 0.5, -0.25]]),
    )
    assert bq.greedy_joint().tolist() == [2 * 5 + 3]
    assert float(bq.max()) == pytest.approx(0.5 + 0.9 + 0.5)
    assert int(bq.joint().argmax()) == 13


# --------------------------------------------------------------------------------------------
# TD target


def test_td_target_masks_terminals_and_uses_the_online_argmax() -> None:
    gamma = 0.9
    # Online network prefers (d=1, m=0); the target network prefers (d=0, m=1).
    online = BranchQ(
        value=torch.zeros(3),
        direction=torch.tensor([[0.0, 1.0] + [0.0] * 6] * 3),
        step=torch.tensor([[1.0, 0.0, 0.0, 0.0, 0.0]] * 3),
    )
    target = BranchQ(
        value=torch.tensor([2.0, 2.0, 2.0]),
        direction=torch.tensor([[3.0, 0.5] + [0.0] * 6] * 3),
        step=torch.tensor([[0.25, 4.0, 0.0, 0.0, 0.0]] * 3),
    )
    r = torch.tensor([1.5, 0.0, 0.3])
    terminal = torch.tensor([1.0, 0.0, 1.0])
    y = td_target(r, terminal, online, target, gamma, double=True)
    # Terminal rows: y = r. Row 1: y = 0 + 0.9 * Q_target(s', (1, 0)) = 0.9 * (2 + 0.5 + 0.25).
    assert y.tolist() == pytest.approx([1.5, 0.9 * 2.75, 0.3])
    y_plain = td_target(r, terminal, online, target, gamma, double=False)
    assert y_plain.tolist() == pytest.approx([1.5, 0.9 * (2 + 3 + 4), 0.3])
    # Timeouts are not terminals: a zero terminal flag always bootstraps.
    y_all = td_target(r, torch.zeros(3), online, target, gamma)
    assert y_all.tolist() == pytest.approx([1.5 + 0.9 * 2.75, 0.9 * 2.75, 0.3 + 0.9 * 2.75])


# --------------------------------------------------------------------------------------------
# Reward and action space


def test_reward_values_by_hand() -> None:
    e = math.e
    by_hand = {
        0: 1.5,  # 1 + 1/(1 + 1)
        1: 1 + 1 / (1 + e),  # 1.268941...
        2: 1 + 1 / (1 + e * e),  # 1.119203...
        3: 1 + 1 / (1 + e**3),  # 1.047426...
        4: 1 + 1 / (1 + e**4),  # 1.017986...
        5: 1 + 1 / (1 + e**5),  # 1.006693...
    }
    decimals = {0: 1.5, 1: 1.2689414, 2: 1.1192029, 3: 1.0474259, 4: 1.0179862, 5: 1.0066929}
    for p, value in by_hand.items():
        assert reward(True, p) == pytest.approx(value, abs=1e-12)
        assert reward(True, p) == pytest.approx(decimals[p], abs=1e-7)
        assert reward(False, p) == 0.0
    np.testing.assert_allclose(success_reward(np.arange(6)), list(decimals.values()), atol=1e-7)


def test_joint_index_round_trip() -> None:
    seen = set()
    for d in range(8):
        for m in range(5):
            j = joint_index(d, m)
            assert 0 <= j < N_MOVES
            assert split_joint_index(j) == (d, m)
            seen.add(j)
    assert seen == set(range(40))
    arr = np.arange(40)
    d, m = split_joint_index(arr)
    np.testing.assert_array_equal(joint_index(d, m), arr)
    t = torch.arange(40)
    td, tm = split_joint_index(t)
    assert torch.equal(joint_index(td, tm), t)


def test_directions_and_step_sizes() -> None:
    assert DIRECTIONS[:4] == ("left", "right", "up", "down") and len(STEP_SIZES_PX) == 5
    np.testing.assert_allclose(np.linalg.norm(DIRECTION_VECTORS, axis=1), 1.0)
    p = np.array([40.0, 40.0])
    for name, (dx, dy) in {"left": (-6, 0), "right": (6, 0), "up": (0, -6), "down": (0, 6)}.items():
        q = move(p, joint_index(DIRECTIONS.index(name), 1))  # step 1 = 6 px
        np.testing.assert_allclose(q, [40 + dx, 40 + dy])
    q = move(p, joint_index(DIRECTIONS.index("right-down"), 4))  # 30 px along the diagonal
    np.testing.assert_allclose(q, [40 + 30 / np.sqrt(2), 40 + 30 / np.sqrt(2)], atol=1e-5)


# --------------------------------------------------------------------------------------------
# Checkpoint


def test_checkpoint_round_trip_and_bad_checkpoint(tmp_path: Path) -> None:
    path = write_log(tmp_path, "t", n_poses=2)
    run = train_dqn(
        path,
        tmp_path / "run",
        DQNTrainConfig(max_updates=3, batch_size=8),
        config=load_transitions(path).dqn_config(**_tiny()),
    )
    learner, meta = load_dqn(run)
    assert meta["model"] == "dqn" and len(meta["metrics"]) >= 1
    data = load_transitions(path)
    obs = data.batch(np.arange(5))["observations"]
    again, _ = load_dqn(run)
    assert torch.equal(learner.branch_q(obs).joint(), again.branch_q(obs).joint())
    meta["config"]["hidden_dim"] = 8  # the weights are for another width
    (run / "checkpoint.json").write_text(json.dumps(meta))
    with pytest.raises(VtError, match="do not match"):
        load_dqn(run)


def _tiny() -> dict:
    t = DQNConfig.tiny()
    return dict(
        channels=t.channels,
        feature_dim=t.feature_dim,
        hidden_dim=t.hidden_dim,
        input_pool=t.input_pool,
    )


# --------------------------------------------------------------------------------------------
# Offline training beats the behaviour policy


def success_rate(env: ExplorationEnv, starts: list, act: Callable[..., int]) -> float:
    wins = 0
    for s in starts:
        obs = env.reset(s)
        rng = np.random.default_rng([s.seed, 7])
        while True:
            obs, _, terminal, timeout, _ = env.step(act(obs, rng))
            if terminal or timeout:
                wins += int(terminal)
                break
    return wins / len(starts)


@pytest.fixture
def one_thread() -> Iterator[None]:
    """Train on one thread: on a shared 2-core machine two OpenMP threads contend and run slower."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def random_versus_offline_dqn(
    sim: Any,
    env: ExplorationEnv,
    out: Path,
    test_configs: list[str],
    n_poses: int,
    n_updates: int,
    n_location_classes: int,
    algo: str = "dqn",
    cql_alpha: float = 1.0,
) -> tuple[float, float, dict[str, Any]]:
    """Log ``n_poses`` random-policy grasp episodes per configuration, train the tiny DQN offline
    from the file, and return the success rates within the budget (random, DQN) over fresh
    episodes (20 new poses per configuration), with the run's checkpoint.json."""
    from vtmodels.rl.transitions import write_transitions

    starts = episode_starts(sim.config_names, sim.sample_pose, ["grasp"], n_poses, [1], seed=0)
    log = roll_transitions(env, starts, RandomPolicy())
    path = write_transitions(
        log,
        out / "t.h5",
        config_names=sim.config_names,
        test_configs=test_configs,
        policy="random",
        n_location_classes=n_location_classes,
        provenance={},
    )
    data = load_transitions(path)
    train = DQNTrainConfig(
        algo=algo,
        cql_alpha=cql_alpha,
        max_updates=n_updates,
        batch_size=32,
        lr=1e-3,
        gamma=0.9,
        target_update_interval=50,
        seed=0,
    )
    learner, meta = load_dqn(train_dqn(path, out / "run", train, data.dqn_config(**_tiny())))
    eval_starts = episode_starts(sim.config_names, sim.sample_pose, ["grasp"], 20, [1], seed=99)
    random_rate = success_rate(env, eval_starts, RandomPolicy())
    dqn_rate = success_rate(
        env, eval_starts, lambda obs, rng: int(learner.act(stack_observations([obs]))[0])
    )
    return random_rate, dqn_rate, meta


@pytest.mark.parametrize(("algo", "alpha"), [("dqn", 0.0), ("cql", 0.1)])
def test_offline_learner_beats_the_random_behaviour_policy(
    tmp_path: Path, one_thread: None, algo: str, alpha: float
) -> None:
    """The plain DQN, and CQL with a light conservative weight: on a random log CQL(H) pulls
    the policy toward the logged (uniform) actions, so at alpha 1 it stays near the behaviour
    (measured with the 3-30 px steps: random 0.10, alpha 0.1 0.60, dqn 0.69; with the 3-15 px
    steps alpha 1 had 0.21 against random's 0.20)."""
    sim = FakeSimulator()
    env = ExplorationEnv(sim, "t", oracle_location_map(sim), config=EnvConfig(budget=4))
    random_rate, dqn_rate, meta = random_versus_offline_dqn(
        sim,
        env,
        tmp_path,
        ["bar/w2"],
        n_poses=20,
        n_updates=300,
        n_location_classes=5,
        algo=algo,
        cql_alpha=alpha,
    )
    assert meta["learner"]["algo"] == algo
    # Held-out TD error and the other offline metrics are recorded per epoch.
    assert all(np.isfinite(m["td_error"]) for m in meta["metrics"])
    # 80 evaluation episodes (new poses, all four configurations); the random policy succeeds
    # 1 time in 10 at this seed, the learnt policies 3 in 5 or more.
    assert dqn_rate >= random_rate + 0.25, (dqn_rate, random_rate)


@pytest.mark.slow
def test_offline_dqn_beats_random_in_the_built_in_simulator(
    tmp_path: Path, one_thread: None
) -> None:
    """sim-vtgp grasps, state T (regions + tactile), logged by the random policy: the DQN trained
    offline from that file succeeds more often, within the 5-attempt budget, than the policy that
    logged it, by more than two standard errors of the difference over 300 fresh episodes
    (measured with the 3-30 px steps and the default time-aware, bounded network: 37.3 % against
    18.7 %, 5.2 standard errors, from 40 logged poses per configuration)."""
    from vtdata.sim import Simulator
    from vtmodels.rl.rollouts import location_source

    sim = Simulator("sim-vtgp")
    env = ExplorationEnv(
        sim, "t", location_source(sim, {"kind": "oracle"}), config=EnvConfig(budget=5)
    )
    random_rate, dqn_rate, _ = random_versus_offline_dqn(
        sim,
        env,
        tmp_path,
        ["I/w0", "T/w4", "X/w2"],
        n_poses=40,
        n_updates=1500,
        n_location_classes=6,
    )
    n = 20 * len(sim.config_names)
    se = math.sqrt((random_rate * (1 - random_rate) + dqn_rate * (1 - dqn_rate)) / n)
    assert dqn_rate - random_rate > 2 * se, (dqn_rate, random_rate, se)
