"""Offline DQN with a three-branch Q network (paper section III-B, eq. 3-5), and a landing branch.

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

The paper's network is ``DQNConfig()`` as it stands. What ``vt train dqn`` builds by default
(:meth:`vtmodels.rl.transitions.Transitions.dqn_config`) differs in six ways, each a field:

* ``peak_action`` (where the transitions were logged with it, as ``vt transitions`` does by
  default): a 41st action beside the 40 moves, an attempt at the state's peak (the object pixel
  where its map is highest, what the planner without RL tries; for T+RL, the ``centroid``
  rule's pixel), valued ``Q_s(s) + Q_peak(s)`` from a head of its own, plus its landing
  term. From a random start the 40 moves cannot reach a narrow push band: the landing point of
  highest map value succeeded on 45 % of sim-vtgp's pushes where the map's argmax did on 92 %
  (``bench/reach.py --model``), so a planner of moves alone stayed below its own map.

* ``landing_branch``: a fourth, joint term ``Q_land(s, a)``, scored by a small MLP (plus a linear
  term) from what the action's landing point shows: the map's value there, whether it is on the
  object, its distance to the object's centroid (:func:`landing_features`), with a context from
  the shared features; centred over the 40 actions. The three branches are additive in
  direction and step, so they cannot say "12 px to the right, but 30 px up"; the landing term
  can, and the joint max and argmax are then taken over the 40 joint values.
  ``map_prior`` starts its linear term at the map's ranking (the untrained greedy move is the
  best landing point by the map).
* ``map_encoder = "landing"``: the maps reach the network only through the landing features
  (their mean and maximum over the actions feed the shared features) instead of the CNN, whose
  updates cost about 17 times as much on a CPU (``docs/benchmark.md``, the planner).
* ``touch_input`` off for the states with a map (AGN+RL, AGN-T+RL): the AGN has already read the
  explorations' touch; the raw tactile values let the network tell the training configurations
  apart, and with them its TD error on held-out configurations grew 15-fold in 1000 updates
  (the state T+RL keeps them: they are all it knows of the mass).
* ``horizon``: time-aware values over the logged budget of attempts. The state carries the
  attempts made, and the budget's last attempt ends the episode, so ``Q(s_0, a)`` estimates the
  return of the budget the policy is scored with.
* ``bounded``: ``Q = cap(s) * sigmoid(sum of the branches)`` with ``cap`` the reward of a success at
  the next attempt (eq. 5), the most any return from ``s`` can be; the argmax is unchanged.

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
from vtmodels.rl.explore_env import (
    DIRECTION_VECTORS,
    N_DIRECTIONS,
    N_STEP_SIZES,
    STEP_SIZES_PX,
    joint_index,
)

MODEL_NAME = "dqn"
MAP_ENCODERS = ("cnn", "landing")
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
    ``landing_branch``: a fourth term ``Q_land(s, a)`` scored from what each joint action's
    landing point shows (module docstring); ``False`` is the paper's three branches exactly.
    ``map_encoder``: ``cnn`` (the paper's: the three conv layers over the maps) or ``landing``
    (the maps are read only at the 40 landing points: an MLP over the mean and the maximum of
    each landing feature over the actions; needs ``landing_branch``).
    ``touch_input``: the touch vector is part of the network's input (``False``: it is left out,
    for states whose affordance map has already read the explorations' touch).
    ``bounded``: every value lies between 0 and the reward of a success at the next attempt
    (``1 + 1/(1 + e^(p+1))`` after p attempts, eq. 5; with no time in the state, the first
    attempt's), the most any return from that state can be: ``Q = cap * sigmoid(sum)``.
    ``map_prior``: the landing branch's linear term starts out ranking the landing points by the
    map (on the object, higher map value, nearer the centroid), so the untrained greedy move is
    the map's best landing point and training refines it.
    ``horizon``: the attempt budget the value is over (time-aware, the state then carries the
    attempts made, and the last attempt of the budget ends the episode); ``None``: no time in
    the state, a timeout bootstraps (infinite horizon).
    ``peak_action``: a 41st action, the attempt at the state's peak (the observation's ``peak``,
    :func:`vtmodels.rl.explore_env.peak_point`), valued ``Q_s(s) + Q_peak(s)`` (plus its landing
    term, the peak read as one more landing point); ``False``: the paper's 40 moves.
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
    landing_branch: bool = False
    horizon: int | None = None
    map_encoder: str = "cnn"
    touch_input: bool = True
    bounded: bool = False
    map_prior: bool = False
    peak_action: bool = False

    @property
    def n_map_channels(self) -> int:
        """Affordance map (optional) + location foreground + location label + position disk."""
        return int(self.has_affordance_map) + 3

    @property
    def vector_dim(self) -> int:
        """Touch vector (if ``touch_input``) + normalised position (2) + affordance one-hot (4)
        + (time-aware) the share of the budget already spent (1)."""
        touch = self.touch_dim if self.touch_input else 0
        return touch + 2 + len(S.AFFORDANCES) + int(self.horizon is not None)

    @property
    def n_actions(self) -> int:
        """The 40 moves, and the peak action where there is one."""
        return self.n_directions * self.n_steps + int(self.peak_action)

    @property
    def n_landing_features(self) -> int:
        """Per landing point: the affordance map's value (if any), on the object (0/1), the
        distance to the object's centroid in units of half the image, and the move (dx, dy)."""
        return int(self.has_affordance_map) + 4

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

    value [B] = Q_s(s); direction [B, 8] = Q_md(s, .); step [B, 5] = Q_ms(s, .); landing
    [B, A] = Q_land(s, .) over the A joint actions, or None (the paper's three branches); peak
    [B] = Q_peak(s), the peak action's own term (action 40: ``Q = Q_s + Q_peak``, plus its
    landing term), or None (the 40 moves alone). Each action branch sums to zero over its
    actions. With neither ``landing`` nor ``peak`` the maximum and argmax factorise into
    per-branch ones; otherwise they are taken over the joint values.
    ``cap`` [B], or None: the values are bounded, ``Q = cap * sigmoid(sum of the branches)``,
    a monotone map, so the argmax is the branches' own.
    """

    value: torch.Tensor
    direction: torch.Tensor
    step: torch.Tensor
    landing: torch.Tensor | None = None
    cap: torch.Tensor | None = None
    peak: torch.Tensor | None = None

    def _bound(self, q: torch.Tensor) -> torch.Tensor:
        if self.cap is None:
            return q
        cap = self.cap if q.dim() == 1 else self.cap[:, None]
        return cap * torch.sigmoid(q)

    @property
    def factorised(self) -> bool:
        """Whether the max and argmax are the per-branch ones (the paper's three branches)."""
        return self.landing is None and self.peak is None

    def _sum(self) -> torch.Tensor:
        q = self.value[:, None, None] + self.direction[:, :, None] + self.step[:, None, :]
        q = q.reshape(q.shape[0], -1)
        if self.peak is not None:
            q = torch.cat([q, (self.value + self.peak)[:, None]], dim=1)
        return q if self.landing is None else q + self.landing

    def logits(self) -> torch.Tensor:
        """The joint sums of the branches before the bound [B, A] (``joint()`` itself where the
        values are unbounded): what the conservative term of CQL runs over."""
        return self._sum()

    def joint(self) -> torch.Tensor:
        """All joint Q values [B, 8 * 5 (+ 1)]; column ``d * 5 + m`` is Q(s, (d, m)), column 40
        (where there is a peak action) Q(s, peak)."""
        return self._bound(self._sum())

    def greedy(self) -> tuple[torch.Tensor, torch.Tensor]:
        """argmax_a Q(s, a) among the 40 moves as (direction [B], step [B])."""
        if self.factorised:
            return self.direction.argmax(dim=1), self.step.argmax(dim=1)
        n_moves = self.direction.shape[1] * self.step.shape[1]
        a = self._sum()[:, :n_moves].argmax(dim=1)
        return a // self.step.shape[1], a % self.step.shape[1]

    def greedy_joint(self) -> torch.Tensor:
        """argmax_a Q(s, a) as joint indices [B] (``direction * 5 + step``, or 40: the peak)."""
        if self.factorised:
            d, m = self.greedy()
            return d * self.step.shape[1] + m
        return self._sum().argmax(dim=1)

    def max(self) -> torch.Tensor:
        """max_a Q(s, a) [B] (= Q_s + max_d Q_md + max_m Q_ms for the three branches alone)."""
        if not self.factorised:
            return self._bound(self._sum().max(dim=1).values)
        return self._bound(
            self.value + self.direction.max(dim=1).values + self.step.max(dim=1).values
        )

    def at(self, direction: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
        """Q(s, (direction, step)) [B] for integer tensors direction [B], step [B] (moves)."""
        return self.at_joint(direction * self.step.shape[1] + step)

    def at_joint(self, action: torch.Tensor) -> torch.Tensor:
        """Q(s, a) [B] for joint action indices [B] (the peak action included)."""
        return self._bound(self._sum().gather(1, action[:, None]).squeeze(1))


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
            bootstrap = next_target.at_joint(next_online.greedy_joint())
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


def landing_offsets() -> torch.Tensor:
    """The 40 joint actions' moves (dx, dy px) in joint order ``d * 5 + m``: float32 [40, 2]."""
    steps = torch.tensor(STEP_SIZES_PX, dtype=torch.float64)
    dirs = torch.from_numpy(DIRECTION_VECTORS)
    return (dirs[:, None, :] * steps[None, :, None]).reshape(-1, 2).float()


def landing_features(
    position: torch.Tensor,
    location_map: torch.Tensor,
    affordance_map: torch.Tensor | None,
    peak: torch.Tensor | None = None,
) -> torch.Tensor:
    """What each joint action's landing point shows: float32 [B, 40 (+ 1), F].

    The landing point is ``position`` [B, 2] (x, y px) moved by the action and kept inside the
    image (as :func:`vtmodels.rl.explore_env.move`), read at its nearest pixel; with ``peak``
    [B, 2] given, the peak action's landing point, the peak itself, is row 40. Features, in
    order: the affordance map's value in [0, 1] (only when ``affordance_map`` uint8 [B, 88, 88]
    is given), whether the location map [B, 88, 88] has the object there (0/1), and the landing
    point's distance to the centroid of the location map's object pixels, in units of half the
    image (the image centre where there are none), and the move itself (dx, dy over the largest
    step), so that the branch can combine a touch reading with a way to go.
    """
    size = location_map.shape[-1]
    b = position.shape[0]
    offsets = landing_offsets().to(position.device)[None].expand(b, -1, -1)  # (B, 40, 2)
    if peak is not None:
        offsets = torch.cat([offsets, (peak.float() - position.float())[:, None, :]], dim=1)
    land = (position.float()[:, None, :] + offsets).clamp(0.0, size - 1.0)  # (B, A, 2)
    idx = torch.round(land).long()
    flat = idx[..., 1] * size + idx[..., 0]  # (B, 40)
    fg = (location_map > 0).float().reshape(b, -1)
    feats = []
    if affordance_map is not None:
        feats.append(affordance_map.float().reshape(b, -1).gather(1, flat) / 255.0)
    feats.append(fg.gather(1, flat))
    coords = torch.arange(size, dtype=torch.float32, device=position.device)
    count = fg.sum(dim=1)
    n = count.clamp(min=1.0)
    fg2 = fg.reshape(b, size, size)
    cx = (fg2.sum(dim=1) * coords).sum(dim=1) / n
    cy = (fg2.sum(dim=2) * coords).sum(dim=1) / n
    centre = torch.where(
        (count > 0)[:, None],
        torch.stack([cx, cy], dim=1),
        torch.full((b, 2), (size - 1) / 2.0, device=position.device),
    )
    feats.append((land - centre[:, None, :]).norm(dim=2) / (size / 2.0))
    move = offsets / max(STEP_SIZES_PX)
    feats += [move[..., 0], move[..., 1]]
    return torch.stack(feats, dim=2)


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
        if config.map_encoder not in MAP_ENCODERS:
            raise VtError(f"map_encoder {config.map_encoder!r} is not one of {MAP_ENCODERS}")
        if config.map_encoder == "landing" and not config.landing_branch:
            raise VtError("map_encoder 'landing' reads the landing points: set landing_branch")
        c1, c2, c3 = config.channels
        if config.map_encoder == "landing":
            self.landing_summary = nn.Sequential(
                nn.Linear(2 * config.n_landing_features, config.feature_dim),
                nn.ReLU(inplace=True),
            )
        else:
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
        if config.peak_action:
            self.peak_head = nn.Linear(config.hidden_dim, 1)
        if config.landing_branch:
            self.landing_linear = nn.Linear(config.n_landing_features, 1)
            if config.map_prior:
                # Start from the map: on the object (+2), higher where the map is (+4 per unit
                # of map value), nearer the centroid (-1 per half image); the rest learnt.
                prior = [4.0] * int(config.has_affordance_map) + [2.0, -1.0, 0.0, 0.0]
                with torch.no_grad():
                    self.landing_linear.weight.copy_(torch.tensor([prior]))
                    self.landing_linear.bias.zero_()
            self.landing_state = nn.Linear(config.hidden_dim, 16)
            self.landing_head = nn.Sequential(
                nn.Linear(config.n_landing_features + 16, 32),
                nn.ReLU(inplace=True),
                nn.Linear(32, 1),
            )

    def encode(self, obs: Mapping[str, torch.Tensor]) -> tuple[torch.Tensor | None, torch.Tensor]:
        """Observation dict -> (maps [B, C, 88, 88] in [0, 1], or None for the ``landing``
        encoder, which does not read them whole; vector [B, touch + 6 (+ 1)])."""
        cfg = self.config
        position = obs["position"].float()
        parts = [position / S.IMAGE_SIZE, obs["affordance"].float()]
        if cfg.touch_input:
            parts.insert(0, obs["touch"].float())
        if cfg.horizon is not None:
            parts.append(obs["attempts"].float().reshape(-1, 1) / cfg.horizon)
        vector = torch.cat(parts, dim=1)
        if cfg.map_encoder == "landing":
            return None, vector
        loc = obs["location_map"].float()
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
        return maps, vector

    def forward(self, obs: Mapping[str, torch.Tensor]) -> BranchQ:
        maps, vector = self.encode(obs)
        feats = None
        if self.config.landing_branch:
            feats = landing_features(
                obs["position"],
                obs["location_map"],
                obs["affordance_map"] if self.config.has_affordance_map else None,
                obs["peak"] if self.config.peak_action else None,
            )  # (B, A, F)
        if self.config.map_encoder == "landing":
            assert feats is not None
            summary = torch.cat([feats.mean(dim=1), feats.max(dim=1).values], dim=1)
            map_feat = self.landing_summary(summary)
        else:
            assert maps is not None
            if self.config.input_pool > 1:
                maps = F.avg_pool2d(maps, self.config.input_pool)
            x = self.cnn(maps).flatten(1)  # (B, c3 * 11 * 11)
            map_feat = F.relu(self.cnn_fc(x))
        h = self.merge(torch.cat([map_feat, self.vector_mlp(vector)], dim=1))  # (B, hidden)
        a_md = self.direction_head(h)
        a_ms = self.step_head(h)
        landing = None
        if feats is not None:
            ctx = self.landing_state(h)[:, None, :].expand(-1, feats.shape[1], -1)
            a_land = (
                self.landing_linear(feats) + self.landing_head(torch.cat([feats, ctx], dim=2))
            ).squeeze(2)  # (B, A)
            landing = a_land - a_land.mean(dim=1, keepdim=True)
        cap = None
        if self.config.bounded:
            if self.config.horizon is not None:
                p = obs["attempts"].float().reshape(-1)
            else:  # no time in the state: the first attempt's reward bounds every return
                p = torch.zeros(h.shape[0], device=h.device)
            cap = 1.0 + torch.sigmoid(-(p + 1.0))  # 1 + 1 / (1 + e^(p + 1)), eq. 5 at p + 1
        return BranchQ(
            value=self.value_head(h).squeeze(1),
            direction=a_md - a_md.mean(dim=1, keepdim=True),
            step=a_ms - a_ms.mean(dim=1, keepdim=True),
            landing=landing,
            cap=cap,
            peak=self.peak_head(h).squeeze(1) if self.config.peak_action else None,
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
    "landing_features",
    "landing_offsets",
    "position_disks",
    "td_target",
]
