"""The exploration environment of the paper's motion-planning module (section III-B).

An episode is one mass configuration of an object, at one pose in the camera image, and one
affordance (``grasp`` or ``push_translate``). It starts with ``n_explorations`` random explorations
(where a random explorer would try, :meth:`Simulator.sample_exploration`, each tried and scored
by the simulator); the agent stands at the last of them. Each action moves the manipulation point
by one of 8 directions and one of 5 step sizes *taken together* (and, where the environment
offers it, a 41st action goes to the state's peak instead: :data:`PEAK_ACTION`, :func:`peak_point`,
so that a planner can always attempt where its map is highest); the simulator tries the action at
the new location with the explorer's angle there (:meth:`Simulator.action_angle`: the fixed
closing axis for a grasp, the inward normal of the nearest face for a push) and scores it
exactly. The episode ends on success (``terminal``) or when ``budget`` attempts have been spent
(``timeout``).

Reward after the p-th attempt (paper eq. 5): ``r = 1 + 1 / (1 + e^p)`` on success, else 0. The
agent's first move is attempt p = 1, so a first-attempt success earns 1.269 and every further step
earns less, down to 1 + 1/(1+e^5) = 1.0067 at p = 5 (p = 0, 1.5, would be a success without
moving, which the episode does not offer: it starts after the explorations).

State (paper section III-B): the affordance map that a trained AGN / AGN-T predicts for the query
image given the explorations so far (absent for T+RL), the location map of the location classifier
(region labels over the image, 0 = background), the agent's position, the affordance one-hot,
and the touch reading of the last attempt: the temporal differences of its three tactile frames
``[frame_mid - frame_contact, frame_end - frame_mid]`` (96 values) for T+RL and AGN-T+RL, or its 6-D
F/T for AGN+RL (the paper's AGN+RL uses no tactile sensor).

Image axes: x = column (right), y = row (down); "up" is -y. The object stays at its pose: each
attempt is scored as a fresh trial at the same pose (a failed grasp or push is undone before the
next one, as when an operator resets the object).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from vtdata import schema as S
from vtdata.errors import VtError

# --------------------------------------------------------------------------------------------
# Action space: direction x step size, one joint index

DIRECTIONS = ("left", "right", "up", "down", "left-up", "left-down", "right-up", "right-down")
_R = 1.0 / math.sqrt(2.0)
# Unit vectors (dx, dy) in image pixels; diagonal moves have the same length as straight ones.
DIRECTION_VECTORS = np.array(
    [[-1, 0], [1, 0], [0, -1], [0, 1], [-_R, -_R], [-_R, _R], [_R, -_R], [_R, _R]],
    dtype=np.float64,
)
# Step sizes in image pixels (88x88 image). 3 px is a bit more than half the 5 px exploration
# radius, the smallest move that reaches a new patch; 12 px is about one brick cell (12.7 px for
# sim-vtgp's 31.8 mm DUPLO pitch at 2.5 mm/px, 13.3 px for sim-ycbusr's 40 mm cubes at 3 mm/px);
# 30 px crosses two and a half cells, so that one move from anywhere on an object reaches its best
# location. With the largest step at 15 px the best of the 40 landing points from a random
# exploration (true success probabilities, sim-vtgp seen fold 0, two explorations) succeeds 0.46
# of the time on grasps where the best object pixel does 0.51; with 30 px, 0.50 (bench/reach.py).
STEP_SIZES_PX = (3.0, 6.0, 12.0, 20.0, 30.0)
N_DIRECTIONS = len(DIRECTIONS)
N_STEP_SIZES = len(STEP_SIZES_PX)
N_MOVES = N_DIRECTIONS * N_STEP_SIZES  # the paper's joint actions
# One more action where the environment offers it (EnvConfig.peak_action): attempt at the state's
# peak, the object pixel where its affordance map is highest (what a planner without RL tries),
# or, for state t, which has no map, the best object pixel by the centroid rule (peak_point).
PEAK_ACTION = N_MOVES
N_ACTIONS = N_MOVES + 1


def n_actions(peak_action: bool) -> int:
    """How many actions an environment with or without the peak action offers (41 or 40)."""
    return N_ACTIONS if peak_action else N_MOVES


STATES = ("t", "agn", "agn-t")  # T+RL, AGN+RL, AGN-T+RL
ENV_AFFORDANCES = ("grasp", "push_translate")
TOUCH_DIMS = {"t": 2 * S.TACTILE_DIM, "agn": len(S.FT_COMPONENTS), "agn-t": 2 * S.TACTILE_DIM}


def joint_index(direction: Any, step: Any) -> Any:
    """Joint move index ``direction * 5 + step`` (ints, integer arrays or tensors)."""
    return direction * N_STEP_SIZES + step


def split_joint_index(index: Any) -> tuple[Any, Any]:
    """(direction, step) of a joint move index: ``(index // 5, index % 5)`` (the peak action,
    40, has no direction: it splits to (8, 0), outside the directions)."""
    return index // N_STEP_SIZES, index % N_STEP_SIZES


def success_reward(p: Any) -> Any:
    """``1 + 1 / (1 + e^p)``: the reward for a success found after ``p`` steps (paper eq. 5)."""
    return 1.0 + 1.0 / (1.0 + np.exp(np.asarray(p, dtype=np.float64)))


def reward(success: bool, p: int) -> float:
    """Paper eq. 5: ``1 + 1/(1 + e^p)`` if the p-th attempt succeeded, else 0."""
    return float(success_reward(p)) if success else 0.0


def move(point: np.ndarray, action: int) -> np.ndarray:
    """The location reached from ``point`` (x, y px) by joint move ``action`` (0..39), kept
    inside the image."""
    d, m = split_joint_index(int(action))
    target = np.asarray(point, dtype=np.float64) + STEP_SIZES_PX[m] * DIRECTION_VECTORS[d]
    return np.clip(target, 0.0, S.IMAGE_SIZE - 1.0).astype(np.float32)


def landing_points(point: np.ndarray) -> np.ndarray:
    """Where each of the 40 joint moves lands from ``point``: float32 [40, 2] (x, y px)."""
    return np.stack([move(point, a) for a in range(N_MOVES)])


def peak_point(
    amap: np.ndarray | None,
    location_map: np.ndarray,
    affordance: str = "grasp",
    angle_at: Callable[[np.ndarray], float] | None = None,
) -> np.ndarray:
    """The state's peak (x, y px), float32 [2]: the pixel where ``amap`` [88, 88] is highest
    among the location map's object pixels (all pixels where it has none), as the planners
    without RL choose. Without a map (state ``t``), the best object pixel by the ``centroid``
    rule of the reference rows (:func:`vtmodels.evaluation.reference.centroid_scores`, with the
    centroid of the location map's object pixels): for a grasp the pixel nearest the centroid,
    for a push the outline pixel (an object pixel beside the background) whose push line, along
    ``angle_at(point)`` (the explorer's angle there), passes nearest the centroid (for
    ``push_translate``) or turns it most (``push_cw``, ``push_ccw``); ties go to the first pixel
    in row order. The image centre where there is no object."""
    on_object = np.asarray(location_map) > 0
    if amap is not None:
        m = np.asarray(amap, dtype=np.float64)
        if on_object.any():
            m = np.where(on_object, m, -np.inf)
        return map_argmax(m)
    if not on_object.any():
        c = (S.IMAGE_SIZE - 1) / 2.0
        return np.array([c, c], dtype=np.float32)
    from vtmodels.evaluation.reference import centroid_scores

    rows, cols = np.nonzero(on_object)
    centre = np.array([cols.mean(), rows.mean()])
    candidates = on_object
    if affordance != "grasp":
        padded = np.pad(on_object, 1)
        inner = padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:]
        candidates = on_object & ~inner
        rows, cols = np.nonzero(candidates)
    points = np.stack([cols, rows], axis=1).astype(np.float64)
    if affordance == "grasp" or angle_at is None:
        angles = np.zeros(points.shape[0])
    else:
        angles = np.array([angle_at(p) for p in points], dtype=np.float64)
    scores = centroid_scores(
        points, angles, np.repeat(centre[None], points.shape[0], axis=0), [affordance] * len(points)
    )
    return points[int(np.argmax(scores))].astype(np.float32)


def affordance_success(affordance: str, action: int, outcome: int) -> bool:
    """Whether a trial's outcome counts as success for ``affordance`` (schema's rules)."""
    act, good = S.AFFORDANCE_RULES[affordance]
    return action == act and outcome == good


def affordance_one_hot(affordance: str) -> np.ndarray:
    v = np.zeros(len(S.AFFORDANCES), dtype=np.float32)
    v[S.AFFORDANCES.index(affordance)] = 1.0
    return v


# --------------------------------------------------------------------------------------------
# What the environment needs from its collaborators


class SimulatorLike(Protocol):
    """The part of :class:`vtdata.sim.Simulator` the environment uses."""

    object_names: list[str]
    config_names: list[str]
    config_object: list[int]

    def render(
        self, object_name: str, pose: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray: ...

    def cell_map(self, object_name: str, pose: np.ndarray) -> np.ndarray: ...

    def try_action(
        self,
        config_name: str,
        pose: np.ndarray,
        action: int,
        point_px: np.ndarray,
        angle_rad: float,
        rng: np.random.Generator,
    ) -> Any: ...

    def sample_exploration(
        self, object_name: str, pose: np.ndarray, action: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, float]: ...

    def action_angle(
        self, object_name: str, pose: np.ndarray, action: int, point_px: np.ndarray
    ) -> float: ...


@dataclass(frozen=True)
class Exploration:
    """One tried location: point (x, y px), angle (rad), the trial's outcome code and readings."""

    point: np.ndarray
    angle: float
    action: int
    outcome: int
    ft: np.ndarray  # float32 [6]
    tactile: np.ndarray  # float32 [3, 48]
    success: bool


# An affordance map source: (query image uint8 [88,88,3], explorations, affordance) -> [88,88] in
# [0, 1]. The AGN / AGN-T / baseline checkpoints provide one (vtmodels.rl.policy_eval).
AffordanceMapFn = Callable[[np.ndarray, Sequence[Exploration], str], np.ndarray]
# A location map source: (image uint8 [88,88,3], object name, pose) -> uint8 [88,88] region labels.
LocationMapFn = Callable[[np.ndarray, str, np.ndarray], np.ndarray]


def oracle_location_map(sim: SimulatorLike) -> LocationMapFn:
    """The simulator's own cell map as the location map (labels ``cell + 1``, 0 background).

    The upper bound of what the location classifier can give; used by tests and ablations.
    """

    def location(image: np.ndarray, object_name: str, pose: np.ndarray) -> np.ndarray:
        cells = np.asarray(sim.cell_map(object_name, pose))
        return (cells.astype(np.int32) + 1).astype(np.uint8)

    return location


def touch_vector(state: str, trial: Exploration) -> np.ndarray:
    """The state's touch reading of one trial, float32 [96] or [6] (see module docstring)."""
    if state == "agn":
        return np.asarray(trial.ft, dtype=np.float32).copy()
    tactile = np.asarray(trial.tactile, dtype=np.float32)
    if not np.isfinite(tactile).all():
        raise VtError(
            f"state {state!r} needs tactile frames, but the simulator returned NaN tactile "
            "(a profile without tactile, such as sim-ycbusr): use --state agn"
        )
    return np.diff(tactile, axis=0).reshape(-1)  # [frame1 - frame0, frame2 - frame1]


# --------------------------------------------------------------------------------------------
# The environment


@dataclass(frozen=True)
class EnvConfig:
    """``n_explorations``: random explorations before the agent acts (the paper's e).
    ``budget``: attempts the agent may make before the episode times out. ``peak_action``: offer
    a 41st action, an attempt at the state's peak (:func:`peak_point`), beside the paper's 40
    moves; the observation then carries the peak."""

    n_explorations: int = 1
    budget: int = 5
    peak_action: bool = False


@dataclass
class EpisodeStart:
    """What fixes an episode: configuration, pose, affordance and the seed of its draws."""

    config_name: str
    pose: np.ndarray
    affordance: str
    seed: int
    n_explorations: int | None = None  # None: the environment's EnvConfig.n_explorations


@dataclass
class EpisodeState:
    start: EpisodeStart
    object_name: str
    action: int
    image: np.ndarray
    location_map: np.ndarray
    explorations: list[Exploration] = field(default_factory=list)
    peak: np.ndarray | None = None  # the last observation's peak (EnvConfig.peak_action)
    n_attempts: int = 0
    done: bool = False
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))


class ExplorationEnv:
    """Episodes over a simulator: :meth:`reset` then :meth:`step` until ``terminal or timeout``.

    Observations are dicts of numpy arrays (one state, no batch axis): ``affordance_map`` uint8
    [88, 88] (map x 255, rounded; omitted for state ``t``), ``location_map`` uint8 [88, 88],
    ``position`` float32 [2] px, ``touch`` float32 [D], ``affordance`` float32 [4], ``attempts``
    float32 scalar (attempts made so far; not stored in a transitions file, whose ``infos/step``
    holds it), and with ``EnvConfig.peak_action`` the ``peak`` float32 [2] px (:func:`peak_point`
    of the state's map: the full-precision map, not its uint8 copy, so that the peak is where a
    planner without RL would try).
    """

    def __init__(
        self,
        sim: SimulatorLike,
        state: str,
        location_map: LocationMapFn,
        affordance_map: AffordanceMapFn | None = None,
        config: EnvConfig = EnvConfig(),
    ) -> None:
        if state not in STATES:
            raise VtError(f"state {state!r} is not one of {STATES}")
        if state != "t" and affordance_map is None:
            raise VtError(f"state {state!r} needs an affordance model (--affordance-model RUN/)")
        if config.n_explorations < 1 or config.budget < 1:
            raise VtError("the environment needs n_explorations >= 1 and budget >= 1")
        self.sim = sim
        self.state = state
        self.location_fn = location_map
        self.affordance_fn = affordance_map
        self.config = config
        self.episode: EpisodeState | None = None

    @property
    def touch_dim(self) -> int:
        return TOUCH_DIMS[self.state]

    def _try_here(self, ep: EpisodeState, point: np.ndarray) -> Exploration:
        """Try at ``point`` with the angle the explorer uses there."""
        angle = self.sim.action_angle(ep.object_name, ep.start.pose, ep.action, point)
        return self._try(ep, point, angle)

    def _try(self, ep: EpisodeState, point: np.ndarray, angle: float) -> Exploration:
        trial = self.sim.try_action(
            ep.start.config_name,
            ep.start.pose,
            ep.action,
            np.asarray(point, np.float32),
            float(angle),
            ep.rng,
        )
        return Exploration(
            point=np.asarray(point, dtype=np.float32),
            angle=float(angle),
            action=ep.action,
            outcome=int(trial.outcome),
            ft=np.asarray(trial.ft, dtype=np.float32),
            tactile=np.asarray(trial.tactile, dtype=np.float32),
            success=affordance_success(ep.start.affordance, ep.action, int(trial.outcome)),
        )

    def observe(self) -> dict[str, np.ndarray]:
        """The observation of the current episode's state."""
        ep = self._episode()
        last = ep.explorations[-1]
        obs = {
            "location_map": ep.location_map,
            "position": last.point.astype(np.float32),
            "touch": touch_vector(self.state, last),
            "affordance": affordance_one_hot(ep.start.affordance),
            "attempts": np.array(ep.n_attempts, dtype=np.float32),
        }
        amap = None
        if self.state != "t":
            assert self.affordance_fn is not None
            amap = np.asarray(self.affordance_fn(ep.image, ep.explorations, ep.start.affordance))
            obs["affordance_map"] = np.clip(np.rint(amap * 255.0), 0, 255).astype(np.uint8)
        # A map changes with every attempt, so its peak does; state t's peak reads only the
        # episode's location map, affordance and pose, and is found once per episode.
        if self.config.peak_action and (amap is not None or ep.peak is None):

            def angle_at(point: np.ndarray) -> float:
                return self.sim.action_angle(ep.object_name, ep.start.pose, ep.action, point)

            ep.peak = peak_point(amap, ep.location_map, ep.start.affordance, angle_at)
        if ep.peak is not None:
            obs["peak"] = ep.peak.copy()
        return obs

    @property
    def n_actions(self) -> int:
        return n_actions(self.config.peak_action)

    def _episode(self) -> EpisodeState:
        if self.episode is None:
            raise VtError("call reset() before step()")
        return self.episode

    def reset(
        self, start: EpisodeStart, explorations: Sequence[Exploration] | None = None
    ) -> dict[str, np.ndarray]:
        """Start an episode: render the object, draw and try the random explorations (or take
        the given ones), and return the first observation."""
        if start.affordance not in ENV_AFFORDANCES:
            raise VtError(f"affordance {start.affordance!r} is not one of {ENV_AFFORDANCES}")
        config = self.sim.config_names.index(start.config_name)
        object_name = self.sim.object_names[self.sim.config_object[config]]
        action = S.AFFORDANCE_RULES[start.affordance][0]
        rng = np.random.default_rng(start.seed)
        pose = np.asarray(start.pose, dtype=np.float32)
        image = np.asarray(self.sim.render(object_name, pose, rng))
        ep = EpisodeState(
            start=start,
            object_name=object_name,
            action=action,
            image=image,
            location_map=np.asarray(self.location_fn(image, object_name, pose), dtype=np.uint8),
            rng=rng,
        )
        self.episode = ep
        if explorations is not None:
            ep.explorations = list(explorations)
        else:
            n = start.n_explorations or self.config.n_explorations
            for _ in range(n):
                point, angle = self.sim.sample_exploration(object_name, pose, action, rng)
                ep.explorations.append(self._try(ep, np.asarray(point), float(angle)))
        if not ep.explorations:
            raise VtError("an episode needs at least one exploration to start from")
        return self.observe()

    def initial_explorations(self) -> list[Exploration]:
        """The explorations the current episode started from (before any attempt)."""
        ep = self._episode()
        return ep.explorations[: len(ep.explorations) - ep.n_attempts]

    def try_at(self, point: np.ndarray) -> Exploration:
        """Try the episode's action at ``point`` (x, y px) with the explorer's angle there,
        outside the step bookkeeping: how a framework without RL attempts the argmax of its map.
        The trial is recorded as an exploration."""
        ep = self._episode()
        point = np.clip(np.asarray(point, dtype=np.float32), 0.0, S.IMAGE_SIZE - 1.0)
        trial = self._try_here(ep, point)
        ep.explorations.append(trial)
        return trial

    def step(self, action: int) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Move by joint ``action`` (or, for :data:`PEAK_ACTION`, go to the last observation's
        peak) and try there. Returns (observation, reward, terminal, timeout, info) with
        info = {"point", "outcome", "success", "p"}."""
        ep = self._episode()
        if ep.done:
            raise VtError("the episode has ended: call reset()")
        if not 0 <= int(action) < self.n_actions:
            raise VtError(f"action {action} is outside 0..{self.n_actions - 1}")
        if int(action) == PEAK_ACTION:
            assert ep.peak is not None
            point = ep.peak
        else:
            point = move(ep.explorations[-1].point, int(action))
        trial = self._try_here(ep, point)
        ep.explorations.append(trial)
        ep.n_attempts += 1
        p = ep.n_attempts
        terminal = trial.success
        timeout = (not terminal) and p >= self.config.budget
        ep.done = terminal or timeout
        info = {"point": point, "outcome": trial.outcome, "success": trial.success, "p": p}
        return self.observe(), reward(trial.success, p), terminal, timeout, info


def map_value_at(amap: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Values of a [88, 88] map at points [n, 2] (x, y px), nearest pixel."""
    pts = np.rint(np.asarray(points)).astype(np.int64)
    cols = np.clip(pts[:, 0], 0, amap.shape[1] - 1)
    rows = np.clip(pts[:, 1], 0, amap.shape[0] - 1)
    return np.asarray(amap)[rows, cols]


def map_argmax(amap: np.ndarray) -> np.ndarray:
    """The pixel with the highest value as a point (x = column, y = row), float32 [2]."""
    row, col = np.unravel_index(int(np.argmax(amap)), np.asarray(amap).shape)
    return np.array([col, row], dtype=np.float32)


# --------------------------------------------------------------------------------------------
# Affordance maps from a trained AGN / AGN-T / baseline checkpoint


class ModelAffordanceMap:
    """The affordance map a trained model (``vt train agn|baseline``) predicts for the query
    image given the explorations so far (the last ``max_supports`` of them as supports).

    The explorations become a small dataset of the query's configuration, so the supports are
    drawn, masked and standardised exactly as in training
    (:class:`vtdata.fewshot.episodes.EpisodeDataset`
    with the checkpoint's touch statistics and modality).
    """

    def __init__(self, model: Any, meta: dict[str, Any], max_supports: int = 5) -> None:
        from vtdata.fewshot.touch import TouchStats

        self.model = model.eval()
        self.meta = meta
        self.name = str(meta.get("model", "?"))
        self.modality = str(meta.get("modality", getattr(model.config, "modality", "none")))
        self.stats = TouchStats.from_dict(meta["touch_stats"])
        self.affordances = model.affordances  # None: every affordance (AGN)
        self.max_supports = max_supports

    @classmethod
    def from_run(
        cls, run_dir: Any, device: str = "cpu", max_supports: int = 5
    ) -> ModelAffordanceMap:
        from vtmodels.checkpoint import load_checkpoint

        model, meta = load_checkpoint(run_dir, device)
        return cls(model, meta, max_supports)

    def training(self) -> dict[str, Any]:
        """How the model was trained, from its checkpoint: the recipe's name, the optimiser
        steps taken and the seed (provenance of every result made with its maps)."""
        recipe = self.meta.get("recipe") or {}
        return {
            "recipe": recipe.get("name"),
            "steps": self.meta.get("step"),
            "seed": self.meta.get("seed"),
        }

    def answers(self, affordance: str) -> bool:
        return self.affordances is None or affordance in self.affordances

    def __call__(
        self, image: np.ndarray, explorations: Sequence[Exploration], affordance: str
    ) -> np.ndarray:
        import torch

        from vtdata.fewshot.episodes import EpisodeDataset, EpisodeList
        from vtdata.store import Dataset

        if not self.answers(affordance):
            raise VtError(
                f"affordance model {self.name!r} answers {self.affordances}, not {affordance!r}"
            )
        sup = list(explorations)[-self.max_supports :]
        n = len(sup) + 1
        action = S.AFFORDANCE_RULES[affordance][0]
        query = Exploration(
            np.zeros(2, np.float32),
            0.0,
            action,
            0,
            np.zeros(6, np.float32),
            np.zeros((3, S.TACTILE_DIM), np.float32),
            False,
        )
        rows = [query, *sup]
        ds = Dataset(
            name="explorations",
            source="sim",
            object_names=["object"],
            config_object=np.zeros(1, np.int16),
            config_names=["object/config"],
            config_com=np.zeros((1, 2), np.float32),
            image=np.repeat(np.asarray(image, np.uint8)[None], n, axis=0),
            config=np.zeros(n, np.int16),
            action=np.full(n, action, np.int8),
            point=np.stack([r.point for r in rows]).astype(np.float32),
            angle=np.array([r.angle for r in rows], np.float32),
            outcome=np.array([r.outcome for r in rows], np.int8),
            ft=np.stack([r.ft for r in rows]).astype(np.float32),
            tactile=np.stack([r.tactile for r in rows]).astype(np.float32),
            pose=np.zeros((n, 3), np.float32),
        )
        episodes = EpisodeList(
            episodes=[{"query": 0, "supports": list(range(1, n)), "affordance": affordance}],
            k=n - 1,
        )
        eds = EpisodeDataset(
            ds,
            np.arange(n),
            k=n - 1,
            modality=self.modality,
            stats=self.stats,
            affordances=[affordance],
            episodes=episodes,
        )
        device = next(self.model.parameters()).device
        batch = {k: torch.from_numpy(v).to(device) for k, v in eds.assemble([0]).items()}
        with torch.no_grad():
            out = self.model(batch)["map"]  # (1, 1, 88, 88)
        return out[0, 0].float().cpu().numpy()


def simulator_of(ds: Any) -> Any:
    """The simulator that made a ``vt simulate`` dataset (:meth:`Simulator.from_dataset`: a
    dataset from another source has none, which is a :class:`VtDataError`)."""
    from vtdata.sim import Simulator

    return Simulator.from_dataset(ds)
