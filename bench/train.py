"""AGN-T training throughput against the machine's dense-matmul rate, measured in the same run.

    .venv/bin/python bench/train.py [--batch 32] [--k 5] [--steps 3] [--rounds 3] [--device cpu]
                                    [--threads N] [--auroc] [--auroc-epochs 4]

For AGN-T (``build_model("agn-t")``) at batch 32 and k = 5, one training step is forward + loss
+ backward + Adam step on a fixed batch in the contract's layout (synthetic values: the speed of
the network does not depend on them). A step's time is the fastest over round-robin rounds of
the variants (the machine is shared: the minimum is the least disturbed figure), a matmul's the
fastest of 7. For each variant it prints

* queries per second (episodes per second of training),
* FLOPs per query: ``torch.utils.flop_counter.FlopCounterMode`` over forward and backward of one
  step (convolutions and matrix products; element-wise work is not counted), divided by the batch,
* the achieved FLOP rate (FLOPs per query x queries per second),
* that rate as a fraction of a large square matmul's rate measured in the same run: fp32 against
  an fp32 matmul, bf16 against a bf16 matmul (n = 2048 on CPU, 8192 on CUDA),

for fp32 eager (NCHW, the reference), fp32 with channels-last memory (what ``--precision fp32``
runs) and bf16 autocast with channels-last memory (what ``--precision bf16`` runs), and each one's
speed-up over fp32 eager. With ``--auroc`` it also trains a short fp32 and a short
bf16 run of AGN-T on sim-vtgp (fold 0, seen, ``--auroc-epochs`` epochs of at most 40 steps) and
prints each run's test AUROC per affordance (sklearn), to show whether bf16 changes it.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from collections.abc import Callable

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from vtmodels.registry import build_model
from vtmodels.training.train_loop import autocast, to_device, train_one_epoch


def synthetic_batch(b: int, k: int, touch_dim: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {
        "query_image": torch.rand(b, 3, 88, 88, generator=g),
        "query_point": torch.rand(b, 2, generator=g) * 87,
        "affordance": torch.eye(4)[torch.randint(0, 4, (b,), generator=g)],
        "label": torch.randint(0, 2, (b,), generator=g).float(),
        "support_image": torch.rand(b, k, 3, 88, 88, generator=g),
        "support_mask": (torch.rand(b, k, 88, 88, generator=g) < 0.01).float(),
        "support_touch": torch.randn(b, k, touch_dim, generator=g),
        "support_label": torch.randint(0, 2, (b, k), generator=g).float(),
    }


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def seconds_per_call(fn: Callable[[], object], device: torch.device, n: int, warmup: int) -> float:
    """The fastest of ``n`` calls after ``warmup`` calls: on a machine shared with other work
    the minimum is the estimate least disturbed by it (as ``timeit`` advises)."""
    for _ in range(warmup):
        fn()
    sync(device)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        sync(device)
        times.append(time.perf_counter() - t0)
    return min(times)


def matmul_rate(dtype: torch.dtype, device: torch.device) -> float:
    """FLOP/s of a square matmul (2 n^3 FLOPs)."""
    n = 8192 if device.type == "cuda" else 2048
    a = torch.randn(n, n, device=device).to(dtype)
    b = torch.randn(n, n, device=device).to(dtype)
    s = seconds_per_call(lambda: torch.mm(a, b), device, n=7, warmup=2)
    return 2 * n**3 / s


def training_step(
    precision: str, channels_last: bool, batch_size: int, k: int, device: torch.device
) -> tuple[Callable[[], None], int]:
    """A closure running one AGN-T training step, and its FLOPs (forward + backward)."""
    model = build_model("agn-t").to(device)
    if channels_last:
        model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(model.parameters(), lr=5e-4, weight_decay=2e-4)
    batch = to_device(synthetic_batch(batch_size, k, model.config.touch_dim), device, channels_last)

    def step() -> None:  # exactly what training runs per batch
        train_one_epoch(model, [batch], opt, device=device, precision=precision)

    step()
    counter = FlopCounterMode(display=False)
    with counter:
        with autocast(device, precision):
            out = model(batch)
        loss, _ = model.loss_from_outputs(out, batch)
        loss.backward()
    return step, int(counter.get_total_flops())


def short_run_auroc(precision: str, epochs: int) -> dict[str, float]:
    """Test AUROC per affordance of a short AGN-T run on sim-vtgp, fold 0, seen."""
    from sklearn.metrics import roc_auc_score

    from vtdata.fewshot.episodes import EpisodeDataset, episode_loader, make_eval_episodes
    from vtdata.fewshot.touch import TouchStats
    from vtdata.sim import simulate
    from vtdata.splits import make_splits, splits_from_dict
    from vtmodels.checkpoint import load_checkpoint
    from vtmodels.prediction.predict import predict_scores
    from vtmodels.training.train import train
    from vtmodels.training.train_config import TrainConfig

    ds = simulate("sim-vtgp", seed=0, scale=1.0)
    splits = splits_from_dict(make_splits(ds, n_folds=5, seed=0))
    cfg = TrainConfig(
        model="agn-t", epochs=epochs, max_steps_per_epoch=40, precision=precision, eval_every=0
    )
    with tempfile.TemporaryDirectory() as tmp:
        model, meta = load_checkpoint(train(ds, splits, cfg, tmp))
    test = splits.sample_index(ds, "seen", 0, "test")
    episodes = make_eval_episodes(ds, test, k=5, seed=0)
    stats = TouchStats.from_dict(meta["touch_stats"])
    out: dict[str, float] = {}
    for affordance in ds.affordances:
        mine = [e for e in episodes.episodes if e["affordance"] == affordance]
        data = EpisodeDataset(
            ds,
            test,
            k=5,
            modality="ft+tactile",
            stats=stats,
            affordances=[affordance],
            episodes=type(episodes)(episodes=mine, k=5),
        )
        scores, labels = predict_scores(
            model, episode_loader(data, 64, False, 0), precision=precision
        )
        out[affordance] = (
            float(roc_auc_score(labels, scores)) if 0 < labels.sum() < labels.size else np.nan
        )
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--k", type=int, default=5)
    p.add_argument("--steps", type=int, default=3, help="timed steps per variant and round")
    p.add_argument("--rounds", type=int, default=3, help="round-robin rounds (fastest step)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    p.add_argument("--auroc", action="store_true", help="also compare short-run AUROC")
    p.add_argument("--auroc-epochs", type=int, default=4)
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    print(
        f"torch {torch.__version__}, {platform.processor() or platform.machine()}, "
        f"{torch.get_num_threads()} threads, device {device}, AGN-T batch {args.batch}, "
        f"k {args.k}"
    )
    rates = {
        "fp32": matmul_rate(torch.float32, device),
        "bf16": matmul_rate(torch.bfloat16, device),
    }
    print(f"matmul: fp32 {rates['fp32'] / 1e9:.1f} GFLOP/s, bf16 {rates['bf16'] / 1e9:.1f} GFLOP/s")
    qps: dict[str, float] = {}
    variants = (
        ("fp32 eager (NCHW)", "fp32", False),
        ("fp32 channels_last (vt: fp32)", "fp32", True),
        ("bf16 autocast + channels_last", "bf16", True),
    )
    steps = {
        label: training_step(precision, channels_last, args.batch, args.k, device)
        for label, precision, channels_last in variants
    }
    # Round-robin rounds, so that a burst of other load on the machine hits every variant.
    best = dict.fromkeys(steps, float("inf"))
    for _ in range(args.rounds):
        for label, (step, _) in steps.items():
            best[label] = min(best[label], seconds_per_call(step, device, n=args.steps, warmup=1))
    for label, precision, _ in variants:
        qps[label] = args.batch / best[label]
        per_query = steps[label][1] / args.batch
        achieved = per_query * qps[label]
        print(
            f"{label:30s} {qps[label]:7.1f} queries/s  {per_query / 1e9:.2f} GFLOP/query  "
            f"{achieved / 1e9:7.1f} GFLOP/s  = {achieved / rates[precision]:.2f} of the "
            f"{precision} matmul rate"
        )
    eager = qps[variants[0][0]]
    print(
        "speed-up over fp32 eager: "
        + ", ".join(f"{label} {q / eager:.2f}x" for label, q in list(qps.items())[1:])
    )
    if args.auroc:
        for precision in ("fp32", "bf16"):
            t0 = time.perf_counter()
            auroc = short_run_auroc(precision, args.auroc_epochs)
            shown = ", ".join(f"{a} {v:.3f}" for a, v in auroc.items())
            print(f"short run {precision}: test AUROC {shown} ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
