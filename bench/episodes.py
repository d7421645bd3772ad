"""Episode assembly rate against the AGN-T training step's consumption rate, in the same run.

    .venv/bin/python bench/episodes.py [--profile sim-vtgp] [--scale 1.0] [--batches 80]
                                       [--steps 8] [--workers 0] [--device cpu]

Assembly: a fold's training part of the dataset, k = 5 supports, flips on, batch 32, through
``episode_loader`` (supports redrawn with ``set_epoch``, timed separately). Training: AGN-T
(``build_model("agn-t")``), Adam, forward + loss + backward + step on batches assembled
beforehand, so the two figures do not include each other. The ratio must be at least 10.
Uses the built-in simulator when it is there, else a synthetic dataset of the same size.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import torch

from vtdata.fewshot.episodes import EpisodeDataset, episode_loader
from vtdata.fewshot.touch import TouchStats
from vtdata.splits import make_splits, splits_from_dict
from vtdata.store import Dataset


def synthetic_vtgp(seed: int = 0, scale: float = 1.0) -> Dataset:
    """5 objects x 3 configurations, 2442 grasps and 3234 pushes (the sim-vtgp sizes),
    random values in every field; only the sizes matter for this benchmark."""
    rng = np.random.default_rng(seed)
    n_configs = 15
    n_grasp, n_push = round(2442 * scale), round(3234 * scale)
    action = np.concatenate([np.zeros(n_grasp, np.int8), np.ones(n_push, np.int8)])
    n = action.size
    config = (np.arange(n) % n_configs).astype(np.int16)
    return Dataset(
        name="synthetic-vtgp",
        source="sim",
        object_names=["I", "i", "T", "L", "X"],
        config_object=np.repeat(np.arange(5), 3).astype(np.int16),
        config_names=[f"{o}/w{j}" for o in ("I", "i", "T", "L", "X") for j in range(3)],
        config_com=np.zeros((n_configs, 2), np.float32),
        image=rng.integers(0, 256, (n, 88, 88, 3), dtype=np.uint8),
        config=config,
        action=action,
        point=rng.uniform(5, 83, (n, 2)).astype(np.float32),
        angle=rng.uniform(-np.pi, np.pi, n).astype(np.float32),
        outcome=np.where(action == 0, rng.integers(0, 2, n), rng.integers(0, 4, n)).astype(np.int8),
        ft=rng.normal(0, 1, (n, 6)).astype(np.float32),
        tactile=rng.normal(0, 0.1, (n, 3, 48)).astype(np.float32),
        pose=np.zeros((n, 3), np.float32),
    )


def load_data(profile: str, scale: float) -> Dataset:
    try:
        from vtdata.sim import simulate  # type: ignore[attr-defined, unused-ignore]
    except ImportError:
        print(f"(vtdata.sim.simulate is not available: synthetic data of {profile}'s size)")
        return synthetic_vtgp(scale=scale)
    ds: Dataset = simulate(profile, seed=0, scale=scale)
    return ds


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--profile", default="sim-vtgp")
    p.add_argument("--scale", type=float, default=1.0)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--k", type=int, default=5)
    p.add_argument("--batches", type=int, default=80, help="batches timed for assembly")
    p.add_argument("--steps", type=int, default=8, help="training steps timed")
    p.add_argument("--workers", type=int, default=0, help="DataLoader workers for assembly")
    p.add_argument("--device", default="cpu")
    args = p.parse_args()

    t0 = time.perf_counter()
    ds = load_data(args.profile, args.scale)
    print(f"data: {ds.name}, {ds.n_samples} samples ({time.perf_counter() - t0:.1f} s)")
    splits = splits_from_dict(make_splits(ds, n_folds=5, seed=0))
    train = splits.sample_index(ds, "seen", 0, "train")
    stats = TouchStats.fit(ds, train, "ft+tactile")

    t0 = time.perf_counter()
    episodes = EpisodeDataset(
        ds, train, k=args.k, modality="ft+tactile", stats=stats, augment=True, seed=0
    )
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    n_draws = 5
    for epoch in range(1, 1 + n_draws):
        episodes.set_epoch(epoch)
    draw_s = (time.perf_counter() - t0) / n_draws
    print(
        f"episode dataset: {len(episodes)} training episodes per epoch, built in {build_s:.2f} s,"
        f" supports + flips redrawn in {draw_s * 1e3:.1f} ms per epoch"
    )

    loader = episode_loader(episodes, args.batch, shuffle=True, seed=0, num_workers=args.workers)
    it = iter(loader)
    for _ in range(3):  # warm-up
        next(it)
    n = 0
    t0 = time.perf_counter()
    kept: list[dict[str, torch.Tensor]] = []
    for _ in range(args.batches):
        try:
            batch = next(it)
        except StopIteration:
            it = iter(loader)
            batch = next(it)
        n += batch["label"].shape[0]
        if len(kept) < args.steps + 2:
            kept.append(batch)
    assembly_rate = n / (time.perf_counter() - t0)

    from vtmodels.registry import build_model

    device = torch.device(args.device)
    model = build_model("agn-t").to(device)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=5e-4, weight_decay=2e-4)
    kept = [{k: v.to(device) for k, v in b.items()} for b in kept]

    def step(b: dict[str, torch.Tensor]) -> None:
        opt.zero_grad(set_to_none=True)
        loss, _ = model.loss(b)
        loss.backward()
        opt.step()

    for b in kept[:2]:  # warm-up
        step(b)
    if device.type == "cuda":
        torch.cuda.synchronize()
    t0 = time.perf_counter()
    for b in kept[2 : 2 + args.steps]:
        step(b)
    if device.type == "cuda":
        torch.cuda.synchronize()
    train_rate = args.steps * args.batch / (time.perf_counter() - t0)

    print(
        f"machine: {platform.processor() or platform.machine()}, torch {torch.__version__},"
        f" {torch.get_num_threads()} threads, device {device}"
    )
    print(
        f"episode assembly   : {assembly_rate:8.1f} episodes/s  (k = {args.k}, flips, batch"
        f" {args.batch}, {args.workers} workers)"
    )
    print(f"AGN-T training step: {train_rate:8.1f} episodes/s  (fp32, forward+backward+Adam)")
    ratio = assembly_rate / train_rate
    verdict = "ok" if ratio >= 10 else "TOO SLOW"
    print(f"ratio assembly / training: {ratio:.1f}x  (needs >= 10x: {verdict})")


if __name__ == "__main__":
    main()
