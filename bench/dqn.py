"""Offline DQN updates per second at batch 64, against d3rlpy's DoubleDQN on the same data and
the same network trunk, measured in the same run.

    .venv/bin/python bench/dqn.py [--updates 30] [--threads 1] [--rows 400] [--input-pool 1]

The data is a transitions file logged in the built-in simulator (sim-vtgp, state T: location map,
position, 96 tactile differences, affordance one-hot; random policy). vt's learner is
:class:`vtmodels.rl.dqn_train.DQNLearner` with the default :class:`DQNConfig` (the AGN's 5x5 conv
trunk at 88x88, egocentric maps, three centred branches, Double-DQN target, target network).

d3rlpy is optional and not a vt dependency. When ``import d3rlpy`` works, its ``DoubleDQN`` is
built with an encoder that *is* vt's trunk (``encode`` + CNN + touch MLP + merge, hidden 128),
so the two differ only in the head (d3rlpy: one linear layer to 40 joint Q values; vt: 1 + 8 + 5
branch outputs) and in each library's batching. To run it without touching the project's
dependencies, install d3rlpy into a throwaway virtual environment that sees this one's packages:

    python3 -m venv /tmp/d3venv
    echo "$(.venv/bin/python -c 'import site; print(site.getsitepackages()[0])')" \\
        > "$(/tmp/d3venv/bin/python -c 'import site; print(site.getsitepackages()[0])')/vt.pth"
    /tmp/d3venv/bin/pip install d3rlpy
    PYTHONPATH=. /tmp/d3venv/bin/python bench/dqn.py
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch


def make_file(path: Path, n_poses: int) -> Path:
    from vtdata.sim import Simulator
    from vtmodels.rl.explore_env import EnvConfig, ExplorationEnv
    from vtmodels.rl.location import N_REGIONS
    from vtmodels.rl.rollouts import RandomPolicy, episode_starts, location_source, roll_transitions
    from vtmodels.rl.transitions import write_transitions

    sim = Simulator("sim-vtgp")
    env = ExplorationEnv(sim, "t", location_source(sim, {"kind": "oracle"}), config=EnvConfig())
    starts = episode_starts(sim.config_names, sim.sample_pose, ["grasp"], n_poses, [1], seed=0)
    log = roll_transitions(env, starts, RandomPolicy())
    return write_transitions(
        log,
        path,
        config_names=sim.config_names,
        test_configs=sim.config_names[:1],
        policy="random",
        n_location_classes=N_REGIONS,
        provenance={},
    )


def time_vt(path: Path, n_updates: int, input_pool: int) -> tuple[float, int]:
    from vtmodels.rl.dqn_train import DQNLearner, DQNTrainConfig, ObservationStats
    from vtmodels.rl.transitions import load_transitions

    data = load_transitions(path)
    cfg = data.dqn_config(input_pool=input_pool)
    rows = data.rows("train")
    learner = DQNLearner(cfg, DQNTrainConfig(batch_size=64), ObservationStats.fit(data.touch))
    rng = np.random.default_rng(0)
    for _ in range(3):  # warm-up
        learner.update(data.batch(rng.choice(rows, 64)))
    t0 = time.perf_counter()
    for _ in range(n_updates):
        learner.update(data.batch(rng.choice(rows, 64)))
    params = sum(p.numel() for p in learner.online.parameters())
    return n_updates / (time.perf_counter() - t0), params


def time_d3rlpy(path: Path, n_updates: int, input_pool: int) -> tuple[float, int] | str:
    try:
        import d3rlpy
        from d3rlpy.models.torch import Encoder
    except ImportError as e:
        return f"d3rlpy is not importable here ({e}); see this script's docstring"
    from vtmodels.rl.dqn import build_network
    from vtmodels.rl.transitions import d3rlpy_arrays, load_transitions, observation_keys

    data = load_transitions(path)
    cfg = data.dqn_config(input_pool=input_pool)
    keys = observation_keys(data.state)

    class VtTrunk(Encoder):  # type: ignore[misc]
        """vt's trunk on d3rlpy's tuple observation (in observation_keys order)."""

        def __init__(self) -> None:
            super().__init__()
            self.net = build_network(cfg, seed=0)

        def forward(self, x: Any) -> torch.Tensor:
            import torch.nn.functional as F

            obs = dict(zip(keys, x, strict=True))
            maps, vector = self.net.encode(obs)
            if cfg.input_pool > 1:
                maps = F.avg_pool2d(maps, cfg.input_pool)
            h = self.net.cnn(maps).flatten(1)
            feat = torch.cat([F.relu(self.net.cnn_fc(h)), self.net.vector_mlp(vector)], dim=1)
            return self.net.merge(feat)

    @dataclasses.dataclass()
    class VtTrunkFactory(d3rlpy.models.EncoderFactory):  # type: ignore[misc]
        def create(self, observation_shape: Any) -> VtTrunk:
            return VtTrunk()

        @staticmethod
        def get_type() -> str:
            return "vt_trunk"

    dataset = d3rlpy.dataset.MDPDataset(**d3rlpy_arrays(path))
    algo = d3rlpy.algos.DoubleDQNConfig(
        batch_size=64,
        learning_rate=3e-4,
        target_update_interval=100,
        gamma=0.9,
        encoder_factory=VtTrunkFactory(),
    ).create(device="cpu:0")
    # As d3rlpy's own fit() does for tuple observations (build_with_dataset keeps only the first
    # array's shape in d3rlpy 2.8.1).
    shape = dataset.sample_transition().observation_signature.shape
    algo.create_impl(shape if len(shape) > 1 else shape[0], dataset.dataset_info.action_size)
    rb = dataset  # MDPDataset is a ReplayBuffer: sample_transition_batch draws a batch
    for _ in range(3):
        algo.update(rb.sample_transition_batch(64))
    t0 = time.perf_counter()
    for _ in range(n_updates):
        algo.update(rb.sample_transition_batch(64))
    assert algo.impl is not None
    params = sum(p.numel() for p in algo.impl.modules.q_funcs.parameters())
    return n_updates / (time.perf_counter() - t0), params


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=30, help="timed updates per learner")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch default)")
    ap.add_argument("--poses", type=int, default=8, help="poses per configuration in the file")
    ap.add_argument("--input-pool", type=int, default=1, help="DQNConfig.input_pool")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        path = make_file(Path(tmp) / "t.h5", args.poses)
        import h5py

        with h5py.File(path) as h:
            n_rows = h["actions"].shape[0]
        print(
            f"data: {n_rows} transitions (sim-vtgp, state t, random policy); batch 64; "
            f"torch {torch.__version__}, {torch.get_num_threads()} threads; "
            f"input_pool {args.input_pool}"
        )
        vt_rate, vt_params = time_vt(path, args.updates, args.input_pool)
        print(
            f"vt DQNLearner (3 branches, Double DQN): {vt_rate:.2f} updates/s, "
            f"{vt_params} parameters"
        )
        d3 = time_d3rlpy(path, args.updates, args.input_pool)
        if isinstance(d3, str):
            print(f"d3rlpy DoubleDQN: not measured: {d3}")
        else:
            rate, params = d3
            print(
                f"d3rlpy DoubleDQN (same trunk, 40-way head): {rate:.2f} updates/s, "
                f"{params} parameters (online Q)"
            )
            print(f"ratio vt / d3rlpy: {vt_rate / rate:.2f}")


if __name__ == "__main__":
    main()
