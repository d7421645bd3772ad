"""The transitions file: the HDF5 file of logged steps the offline DQN trains from (written from
the rollouts of :mod:`vtmodels.rl.rollouts`), its rows in memory, and its reader.

File layout (``vt_transitions = 1``), one row per step, field names as d3rlpy's ``MDPDataset``
and D4RL / Minari use them, so the data moves to those libraries with plain h5py reads::

    /observations/<key>       the state s_t, one array per key (see below)
    /next_observations/<key>  the state s_{t+1} (zeros where terminals = 1, as d3rlpy pads)
    /actions                  int64 [N]      joint index  direction * 5 + step, or 40: the peak
    /action_pair              int64 [N, 2]   (direction, step): DIRECTIONS x STEP_SIZES_PX;
                                             (-1, -1) for the peak action
    /rewards                  float32 [N]    1 + 1/(1+e^p) on success at the p-th attempt, else 0
    /terminals                float32 [N]    1.0 where the attempt succeeded (episode ends)
    /timeouts                 float32 [N]    1.0 where the budget ran out (cut, not absorbing)
    /episode_ids              int64 [N]      episode of each row; rows of an episode are contiguous
    /infos/step               int16 [N]      0-based step in the episode (attempt p = step + 1)
    /infos/point              float32 [N, 2] the location tried, px (x = column, y = row)
    /infos/outcome            int8 [N]       the trial's outcome code (schema)
    /episodes/config          int16 [E]      index into /configs/name
    /episodes/affordance      int8 [E]       index into schema.AFFORDANCES
    /episodes/pose            float32 [E, 3] object pose (x px, y px, theta rad)
    /episodes/n_explorations  int16 [E]      random explorations before the first step
    /episodes/seed            int64 [E]      seed of the episode's draws
    /configs/name             str [C]        the simulator's configuration names
    /mask/train, /mask/test   int64          episode ids of each part (robomimic's filter keys):
                                             the test part holds out whole configurations

Observation keys: ``affordance_map`` uint8 [N, 88, 88] (map x 255; absent for state ``t``),
``location_map`` uint8 [N, 88, 88] (0 background, 1.. object regions), ``position`` float32
[N, 2] px, ``touch`` float32 [N, D] (D = 96 tactile temporal differences, or 6 F/T for state
``agn``), ``affordance`` float32 [N, 4] one-hot over schema.AFFORDANCES, and in a file logged with
the peak action (attribute ``peak_action`` = 1) ``peak`` float32 [N, 2] px, the point action 40
goes to (:func:`vtmodels.rl.explore_env.peak_point`).

Root attributes: ``vt_transitions``, ``state``, ``policy``, ``epsilon`` (the behaviour's share
of uniform actions: 1.0 for ``random``; absent in files written before it), ``n_location_classes``,
``observation_keys`` (JSON list, the order of d3rlpy's tuple observation), ``directions``,
``step_sizes_px``, ``peak_action`` (absent in files written before it: the 40 moves alone) and
``provenance`` (JSON).

For d3rlpy: ``MDPDataset(**d3rlpy_arrays(path))`` (tuple observations, d3rlpy >= 2.4). d3rlpy
keeps no next observations, so it cannot use the last row of an episode cut by a timeout (it has
no following row); the file's ``next_observations`` keep it for vt's own trainer.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch

from vtdata import schema as S
from vtdata.atomic import atomic_h5
from vtdata.errors import VtDataError, VtError
from vtmodels.rl.explore_env import (
    DIRECTIONS,
    PEAK_ACTION,
    STATES,
    STEP_SIZES_PX,
    TOUCH_DIMS,
    EpisodeStart,
    n_actions,
    split_joint_index,
)

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
_STR = h5py.string_dtype("utf-8")


def observation_keys(state: str, peak_action: bool = False) -> tuple[str, ...]:
    """Observation arrays of a state kind, in the file's (and d3rlpy's tuple) order."""
    maps = ("affordance_map",) if state != "t" else ()
    peak = ("peak",) if peak_action else ()
    return (*maps, "location_map", "position", "touch", "affordance", *peak)


def observation_spec(
    state: str, peak_action: bool = False
) -> dict[str, tuple[tuple[int, ...], str]]:
    """Per-row shape and dtype of every observation key of ``state``."""
    spec = {
        "affordance_map": ((S.IMAGE_SIZE, S.IMAGE_SIZE), "uint8"),
        "location_map": ((S.IMAGE_SIZE, S.IMAGE_SIZE), "uint8"),
        "position": ((2,), "float32"),
        "touch": ((TOUCH_DIMS[state],), "float32"),
        "affordance": ((len(S.AFFORDANCES),), "float32"),
        "peak": ((2,), "float32"),
    }
    return {k: spec[k] for k in observation_keys(state, peak_action)}


@dataclass
class TransitionLog:
    """Rows collected in memory, in the file's layout (see module docstring)."""

    state: str
    peak_action: bool = False
    observations: dict[str, list[np.ndarray]] = field(default_factory=dict)
    next_observations: dict[str, list[np.ndarray]] = field(default_factory=dict)
    actions: list[int] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    terminals: list[float] = field(default_factory=list)
    timeouts: list[float] = field(default_factory=list)
    episode_ids: list[int] = field(default_factory=list)
    steps: list[int] = field(default_factory=list)
    points: list[np.ndarray] = field(default_factory=list)
    outcomes: list[int] = field(default_factory=list)
    episodes: list[EpisodeStart] = field(default_factory=list)
    episode_success: list[bool] = field(default_factory=list)

    def add(
        self,
        obs: Mapping[str, np.ndarray],
        action: int,
        reward: float,
        next_obs: Mapping[str, np.ndarray],
        terminal: bool,
        timeout: bool,
        info: Mapping[str, Any],
    ) -> None:
        for k in observation_keys(self.state, self.peak_action):
            self.observations.setdefault(k, []).append(np.asarray(obs[k]))
            nxt = np.zeros_like(np.asarray(obs[k])) if terminal else np.asarray(next_obs[k])
            self.next_observations.setdefault(k, []).append(nxt)
        self.actions.append(int(action))
        self.rewards.append(float(reward))
        self.terminals.append(float(terminal))
        self.timeouts.append(float(timeout))
        self.episode_ids.append(len(self.episodes) - 1)
        self.steps.append(int(info["p"]) - 1)
        self.points.append(np.asarray(info["point"], dtype=np.float32))
        self.outcomes.append(int(info["outcome"]))

    @property
    def n_rows(self) -> int:
        return len(self.actions)


# --------------------------------------------------------------------------------------------
# Writing


def write_transitions(
    log: TransitionLog,
    path: str | os.PathLike[str],
    *,
    config_names: Sequence[str],
    test_configs: Sequence[str],
    policy: str,
    n_location_classes: int,
    provenance: Mapping[str, Any],
    epsilon: float | None = None,
) -> Path:
    """Write ``log`` to ``path`` atomically (:func:`vtdata.atomic.atomic_h5`).
    ``epsilon``: the behaviour's share of uniform actions (1.0 for random), an attribute."""
    path = Path(path)
    if log.n_rows == 0:
        raise VtError(f"{path}: no transitions to write")
    unknown = sorted(set(test_configs) - set(config_names))
    if unknown:
        raise VtError(f"test configurations {unknown} are not simulator configurations")
    config_index = {n: i for i, n in enumerate(config_names)}
    ep_config = np.array([config_index[s.config_name] for s in log.episodes], dtype=np.int16)
    is_test = np.isin(ep_config, [config_index[n] for n in test_configs])
    ids = np.arange(len(log.episodes), dtype=np.int64)
    actions = np.asarray(log.actions, dtype=np.int64)
    direction, step = split_joint_index(actions)
    peak = actions == PEAK_ACTION
    direction, step = np.where(peak, -1, direction), np.where(peak, -1, step)
    spec = observation_spec(log.state, log.peak_action)
    with atomic_h5(path) as h:
        h.attrs["vt_transitions"] = FORMAT_VERSION
        h.attrs["state"] = log.state
        h.attrs["policy"] = policy
        if epsilon is not None:
            h.attrs["epsilon"] = float(epsilon)
        h.attrs["n_location_classes"] = int(n_location_classes)
        h.attrs["observation_keys"] = json.dumps(list(spec))
        h.attrs["directions"] = json.dumps(list(DIRECTIONS))
        h.attrs["step_sizes_px"] = json.dumps(list(STEP_SIZES_PX))
        h.attrs["peak_action"] = int(log.peak_action)
        h.attrs["provenance"] = json.dumps(dict(provenance), sort_keys=True)
        for group, source in (
            ("observations", log.observations),
            ("next_observations", log.next_observations),
        ):
            for k, (shape, dtype) in spec.items():
                arr = np.stack(source[k]).astype(dtype)
                opts: dict[str, Any] = {}
                if len(shape) == 2:  # maps: one row per chunk, compressed
                    opts = dict(
                        chunks=(1, *shape), compression="gzip", compression_opts=4, shuffle=True
                    )
                h.create_dataset(f"{group}/{k}", data=arr, **opts)
        h.create_dataset("actions", data=actions)
        h.create_dataset("action_pair", data=np.stack([direction, step], axis=1))
        h.create_dataset("rewards", data=np.asarray(log.rewards, dtype=np.float32))
        h.create_dataset("terminals", data=np.asarray(log.terminals, dtype=np.float32))
        h.create_dataset("timeouts", data=np.asarray(log.timeouts, dtype=np.float32))
        h.create_dataset("episode_ids", data=np.asarray(log.episode_ids, dtype=np.int64))
        h.create_dataset("infos/step", data=np.asarray(log.steps, dtype=np.int16))
        h.create_dataset("infos/point", data=np.stack(log.points).astype(np.float32))
        h.create_dataset("infos/outcome", data=np.asarray(log.outcomes, dtype=np.int8))
        h.create_dataset("episodes/config", data=ep_config)
        h.create_dataset(
            "episodes/affordance",
            data=np.array([S.AFFORDANCES.index(s.affordance) for s in log.episodes], dtype=np.int8),
        )
        h.create_dataset(
            "episodes/pose",
            data=np.stack([np.asarray(s.pose, np.float32) for s in log.episodes]),
        )
        h.create_dataset(
            "episodes/n_explorations",
            data=np.array([s.n_explorations or 0 for s in log.episodes], dtype=np.int16),
        )
        h.create_dataset(
            "episodes/seed", data=np.array([s.seed for s in log.episodes], dtype=np.int64)
        )
        h.create_dataset("configs/name", data=list(config_names), dtype=_STR)
        h.create_dataset("mask/train", data=ids[~is_test])
        h.create_dataset("mask/test", data=ids[is_test])
    return path


# --------------------------------------------------------------------------------------------
# Reading


@dataclass
class Transitions:
    """A whole transitions file in memory (see the module docstring for every field)."""

    path: Path
    state: str
    policy: str
    n_location_classes: int
    observations: dict[str, np.ndarray]
    next_observations: dict[str, np.ndarray]
    actions: np.ndarray
    rewards: np.ndarray
    terminals: np.ndarray
    timeouts: np.ndarray
    episode_ids: np.ndarray
    steps: np.ndarray
    masks: dict[str, np.ndarray]
    attrs: dict[str, Any]
    sha256: str = ""

    @property
    def n_rows(self) -> int:
        return int(self.actions.shape[0])

    @property
    def touch(self) -> np.ndarray:
        return self.observations["touch"]

    def rows(self, part: str) -> np.ndarray:
        """Row indices of the episodes in ``mask/<part>`` (``train`` or ``test``)."""
        if part not in self.masks:
            raise VtError(f"{self.path}: no mask/{part}; expected one of {sorted(self.masks)}")
        return np.flatnonzero(np.isin(self.episode_ids, self.masks[part]))

    @property
    def peak_action(self) -> bool:
        """Whether the episodes were logged with the peak action (41 actions, else 40)."""
        return "peak" in self.observations

    @property
    def n_actions(self) -> int:
        return n_actions(self.peak_action)

    def batch(self, rows: np.ndarray) -> dict[str, Any]:
        """Rows as tensors: observations / next_observations dicts (with ``attempts``, the
        attempts made before the state, from ``infos/step``), the joint action, rewards,
        terminals, timeouts (what :meth:`vtmodels.rl.dqn_train.DQNLearner.loss` takes)."""
        rows = np.asarray(rows, dtype=np.int64)
        attempts = self.steps[rows].astype(np.float32)  # attempts made before the row's action
        return {
            "observations": {
                **{k: torch.from_numpy(v[rows]) for k, v in self.observations.items()},
                "attempts": torch.from_numpy(attempts),
            },
            "next_observations": {
                **{k: torch.from_numpy(v[rows]) for k, v in self.next_observations.items()},
                "attempts": torch.from_numpy(attempts + 1.0),
            },
            "action": torch.from_numpy(np.ascontiguousarray(self.actions[rows])),
            "rewards": torch.from_numpy(self.rewards[rows]),
            "terminals": torch.from_numpy(self.terminals[rows]),
            "timeouts": torch.from_numpy(self.timeouts[rows]),
        }

    @property
    def budget(self) -> int | None:
        """The attempt budget the episodes were logged with: the provenance's ``env.budget``,
        else one more than the step of a timed-out row; None when neither tells."""
        prov = self.attrs.get("provenance")
        try:
            budget = json.loads(prov)["env"]["budget"] if isinstance(prov, str) else None
        except (ValueError, KeyError, TypeError):
            budget = None
        if budget is None and np.any(self.timeouts > 0):
            budget = int(self.steps[self.timeouts > 0].max()) + 1
        return None if budget is None else int(budget)

    def dqn_config(self, **overrides: Any) -> Any:
        """The default :class:`vtmodels.rl.dqn.DQNConfig` for this file's state: bounded values
        over the logged budget where the file tells it; for the states with a map the landing
        branch with the map prior, the landing encoder and no touch vector (an AGN's map has
        already read the explorations' touch); for state ``t`` the paper's three branches over
        the CNN and the touch vector (:mod:`vtmodels.rl.dqn`)."""
        from vtmodels.rl.dqn import DQNConfig

        has_map = "affordance_map" in self.observations
        base: dict[str, Any] = dict(
            has_affordance_map=has_map,
            touch_dim=int(self.touch.shape[1]),
            n_location_classes=self.n_location_classes,
            landing_branch=has_map,
            map_encoder="landing" if has_map else "cnn",
            touch_input=not has_map,
            bounded=True,
            map_prior=has_map,
            horizon=self.budget,
            peak_action=self.peak_action,
        )
        base.update(overrides)
        return DQNConfig(**base)

    def check_config(self, cfg: Any) -> None:
        """Raise when a DQN config does not fit this file's observations."""
        if cfg.has_affordance_map != ("affordance_map" in self.observations):
            raise VtError(
                f"{self.path}: state {self.state!r} "
                f"{'has' if 'affordance_map' in self.observations else 'has no'} affordance map, "
                f"the DQN config says has_affordance_map={cfg.has_affordance_map}"
            )
        if cfg.touch_dim != self.touch.shape[1]:
            raise VtError(
                f"{self.path}: /observations/touch has {self.touch.shape[1]} values per row, "
                f"the DQN config expects touch_dim={cfg.touch_dim}"
            )
        if cfg.peak_action != self.peak_action:
            raise VtError(
                f"{self.path}: the episodes were logged with {self.n_actions} actions, the DQN "
                f"config has {n_actions(cfg.peak_action)} (peak_action={cfg.peak_action})"
            )
        if cfg.horizon is not None and self.budget not in (None, cfg.horizon):
            raise VtError(
                f"{self.path}: the episodes were logged with a budget of {self.budget} attempts, "
                f"the DQN config's horizon is {cfg.horizon}"
            )

    def provenance(self) -> dict[str, Any]:
        """What a DQN run records about the file it was trained on."""
        return {
            "path": str(self.path),
            "sha256": self.sha256,
            "state": self.state,
            "policy": self.policy,
            "epsilon": None if "epsilon" not in self.attrs else float(self.attrs["epsilon"]),
            "n_rows": self.n_rows,
            "n_train_episodes": int(self.masks["train"].size),
            "n_test_episodes": int(self.masks["test"].size),
            "provenance": json.loads(self.attrs.get("provenance", "{}")),
        }


def _bad(path: Path, where: str, what: str) -> VtDataError:
    return VtDataError(f"{path}: {where} {what}: re-run vt transitions")


def load_transitions(path: str | os.PathLike[str]) -> Transitions:
    """Validate and load a transitions file; raises :class:`VtDataError` naming the field."""
    from vtdata.store import file_sha256

    path = Path(path)
    if not path.is_file():
        raise VtDataError(f"{path}: no such file")
    if not h5py.is_hdf5(path):
        raise VtDataError(f"{path}: not an HDF5 file: expected a vt transitions file")
    try:
        with h5py.File(path, "r") as h:
            attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in h.attrs.items()}
            version = attrs.get("vt_transitions")
            if version is None:
                raise VtDataError(
                    f"{path}: attribute vt_transitions is missing: not a vt "
                    "transitions file (make one with vt transitions)"
                )
            if int(version) != FORMAT_VERSION:
                raise _bad(path, "attribute vt_transitions", f"is {version}, expected 1")
            state = str(attrs.get("state"))
            if state not in STATES:
                raise _bad(path, "attribute state", f"is {state!r}, expected one of {STATES}")
            steps = attrs.get("step_sizes_px")
            logged = None if steps is None else [float(v) for v in json.loads(steps)]
            if logged is not None and logged != list(STEP_SIZES_PX):
                raise _bad(
                    path,
                    "attribute step_sizes_px",
                    f"is {logged}, this vt moves by {list(STEP_SIZES_PX)} px",
                )
            peak = bool(int(attrs.get("peak_action", 0)))
            spec = observation_spec(state, peak)
            arrays: dict[str, np.ndarray] = {}
            for group in ("observations", "next_observations"):
                for k in spec:
                    key = f"{group}/{k}"
                    if key not in h:
                        raise _bad(path, f"/{key}", f"is missing (state {state!r} needs it)")
                    arrays[key] = h[key][()]
            for key in (
                "actions",
                "rewards",
                "terminals",
                "timeouts",
                "episode_ids",
                "infos/step",
                "mask/train",
                "mask/test",
            ):
                if key not in h:
                    raise _bad(path, f"/{key}", "is missing")
                arrays[key] = h[key][()]
    except OSError as e:
        raise VtDataError(f"{path}: unreadable, the file may be truncated ({e})") from None
    n = arrays["actions"].shape[0]
    for key, arr in arrays.items():
        if key.startswith("mask/"):
            continue
        if arr.shape[0] != n:
            raise _bad(path, f"/{key}", f"has {arr.shape[0]} rows, /actions has {n}")
        name = key.split("/", 1)[1] if "observations/" in key else None
        if name is not None:
            shape, dtype = spec[name]
            if arr.shape[1:] != shape or arr.dtype != np.dtype(dtype):
                raise _bad(
                    path,
                    f"/{key}",
                    f"is {arr.dtype} {arr.shape[1:]} per row, expected {dtype} {shape}",
                )
    actions = arrays["actions"]
    n_act = n_actions(peak)
    if actions.size and (actions.min() < 0 or actions.max() >= n_act):
        raise _bad(path, "/actions", f"holds values outside 0..{n_act - 1}")
    terminals = arrays["terminals"].astype(np.float32)
    timeouts = arrays["timeouts"].astype(np.float32)
    if np.any((terminals > 0) & (timeouts > 0)):
        raise _bad(path, "/terminals", "and /timeouts are both set on one row")
    return Transitions(
        path=path,
        state=state,
        policy=str(attrs.get("policy", "")),
        n_location_classes=int(attrs.get("n_location_classes", 1)),
        observations={k: arrays[f"observations/{k}"] for k in spec},
        next_observations={k: arrays[f"next_observations/{k}"] for k in spec},
        actions=actions.astype(np.int64),
        rewards=arrays["rewards"].astype(np.float32),
        terminals=terminals,
        timeouts=timeouts,
        episode_ids=arrays["episode_ids"].astype(np.int64),
        steps=arrays["infos/step"].astype(np.int64),
        masks={"train": arrays["mask/train"], "test": arrays["mask/test"]},
        attrs=attrs,
        sha256=file_sha256(path),
    )


def d3rlpy_arrays(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Keyword arguments for ``d3rlpy.dataset.MDPDataset`` read from a transitions file with
    plain h5py: ``observations`` (list of arrays [N, ...], in ``observation_keys`` order),
    ``actions`` int64 [N, 1] (discrete joint index), ``rewards`` float32 [N, 1], ``terminals``
    float32 [N], ``timeouts`` float32 [N]."""
    with h5py.File(path, "r") as h:
        keys = json.loads(h.attrs["observation_keys"])
        return {
            "observations": [h[f"observations/{k}"][()] for k in keys],
            "actions": h["actions"][()].reshape(-1, 1),
            "rewards": h["rewards"][()].astype(np.float32).reshape(-1, 1),
            "terminals": h["terminals"][()].astype(np.float32),
            "timeouts": h["timeouts"][()].astype(np.float32),
        }


__all__ = [
    "FORMAT_VERSION",
    "TransitionLog",
    "Transitions",
    "d3rlpy_arrays",
    "load_transitions",
    "observation_keys",
    "observation_spec",
    "write_transitions",
]
