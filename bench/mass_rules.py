"""How much can the explorations tell? ``python bench/mass_rules.py DATA.h5 --splits S``

The ``centroid`` reference row (:mod:`vtmodels.evaluation.reference`) scores a query from the
object's visual centroid: it knows where the object is, not where its mass is. This script scores
the same fixed evaluation episodes as ``vt eval`` (per setting and fold, k supports) with the same
rule read about other centres, on a simulated dataset (it needs the true poses):

* ``centroid``: the area centroid of the object (the pose's origin), what an image can show;
* ``com``: the true centre of mass of the configuration; the rule's ceiling when the mass is
  known exactly (the simulator's ``oracle`` also knows friction and the physics);
* ``com-sym``: the true centre of mass known only up to the shape's quarter turns that leave
  it unchanged (``symmetry.quarter_turns``; on sim-vtgp I and i a half turn, X every quarter
  turn), the score averaged over them. No image tells those poses apart (the weights are
  hidden and the look is the same), so this is the most of the mass that a model could bring
  into the query's frame;
* ``touch``: the centre of mass estimated from the episode's k supports with their true poses,
  by a simple estimator. A support grasp that lifted the object (F/T ``fz`` above 0.5 N) measures
  the CoM's offset from the tool axis, ``(x, y) = (-ty, tx) / fz`` in the tool frame (the
  weight's moment, :mod:`vtdata.sim.sensors`); that offset is taken into the object frame with
  the support's own pose and averaged. A support push says on which side of its push line the
  CoM lies (``cw``: positive moment, ``ccw``: negative; ``translate``: near the line); the
  estimate is the mean of the candidate offsets on a 1 mm grid that agree with the most
  supports. Without such evidence it falls back to the area centroid.
* ``ft``: as ``touch``, but a support push is read through its F/T as well. A regressor
  (scikit-learn's ``HistGradientBoostingRegressor``) fitted on the fold's training pushes maps
  one push's outcome, F/T, push point and direction (object frame, true pose) to the component
  of the CoM's offset along its push line's normal; the episode's CoM is the least-squares
  offset whose components along its supports' normals best match the regressor's k readings.
  It is learnt from the training configurations only, but from their true CoMs, which no
  model is given (a model learns from outcomes). Grasps as ``touch``.

``touch`` and ``ft`` read the supports' true poses (not estimated from their images) and their
full outcomes (a model is shown each support as positive or negative for the queried
affordance); ``touch`` does not read the push forces' magnitudes, neither reads the tactile
frames. They say what these readings carry for this rule, not what every reading could. Prints
AUROC per affordance (mean ± sd over the folds).
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np
from sklearn.ensemble import HistGradientBoostingRegressor
from symmetry import quarter_turns  # bench/symmetry.py, beside this script

from vtdata import schema as S
from vtdata.sim import grasp as G
from vtdata.sim.simulator import Simulator, to_object_frame
from vtdata.splits import load_splits
from vtdata.store import affordance_labels, load_dataset
from vtmodels.evaluation.reference import centroid_scores
from vtmodels.evaluation.scoring import eval_episodes
from vtmodels.metrics import auroc, format_mean_sd, summarize_folds

RULES = ("centroid", "com", "com-sym", "touch", "ft")
LIFTED_N = 0.5  # a support grasp whose F/T fz exceeds this (N) held the object's weight
GRID_M = np.arange(-0.03, 0.0301, 0.001)  # candidate CoM offsets along each object axis, m
NEAR_LINE_M = 0.004  # a translating push's line passes this close to the CoM
RIDGE = 1e-3  # least_squares_offset's ridge, per unit normal
AXIAL_FLOOR_N = 0.05  # the lateral-over-axial force ratio's denominator is kept above this


def rot(theta: np.ndarray) -> np.ndarray:
    """Rotation matrices [n, 2, 2] (object frame -> image frame)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def to_image_px(offset_m: np.ndarray, pose: np.ndarray, m_per_px: float) -> np.ndarray:
    """Object-frame offsets [n, 2] m -> image px for poses [n, 3]."""
    return pose[:, :2] + np.einsum("nij,nj->ni", rot(pose[:, 2]), offset_m) / m_per_px


def grasp_estimate(
    ds: object, supports: np.ndarray, m_per_px: float, sim: Simulator | None = None
) -> np.ndarray | None:
    """CoM offset (object frame, m) from the lifted support grasps, or None. A two-finger grasp
    (``sim`` given, no suction) squeezes the object onto the nearest face-aligned axis and
    centres its contact faces on the tool axis (:mod:`vtdata.sim.grasp`), so the tool frame is
    taken back through that geometry, which the object's shape alone decides."""
    ft = ds.ft[supports].astype(np.float64)  # type: ignore[attr-defined]
    lifted = ft[:, 2] > LIFTED_N
    if not lifted.any():
        return None
    s = supports[lifted]
    tool = np.stack([-ft[lifted, 4], ft[lifted, 3]], 1) / ft[lifted, 2:3]  # CoM - tool axis
    angle = ds.angle[s].astype(np.float64)  # type: ignore[attr-defined]
    pose = ds.pose[s].astype(np.float64)  # type: ignore[attr-defined]
    point = ds.point[s].astype(np.float64)  # type: ignore[attr-defined]
    point_m = to_object_frame(point, pose, m_per_px)[0]
    if sim is None or sim.profile.suction is not None:  # the cup holds the object where it lies
        return (point_m + np.einsum("nij,nj->ni", rot(angle - pose[:, 2]), tool)).mean(0)
    gp = sim.profile.grasp
    assert gp is not None
    poly = sim.polyominoes[sim.config_object[int(ds.config[s[0]])]]  # type: ignore[attr-defined]
    axis = G.snapped_axis(angle - pose[:, 2])
    perp = np.stack([-axis[:, 1], axis[:, 0]], 1)
    con = G.aligned_contacts(poly, point_m, axis, 0.5 * gp.pad_width_m)
    along = tool[:, 0] + 0.5 * (con.s_max + con.s_min)
    return (point_m + along[:, None] * axis + tool[:, 1:2] * perp).mean(0)


def push_estimate(ds: object, supports: np.ndarray, m_per_px: float) -> np.ndarray | None:
    """CoM offset (object frame, m) most consistent with the support pushes' outcomes."""
    outcome = ds.outcome[supports]  # type: ignore[attr-defined]
    said = outcome != S.PUSH_OUTCOMES.index("mixed")
    if not said.any():
        return None
    s, outcome = supports[said], outcome[said]
    pose = ds.pose[s].astype(np.float64)  # type: ignore[attr-defined]
    gx, gy = np.meshgrid(GRID_M, GRID_M)
    cand = np.stack([gx.ravel(), gy.ravel()], 1)  # [m, 2] object frame
    # moment arm of each candidate CoM about each support's push line, m: [m, n]
    com_img = pose[None, :, :2] * m_per_px + np.einsum("nij,mj->mni", rot(pose[:, 2]), cand)
    rel = ds.point[s][None].astype(np.float64) * m_per_px - com_img  # type: ignore[attr-defined]
    a = ds.angle[s].astype(np.float64)  # type: ignore[attr-defined]
    tau = rel[..., 0] * np.sin(a) - rel[..., 1] * np.cos(a)
    agree = np.where(
        outcome == S.PUSH_OUTCOMES.index("cw"),
        tau > 0,
        np.where(outcome == S.PUSH_OUTCOMES.index("ccw"), tau < 0, np.abs(tau) < NEAR_LINE_M),
    ).sum(1)
    return cand[agree == agree.max()].mean(0)


def push_features(ds: object, idx: np.ndarray, m_per_px: float) -> tuple[np.ndarray, np.ndarray]:
    """What the ``ft`` reader sees of pushes ``idx``, [n, 16]: the area centroid's moment arm
    about the push line (m), the push point (m) and direction in the object frame, the outcome
    one-hot, the F/T and the lateral-over-axial force ratio. Also each push line's normal in the
    object frame, [n, 2]: the arm of a CoM at object-frame offset ``c`` is the centroid's arm
    plus ``normal @ c``."""
    pose = ds.pose[idx].astype(np.float64)  # type: ignore[attr-defined]
    angle = ds.angle[idx].astype(np.float64)  # type: ignore[attr-defined]
    point_px = ds.point[idx].astype(np.float64)  # type: ignore[attr-defined]
    rel = (point_px - pose[:, :2]) * m_per_px
    arm = rel[:, 0] * np.sin(angle) - rel[:, 1] * np.cos(angle)
    to_object = rot(pose[:, 2]).transpose(0, 2, 1)
    point = np.einsum("nij,nj->ni", to_object, rel)
    normal = -np.einsum("nij,nj->ni", to_object, np.stack([np.sin(angle), -np.cos(angle)], 1))
    turn = angle - pose[:, 2]
    outcome = ds.outcome[idx].astype(np.int64)  # type: ignore[attr-defined]
    ft = ds.ft[idx].astype(np.float64)  # type: ignore[attr-defined]
    ratio = ft[:, 1] / np.maximum(np.abs(ft[:, 0]), AXIAL_FLOOR_N)
    cols = [arm[:, None], point, np.cos(turn)[:, None], np.sin(turn)[:, None]]
    cols += [np.eye(len(S.PUSH_OUTCOMES))[outcome], ft, ratio[:, None]]
    return np.concatenate(cols, 1), normal


def fit_push_reader(
    ds: object, train: np.ndarray, m_per_px: float, com: np.ndarray
) -> HistGradientBoostingRegressor | None:
    """The ``ft`` rule's regressor, fitted on the pushes among samples ``train``: features
    (:func:`push_features`) -> the true CoM offset's component along the push line's normal, m.
    None without pushes."""
    push = train[ds.action[train] == S.ACTION_PUSH]  # type: ignore[attr-defined]
    if push.size == 0:
        return None
    x, normal = push_features(ds, push, m_per_px)
    target = (normal * com[ds.config[push].astype(np.int64)]).sum(1)  # type: ignore[attr-defined]
    return HistGradientBoostingRegressor(random_state=0).fit(x, target)


def least_squares_offset(normal: np.ndarray, component: np.ndarray) -> np.ndarray:
    """The offset ``c`` [2] minimising ``sum_s (normal_s @ c - component_s)^2 + RIDGE |c|^2`` over
    normals [n, 2] and components [n]. A polyomino's faces are axis-aligned, so supports that
    all pushed parallel faces leave one axis unmeasured; the small ridge keeps it at the
    centroid's (0) instead of the float32 poses' rounding noise, and shrinks the measured one by
    ``RIDGE / n``."""
    gram = normal.T @ normal + RIDGE * np.eye(2)
    return np.linalg.solve(gram, normal.T @ component)


def orbit_scores(
    point: np.ndarray,
    angle: np.ndarray,
    offset_m: np.ndarray,
    pose: np.ndarray,
    turns: np.ndarray,
    affordance: list[str],
    m_per_px: float,
) -> np.ndarray:
    """The rule's scores [n] about object-frame offsets [n, 2], averaged over the offsets turned
    by each of ``turns`` (rad)."""
    scores = np.zeros(len(affordance))
    for t in turns:
        turned = offset_m @ rot(np.array([t]))[0].T
        centre = to_image_px(turned, pose, m_per_px)
        scores += centroid_scores(point, angle, centre, affordance) / len(turns)
    return scores


def score_rules(
    ds: object,
    sim: Simulator,
    episodes: list[dict],
    reader: HistGradientBoostingRegressor | None = None,
) -> dict[str, np.ndarray]:
    m_per_px = sim.profile.camera.m_per_px
    com = sim.config_com().astype(np.float64)
    q = np.array([e["query"] for e in episodes], dtype=np.int64)
    aff = [str(e["affordance"]) for e in episodes]
    pose = ds.pose[q].astype(np.float64)  # type: ignore[attr-defined]
    offsets = {
        "centroid": np.zeros((q.size, 2)),
        "com": com[ds.config[q].astype(np.int64)],  # type: ignore[attr-defined]
        "touch": np.zeros((q.size, 2)),
        "ft": np.zeros((q.size, 2)),
    }
    for i, e in enumerate(episodes):
        sup = np.asarray(e["supports"], dtype=np.int64)
        if e["affordance"] == "grasp":
            est = grasp_estimate(ds, sup, m_per_px, sim)
        else:
            est = push_estimate(ds, sup, m_per_px)
        if est is not None:
            offsets["touch"][i] = offsets["ft"][i] = est
    push = [i for i, e in enumerate(episodes) if e["affordance"] != "grasp"]
    if reader is not None and push:  # the ft rule's pushes: k regressed components each
        sup = np.array([episodes[i]["supports"] for i in push], dtype=np.int64)  # [n, k]
        x, normal = push_features(ds, sup.ravel(), m_per_px)
        component = reader.predict(x).reshape(sup.shape)
        normal = normal.reshape(*sup.shape, 2)
        for j, i in enumerate(push):
            offsets["ft"][i] = least_squares_offset(normal[j], component[j])
    point = ds.point[q].astype(np.float64)  # type: ignore[attr-defined]
    angle = ds.angle[q].astype(np.float64)  # type: ignore[attr-defined]
    scores = {
        r: centroid_scores(point, angle, to_image_px(offset, pose, m_per_px), aff)
        for r, offset in offsets.items()
    }
    scores["com-sym"] = np.zeros(q.size)
    obj = np.array([sim.config_object[int(c)] for c in ds.config[q]])  # type: ignore[attr-defined]
    for o in np.unique(obj):
        on = np.flatnonzero(obj == o)
        turns = np.array(quarter_turns(sim.polyominoes[o])) * np.pi / 2
        scores["com-sym"][on] = orbit_scores(
            point[on], angle[on], offsets["com"][on], pose[on], turns, [aff[i] for i in on],
            m_per_px,
        )  # fmt: skip
    return scores


def fmt(summary: object) -> str:
    return format_mean_sd(summary.mean, summary.std)  # type: ignore[attr-defined]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("data", type=Path)
    p.add_argument("--splits", type=Path, required=True)
    p.add_argument("--k", type=int, default=5)
    p.add_argument("--folds", default="all", help="comma-separated folds, or all")
    args = p.parse_args()
    ds = load_dataset(args.data)
    splits = load_splits(args.splits)
    sim = Simulator.from_dataset(ds)
    labels_all = affordance_labels(ds.action, ds.outcome)
    folds = (
        range(splits.n_folds) if args.folds == "all" else [int(f) for f in args.folds.split(",")]
    )
    print(f"{ds.name}: k = {args.k}, folds {list(folds)}; AUROC mean ± sd over folds")
    print("setting  affordance      " + "  ".join(f"{r:>13}" for r in RULES))
    for setting in splits.settings:
        values: dict[tuple[str, str], list[float]] = defaultdict(list)
        for fold in folds:
            eps = eval_episodes(ds, splits, setting, fold, args.k).episodes
            train = splits.sample_index(ds, setting, fold, "train")
            reader = fit_push_reader(ds, train, sim.profile.camera.m_per_px, sim.config_com())
            scores = score_rules(ds, sim, eps, reader)
            q = np.array([e["query"] for e in eps], dtype=np.int64)
            aff = np.array([e["affordance"] for e in eps])
            cols = np.array([S.AFFORDANCES.index(a) for a in aff])
            labels = labels_all[q, cols]
            for a in sorted(set(aff), key=S.AFFORDANCES.index):
                on = aff == a
                for r in RULES:
                    values[(a, r)].append(auroc(labels[on], scores[r][on]))
        for a in sorted({a for a, _ in values}, key=S.AFFORDANCES.index):
            row = [fmt(summarize_folds(values[(a, r)])) for r in RULES]
            print(f"{setting:8s} {a:15s} " + "  ".join(f"{c:>13}" for c in row), flush=True)


if __name__ == "__main__":
    main()
