"""The conservative learner (discrete CQL(H), Kumar et al. 2020): its regulariser by hand, its
loss against d3rlpy's DiscreteCQL on the same network, weights and batch, the algorithm in
every checkpoint."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from torch import nn

from tests.test_dqn import _tiny
from tests.test_transitions import write_log
from vtdata.errors import VtError
from vtmodels.rl.dqn_train import (
    DQNLearner,
    DQNTrainConfig,
    ObservationStats,
    conservative_term,
    load_dqn,
    train_dqn,
)
from vtmodels.rl.transitions import load_transitions, observation_keys


def test_conservative_term_by_hand() -> None:
    # Row 0: Q = log(1, 2, 3, 4), logged action 3: log(1+2+3+4) - log 4 = log 2.5.
    # Row 1: Q = 0 everywhere, logged action 0: log 4 - 0.
    q = torch.tensor([[0.0, math.log(2), math.log(3), math.log(4)], [0.0, 0.0, 0.0, 0.0]])
    value = conservative_term(q, torch.tensor([3, 0]))
    assert float(value) == pytest.approx((math.log(2.5) + math.log(4)) / 2, abs=1e-6)
    # The logged action at the row's maximum of a peaked Q gives nearly nothing to push down.
    peaked = torch.tensor([[2.0, -2.0, -2.0, -2.0]])
    assert float(conservative_term(peaked, torch.tensor([0]))) == pytest.approx(
        math.log(1 + 3 * math.exp(-4)), rel=1e-5
    )
    assert float(conservative_term(peaked, torch.tensor([1]))) == pytest.approx(
        4 + math.log(1 + 3 * math.exp(-4)), rel=1e-5
    )


def test_conservative_term_temperature_by_hand() -> None:
    # tau * log(e^(1/tau) + e^(0/tau)) - Q_logged, at tau = 0.5 and logged action 1 (Q = 0):
    # 0.5 * log(e^2 + 1).
    q = torch.tensor([[1.0, 0.0]])
    value = conservative_term(q, torch.tensor([1]), temperature=0.5)
    assert float(value) == pytest.approx(0.5 * math.log(math.exp(2.0) + 1.0), rel=1e-6)
    # A cold log-sum-exp is the hard maximum: max_a Q - Q_logged, the gap to the best action.
    cold = conservative_term(torch.tensor([[0.3, 1.2, -0.4]]), torch.tensor([0]), 1e-3)
    assert float(cold) == pytest.approx(1.2 - 0.3, abs=1e-3)
    with pytest.raises(VtError, match="--cql-temperature"):
        DQNTrainConfig(cql_temperature=0.0)


def _learner(
    tmp_path: Path,
    algo: str,
    alpha: float,
    huber: bool = False,
    bounded: bool = True,
    temperature: float = 1.0,
) -> tuple:
    path = write_log(tmp_path, "t", n_poses=2)
    data = load_transitions(path)
    cfg = data.dqn_config(**_tiny(), bounded=bounded)
    train = DQNTrainConfig(
        algo=algo,
        cql_alpha=alpha,
        cql_temperature=temperature,
        huber=huber,
        gamma=0.9,
        seed=3,
    )
    learner = DQNLearner(cfg, train, ObservationStats.fit(data.touch))
    # A target network unlike the online one, so that the Double-DQN argmax matters.
    with torch.no_grad():
        g = torch.Generator().manual_seed(5)
        for p in learner.target.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=g))
    return learner, data.batch(np.arange(min(24, data.n_rows)))


def test_cql_loss_is_the_td_loss_plus_alpha_times_the_gap(tmp_path: Path) -> None:
    learner, batch = _learner(tmp_path, "cql", 0.7)
    loss, metrics = learner.loss(batch)
    plain, plain_metrics = _learner(tmp_path / "b", "dqn", 0.7)[0].loss(batch)
    assert "conservative" not in plain_metrics
    # Same seed, same network: the TD part is the plain DQN's loss.
    assert metrics["td_loss"] == pytest.approx(float(plain.detach()), rel=1e-6)
    # The gap from the joint table before the bound, computed with numpy: the values are the
    # cap times the sigmoid of these sums.
    with torch.no_grad():
        q = learner.online(learner.prepare(batch["observations"]))
        joint = q.logits().numpy()
        bounded = q.joint().numpy()
    assert q.cap is not None
    cap = q.cap.numpy()[:, None]
    np.testing.assert_allclose(bounded, cap / (1 + np.exp(-joint)), rtol=1e-5)
    logged = batch["action"].numpy()
    m = joint.max(axis=1, keepdims=True)
    lse = m[:, 0] + np.log(np.exp(joint - m).sum(axis=1))
    gap = float(np.mean(lse - joint[np.arange(joint.shape[0]), logged]))
    assert metrics["conservative"] == pytest.approx(gap, rel=1e-5)
    assert float(loss.detach()) == pytest.approx(metrics["td_loss"] + 0.7 * gap, rel=1e-5)


def test_the_loss_uses_the_temperature(tmp_path: Path) -> None:
    learner, batch = _learner(tmp_path, "cql", 0.7, temperature=0.25)
    loss, metrics = learner.loss(batch)
    with torch.no_grad():
        joint = learner.online(learner.prepare(batch["observations"])).logits().numpy()
    z = joint / 0.25
    m = z.max(axis=1, keepdims=True)
    soft = 0.25 * (m[:, 0] + np.log(np.exp(z - m).sum(axis=1)))
    gap = float(np.mean(soft - joint[np.arange(joint.shape[0]), batch["action"].numpy()]))
    assert metrics["conservative"] == pytest.approx(gap, rel=1e-5)
    assert float(loss.detach()) == pytest.approx(metrics["td_loss"] + 0.7 * gap, rel=1e-5)
    # Colder than CQL(H): tau * logsumexp(z / tau) grows with tau (its derivative is the
    # entropy of softmax(z / tau)), so on the same network and batch the gap is smaller.
    warm = _learner(tmp_path / "warm", "cql", 0.7)[0].loss(batch)[1]["conservative"]
    assert gap < warm


def test_cql_loss_matches_d3rlpy_discrete_cql(tmp_path: Path) -> None:
    """d3rlpy's DiscreteCQLImpl.compute_target and compute_loss over our network (its encoder
    returns our 40 joint values, its fc layer is the identity), on the same batch and weights:
    Double-DQN target, Huber TD loss and conservative term agree with ours."""
    pytest.importorskip("d3rlpy")
    from d3rlpy.algos.qlearning.torch.cql_impl import DiscreteCQLImpl
    from d3rlpy.models.torch.q_functions.ensemble_q_function import (
        DiscreteEnsembleQFunctionForwarder,
    )
    from d3rlpy.models.torch.q_functions.mean_q_function import (
        DiscreteMeanQFunction,
        DiscreteMeanQFunctionForwarder,
    )

    alpha = 0.5
    learner, batch = _learner(tmp_path, "cql", alpha, huber=True, bounded=False)

    keys = observation_keys("t")  # d3rlpy's tuple observation, in the file's order

    class JointQ(nn.Module):
        def __init__(self, net: nn.Module) -> None:
            super().__init__()
            self.net = net

        def forward(self, x: tuple) -> torch.Tensor:
            return self.net(dict(zip(keys, x, strict=True))).joint()  # (B, 40)

    def forwarder(net: nn.Module) -> DiscreteEnsembleQFunctionForwarder:
        q = DiscreteMeanQFunction(JointQ(net), 40, 40)
        with torch.no_grad():
            q._fc.weight.copy_(torch.eye(40))
            q._fc.bias.zero_()
        return DiscreteEnsembleQFunctionForwarder([DiscreteMeanQFunctionForwarder(q, 40)], 40)

    impl = object.__new__(DiscreteCQLImpl)  # the loss only, without d3rlpy's optimiser set-up
    impl._q_func_forwarder = forwarder(learner.online)
    impl._targ_q_func_forwarder = forwarder(learner.target)
    impl._gamma = 0.9
    impl._alpha = alpha
    impl._action_size = 40
    joint = batch["action"]
    b = SimpleNamespace(
        observations=tuple(learner.prepare(batch["observations"])[k] for k in keys),
        next_observations=tuple(learner.prepare(batch["next_observations"])[k] for k in keys),
        actions=joint[:, None],
        rewards=batch["rewards"][:, None],
        terminals=batch["terminals"][:, None],
        intervals=torch.ones(joint.shape[0], 1),
    )
    learner.online.train()
    theirs = impl.compute_loss(b, impl.compute_target(b))
    loss, metrics = learner.loss(batch)
    assert metrics["td_loss"] == pytest.approx(float(theirs.td_loss), rel=1e-5)
    assert metrics["conservative"] == pytest.approx(float(theirs.conservative_loss), rel=1e-5)
    assert float(loss.detach()) == pytest.approx(float(theirs.loss), rel=1e-5)


def test_algo_is_checked_and_recorded(tmp_path: Path) -> None:
    with pytest.raises(VtError, match="--algo 'bcq'"):
        DQNTrainConfig(algo="bcq")
    with pytest.raises(VtError, match="--cql-alpha"):
        DQNTrainConfig(cql_alpha=-1.0)
    assert DQNTrainConfig().algo == "cql"
    # A config recorded before the learner was named was the plain DQN.
    assert DQNTrainConfig.from_dict({"gamma": 0.8}).algo == "dqn"
    path = write_log(tmp_path, "t", n_poses=2)
    cfg = load_transitions(path).dqn_config(**_tiny())
    run = train_dqn(path, tmp_path / "run", DQNTrainConfig(max_updates=2, batch_size=8), cfg)
    learner, meta = load_dqn(run)
    assert meta["learner"] == {
        "algo": "cql",
        "gamma": 0.9,
        "double": True,
        "cql_alpha": 1.0,
        "cql_temperature": 1.0,
    }
    assert learner.train_config.algo == "cql" and learner.train_config.cql_alpha == 1.0
