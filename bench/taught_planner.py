"""How far can T+RL's state take a network? ``python bench/taught_planner.py DATA.h5 --splits S``

The ceiling of a map-free planner (state ``t``: the location map, the last exploration's point
and touch, the affordance) for a network trained on the training configurations of one fold:
the DQN's own network is taught the true one-attempt success probability of every one of the
41 actions (the 40 moves and the attempt at the ``centroid`` rule's peak) of every start, by
cross-entropy, instead of learning it from logged rewards. It is then scored on the fold's test
configurations: the mean over starts of the true success probability of its best action (as
``point_success_probability`` computes it, ``--draws`` noise-free trials per point). Beside it,
on the same starts: the peak action alone (where T+RL tries first) and the best of the 41
actions for the true configuration (what a perfect reader of the state's history could do with
one action).

``--landing`` also teaches the network with the landing branch (``DQNConfig.landing_branch``:
a joint term per action from its landing point and move, with a context from the touch), which
the three additive branches cannot express.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from vtdata import schema as S
from vtdata.store import file_sha256, load_dataset
from vtmodels.rl.dqn import DQNConfig, build_network
from vtmodels.rl.dqn_train import ObservationStats
from vtmodels.rl.explore_env import (
    PEAK_ACTION,
    EnvConfig,
    ExplorationEnv,
    landing_points,
    oracle_location_map,
)
from vtmodels.rl.frameworks import point_success_probability
from vtmodels.rl.rollouts import (
    episode_starts,
    held_out_configs,
    simulator_of,
    stack_observations,
)


def labelled_starts(
    env: ExplorationEnv, sim: Any, starts: list[Any], draws: int, seed: int
) -> tuple[dict[str, torch.Tensor], np.ndarray]:
    """Observations of every start and the true success probability of its 41 actions."""
    rng = np.random.default_rng(seed)
    rows, probs = [], []
    for start in starts:
        obs = env.reset(start)
        points = np.concatenate([landing_points(obs["position"]), obs["peak"][None]], axis=0)
        probs.append(
            point_success_probability(
                sim, start.config_name, start.pose, start.affordance, points, rng, draws
            )
        )
        rows.append(obs)
    return stack_observations(rows), np.stack(probs).astype(np.float32)


def teach(
    cfg: DQNConfig,
    obs: dict[str, torch.Tensor],
    probs: np.ndarray,
    steps: int,
    seed: int,
) -> torch.nn.Module:
    """The network fitted by cross-entropy to the success probabilities of all its actions."""
    net = build_network(cfg, seed)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    target = torch.from_numpy(probs)
    gen = torch.Generator().manual_seed(seed)
    n = target.shape[0]
    for _ in range(steps):
        idx = torch.randint(0, n, (64,), generator=gen)
        batch = {k: v[idx] for k, v in obs.items()}
        loss = F.binary_cross_entropy_with_logits(net(batch).logits(), target[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    return net


def chosen(net: torch.nn.Module, obs: dict[str, torch.Tensor]) -> np.ndarray:
    with torch.no_grad():
        return net(obs).logits().argmax(dim=1).numpy()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data")
    ap.add_argument("--splits", default=None)
    ap.add_argument("--fold", type=int, default=0)
    ap.add_argument("--setting", default="seen")
    ap.add_argument("--poses", type=int, default=40, help="poses per training configuration")
    ap.add_argument("--test-poses", type=int, default=100, help="poses per test configuration")
    ap.add_argument("--draws", type=int, default=8)
    ap.add_argument("--steps", type=int, default=3000, help="updates of 64 starts")
    ap.add_argument("--landing", action="store_true", help="also teach the landing branch")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    ds = load_dataset(args.data)
    sim = simulator_of(ds)
    held = held_out_configs(ds, file_sha256(args.data), args.splits, args.fold, args.setting)
    train_configs = [c for c in sim.config_names if c not in held.test_configs]
    env = ExplorationEnv(
        sim, "t", oracle_location_map(sim), None, EnvConfig(budget=5, peak_action=True)
    )
    affs = [a for a in ("grasp", "push_translate") if S.AFFORDANCE_RULES[a][0] in sim.actions]

    def starts(configs: list[str], poses: int, seed: int) -> list[Any]:
        return episode_starts(configs, sim.sample_pose, affs, poses, (1, 2), seed)

    train_starts = starts(train_configs, args.poses, args.seed)
    train_obs, train_p = labelled_starts(env, sim, train_starts, args.draws, args.seed)
    test_starts = starts(list(held.test_configs), args.test_poses, args.seed + 1)
    test_obs, test_p = labelled_starts(env, sim, test_starts, args.draws, args.seed + 1)
    print(
        f"train {len(train_p)} starts on {len(train_configs)} configurations, test "
        f"{len(test_p)} on {', '.join(held.test_configs)}; labelled in "
        f"{time.perf_counter() - t0:.0f} s"
    )
    stats = ObservationStats.fit(train_obs["touch"].numpy())
    train_obs["touch"] = stats.apply(train_obs["touch"])
    test_obs["touch"] = stats.apply(test_obs["touch"])
    n_loc = int(max(train_obs["location_map"].max(), test_obs["location_map"].max())) + 1
    base = dict(
        has_affordance_map=False,
        touch_dim=int(train_obs["touch"].shape[1]),
        n_location_classes=max(n_loc, 2),
        input_pool=2,
        horizon=5,
        peak_action=True,
    )
    nets = {"three branches": DQNConfig(**base)}
    if args.landing:
        nets["landing branch"] = DQNConfig(**base, landing_branch=True)
    columns: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, cfg in nets.items():
        t1 = time.perf_counter()
        net = teach(cfg, train_obs, train_p, args.steps, args.seed)
        columns[name] = (chosen(net, train_obs), chosen(net, test_obs))
        print(f"taught {name} in {time.perf_counter() - t1:.0f} s")
    aff_of = np.array([s.affordance for s in test_starts])
    e_of = np.array([s.n_explorations for s in test_starts])
    train_aff = np.array([s.affordance for s in train_starts])
    print(
        "affordance | e | starts | peak | "
        + " | ".join(f"taught, {k} (train)" for k in columns)
        + " | best of 41"
    )
    for aff in affs:
        tm = np.flatnonzero(train_aff == aff)
        for e in (1, 2):
            rows = np.flatnonzero((aff_of == aff) & (e_of == e))
            cells = [f"{100 * test_p[rows, PEAK_ACTION].mean():.1f}"]
            for tr, te in columns.values():
                cells.append(
                    f"{100 * test_p[rows, te[rows]].mean():.1f} "
                    f"({100 * train_p[tm, tr[tm]].mean():.1f})"
                )
            cells.append(f"{100 * test_p[rows].max(axis=1).mean():.1f}")
            print(f"{aff} | {e} | {rows.size} | " + " | ".join(cells))
    print(f"took {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
