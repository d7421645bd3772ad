"""The explorations reach the map: a task that only the supports can solve.

An L of five 8 px cells lies on a plain table at a random pose. Two configurations differ only
in a hidden weight (six cells' mass): on the end of the long arm (A) or on the foot (B). The
query is a push on the long arm's outer face, 1.4 cells from the foot's end, straight in: the
centre of mass lies on one side of its line for A and on the other for B, so the push turns the
L one way for A and the other way for B, and the query image (the L at its pose) is the same for
both. Supports are pushes on
other faces at other poses, labelled by the same rule (the sign of the push's moment about the
centre of mass). A map that reads its supports tells A from B; one that ignores them cannot
do better than chance.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vtdata.fewshot.episodes import EpisodeDataset, EpisodeList, episode_loader
from vtdata.fewshot.touch import TouchStats
from vtdata.registration import register
from vtdata.segment import object_mask
from vtdata.store import Dataset
from vtmodels.evaluation.reference import centroid_scores
from vtmodels.metrics import auroc
from vtmodels.prediction.predict import predict_scores
from vtmodels.registry import build_tiny

CELL = 8.0
CELLS = np.array([[0, 0], [1, 0], [2, 0], [3, 0], [0, 1]], float)  # (column, row) in cells
HEAVY = {0: 3, 1: 4}  # configuration -> the cell holding the weight
TABLE = np.array([150, 150, 140], np.uint8)
BRICK = np.array([200, 60, 40], np.uint8)
TRANSLATE_PX = 1.0
N_TRAIN, N_TEST = 120, 40  # per configuration


def _frame(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def _cells_centre() -> np.ndarray:
    return (CELLS + 0.5).mean(0) * CELL


def _render(pose: np.ndarray) -> np.ndarray:
    """The L at pose (x, y, theta): object frame px about the cells' centroid -> image."""
    ys, xs = np.mgrid[0:88, 0:88].astype(float)
    rel = np.stack([xs - pose[0], ys - pose[1]], -1) @ _frame(pose[2])  # image -> object frame
    u = (rel + _cells_centre()) / CELL
    inside = np.zeros((88, 88), bool)
    for cx, cy in CELLS:
        inside |= (
            (u[..., 0] >= cx) & (u[..., 0] < cx + 1) & (u[..., 1] >= cy) & (u[..., 1] < cy + 1)
        )
    image = np.broadcast_to(TABLE, (88, 88, 3)).copy()
    image[inside] = BRICK
    return image


def _to_image(pose: np.ndarray, local: np.ndarray) -> np.ndarray:
    return pose[:2] + (local - _cells_centre()) @ _frame(pose[2]).T


def _faces() -> list[tuple[np.ndarray, np.ndarray]]:
    """(point just outside a face's middle, inward direction) in the object frame, px."""
    out = []
    occupied = {tuple(c) for c in CELLS.astype(int)}
    for cx, cy in CELLS.astype(int):
        for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            if (cx + dx, cy + dy) in occupied:
                continue
            middle = (np.array([cx, cy]) + 0.5 + 0.5 * np.array([dx, dy])) * CELL
            out.append((middle + 1.5 * np.array([dx, dy]), -np.array([dx, dy], float)))
    return out


def _sample(config: int, query: bool, rng: np.random.Generator) -> tuple:
    pose = np.array([rng.uniform(38, 50), rng.uniform(38, 50), rng.uniform(-np.pi, np.pi)])
    faces = _faces()
    if query:  # the long arm's outer face (row -1 side), 1.4 cells along it
        point, inward = np.array([1.4 * CELL, -1.5]), np.array([0.0, 1.0])
    else:
        point, inward = faces[rng.integers(len(faces))]
        point = point + rng.uniform(-2.5, 2.5) * np.abs(inward[::-1])
    masses = np.ones(len(CELLS))
    masses[HEAVY[config]] += 6.0
    com = _to_image(pose, ((CELLS + 0.5) * CELL * masses[:, None]).sum(0) / masses.sum())
    p = _to_image(pose, point)
    d = _frame(pose[2]) @ inward
    tau = (p - com)[0] * d[1] - (p - com)[1] * d[0]
    outcome = 1 if abs(tau) < TRANSLATE_PX else (2 if tau > 0 else 3)
    return _render(pose), p, float(np.arctan2(d[1], d[0])), outcome, pose


def task_dataset(seed: int = 0) -> tuple[Dataset, np.ndarray, np.ndarray]:
    """The dataset, its training samples and its test queries (module docstring)."""
    rng = np.random.default_rng(seed)
    rows: list[tuple] = []
    train: list[int] = []
    test: list[int] = []
    for config in (0, 1):
        for i in range(N_TRAIN + 2 * N_TEST):
            query = i >= N_TRAIN + N_TEST  # the last N_TEST of each configuration
            (train if i < N_TRAIN else test).append(len(rows))
            rows.append((config, *_sample(config, query, rng)))
    n = len(rows)
    ds = Dataset(
        name="support-task",
        source="sim",
        object_names=["L"],
        config_object=np.zeros(2, np.int16),
        config_names=["L/end", "L/foot"],
        config_com=np.full((2, 2), np.nan, np.float32),
        image=np.stack([r[1] for r in rows]),
        config=np.array([r[0] for r in rows], np.int16),
        action=np.ones(n, np.int8),
        point=np.stack([r[2] for r in rows]).astype(np.float32),
        angle=np.array([r[3] for r in rows], np.float32),
        outcome=np.array([r[4] for r in rows], np.int8),
        ft=np.zeros((n, 6), np.float32),
        tactile=np.full((n, 3, 48), np.nan, np.float32),
        pose=np.stack([r[5] for r in rows]).astype(np.float32),
    )
    return ds, np.array(train), np.array(test)


def test_the_query_push_turns_the_two_configurations_opposite_ways() -> None:
    ds, _, test = task_dataset()
    queries = test[np.isin(test, np.flatnonzero(ds.point[:, 0] > -1))]
    last = [q for q in queries if (q % (N_TRAIN + 2 * N_TEST)) >= N_TRAIN + N_TEST]
    outcome: dict[int, set[int]] = {int(ds.config[q]): set() for q in last}
    for q in last:
        outcome[int(ds.config[q])].add(int(ds.outcome[q]))
    assert outcome == {0: {2}, 1: {3}} or outcome == {0: {3}, 1: {2}}


def test_registration_finds_the_relative_turn_of_the_L() -> None:
    ds, _, _ = task_dataset()
    masks = torch.from_numpy(np.stack([object_mask(im) for im in ds.image[:20]])).float()
    phi, weight, _, _ = register(masks[:10], masks[10:20, None])
    truth = ds.pose[:10, 2] - ds.pose[10:20, 2]
    error = np.angle(np.exp(1j * (phi[:, 0, 0].numpy() - truth)))
    assert np.abs(error).max() < np.radians(6)  # 4 degree steps, a 2 px cell
    assert (weight[:, 0, 1:] == 0).all()  # the L has no symmetry: one rotation kept


def _episodes(ds: Dataset, test: np.ndarray, k: int, seed: int) -> EpisodeList:
    rng = np.random.default_rng(seed)
    eps = []
    for q in test:
        per = N_TRAIN + 2 * N_TEST
        if q % per < N_TRAIN + N_TEST:
            continue
        pool = test[(ds.config[test] == ds.config[q]) & (test % per < N_TRAIN + N_TEST)]
        s = rng.choice(pool, k, replace=False).tolist()
        eps.append({"query": int(q), "supports": s, "affordance": "push_cw"})
    return EpisodeList(episodes=eps, k=k)


def _train_and_score(name: str, steps: int) -> tuple[float, float]:
    ds, train, test = task_dataset()
    torch.manual_seed(0)
    model = build_tiny(name, norm="batch", label_all_maps=True)
    stats = TouchStats.fit(ds, train, model.config.modality)
    data = EpisodeDataset(
        ds, train, k=5, k_min=0, modality=model.config.modality, stats=stats, augment=True
    )
    optimiser = torch.optim.Adam(model.parameters(), lr=2e-3)
    step, epoch = 0, 0
    while step < steps:
        data.set_epoch(epoch)
        for batch in episode_loader(data, 16, True, 0):
            model.train()
            loss, _ = model.loss(batch)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            step += 1
            if step >= steps:
                break
        epoch += 1
    out = []
    for k in (0, 5):
        fixed = _episodes(ds, test, k, seed=1)
        scored = EpisodeDataset(
            ds, test, k=k, modality=model.config.modality, stats=stats, episodes=fixed
        )
        scores, labels = predict_scores(model, episode_loader(scored, 32, False, 0))
        out.append(auroc(labels, scores))
    return out[0], out[1]


@pytest.mark.slow
def test_the_default_agn_reads_supports_taken_at_other_poses() -> None:
    k0, k5 = _train_and_score("agn", steps=200)
    peb0, peb5 = _train_and_score("agn-peb", steps=200)
    print(
        f"push_cw AUROC, k = 0 / 5: agn {k0:.3f} / {k5:.3f}; the paper's literal support pathway"
        f" (agn-peb) {peb0:.3f} / {peb5:.3f}"
    )
    assert k5 >= 0.95
    assert abs(k0 - 0.5) < 0.15  # the image alone cannot tell A from B


def test_the_centroid_rule_cannot_tell_the_configurations_apart() -> None:
    ds, _, test = task_dataset()
    fixed = _episodes(ds, test, 1, seed=1)
    q = np.array([e["query"] for e in fixed.episodes])
    centres = np.stack([np.argwhere(object_mask(ds.image[i]))[:, ::-1].mean(0) for i in q])
    scores = centroid_scores(
        ds.point[q], ds.angle[q].astype(np.float64), centres, ["push_cw"] * q.size
    )
    labels = (ds.outcome[q] == 2).astype(int)
    assert abs(auroc(labels, scores) - 0.5) < 0.15
