"""Data-parallel training: two gloo processes on CPU, the same code path torchrun takes."""

from __future__ import annotations

import json
import os
import socket
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp
from safetensors.torch import load_file

from tests.test_train import learnable_dataset, tiny_cfg, two_fold
from vtmodels.checkpoint import load_checkpoint
from vtmodels.training.train import resolve_model, train
from vtmodels.training.train_state import weights_digest

BATCH_PER_RANK = 4


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run_rank(rank: int, world: int, port: int, out: str, recipe: str) -> None:
    """One torchrun-style worker: the environment torchrun sets, then the library call."""
    os.environ.update(
        RANK=str(rank),
        LOCAL_RANK=str(rank),
        WORLD_SIZE=str(world),
        MASTER_ADDR="127.0.0.1",
        MASTER_PORT=str(port),
    )
    torch.set_num_threads(1)
    ds = learnable_dataset()
    train(ds, two_fold(ds), tiny_cfg(batch_size=BATCH_PER_RANK, recipe=recipe), Path(out))


@pytest.mark.slow
def test_two_gloo_ranks_hold_identical_weights(tmp_path: Path) -> None:
    """Under the paper's recipe (no batch norm: each rank's batch statistics would differ from
    those of the union), two ranks train exactly what one process does on both batches."""
    out = tmp_path / "ddp"
    mp.spawn(run_rank, args=(2, free_port(), str(out), "paper"), nprocs=2, join=True)
    meta = json.loads((out / "checkpoint.json").read_text())
    assert meta["world_size"] == 2 and meta["epoch"] == 2 and meta["step"] == 4
    digests = meta["rank_weights_sha256"]  # each rank's own weights, gathered at the checkpoint
    assert len(digests) == 2 and digests[0] == digests[1]

    # The file rank 0 wrote holds those weights, and they are a data-parallel run's: the same
    # as one process taking both ranks' episodes in one batch (averaged gradients = the mean
    # loss over the union), up to float rounding, and not the initial weights.
    ddp_model, _ = load_checkpoint(out)
    assert weights_digest(ddp_model) == digests[0]
    ds = learnable_dataset()
    single_cfg = tiny_cfg(batch_size=2 * BATCH_PER_RANK, recipe="paper")
    single = train(ds, two_fold(ds), single_cfg, tmp_path / "one")
    ddp_weights = load_file(str(out / "model.safetensors"))
    one_weights = load_file(str(single / "model.safetensors"))
    initial = resolve_model(single_cfg)[2].state_dict()
    for key, value in one_weights.items():
        torch.testing.assert_close(ddp_weights[key], value, rtol=1e-4, atol=1e-5, msg=key)
    moved = [k for k in initial if not torch.allclose(initial[k], ddp_weights[k], atol=1e-4)]
    assert len(moved) == len(initial)


@pytest.mark.slow
def test_batch_norm_statistics_are_rank_zeros_on_every_rank(tmp_path: Path) -> None:
    """Under the fast recipe (batch norm) each rank updates its running statistics from its own
    batch; the checkpoint shares rank 0's, so every rank holds the same weights and buffers."""
    out = tmp_path / "ddp"
    mp.spawn(run_rank, args=(2, free_port(), str(out), "fast"), nprocs=2, join=True)
    meta = json.loads((out / "checkpoint.json").read_text())
    digests = meta["rank_weights_sha256"]
    assert len(digests) == 2 and digests[0] == digests[1]
    weights = load_file(str(out / "model.safetensors"))
    assert any(k.endswith("running_var") for k in weights)
