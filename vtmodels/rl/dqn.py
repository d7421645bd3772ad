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
transitions in :mod:`vtmodels.rl.transitions`. Training (:mod:`vtmodels.rl.dqn_train`) uses only
the logged file (offline).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from vtdata import schema as S
from vtdata.errors import VtError
from vtmodels.rl.explore_env import N_DIRECTIONS, N_STEP_SIZES, joint_index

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


__all__ = [
    "BranchQ",
    "BranchingQNetwork",
    "DQNConfig",
    "build_network",
    "centre_on",
    "joint_index",
    "position_disks",
    "td_target",
]
