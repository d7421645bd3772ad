"""Offline DQN with a three-branch Q network (paper section III-B, eq. 3-5).

The network scores the joint action ``a = (a_md, a_ms)`` (moving direction x moving step size) as

    Q(s, a) = Q_s(s) + Q_md(s, a_md) + Q_ms(s, a_ms)                             (paper eq. 3)

over one shared feature extractor ``f(s)`` (the AGN's query CNN: three 5x5 convolutions, stride 1,
padding 2, each followed by 2x2 max pooling, 88 -> 44 -> 22 -> 11, then fc to 64; plus an MLP for
the touch vector). The sum alone is not identifiable: adding ``c`` to ``Q_md`` and subtracting it
from ``Q_s`` leaves ``Q`` unchanged. Each action branch is therefore centred over its actions,

    Q_md(s, d) = A_md(s, d) - (1/8) sum_d' A_md(s, d'),
    Q_ms(s, m) = A_ms(s, m) - (1/5) sum_m' A_ms(s, m'),

so ``Q_s(s)`` is the mean of ``Q(s, .)`` over all 40 joint actions (the dueling decomposition of
Wang et al. 2016 applied per branch, as in the action-branching networks of Tavakoli et al. 2018
that the paper's references XuICRA2021 and fangicip2021 build on). Because the two action terms are
additive and independent, the joint maximum factorises exactly:

    max_a Q(s, a) = Q_s(s) + max_d Q_md(s, d) + max_m Q_ms(s, m),
    argmax_a Q(s, a) = (argmax_d Q_md(s, d), argmax_m Q_ms(s, m)).

Loss (paper eq. 4, with a target network ``theta^-`` and the Double-DQN argmax of van Hasselt,
Guez and Silver 2016):

    a*  = argmax_a' Q(s', a'; theta)                      (online network, factorised)
    y   = r + gamma * (1 - terminal) * Q(s', a*; theta^-)
    L(theta) = E_(s,a,r,s') [ (y - Q(s, a; theta))^2 ]     (or the Huber loss of y - Q)

``terminal`` is 1 only where the episode ended because a manipulation location succeeded; an
episode cut off by the exploration budget (``timeouts``) still bootstraps from ``s'``, because the
state does not contain the remaining budget (Pardo et al. 2018, "Time limits in RL").

The reward (paper eq. 5) and the action space live in :mod:`vtmodels.rl.explore_env`; the logged
transitions in :mod:`vtmodels.rl.transitions`. Training uses only the logged file (offline).
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vtdata import schema as S
from vtdata.atomic import atomic_path, write_text_atomic
from vtdata.errors import VtError
from vtmodels.rl.explore_env import N_DIRECTIONS, N_STEP_SIZES, joint_index

log = logging.getLogger(__name__)

MODEL_NAME = "dqn"
POSITION_RADIUS_PX = S.MASK_RADIUS_PX  # the agent's location is drawn like an exploration disk


# --------------------------------------------------------------------------------------------
# Config


@dataclass(frozen=True)
class DQNConfig:
    """Architecture of the three-branch Q network.

    ``has_affordance_map``: the state carries an AGN/AGN-T map (False for T+RL).
    ``touch_dim``: length of the touch vector (96 tactile temporal differences, or 6 F/T).
    ``n_location_classes``: classes of the location map (0 = background, 1.. = object regions).
    ``channels``: widths of the three 5x5 conv layers; ``input_pool``: average-pool factor applied
    to the 88x88 maps first (1 = the paper's resolution; 2 halves the cost for CPU tests).
    ``egocentric``: the maps are shifted so that the agent's position is the centre pixel
    (88x88 window of the zero-padded maps, as the location classifier's crops): every action
    then lands at the same offset from the centre in every state, which a small CNN learns far
    faster than relating a position disk to a map; the last plane then marks which pixels lie
    inside the image instead of the position disk. ``False``: the maps as they are.
    """

    has_affordance_map: bool = True
    touch_dim: int = 2 * S.TACTILE_DIM
    n_location_classes: int = 7
    channels: tuple[int, int, int] = (16, 32, 64)
    feature_dim: int = 64
    hidden_dim: int = 128
    input_pool: int = 1
    egocentric: bool = True
    n_directions: int = N_DIRECTIONS
    n_steps: int = N_STEP_SIZES

    @property
    def n_map_channels(self) -> int:
        """Affordance map (optional) + location foreground + location label + position disk."""
        return int(self.has_affordance_map) + 3

    @property
    def vector_dim(self) -> int:
        """Touch vector + normalised position (2) + affordance one-hot (4)."""
        return self.touch_dim + 2 + len(S.AFFORDANCES)

    @classmethod
    def tiny(cls, **overrides: Any) -> DQNConfig:
        """A small network for tests (a few thousand parameters, 44x44 maps)."""
        base: dict[str, Any] = dict(channels=(4, 8, 8), feature_dim=16, hidden_dim=32, input_pool=2)
        base.update(overrides)
        return cls(**base)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["channels"] = list(self.channels)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> DQNConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise VtError(f"dqn config: unknown keys {sorted(unknown)}; known: {sorted(known)}")
        d = dict(d)
        if "channels" in d:
            d["channels"] = tuple(int(c) for c in d["channels"])
        return cls(**d)


# --------------------------------------------------------------------------------------------
# Branch values: the factorised max, argmax and joint table


class BranchQ(NamedTuple):
    """Centred branch values of a batch of states.

    value [B] = Q_s(s); direction [B, 8] = Q_md(s, .); step [B, 5] = Q_ms(s, .). Each action
    branch sums to zero over its actions.
    """

    value: torch.Tensor
    direction: torch.Tensor
    step: torch.Tensor

    def joint(self) -> torch.Tensor:
        """All joint Q values [B, 8 * 5]; column ``d * 5 + m`` is Q(s, (d, m))."""
        q = self.value[:, None, None] + self.direction[:, :, None] + self.step[:, None, :]
        return q.reshape(q.shape[0], -1)

    def greedy(self) -> tuple[torch.Tensor, torch.Tensor]:
        """argmax_a Q(s, a) as (direction [B], step [B]), from the per-branch argmaxes."""
        return self.direction.argmax(dim=1), self.step.argmax(dim=1)

    def greedy_joint(self) -> torch.Tensor:
        """argmax_a Q(s, a) as joint indices [B] (``direction * 5 + step``)."""
        d, m = self.greedy()
        return d * self.step.shape[1] + m

    def max(self) -> torch.Tensor:
        """max_a Q(s, a) [B] = Q_s + max_d Q_md + max_m Q_ms."""
        return self.value + self.direction.max(dim=1).values + self.step.max(dim=1).values

    def at(self, direction: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
        """Q(s, (direction, step)) [B] for integer tensors direction [B], step [B]."""
        return (
            self.value
            + self.direction.gather(1, direction[:, None]).squeeze(1)
            + self.step.gather(1, step[:, None]).squeeze(1)
        )


def td_target(
    reward: torch.Tensor,
    terminal: torch.Tensor,
    next_online: BranchQ,
    next_target: BranchQ,
    gamma: float,
    double: bool = True,
) -> torch.Tensor:
    """TD target ``y = r + gamma * (1 - terminal) * Q_target(s', a*)`` [B] (no gradient).

    Double DQN (``double=True``): ``a* = argmax Q_online(s', .)``, evaluated by the target
    network. Plain DQN: ``max_a Q_target(s', a)``. ``terminal`` is 1.0 where ``s'`` is absorbing.
    """
    with torch.no_grad():
        if double:
            d, m = next_online.greedy()
            bootstrap = next_target.at(d, m)
        else:
            bootstrap = next_target.max()
        return reward + gamma * (1.0 - terminal) * bootstrap


# --------------------------------------------------------------------------------------------
# Network


def position_disks(position: torch.Tensor, size: int, radius: float) -> torch.Tensor:
    """Disks of ``radius`` px around ``position`` [B, 2] (x = column, y = row): [B, size, size]."""
    coords = torch.arange(size, dtype=position.dtype, device=position.device)
    dx = coords[None, None, :] - position[:, 0, None, None]
    dy = coords[None, :, None] - position[:, 1, None, None]
    return (dx * dx + dy * dy <= radius * radius).to(position.dtype)


def centre_on(maps: torch.Tensor, position: torch.Tensor) -> torch.Tensor:
    """88x88 windows of ``maps`` [B, C, 88, 88] centred at ``position`` [B, 2] (x, y px, rounded),
    zero outside the image: pixel (44, 44) of window b is pixel (y_b, x_b) of map b."""
    size = maps.shape[-1]
    half = size // 2
    padded = F.pad(maps, (half, half, half, half))  # (B, C, 2 size, 2 size)
    xy = position.round().long().clamp(0, size - 1)
    return torch.stack(
        [padded[b, :, y : y + size, x : x + size] for b, (x, y) in enumerate(xy.tolist())]
    )


class BranchingQNetwork(nn.Module):
    """Q(s, a) = Q_s + Q_md + Q_ms over one shared feature extractor (paper eq. 3).

    Observations (dict of tensors, as :mod:`vtmodels.rl.transitions` stores them):
    ``affordance_map`` uint8 [B, 88, 88] (map x 255; only when ``has_affordance_map``),
    ``location_map`` uint8 [B, 88, 88] (region labels, 0 background), ``position`` float32
    [B, 2] px, ``touch`` float32 [B, D] (standardised by :class:`ObservationStats`),
    ``affordance`` float32 [B, 4] one-hot.
    """

    def __init__(self, config: DQNConfig) -> None:
        super().__init__()
        self.config = config
        c1, c2, c3 = config.channels
        self.cnn = nn.Sequential(
            nn.Conv2d(config.n_map_channels, c1, 5, stride=1, padding=2),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(2),
            nn.Conv2d(c1, c2, 5, stride=1, padding=2),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(2),
            nn.Conv2d(c2, c3, 5, stride=1, padding=2),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(2),
        )
        side = S.IMAGE_SIZE // config.input_pool // 8  # 11 at full resolution
        self.cnn_fc = nn.Linear(c3 * side * side, config.feature_dim)
        self.vector_mlp = nn.Sequential(
            nn.Linear(config.vector_dim, config.feature_dim), nn.ReLU(inplace=True)
        )
        self.merge = nn.Sequential(
            nn.Linear(2 * config.feature_dim, config.hidden_dim), nn.ReLU(inplace=True)
        )
        self.value_head = nn.Linear(config.hidden_dim, 1)
        self.direction_head = nn.Linear(config.hidden_dim, config.n_directions)
        self.step_head = nn.Linear(config.hidden_dim, config.n_steps)

    def encode(self, obs: Mapping[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Observation dict -> (maps [B, C, 88, 88] in [0, 1], vector [B, touch + 6])."""
        cfg = self.config
        loc = obs["location_map"].float()
        position = obs["position"].float()
        planes = []
        if cfg.has_affordance_map:
            planes.append(obs["affordance_map"].float() / 255.0)
        planes.append((loc > 0).float())
        planes.append(loc / max(cfg.n_location_classes - 1, 1))
        if cfg.egocentric:
            planes.append(torch.ones_like(loc))  # inside the image; zero in the padding
            maps = centre_on(torch.stack(planes, dim=1), position)  # (B, C, 88, 88)
        else:
            planes.append(position_disks(position, S.IMAGE_SIZE, POSITION_RADIUS_PX))
            maps = torch.stack(planes, dim=1)  # (B, C, 88, 88)
        vector = torch.cat(
            [obs["touch"].float(), position / S.IMAGE_SIZE, obs["affordance"].float()], dim=1
        )
        return maps, vector

    def forward(self, obs: Mapping[str, torch.Tensor]) -> BranchQ:
        maps, vector = self.encode(obs)
        if self.config.input_pool > 1:
            maps = F.avg_pool2d(maps, self.config.input_pool)
        x = self.cnn(maps).flatten(1)  # (B, c3 * 11 * 11)
        feat = torch.cat([F.relu(self.cnn_fc(x)), self.vector_mlp(vector)], dim=1)
        h = self.merge(feat)  # (B, hidden)
        a_md = self.direction_head(h)
        a_ms = self.step_head(h)
        return BranchQ(
            value=self.value_head(h).squeeze(1),
            direction=a_md - a_md.mean(dim=1, keepdim=True),
            step=a_ms - a_ms.mean(dim=1, keepdim=True),
        )


def build_network(config: DQNConfig, seed: int) -> BranchingQNetwork:
    """The network with weights initialised from ``seed`` (the global RNG is left untouched)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return BranchingQNetwork(config)


# --------------------------------------------------------------------------------------------
# Observation statistics (touch standardisation, fitted on the training split only)


@dataclass(frozen=True)
class ObservationStats:
    """Mean and standard deviation of the touch vector over the training transitions."""

    touch_mean: np.ndarray
    touch_std: np.ndarray

    @classmethod
    def fit(cls, touch: np.ndarray) -> ObservationStats:
        touch = np.asarray(touch, dtype=np.float64)
        mean = touch.mean(axis=0) if touch.shape[0] else np.zeros(touch.shape[1])
        std = touch.std(axis=0) if touch.shape[0] else np.ones(touch.shape[1])
        std = np.where(std > 1e-6, std, 1.0)  # a constant feature (e.g. an idle taxel) stays 0
        return cls(mean.astype(np.float32), std.astype(np.float32))

    def apply(self, touch: torch.Tensor) -> torch.Tensor:
        mean = torch.as_tensor(self.touch_mean, device=touch.device)
        std = torch.as_tensor(self.touch_std, device=touch.device)
        return (touch.float() - mean) / std

    def to_dict(self) -> dict[str, list[float]]:
        return {"touch_mean": self.touch_mean.tolist(), "touch_std": self.touch_std.tolist()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ObservationStats:
        return cls(
            np.asarray(d["touch_mean"], dtype=np.float32),
            np.asarray(d["touch_std"], dtype=np.float32),
        )


# --------------------------------------------------------------------------------------------
# Learner


@dataclass(frozen=True)
class DQNTrainConfig:
    """Offline training. ``n_epochs`` passes over the training transitions at ``batch_size``
    (or exactly ``max_updates`` updates when set). The target network is copied from the online
    network every ``target_update_interval`` updates. ``huber``: Huber instead of squared TD loss.
    """

    gamma: float = 0.9
    lr: float = 3e-4
    batch_size: int = 64
    n_epochs: int = 20
    max_updates: int | None = None
    target_update_interval: int = 100
    double: bool = True
    huber: bool = False
    grad_clip: float = 10.0
    seed: int = 0
    device: str = "cpu"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class DQNLearner:
    """The online network, its target copy and the optimiser: one offline update at a time."""

    def __init__(
        self, config: DQNConfig, train: DQNTrainConfig, stats: ObservationStats | None = None
    ) -> None:
        self.config = config
        self.train_config = train
        self.device = torch.device(train.device)
        self.online = build_network(config, train.seed).to(self.device)
        self.target = build_network(config, train.seed).to(self.device)
        self.target.load_state_dict(self.online.state_dict())
        self.target.requires_grad_(False)
        self.stats = stats or ObservationStats(
            np.zeros(config.touch_dim, np.float32), np.ones(config.touch_dim, np.float32)
        )
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=train.lr)
        self.n_updates = 0

    def prepare(self, obs: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Move a raw observation batch to the device and standardise its touch vector."""
        out = {k: v.to(self.device) for k, v in obs.items()}
        out["touch"] = self.stats.apply(out["touch"])
        return out

    def loss(self, batch: Mapping[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        """TD loss of a batch: keys ``observations``, ``next_observations`` (dicts), ``direction``,
        ``step`` (int64 [B]), ``rewards``, ``terminals`` (float32 [B])."""
        obs = self.prepare(batch["observations"])
        nxt = self.prepare(batch["next_observations"])
        reward = batch["rewards"].to(self.device).float()
        terminal = batch["terminals"].to(self.device).float()
        d = batch["direction"].to(self.device)
        m = batch["step"].to(self.device)
        q = self.online(obs).at(d, m)
        with torch.no_grad():
            next_target = self.target(nxt)
            next_online = self.online(nxt) if self.train_config.double else next_target
        y = td_target(
            reward,
            terminal,
            next_online,
            next_target,
            self.train_config.gamma,
            self.train_config.double,
        )
        err = y - q
        loss = F.smooth_l1_loss(q, y) if self.train_config.huber else (err * err).mean()
        return loss, {"loss": float(loss.detach()), "q_mean": float(q.detach().mean())}

    def update(self, batch: Mapping[str, Any]) -> dict[str, float]:
        """One gradient step; copies the target network every ``target_update_interval``."""
        self.online.train()
        loss, metrics = self.loss(batch)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(self.online.parameters(), self.train_config.grad_clip)
        self.optimizer.step()
        self.n_updates += 1
        if self.n_updates % self.train_config.target_update_interval == 0:
            self.target.load_state_dict(self.online.state_dict())
        return metrics

    @torch.no_grad()
    def branch_q(self, obs: Mapping[str, torch.Tensor]) -> BranchQ:
        """Branch values of raw observations, online network in eval mode."""
        self.online.eval()
        return self.online(self.prepare(obs))

    @torch.no_grad()
    def act(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Greedy joint action indices [B] for raw observations."""
        return self.branch_q(obs).greedy_joint().cpu()


# --------------------------------------------------------------------------------------------
# Offline training from a transitions file


@dataclass
class DQNEpochMetrics:
    """Offline metrics after one epoch, on the held-out (test-configuration) episodes.

    ``td_error``: mean squared TD error (same target as the loss). ``initial_state_value``: mean
    of ``max_a Q(s_0, a)`` over held-out episodes' first states (d3rlpy's initial-state value
    estimate); ``behaviour_return``: the mean discounted return the behaviour policy actually got
    from those states, for scale. ``action_match``: share of held-out successful episodes whose
    successful (last) action equals the greedy action; ``direction_match``: the same for the
    direction alone.
    """

    epoch: int
    n_updates: int
    train_loss: float
    td_error: float
    initial_state_value: float
    behaviour_return: float
    action_match: float
    direction_match: float
    seconds: float = 0.0


def _batches(n: int, batch_size: int) -> list[slice]:
    return [slice(i, min(i + batch_size, n)) for i in range(0, n, batch_size)]


def evaluate_offline(learner: DQNLearner, data: Any, index: np.ndarray) -> dict[str, float]:
    """Held-out TD error, initial-state value and action match on the rows ``index`` of a
    :class:`vtmodels.rl.transitions.Transitions` (see :class:`DQNEpochMetrics`)."""
    index = np.asarray(index, dtype=np.int64)
    if index.size == 0:
        nan = float("nan")
        return dict(
            td_error=nan,
            initial_state_value=nan,
            behaviour_return=nan,
            action_match=nan,
            direction_match=nan,
        )
    gamma = learner.train_config.gamma
    sq_sum = 0.0
    for sl in _batches(index.size, 256):
        b = data.batch(index[sl])
        obs = learner.prepare(b["observations"])
        nxt = learner.prepare(b["next_observations"])
        with torch.no_grad():
            learner.online.eval()
            q = learner.online(obs).at(
                b["direction"].to(learner.device), b["step"].to(learner.device)
            )
            y = td_target(
                b["rewards"].to(learner.device),
                b["terminals"].to(learner.device),
                learner.online(nxt),
                learner.target(nxt),
                gamma,
                learner.train_config.double,
            )
        sq_sum += float(((y - q) ** 2).sum())
    episode_ids = data.episode_ids[index]
    steps = data.steps[index]
    first = index[steps == 0]
    v0 = learner.branch_q(data.batch(first)["observations"]).max() if first.size else None
    returns = []
    for e in np.unique(episode_ids):
        rows = index[episode_ids == e]
        rows = rows[np.argsort(data.steps[rows])]
        returns.append(float(np.sum(data.rewards[rows] * gamma ** np.arange(rows.size))))
    last_success = index[data.terminals[index] > 0]
    if last_success.size:
        greedy = learner.act(data.batch(last_success)["observations"]).numpy()
        logged = data.actions[last_success]
        match = float(np.mean(greedy == logged))
        dmatch = float(np.mean(greedy // N_STEP_SIZES == logged // N_STEP_SIZES))
    else:
        match = dmatch = float("nan")
    return dict(
        td_error=sq_sum / index.size,
        initial_state_value=float(v0.mean()) if v0 is not None else float("nan"),
        behaviour_return=float(np.mean(returns)),
        action_match=match,
        direction_match=dmatch,
    )


def train_dqn(
    transitions_path: str | Path,
    out_dir: str | Path,
    train: DQNTrainConfig = DQNTrainConfig(),
    config: DQNConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Train the DQN offline from a transitions file; write a checkpoint folder; return it.

    Uses the file's ``train`` episodes for updates and its ``test`` episodes (held-out
    configurations) for the per-epoch metrics. ``config`` defaults to :class:`DQNConfig` sized
    for the file (affordance map present or not, touch dimension, location classes).
    The run folder holds ``model.safetensors`` + ``checkpoint.json`` (config, observation stats,
    per-epoch metrics, the transitions file's sha256 and provenance).
    """
    from vtmodels.rl.transitions import load_transitions

    data = load_transitions(transitions_path)
    cfg = config or data.dqn_config()
    data.check_config(cfg)
    train_rows = data.rows("train")
    test_rows = data.rows("test")
    if train_rows.size == 0:
        raise VtError(f"{transitions_path}: no training transitions (mask/train is empty)")
    stats = ObservationStats.fit(data.touch[train_rows])
    learner = DQNLearner(cfg, train, stats)
    gen = torch.Generator().manual_seed(train.seed)
    per_epoch = max(1, math.ceil(train_rows.size / train.batch_size))
    total = train.max_updates if train.max_updates is not None else per_epoch * train.n_epochs
    n_epochs = math.ceil(total / per_epoch)
    history: list[dict[str, Any]] = []
    done = 0
    for epoch in range(n_epochs):
        t0 = time.perf_counter()
        order = train_rows[torch.randperm(train_rows.size, generator=gen).numpy()]
        losses = []
        for sl in _batches(order.size, train.batch_size):
            if done >= total:
                break
            losses.append(learner.update(data.batch(order[sl]))["loss"])
            done += 1
            if progress is not None:
                progress(done, total)
        metrics = evaluate_offline(learner, data, test_rows)
        row = DQNEpochMetrics(
            epoch=epoch,
            n_updates=learner.n_updates,
            train_loss=float(np.mean(losses)) if losses else float("nan"),
            seconds=time.perf_counter() - t0,
            **metrics,
        )
        history.append(asdict(row))
        log.info("dqn epoch %d: %s", epoch, metrics)
    run = save_dqn(learner, out_dir, history=history, transitions=data.provenance())
    return run


# --------------------------------------------------------------------------------------------
# Checkpoint: model.safetensors + checkpoint.json, nothing pickled


def save_dqn(
    learner: DQNLearner,
    out_dir: str | Path,
    history: list[dict[str, Any]],
    transitions: Mapping[str, Any],
) -> Path:
    """Write the online network and its provenance to ``out_dir`` (created)."""
    from safetensors.torch import save_file

    from vtdata import __version__

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in learner.online.state_dict().items()}
    with atomic_path(out / "model.safetensors") as tmp:
        save_file(state, str(tmp))
    meta = {
        "model": MODEL_NAME,
        "config": learner.config.to_dict(),
        "train_config": learner.train_config.to_dict(),
        "observation_stats": learner.stats.to_dict(),
        "n_updates": learner.n_updates,
        "metrics": history,
        "transitions": dict(transitions),
        "vt_version": __version__,
        "seed": learner.train_config.seed,
    }
    # The JSON last: a folder with checkpoint.json has its weights.
    write_text_atomic(out / "checkpoint.json", json.dumps(meta, indent=1, sort_keys=True))
    return out


def load_dqn(run_dir: str | Path, device: str = "cpu") -> tuple[DQNLearner, dict[str, Any]]:
    """Load a DQN run folder written by :func:`save_dqn` (safetensors + JSON, no pickle)."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    from vtmodels.checkpoint import read_run_folder

    meta, weights = read_run_folder(run_dir, MODEL_NAME, "DQN")
    cfg = DQNConfig.from_dict(meta["config"])
    train = DQNTrainConfig(**{**meta.get("train_config", {}), "device": device})
    learner = DQNLearner(cfg, train, ObservationStats.from_dict(meta["observation_stats"]))
    try:
        state = load_file(str(weights))
        learner.online.load_state_dict(state)
    except (SafetensorError, RuntimeError) as e:
        raise VtError(
            f"{weights}: tensors do not match the config in checkpoint.json ({e})"
        ) from None
    learner.target.load_state_dict(learner.online.state_dict())
    learner.n_updates = int(meta.get("n_updates", 0))
    return learner, meta


__all__ = [
    "BranchQ",
    "BranchingQNetwork",
    "DQNConfig",
    "DQNEpochMetrics",
    "DQNLearner",
    "DQNTrainConfig",
    "ObservationStats",
    "build_network",
    "centre_on",
    "evaluate_offline",
    "joint_index",
    "load_dqn",
    "position_disks",
    "save_dqn",
    "td_target",
    "train_dqn",
]
