"""Rolling a behaviour policy in the exploration environment and logging its transitions.

``vt transitions`` (:func:`log_transitions`): the behaviour policies (uniform, map-greedy,
epsilon-greedy over a map or a trained DQN), the episode starts (poses, affordances and numbers
of explorations per configuration), the sources of the state's maps (the affordance model, the
simulator's regions or a location classifier), the held-out configurations of a fold, and the
rollouts written as a transitions file (:mod:`vtmodels.rl.transitions`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from vtdata import schema as S
from vtdata.errors import VtError
from vtmodels.rl.explore_env import (
    DIRECTIONS,
    PEAK_ACTION,
    STATES,
    STEP_SIZES_PX,
    EnvConfig,
    EpisodeStart,
    ExplorationEnv,
    landing_points,
    map_value_at,
    n_actions,
    simulator_of,
)
from vtmodels.rl.transitions import TransitionLog, write_transitions

POLICIES = ("random", "eps-greedy")


# --------------------------------------------------------------------------------------------
# Behaviour policies


class BehaviourPolicy(Protocol):
    name: str

    def __call__(self, obs: Mapping[str, np.ndarray], rng: np.random.Generator) -> int: ...


def uniform_action(obs: Mapping[str, np.ndarray], rng: np.random.Generator) -> int:
    """A uniform draw over the observation's actions: the 40 moves, and the peak action where
    the observation carries a peak."""
    return int(rng.integers(n_actions("peak" in obs)))


class RandomPolicy:
    """Uniform over the joint actions (40 moves, and the peak action where there is one)."""

    name = "random"

    def __call__(self, obs: Mapping[str, np.ndarray], rng: np.random.Generator) -> int:
        return uniform_action(obs, rng)


class MapGreedyPolicy:
    """Moves to the landing point with the highest affordance-map value among those on the
    object (the location map's foreground; all of them where none is), the peak action's point
    (the observation's ``peak``) among them where there is one, which wins its ties; other ties
    are broken at random. The map is the observation's, else ``map_fn()``'s (a map the state
    does not carry, such as an AGN-T map guiding the log of state ``t``), else the location
    foreground. With a map of its own the state's peak is that map's highest object pixel, so
    the policy then always takes the peak action: where the planner without RL would try."""

    name = "map-greedy"

    def __init__(self, map_fn: Callable[[], np.ndarray] | None = None) -> None:
        self.map_fn = map_fn

    def __call__(self, obs: Mapping[str, np.ndarray], rng: np.random.Generator) -> int:
        points = landing_points(obs["position"])
        if "peak" in obs:
            points = np.concatenate([points, np.asarray(obs["peak"], np.float32)[None]])
        on_object = obs["location_map"] > 0
        if "affordance_map" in obs:
            amap = obs["affordance_map"]
        elif self.map_fn is not None:
            amap = self.map_fn()
        else:
            amap = on_object
        values = map_value_at(np.asarray(amap, dtype=np.float64), points)
        landed = map_value_at(np.asarray(on_object), points).astype(bool)
        if landed.any():
            values = np.where(landed, values, -np.inf)
        best = np.flatnonzero(values >= values.max() - 1e-9)
        if "peak" in obs and PEAK_ACTION in best:
            return PEAK_ACTION
        return int(rng.choice(best))


class EpsilonGreedyPolicy:
    """With probability ``epsilon`` a uniform action, else ``greedy``'s action."""

    name = "eps-greedy"

    def __init__(
        self, greedy: Callable[[Mapping[str, np.ndarray], np.random.Generator], int], epsilon: float
    ) -> None:
        if not 0.0 <= epsilon <= 1.0:
            raise VtError(f"epsilon {epsilon} is outside [0, 1]")
        self.greedy = greedy
        self.epsilon = epsilon

    def __call__(self, obs: Mapping[str, np.ndarray], rng: np.random.Generator) -> int:
        if rng.random() < self.epsilon:
            return uniform_action(obs, rng)
        return int(self.greedy(obs, rng))


def stack_observations(rows: Sequence[Mapping[str, np.ndarray]]) -> dict[str, torch.Tensor]:
    """A list of single observations -> a batch dict of tensors (leading axis B)."""
    keys = rows[0].keys()
    return {k: torch.from_numpy(np.stack([np.asarray(r[k]) for r in rows])) for k in keys}


# --------------------------------------------------------------------------------------------
# Rollouts


def roll_episode(
    env: ExplorationEnv, start: EpisodeStart, policy: BehaviourPolicy, log: TransitionLog
) -> bool:
    """Run one episode of ``policy`` from ``start`` into ``log``; True if it succeeded."""
    obs = env.reset(start)
    rng = np.random.default_rng([start.seed, 1])  # the policy's own stream
    log.episodes.append(start)
    while True:
        action = policy(obs, rng)
        nxt, r, terminal, timeout, info = env.step(action)
        log.add(obs, action, r, nxt, terminal, timeout, info)
        obs = nxt
        if terminal or timeout:
            log.episode_success.append(bool(terminal))
            return bool(terminal)


def roll_transitions(
    env: ExplorationEnv,
    starts: Sequence[EpisodeStart],
    policy: BehaviourPolicy,
    progress: Callable[[int, int], None] | None = None,
) -> TransitionLog:
    """Roll ``policy`` from every start; returns the rows in memory."""
    log = TransitionLog(state=env.state, peak_action=env.config.peak_action)
    for i, start in enumerate(starts):
        roll_episode(env, start, policy, log)
        if progress is not None:
            progress(i + 1, len(starts))
    return log


def episode_starts(
    config_names: Sequence[str],
    poses: Callable[[np.random.Generator], np.ndarray],
    affordances: Sequence[str],
    n_poses: int,
    n_explorations: Sequence[int],
    seed: int,
) -> list[EpisodeStart]:
    """``n_poses`` poses per configuration, each with every affordance and every number of
    explorations in ``n_explorations``; every start has its own seed. Deterministic in ``seed``.

    The same pose and seed are used for all affordances and exploration counts of a pose, so
    frameworks compared on these starts see the same objects, poses and first explorations.
    """
    rng = np.random.default_rng(seed)
    starts = []
    for c, name in enumerate(config_names):
        for j in range(n_poses):
            pose = np.asarray(poses(rng), dtype=np.float32)
            ep_seed = int(np.random.SeedSequence([seed, c, j]).generate_state(1)[0])
            for aff in affordances:
                for e in n_explorations:
                    starts.append(EpisodeStart(name, pose, aff, ep_seed, n_explorations=int(e)))
    return starts


# --------------------------------------------------------------------------------------------
# Sources of the state's maps, the held-out configurations, and the whole logging run


def location_source(sim: Any, spec: Mapping[str, Any]) -> Any:
    """The location-map function a provenance ``spec`` names: ``{"kind": "oracle"}`` (the
    simulator's regions, :class:`vtmodels.rl.location.RegionLabeler`) or ``{"kind": "classifier",
    "run": RUN/, "grid_px": g}`` (a trained :mod:`vtmodels.rl.location` classifier)."""
    from vtmodels.rl.location import ClassifierLocationMap, RegionLabeler
    from vtmodels.rl.location_train import load_location

    kind = spec.get("kind")
    if kind == "oracle":
        labeler = RegionLabeler(sim)
        return lambda image, object_name, pose: labeler.region_map(object_name, pose)
    if kind == "classifier":
        model, _ = load_location(spec["run"])
        return ClassifierLocationMap(model, int(spec.get("grid_px", 4)))
    raise VtError(f"location source {spec!r}: kind must be oracle or classifier")


def location_spec(location_model: str | os.PathLike[str] | None, grid_px: int) -> dict[str, Any]:
    """Provenance of the location map: the simulator's regions, or a classifier run."""
    if location_model is None:
        return {"kind": "oracle"}
    from vtmodels.rl.location_train import load_location

    _, meta = load_location(Path(location_model))  # fails early on a bad folder
    return {
        "kind": "classifier",
        "run": str(Path(location_model).resolve()),
        "grid_px": grid_px,
        "metrics": meta.get("metrics", {}),
    }


@dataclass(frozen=True)
class HeldOut:
    """The test configurations of one fold and where they come from."""

    test_configs: tuple[str, ...]
    setting: str
    fold: int
    split_sha256: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "test_configs": list(self.test_configs),
            "setting": self.setting,
            "fold": self.fold,
            "split_sha256": self.split_sha256,
        }


def held_out_configs(
    ds: Any,
    dataset_sha256: str,
    splits_path: str | os.PathLike[str] | None,
    fold: int,
    setting: str,
    checkpoints: Sequence[Mapping[str, Any]] = (),
) -> HeldOut:
    """The test configurations of (``setting``, ``fold``): from ``splits_path``, else from the
    default split of the dataset (``make_splits(ds, 5, seed 0)``). Refuses a split that differs
    from the one an affordance checkpoint in ``checkpoints`` was trained on (its test
    configurations would leak into training)."""
    from vtdata.splits import load_splits, make_splits, splits_from_dict

    if splits_path is not None:
        splits = load_splits(splits_path, ds, dataset_sha256)
    else:
        splits = splits_from_dict(make_splits(ds, 5, 0, dataset_sha256), source="default split")
    for meta in checkpoints:
        want = meta.get("split_sha256")
        if want and want != splits.sha256:
            raise VtError(
                f"affordance model {meta.get('model')!r} was trained on split {want[:12]}, not "
                f"{splits.sha256[:12]}: pass the same --splits file it was trained with"
            )
        if meta.get("fold") is not None and (int(meta["fold"]), meta.get("setting")) != (
            fold,
            setting,
        ):
            raise VtError(
                f"affordance model {meta.get('model')!r} was trained on {meta.get('setting')} "
                f"fold {meta.get('fold')}, not {setting} fold {fold}: pass the same --fold and "
                "--setting"
            )
    f = splits.fold(setting, fold)
    return HeldOut(tuple(f.test_configs), setting, fold, splits.sha256)


def affordance_source(state: str, run: str | os.PathLike[str] | None) -> Any:
    """The affordance-map source of a state kind: None for ``t``; else the checkpoint at
    ``run``, whose modality must match the state (``agn``: no tactile, ``agn-t``: tactile)."""
    from vtmodels.rl.explore_env import ModelAffordanceMap

    if state == "t":
        if run is not None:
            raise VtError("state t (T+RL) uses no affordance model: drop --affordance-model")
        return None
    if run is None:
        raise VtError(f"state {state!r} needs --affordance-model RUN/ (a vt train agn run)")
    amap = ModelAffordanceMap.from_run(run)
    has_tactile = "tactile" in amap.modality
    if has_tactile != (state == "agn-t"):
        raise VtError(
            f"{run}: model {amap.name!r} has modality {amap.modality!r}, but state {state!r} "
            f"needs a model {'with' if state == 'agn-t' else 'without'} tactile input"
        )
    return amap


@dataclass(frozen=True)
class TransitionsConfig:
    """A logging run: ``n_poses`` random poses per configuration, each with every affordance of
    ``affordances`` (default: grasp, and push_translate where the data has pushes) and every
    number of random explorations in ``n_explorations``; at most ``budget`` attempts per episode.
    ``policy``: ``random``, or ``eps-greedy`` (uniform with probability ``epsilon``, else the
    greedy action of ``dqn_run`` when given, else :class:`MapGreedyPolicy` over the state's map
    or, for state ``t``, the map of ``behaviour_model`` when given). The file's ``epsilon``
    attribute is ``epsilon`` for eps-greedy and 1.0 for random (a uniform action every step).
    ``peak_action``: the episodes offer the peak action beside the 40 moves
    (:class:`vtmodels.rl.explore_env.EnvConfig`); ``False``: the paper's 40 moves alone."""

    state: str = "agn-t"
    policy: str = "random"
    epsilon: float = 0.3
    n_poses: int = 10
    n_explorations: tuple[int, ...] = (1, 2)
    budget: int = 5
    affordances: tuple[str, ...] | None = None
    seed: int = 0
    peak_action: bool = True

    def to_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["n_explorations"] = list(self.n_explorations)
        d["affordances"] = None if self.affordances is None else list(self.affordances)
        return d


class CrossFittedMaps:
    """An affordance-map source whose map for an episode comes from a model that was not trained
    on the episode's configuration: ``by_config[config]`` where it has one (the run of another
    fold, which holds that configuration out), else ``default`` (the fold's own model, whose
    test configurations these are). The DQN then learns from maps as (un)reliable as the ones
    it meets on held-out configurations; maps of the fold's own model on its training
    configurations are in-sample, sharper than any it will be scored on. Everything but the map
    (name, modality, meta) is ``default``'s."""

    def __init__(self, default: Any, by_config: Mapping[str, Any]) -> None:
        self.default = default
        self.by_config = dict(by_config)
        self.env: ExplorationEnv | None = None
        self.name, self.modality, self.meta = default.name, default.modality, default.meta

    def answers(self, affordance: str) -> bool:
        models = [self.default, *self.by_config.values()]
        return all(m.answers(affordance) for m in models)

    def training(self) -> dict[str, Any]:
        return dict(self.default.training())

    def __call__(self, image: np.ndarray, explorations: Any, affordance: str) -> np.ndarray:
        assert self.env is not None and self.env.episode is not None
        model = self.by_config.get(self.env.episode.start.config_name, self.default)
        return np.asarray(model(image, explorations, affordance))


def cross_fitted_maps(
    default: Any,
    runs: Mapping[int, str | os.PathLike[str]],
    splits_path: str | os.PathLike[str],
    setting: str,
    fold: int,
) -> tuple[CrossFittedMaps, dict[str, Any]]:
    """:class:`CrossFittedMaps` from the runs of the other folds (``runs[f]``: the same model
    kind trained on ``setting`` fold ``f`` of the split at ``splits_path``): each training
    configuration of ``fold`` is mapped by the run of the fold that holds it out. Every run is
    checked against its checkpoint (model, modality, split, setting, fold). Returns the source
    and its provenance."""
    from vtdata.splits import load_splits
    from vtmodels.rl.explore_env import ModelAffordanceMap

    splits = load_splits(splits_path)
    own = set(splits.fold(setting, fold).test_configs)
    by_config: dict[str, Any] = {}
    prov: dict[str, Any] = {}
    for f, run in sorted(runs.items()):
        if f == fold:
            continue
        model = ModelAffordanceMap.from_run(run)
        meta = model.meta
        want = (default.name, default.modality, splits.sha256, setting, f)
        got = (
            model.name,
            model.modality,
            meta.get("split_sha256"),
            meta.get("setting"),
            None if meta.get("fold") is None else int(meta["fold"]),
        )
        if got != want:
            raise VtError(
                f"{run}: a cross-fitting run must be {want[0]!r} ({want[1]}) trained on "
                f"{setting} fold {f} of split {splits.sha256[:12]}; it is {got[0]!r} "
                f"({got[1]}) on {got[3]} fold {got[4]} of split {str(got[2])[:12]}"
            )
        configs = [c for c in splits.fold(setting, f).test_configs if c not in own]
        for c in configs:
            by_config[c] = model
        prov[str(f)] = {
            "run": str(Path(run).resolve()),
            "weights_sha256": meta.get("weights_sha256"),
            "configs": configs,
        }
    return CrossFittedMaps(default, by_config), prov


def dqn_greedy(run: str | os.PathLike[str]) -> Callable[[Mapping[str, np.ndarray], Any], int]:
    """The greedy policy of a trained DQN run as a behaviour-policy callable."""
    from vtmodels.rl.dqn_train import load_dqn

    learner, _ = load_dqn(Path(run))
    return lambda obs, rng: int(learner.act(stack_observations([obs]))[0])


def log_transitions(
    dataset: str | os.PathLike[str],
    out: str | os.PathLike[str],
    cfg: TransitionsConfig,
    *,
    affordance_model: str | os.PathLike[str] | None = None,
    location_model: str | os.PathLike[str] | None = None,
    location_grid_px: int = 4,
    dqn_run: str | os.PathLike[str] | None = None,
    behaviour_model: str | os.PathLike[str] | None = None,
    splits: str | os.PathLike[str] | None = None,
    fold: int = 0,
    setting: str = "seen",
    cross_fit: Mapping[int, str | os.PathLike[str]] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Roll a behaviour policy in the simulator of a ``vt simulate`` dataset and write the
    transitions file ``out`` (see the module docstring). Returns ``out``.
    ``behaviour_model``: for eps-greedy in state ``t``, an affordance run (``vt train agn``)
    whose map the greedy moves follow though the state does not show it. ``cross_fit``: runs
    of the affordance model on the split's other folds (fold -> run), from which the training
    configurations' maps are read (:class:`CrossFittedMaps`); needs ``splits``."""
    from vtdata.store import file_sha256, load_dataset
    from vtmodels.rl.explore_env import ENV_AFFORDANCES, ModelAffordanceMap

    if cfg.state not in STATES:
        raise VtError(f"--state {cfg.state!r} is not one of {', '.join(STATES)}")
    if cfg.policy not in POLICIES:
        raise VtError(f"--policy {cfg.policy!r} is not one of {', '.join(POLICIES)}")
    if cfg.n_poses < 1:
        raise VtError(f"--poses {cfg.n_poses}: need at least one pose per configuration")
    ds = load_dataset(dataset)
    sha = file_sha256(dataset)
    sim = simulator_of(ds)
    amap = affordance_source(cfg.state, affordance_model)
    held = held_out_configs(ds, sha, splits, fold, setting, [amap.meta] if amap else [])
    fitted, cross_prov = None, None
    if cross_fit:
        if amap is None or splits is None:
            raise VtError("cross-fitted maps need a state with a map and the --splits file")
        fitted, cross_prov = cross_fitted_maps(amap, cross_fit, splits, setting, fold)
    possible = [a for a in ENV_AFFORDANCES if S.AFFORDANCE_RULES[a][0] in sim.actions]
    affordances = list(cfg.affordances) if cfg.affordances is not None else possible
    bad = [a for a in affordances if a not in possible or (amap and not amap.answers(a))]
    if bad:
        raise VtError(
            f"affordance {bad[0]!r} cannot be logged here: this data and model have "
            f"{[a for a in possible if not amap or amap.answers(a)]}"
        )
    spec = location_spec(location_model, location_grid_px)
    env = ExplorationEnv(
        sim,
        cfg.state,
        location_source(sim, spec),
        fitted or amap,
        EnvConfig(
            n_explorations=min(cfg.n_explorations),
            budget=cfg.budget,
            peak_action=cfg.peak_action,
        ),
    )
    if fitted is not None:
        fitted.env = env
    policy: BehaviourPolicy
    guide = None
    if behaviour_model is not None:
        if cfg.state != "t" or cfg.policy != "eps-greedy" or dqn_run is not None:
            raise VtError(
                "--behaviour-model guides eps-greedy in state t only (states agn and agn-t"
                " follow their own map; --dqn follows the DQN)"
            )
        guide = ModelAffordanceMap.from_run(behaviour_model)
        if any(not guide.answers(a) for a in affordances):
            raise VtError(f"{behaviour_model}: model {guide.name!r} does not answer {affordances}")
    if cfg.policy == "random":
        policy = RandomPolicy()
    elif dqn_run is not None:
        policy = EpsilonGreedyPolicy(dqn_greedy(dqn_run), cfg.epsilon)
    else:
        map_fn = None
        if guide is not None:
            model = guide

            def map_fn() -> np.ndarray:
                ep = env.episode
                assert ep is not None
                return np.asarray(model(ep.image, ep.explorations, ep.start.affordance))

        policy = EpsilonGreedyPolicy(MapGreedyPolicy(map_fn), cfg.epsilon)
    starts = episode_starts(
        sim.config_names,
        lambda rng: sim.sample_pose(rng),
        affordances,
        cfg.n_poses,
        cfg.n_explorations,
        cfg.seed,
    )
    log = roll_transitions(env, starts, policy, progress)
    provenance = {
        "dataset": str(Path(dataset).resolve()),
        "dataset_name": ds.name,
        "dataset_sha256": sha,
        "config": cfg.to_dict(),
        "affordances": affordances,
        "affordance_model": None
        if amap is None
        else {
            "run": str(Path(str(affordance_model)).resolve()),
            "model": amap.name,
            "modality": amap.modality,
            "weights_sha256": amap.meta.get("weights_sha256"),
            **amap.training(),
        },
        "cross_fit": cross_prov,
        "location": spec,
        "dqn_run": None if dqn_run is None else str(Path(dqn_run).resolve()),
        "behaviour_model": None
        if guide is None
        else {
            "run": str(Path(str(behaviour_model)).resolve()),
            "model": guide.name,
            "weights_sha256": guide.meta.get("weights_sha256"),
        },
        "split": held.to_dict(),
        "env": {
            "budget": cfg.budget,
            "step_sizes_px": list(STEP_SIZES_PX),
            "directions": list(DIRECTIONS),
            "peak_action": cfg.peak_action,
        },
    }
    from vtmodels.rl.location import N_REGIONS

    return write_transitions(
        log,
        out,
        config_names=sim.config_names,
        test_configs=held.test_configs,
        policy=policy.name,
        epsilon=1.0 if cfg.policy == "random" else cfg.epsilon,
        n_location_classes=N_REGIONS,
        provenance=provenance,
    )


__all__ = [
    "POLICIES",
    "BehaviourPolicy",
    "CrossFittedMaps",
    "EpsilonGreedyPolicy",
    "HeldOut",
    "MapGreedyPolicy",
    "RandomPolicy",
    "TransitionsConfig",
    "affordance_source",
    "cross_fitted_maps",
    "episode_starts",
    "held_out_configs",
    "location_source",
    "location_spec",
    "log_transitions",
    "roll_episode",
    "roll_transitions",
    "stack_observations",
]
