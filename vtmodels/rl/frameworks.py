"""How each row of Table IV acts on one episode start (paper section IV-C; DESIGN 8).

* The non-RL frameworks ``baseline``, ``agn``, ``agn-t``: one attempt at the argmax of the
  model's map over the object's pixels after the explorations (:func:`non_rl_framework`).
* The RL frameworks ``t+rl``, ``agn+rl``, ``agn-t+rl``: the DQN's greedy actions from the last
  exploration (:func:`rl_framework`): a move, or where the DQN was trained with it the peak
  action, an attempt where the state's map is highest (for T+RL, at the `centroid` rule's pixel),
  with the learnt value of the start state,
  ``V(s_0) = max_a Q(s_0, a)``, beside the discounted return the greedy policy then gets,
  ``G = sum_{p=1..P} gamma^(p-1) r_p`` (the reward and the discount the DQN was trained with;
  P attempts until success or the budget), so an over- or under-estimating learner shows.
* Reference rows on the same starts: ``random``, one attempt where a random explorer tries
  (:meth:`Simulator.sample_exploration`, the floor), and on simulated data ``oracle``, one
  attempt at the object pixel whose success probability for the true configuration is highest
  (the simulator's oracle, :func:`oracle_point`: the ceiling of any one-attempt choice on the
  object, which no framework can see).

Every framework draws the explorations and the trial noise of a start from the start's seed
(:class:`ExplorationEnv`), so all rows see the same object, pose, explorations and noise; the
reference rows draw their own choices from separate streams of that seed.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from vtdata import schema as S
from vtmodels.rl.explore_env import (
    ENV_AFFORDANCES,
    EnvConfig,
    EpisodeStart,
    ExplorationEnv,
    ModelAffordanceMap,
    peak_point,
)

NON_RL = ("baseline", "agn", "agn-t")
RL = ("t+rl", "agn+rl", "agn-t+rl")
REFERENCES = ("random", "oracle")  # the floor and (simulated data) the ceiling
ORACLE_DRAWS = 16  # trials per object pixel in the oracle's success probability


class Attempt(NamedTuple):
    """What one framework did from one start: the first attempt's success, success within the
    budget, attempts used; for RL frameworks the start state's learnt value and the discounted
    return its greedy policy got (None elsewhere)."""

    success: bool
    within_budget: bool
    attempts: int
    start_value: float | None = None
    greedy_return: float | None = None


@dataclass
class Framework:
    """How one framework acts: ``attempt(start)`` returns an :class:`Attempt`."""

    name: str
    attempt: Callable[[EpisodeStart], Attempt]
    affordances: tuple[str, ...]
    provenance: dict[str, Any]


def _empty_location(image: np.ndarray, object_name: str, pose: np.ndarray) -> np.ndarray:
    return np.zeros(image.shape[:2], dtype=np.uint8)


def _empty_affordance(image: np.ndarray, explorations: Any, affordance: str) -> np.ndarray:
    return np.zeros(image.shape[:2], dtype=np.float32)


def _exploring_env(sim: Any) -> ExplorationEnv:
    """An environment that only draws and tries the explorations (empty maps, F/T touch)."""
    return ExplorationEnv(sim, "agn", _empty_location, _empty_affordance)


def _sim_affordances(sim: Any) -> tuple[str, ...]:
    return tuple(a for a in ENV_AFFORDANCES if S.AFFORDANCE_RULES[a][0] in sim.actions)


def non_rl_framework(
    sim: Any, name: str, run: Path, location_spec: Mapping[str, Any] | None = None
) -> Framework:
    """Attempt the argmax of the model's map after the explorations (paper: "a simple motion
    planning module directly utilizing the affordance model outputs").

    The argmax is taken over the pixels the location map labels as object (the same location
    source as the RL frameworks': ``location_spec``, default the simulator's regions): the AGN
    loss supervises the map only at manipulation points, all of them on the object, so off the
    object the map is unconstrained and its global maximum often sits in an image corner. Where
    the location map finds no object, the whole map is used. The point is
    :func:`vtmodels.rl.explore_env.peak_point`, where the RL frameworks' peak action tries.
    """
    from vtmodels.rl.rollouts import location_source

    amap = ModelAffordanceMap.from_run(run)
    spec = dict(location_spec or {"kind": "oracle"})
    location = location_source(sim, spec)
    env = _exploring_env(sim)

    def attempt(start: EpisodeStart) -> Attempt:
        env.reset(start)
        ep = env.episode
        assert ep is not None
        m = amap(ep.image, ep.explorations, start.affordance)
        ok = env.try_at(peak_point(m, location(ep.image, ep.object_name, ep.start.pose))).success
        return Attempt(ok, ok, 1)

    affs = tuple(a for a in ENV_AFFORDANCES if amap.answers(a))
    prov = {
        "run": str(run),
        "model": amap.name,
        "weights_sha256": amap.meta.get("weights_sha256"),
        **amap.training(),
        "argmax_over": {"object pixels of": spec},
    }
    return Framework(name, attempt, affs, prov)


def rl_framework(sim: Any, name: str, run: Path, budget: int) -> Framework:
    """The DQN's greedy moves from the last exploration, with the state its transitions used;
    each attempt also reports ``V(s_0)`` and the discounted return (module docstring)."""
    from vtmodels.rl.dqn_train import DQNTrainConfig, load_dqn
    from vtmodels.rl.rollouts import affordance_source, location_source, stack_observations

    learner, meta = load_dqn(run)
    gamma = learner.train_config.gamma
    tprov = meta["transitions"]
    state = tprov["state"]
    prov = tprov.get("provenance", {})
    model = prov.get("affordance_model")
    amap = affordance_source(state, None if model is None else model["run"])
    loc = location_source(sim, prov.get("location", {"kind": "oracle"}))
    # A time-aware DQN's value is over the budget it was trained for: its episodes run as long.
    budget = learner.config.horizon or budget
    env_cfg = EnvConfig(budget=budget, peak_action=learner.config.peak_action)
    env = ExplorationEnv(sim, state, loc, amap, env_cfg)

    def attempt(start: EpisodeStart) -> Attempt:
        obs = env.reset(start)
        first = None
        start_value = None
        ret = 0.0
        while True:
            q = learner.branch_q(stack_observations([obs]))
            if start_value is None:
                start_value = float(q.max()[0])
            action = int(q.greedy_joint()[0])
            obs, r, terminal, timeout, info = env.step(action)
            ret += gamma ** (int(info["p"]) - 1) * float(r)
            if first is None:
                first = bool(info["success"])
            if terminal or timeout:
                return Attempt(first, bool(terminal), int(info["p"]), start_value, ret)

    affs = tuple(
        a
        for a in prov.get("affordances", ENV_AFFORDANCES)
        if a in ENV_AFFORDANCES and (amap is None or amap.answers(a))
    )
    logged = prov.get("config", {})
    policy = tprov.get("policy")
    out = {
        "run": str(run),
        "state": state,
        "learner": meta.get("learner", DQNTrainConfig.from_dict(meta["train_config"]).learner()),
        "behaviour": {
            "policy": policy,
            "epsilon": tprov.get("epsilon", None if policy == "random" else logged.get("epsilon")),
            "poses": logged.get("n_poses"),
            "guided_by": prov.get("behaviour_model"),
        },
        "network": learner.config.to_dict(),
        "actions": learner.config.n_actions,
        "transitions_sha256": tprov.get("sha256"),
        "affordance_model": model,
        "cross_fit": prov.get("cross_fit"),
        "location": prov.get("location"),
    }
    return Framework(name, attempt, affs, out)


def random_framework(sim: Any) -> Framework:
    """One attempt where a random explorer tries (uniform over the object's area for a grasp,
    over its outline for a push), after the same explorations as every framework."""
    env = _exploring_env(sim)

    def attempt(start: EpisodeStart) -> Attempt:
        env.reset(start)
        ep = env.episode
        assert ep is not None
        rng = np.random.default_rng([start.seed, 2])  # its own stream: the trial noise is shared
        point, _ = sim.sample_exploration(ep.object_name, ep.start.pose, ep.action, rng)
        ok = env.try_at(np.asarray(point)).success
        return Attempt(ok, ok, 1)

    prov = {"reference": "where a random explorer tries (Simulator.sample_exploration)"}
    return Framework("random", attempt, _sim_affordances(sim), prov)


def point_success_probability(
    sim: Any,
    config_name: str,
    pose: np.ndarray,
    affordance: str,
    points: np.ndarray,
    rng: np.random.Generator,
    n_draws: int = ORACLE_DRAWS,
) -> np.ndarray:
    """Success probability of ``affordance`` at each of ``points`` [n, 2] (x, y px) for the true
    configuration at ``pose``, tried with the explorer's angle there: each point's share of
    successes over ``n_draws`` noise-free trials with fresh friction and force draws (as
    :func:`vtdata.sim.oracle.success_probability`). float64 [n]."""
    from vtdata.sim.simulator import N_UNIFORM, TrialNoise

    config = sim.config_names.index(config_name)
    object_name = sim.object_names[sim.config_object[config]]
    action, good = S.AFFORDANCE_RULES[affordance]
    points = np.asarray(points, dtype=np.float64)
    angles = np.array([sim.action_angle(object_name, pose, action, p) for p in points])
    reps = np.repeat(np.arange(points.shape[0]), n_draws)
    noise = TrialNoise.noise_free(rng.random((reps.size, N_UNIFORM)))
    batch = sim.try_batch(
        config,
        action,
        np.repeat(np.asarray(pose, np.float64).reshape(1, 3), reps.size, axis=0),
        points[reps],
        angles[reps],
        noise,
    )
    return (np.asarray(batch.outcome).reshape(-1, n_draws) == good).mean(axis=1)


def oracle_point(
    sim: Any,
    config_name: str,
    pose: np.ndarray,
    affordance: str,
    rng: np.random.Generator,
    n_draws: int = ORACLE_DRAWS,
) -> tuple[np.ndarray, float]:
    """The object pixel (x, y px) with the highest success probability for ``affordance`` on
    the true configuration at ``pose`` (:func:`point_success_probability`), and that
    probability."""
    config = sim.config_names.index(config_name)
    object_name = sim.object_names[sim.config_object[config]]
    rows, cols = np.nonzero(np.asarray(sim.cell_map(object_name, pose)) >= 0)
    points = np.stack([cols, rows], axis=1).astype(np.float64)  # (n, 2): x, y
    prob = point_success_probability(sim, config_name, pose, affordance, points, rng, n_draws)
    best = int(np.argmax(prob))
    return points[best].astype(np.float32), float(prob[best])


def oracle_framework(sim: Any) -> Framework:
    """One attempt at :func:`oracle_point` of the start's true configuration (the ceiling)."""
    env = _exploring_env(sim)
    cache: dict[tuple[str, bytes, str], np.ndarray] = {}

    def attempt(start: EpisodeStart) -> Attempt:
        env.reset(start)
        pose = np.asarray(start.pose, np.float32)
        key = (start.config_name, pose.tobytes(), start.affordance)
        if key not in cache:  # the same pose at every e: one search per pose
            rng = np.random.default_rng([start.seed, 3])
            cache[key] = oracle_point(sim, start.config_name, pose, start.affordance, rng)[0]
        ok = env.try_at(cache[key]).success
        return Attempt(ok, ok, 1)

    prov = {
        "reference": "the object pixel of highest oracle success probability for the true"
        " configuration",
        "oracle_draws": ORACLE_DRAWS,
    }
    return Framework("oracle", attempt, _sim_affordances(sim), prov)


__all__ = [
    "NON_RL",
    "REFERENCES",
    "RL",
    "Attempt",
    "Framework",
    "non_rl_framework",
    "oracle_framework",
    "oracle_point",
    "point_success_probability",
    "random_framework",
    "rl_framework",
]
