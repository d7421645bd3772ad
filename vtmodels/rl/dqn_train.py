"""Offline training of the DQN of :mod:`vtmodels.rl.dqn` from a transitions file: the touch
statistics, the learner (online and target networks, one update at a time), the per-epoch
offline metrics, and the run folder (``model.safetensors`` + ``checkpoint.json``, nothing pickled).

Two learners share the network and the TD target (:func:`vtmodels.rl.dqn.td_target`):

* ``dqn`` (the paper's, section III-B): ``L_TD = E[(y - Q(s, a))^2]`` (or its Huber loss).
* ``cql`` (the default): conservative Q-learning for discrete actions, CQL(H) of Kumar, Zhou,
  Tucker and Levine 2020 ("Conservative Q-Learning for Offline Reinforcement Learning", eq. 4),
  as d3rlpy's ``DiscreteCQL`` computes it::

      L(theta) = L_TD + alpha * (1/B) sum_b [ log sum_a' exp Q(s_b, a') - Q(s_b, a_b) ]

  the log-sum-exp running over all joint actions (40 moves, and the peak where there is one)
  and ``a_b`` the logged action. The second
  term pushes down the Q of actions the log rarely took and pulls up the logged ones, so the
  greedy policy's value cannot run away on actions the data never tried: the extrapolation
  error of a plain offline DQN, whose ``max_a'`` over 40 joint actions that a log of a few
  hundred episodes barely covers values its start states far above any return it achieves.

  For a network with bounded values (``DQNConfig.bounded``: ``Q = cap * sigmoid(z)``) the term
  runs over the unbounded sums ``z`` (:meth:`vtmodels.rl.dqn.BranchQ.logits`), where an action
  the log did not take can be pushed down without limit, so that the log-sum-exp concentrates
  on the logged action and its pull fades. Over the bounded values themselves, which all lie in
  ``[0, cap]`` with ``cap`` about 1.27, the log-sum-exp over 41 actions never concentrates:
  the term then pulls every logged value with a constant force, about ``alpha / 2`` above its TD
  target at the balance with the squared TD error, and on sim-vtgp it held the start states'
  values at the cap (1.269) where the greedy policies' returns were 0.81-0.85.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vtdata.atomic import atomic_path, write_text_atomic
from vtdata.errors import VtError
from vtmodels.rl.dqn import MODEL_NAME, BranchQ, DQNConfig, build_network, td_target
from vtmodels.rl.explore_env import N_STEP_SIZES

log = logging.getLogger(__name__)

ALGOS = ("cql", "dqn")  # the default first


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
    ``algo``: ``cql`` (TD loss + ``cql_alpha`` times the conservative term, module docstring) or
    ``dqn`` (the TD loss alone, the paper's); ``cql_alpha`` is ignored by ``dqn``.
    ``cql_temperature``: the log-sum-exp's temperature ``tau`` (``tau * logsumexp(Q / tau)``, as
    RLlib's CQL ``temperature``; 1 is CQL(H) as published and as d3rlpy has it).
    """

    algo: str = "cql"
    cql_alpha: float = 1.0
    cql_temperature: float = 1.0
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

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise VtError(f"--algo {self.algo!r} is not one of {', '.join(ALGOS)}")
        if not (math.isfinite(self.cql_alpha) and self.cql_alpha >= 0):
            raise VtError(f"--cql-alpha {self.cql_alpha}: expected a number >= 0")
        if not (math.isfinite(self.cql_temperature) and self.cql_temperature > 0):
            raise VtError(f"--cql-temperature {self.cql_temperature}: expected a number > 0")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], **overrides: Any) -> DQNTrainConfig:
        """A recorded config; one recorded before ``algo`` existed was the plain DQN."""
        return cls(**{"algo": "dqn", **d, **overrides})

    def learner(self) -> dict[str, Any]:
        """The algorithm and its hyper-parameters, as every result records them."""
        out: dict[str, Any] = {"algo": self.algo, "gamma": self.gamma, "double": self.double}
        if self.algo == "cql":
            out["cql_alpha"] = self.cql_alpha
            out["cql_temperature"] = self.cql_temperature
        return out


def conservative_term(
    joint_q: torch.Tensor, action: torch.Tensor, temperature: float = 1.0
) -> torch.Tensor:
    """CQL(H)'s regulariser ``(1/B) sum_b [tau logsumexp_a (Q(s_b, a) / tau) - Q(s_b, a_b)]``: a
    scalar from the joint values ``joint_q`` [B, A], the logged joint actions ``action`` [B] and
    the temperature ``tau`` (1: CQL(H) as published)."""
    logged = joint_q.gather(1, action[:, None]).squeeze(1)
    soft = torch.logsumexp(joint_q / temperature, dim=1) * temperature
    return (soft - logged).mean()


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

    def ends(self, batch: Mapping[str, Any]) -> torch.Tensor:
        """Where the TD target does not bootstrap, float32 [B]: a success (``terminals``), and
        for a time-aware network (``config.horizon``) also the budget's last attempt
        (``timeouts``), after which no attempt is left; without time in the state a timeout
        still bootstraps (Pardo et al. 2018)."""
        end = batch["terminals"].to(self.device).float()
        if self.config.horizon is not None and "timeouts" in batch:
            end = torch.maximum(end, batch["timeouts"].to(self.device).float())
        return end

    def loss(self, batch: Mapping[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        """TD loss of a batch: keys ``observations``, ``next_observations`` (dicts), ``action``
        (joint index, int64 [B]), ``rewards``, ``terminals`` and ``timeouts`` (float32 [B])."""
        obs = self.prepare(batch["observations"])
        nxt = self.prepare(batch["next_observations"])
        reward = batch["rewards"].to(self.device).float()
        terminal = self.ends(batch)
        action = batch["action"].to(self.device)
        branches = self.online(obs)
        q = branches.at_joint(action)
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
        td = F.smooth_l1_loss(q, y) if self.train_config.huber else (err * err).mean()
        metrics = {"td_loss": float(td.detach()), "q_mean": float(q.detach().mean())}
        loss = td
        if self.train_config.algo == "cql":
            conservative = conservative_term(
                branches.logits(), action, self.train_config.cql_temperature
            )
            loss = td + self.train_config.cql_alpha * conservative
            metrics["conservative"] = float(conservative.detach())
        metrics["loss"] = float(loss.detach())
        return loss, metrics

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
            q = learner.online(obs).at_joint(b["action"].to(learner.device))
            y = td_target(
                b["rewards"].to(learner.device),
                learner.ends(b),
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
        "learner": learner.train_config.learner(),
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
    train = DQNTrainConfig.from_dict(meta.get("train_config", {}), device=device)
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
    "ALGOS",
    "DQNEpochMetrics",
    "DQNLearner",
    "DQNTrainConfig",
    "ObservationStats",
    "conservative_term",
    "evaluate_offline",
    "load_dqn",
    "save_dqn",
    "train_dqn",
]
