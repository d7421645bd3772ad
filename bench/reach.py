"""How far can one move from the last exploration get? ``python bench/reach.py DATA.h5 --splits S``

The RL frameworks of Table IV make their attempt by one move of the DQN from the last
exploration: 8 directions times 5 step sizes, 40 landing points. This prints, on the test
configurations of one fold of a ``vt simulate`` dataset, with the same episode starts as ``vt
eval-policy`` (random poses, ``--explorations`` random explorations), the mean over starts of
the true success probability (``point_success_probability``: each point's share of ``--draws``
noise-free trials with fresh friction and force draws, as the ``oracle`` row computes it):

* ``oracle``: of the best object pixel (the ceiling of any one-attempt choice);
* ``last``: of the last exploration's own point;
* one column per step-size set: of the best of that set's 40 landing points, the ceiling of a
  one-move policy with those steps (the first is the set in ``vtmodels.rl.explore_env``).

With ``--model RUN`` (a ``vt train agn`` run of the same fold) it also tries, on the same starts,
the landing point of highest map value on the object (the logging policy's greedy move,
``MapGreedyPolicy``) and the map's argmax over the object's pixels (the non-RL frameworks'
attempt), and prints the share of those attempts that succeed.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from vtdata import schema as S
from vtdata.store import file_sha256, load_dataset
from vtmodels.rl.explore_env import (
    DIRECTION_VECTORS,
    STEP_SIZES_PX,
    EnvConfig,
    ExplorationEnv,
    map_argmax,
    oracle_location_map,
)
from vtmodels.rl.frameworks import oracle_point, point_success_probability
from vtmodels.rl.rollouts import (
    MapGreedyPolicy,
    affordance_source,
    episode_starts,
    held_out_configs,
    location_source,
    simulator_of,
)

OTHER_STEPS = {"3-15": (3.0, 6.0, 9.0, 12.0, 15.0), "4-44": (4.0, 10.0, 20.0, 32.0, 44.0)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data")
    ap.add_argument("--splits", default=None)
    ap.add_argument("--fold", type=int, default=0)
    ap.add_argument("--setting", default="seen")
    ap.add_argument("--poses", type=int, default=20, help="poses per test configuration")
    ap.add_argument("--explorations", type=int, default=2)
    ap.add_argument("--draws", type=int, default=16)
    ap.add_argument("--model", default=None, help="an affordance run (vt train agn-t) to follow")
    args = ap.parse_args()
    t0 = time.perf_counter()
    ds = load_dataset(args.data)
    sim = simulator_of(ds)
    held = held_out_configs(ds, file_sha256(args.data), args.splits, args.fold, args.setting)
    env = ExplorationEnv(sim, "t", oracle_location_map(sim), None, EnvConfig())
    model = None if args.model is None else affordance_source("agn-t", args.model)
    maps = None
    if model is not None:
        maps = ExplorationEnv(sim, "agn-t", location_source(sim, {"kind": "oracle"}), model)
    sets = {"current": STEP_SIZES_PX, **OTHER_STEPS}
    print(f"test configurations {', '.join(held.test_configs)}; e = {args.explorations}")
    print(
        "affordance | starts | oracle | last | "
        + " | ".join(f"{k} {tuple(int(s) for s in v)}" for k, v in sets.items())
    )
    for aff in ("grasp", "push_translate"):
        if S.AFFORDANCE_RULES[aff][0] not in sim.actions:
            continue
        starts = episode_starts(
            list(held.test_configs), sim.sample_pose, [aff], args.poses, [args.explorations], 0
        )
        cols: dict[str, list[float]] = {"oracle": [], "last": [], **{k: [] for k in sets}}
        for st in starts:
            env.reset(st)
            ep = env.episode
            assert ep is not None
            last = ep.explorations[-1].point.astype(np.float64)
            rng = np.random.default_rng([st.seed, 9])
            best = oracle_point(sim, st.config_name, st.pose, aff, rng, args.draws)[1]
            cols["oracle"].append(best)
            groups = {"last": last[None]}
            for k, steps in sets.items():
                groups[k] = np.array([last + s * d for d in DIRECTION_VECTORS for s in steps])
            for k, pts in groups.items():
                pts = np.clip(pts, 0.0, S.IMAGE_SIZE - 1.0)
                prob = point_success_probability(
                    sim, st.config_name, st.pose, aff, pts, rng, args.draws
                )
                cols[k].append(float(prob.max()))
        print(f"{aff} | {len(starts)} | " + " | ".join(f"{np.mean(v):.3f}" for v in cols.values()))
        if maps is None:
            continue
        local = argmax = 0
        for st in starts:
            obs = maps.reset(st)
            action = MapGreedyPolicy()(obs, np.random.default_rng([st.seed, 1]))
            local += int(maps.step(action)[4]["success"])
            obs = maps.reset(st)
            amap = np.where(obs["location_map"] > 0, obs["affordance_map"].astype(float), -1.0)
            argmax += int(maps.try_at(map_argmax(amap)).success)
        n = len(starts)
        print(f"{aff}: map's best landing point {local / n:.3f}, map's argmax {argmax / n:.3f}")
    print(f"took {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
