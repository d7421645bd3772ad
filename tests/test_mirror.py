"""Flipped episodes against mirrored scenes tried in the simulator.

A horizontal flip of an episode claims to show the scene mirrored left-right: the polyomino
mirrored (L becomes J), its pose mirrored, and the same action tried there by the same explorer
(the fixed closing axis; a push along the inward normal of the face it touches). Here that scene
is built and tried, with the trial's own friction and force draws and no sensor noise, and the
flipped episode must agree: every label exactly, the F/T to well within the sensor noise. The
vertical flip likewise (rows mirrored), and both flips together (a half turn of the same object).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vtdata import schema as S
from vtdata.fewshot.episodes import EpisodeDataset
from vtdata.fewshot.flips import flip_points, turn_points
from vtdata.fewshot.touch import TACTILE_FRAME, TouchStats
from vtdata.protocol import EXPLORER_KEY, explorer_provenance
from vtdata.sim.profiles import Profile, get_profile
from vtdata.sim.simulator import N_UNIFORM, Simulator, TrialNoise
from vtdata.store import Dataset, affordance_labels

N_PER_GROUP = 10


def _mirrored(profile: Profile, horizontal: bool, vertical: bool) -> Profile:
    """The profile with every object's cells mirrored (columns for horizontal, rows for
    vertical); the cells keep their indices, so each configuration's weights follow them."""
    objects = []
    for o in profile.objects:
        cells = np.array(o.cells)
        for on, k in ((horizontal, 0), (vertical, 1)):
            if on:
                cells[:, k] = cells[:, k].max() - cells[:, k]
        objects.append(dataclasses.replace(o, cells=tuple(map(tuple, cells.tolist()))))
    return dataclasses.replace(profile, objects=tuple(objects))


def _dataset(sim: Simulator, seed: int) -> tuple[Dataset, np.ndarray]:
    """Random explorations of every configuration and action, tried without sensor noise;
    also returns each trial's uniform draws [N, 4]."""
    rng = np.random.default_rng(seed)
    config, action, pose, point, angle, images = [], [], [], [], [], []
    uniforms, outcome, ft, tactile = [], [], [], []
    for c, obj_i in enumerate(sim.config_object):
        obj = sim.object_names[obj_i]
        for a in sim.actions:
            poses = np.array([sim.sample_pose(rng, obj) for _ in range(N_PER_GROUP)])
            tried = [sim.sample_exploration(obj, p, a, rng) for p in poses]
            points = np.array([p for p, _ in tried])
            angles = np.array([t for _, t in tried])
            u = rng.random((N_PER_GROUP, N_UNIFORM))
            batch = sim.try_batch(c, a, poses, points, angles, TrialNoise.noise_free(u))
            images += [sim.render(obj, p, None) for p in poses]
            config += [c] * N_PER_GROUP
            action += [a] * N_PER_GROUP
            pose.append(poses)
            point.append(points)
            angle.append(angles)
            uniforms.append(u)
            outcome.append(batch.outcome)
            ft.append(batch.ft)
            tactile.append(batch.tactile)
    ds = Dataset(
        name=sim.profile.name,
        source="sim",
        object_names=list(sim.object_names),
        config_object=np.array(sim.config_object, dtype=np.int16),
        config_names=list(sim.config_names),
        config_com=sim.config_com(),
        image=np.stack(images),
        config=np.array(config, dtype=np.int16),
        action=np.array(action, dtype=np.int8),
        point=np.concatenate(point).astype(np.float32),
        angle=np.concatenate(angle).astype(np.float32),
        outcome=np.concatenate(outcome).astype(np.int8),
        ft=np.concatenate(ft).astype(np.float32),
        tactile=np.concatenate(tactile).astype(np.float32),
        pose=np.concatenate(pose).astype(np.float32),
        provenance={
            EXPLORER_KEY: explorer_provenance(sim.closing_axis_rad, sim.profile.push is not None)
        },
    )
    return ds, np.concatenate(uniforms)


def _mirror_scene(ds: Dataset, i: int, flip_h: bool, flip_v: bool) -> tuple[np.ndarray, np.ndarray]:
    """Sample ``i``'s pose and point in the flipped scene (the mirrored object's frame)."""
    x, y, theta = (float(v) for v in ds.pose[i])
    size = ds.image.shape[1:3]
    point = flip_points(ds.point[i], flip_h, flip_v, size).astype(np.float64)
    (x, y) = flip_points(np.array([x, y]), flip_h, flip_v, size).astype(np.float64)
    # a single mirror reverses the rotation; two make a half turn
    theta = -theta if flip_h != flip_v else theta + (np.pi if flip_h else 0.0)
    return np.array([x, y, theta]), point


@pytest.mark.parametrize("profile", ["sim-vtgp", "sim-ycbusr"])
def test_flipped_episodes_match_mirrored_scenes(profile: str) -> None:
    base = get_profile(profile)
    sim = Simulator(base)
    ds, uniforms = _dataset(sim, seed=3)
    index = np.arange(ds.n_samples)
    stats = TouchStats.fit(ds, index, "ft")
    ep = EpisodeDataset(ds, index, k=3, modality="ft", stats=stats, augment=True, seed=5)
    mirrored_sims = {
        (h, v): Simulator(_mirrored(base, h, v) if h != v else base)
        for h, v in ((True, False), (False, True), (True, True))
    }
    labels_of = {}
    seen: set[tuple[bool, bool, int, int]] = set()  # flips, action, outcome of the mirror
    n_checked = 0
    for epoch in range(3):
        ep.set_epoch(epoch)
        for i in range(len(ep)):
            flip_h, flip_v = ep.flips(i)
            if not (flip_h or flip_v):
                continue
            e = ep.episode(i)
            item = ep[i]
            shown = S.AFFORDANCES[int(item["affordance"].argmax())]
            j_shown = S.AFFORDANCES.index(shown)
            msim = mirrored_sims[(flip_h, flip_v)]
            samples = [e["query"], *e["supports"]]
            pose_pt = [_mirror_scene(ds, s, flip_h, flip_v) for s in samples]
            obj = ds.object_names[int(ds.config_object[ds.config[samples[0]]])]
            action = int(ds.action[samples[0]])
            angle = np.array([msim.action_angle(obj, p, action, q) for p, q in pose_pt])
            trial = msim.try_batch(
                int(ds.config[samples[0]]),
                action,
                np.stack([p for p, _ in pose_pt]),
                np.stack([q for _, q in pose_pt]),
                angle,
                TrialNoise.noise_free(uniforms[samples]),
            )
            labels = affordance_labels(np.full(len(samples), action), trial.outcome)[:, j_shown]
            # labels exactly: the query's, and every support's colour
            assert item["label"].item() == labels[0], (profile, e, flip_h, flip_v)
            assert item["support_label"].numpy().tolist() == labels[1:].tolist()
            # angles: what the explorer uses in the mirrored scene
            got_angle = np.array([item["query_angle"].item(), *item["support_angle"].tolist()])
            gap = np.angle(np.exp(1j * (got_angle - angle)))
            assert np.abs(gap).max() < 1e-4
            # F/T: far within the sensor noise (0.08 N, 0.004 N·m)
            touch = item["support_touch"].numpy() * stats.std + stats.mean
            np.testing.assert_allclose(touch[:, :3], trial.ft[1:, :3], atol=0.1 * 0.08)
            np.testing.assert_allclose(touch[:, 3:], trial.ft[1:, 3:], atol=0.1 * 0.004)
            for o in trial.outcome:
                seen.add((flip_h, flip_v, action, int(o)))
            labels_of[i] = labels
            n_checked += 1
    assert n_checked > 50
    flips = {(True, False), (False, True), (True, True)}
    for action in sim.actions:
        for o in range(len(S.OUTCOMES[action])):
            for f in flips:
                assert (*f, action, o) in seen, (profile, f, S.OUTCOMES[action][o])


def test_tactile_episodes_are_never_flipped() -> None:
    sim = Simulator("sim-vtgp")
    ds, _ = _dataset(sim, seed=4)
    index = np.arange(ds.n_samples)
    for modality in ("tactile", "ft+tactile"):
        stats = TouchStats.fit(ds, index, modality)
        ep = EpisodeDataset(ds, index, k=2, modality=modality, stats=stats, augment=True)
        for epoch in range(3):
            ep.set_epoch(epoch)
            assert not any(any(ep.flips(i)) for i in range(len(ep)))
    # ... while the F/T-only episodes of the same data are flipped about half the time
    stats = TouchStats.fit(ds, index, "ft")
    ep = EpisodeDataset(ds, index, k=2, modality="ft", stats=stats, augment=True)
    share = np.mean([any(ep.flips(i)) for i in range(len(ep))])
    assert 0.6 < share < 0.9  # 3 of 4 flip draws flip something


def test_rotational_episodes_are_mirrored_only_into_selected_affordances() -> None:
    """One mirror turns a push_cw episode into a push_ccw one: a part asked for push_cw alone
    (a one-affordance model, such as the baseline) gets no single flips of it, only half turns,
    while a part asked for both rotations gets single flips of each."""
    sim = Simulator("sim-vtgp")
    ds, _ = _dataset(sim, seed=4)
    index = np.arange(ds.n_samples)
    stats = TouchStats.fit(ds, index, "ft")

    def flip_kinds(affordances: list[str]) -> tuple[float, float]:
        ep = EpisodeDataset(
            ds, index, k=2, modality="ft", stats=stats, affordances=affordances, augment=True
        )
        flips = np.array([ep.flips(i) for i in range(len(ep))])
        return float(np.mean(flips[:, 0] ^ flips[:, 1])), float(np.mean(flips.all(axis=1)))

    for alone in ("push_cw", "push_ccw"):
        single, half_turn = flip_kinds([alone])
        assert single == 0.0
        assert 0.1 < half_turn < 0.4  # 1 in 4 draws
    single, _ = flip_kinds(["push_cw", "push_ccw"])
    assert 0.3 < single < 0.7  # 2 in 4 draws
    single, _ = flip_kinds(["push_translate"])  # the mirror keeps a translation a translation
    assert 0.3 < single < 0.7


def test_turned_push_episodes_match_turned_scenes() -> None:
    """A quarter turn of a push episode claims to show the scene turned: the object's pose
    turned about the image centre, the push tried where the explorer pushes there. Tried with
    the trial's own draws: labels, angles, F/T and tactile must agree, and the query image is
    the recorded one turned (``np.rot90``)."""
    sim = Simulator("sim-vtgp")
    ds, uniforms = _dataset(sim, seed=4)
    index = np.arange(ds.n_samples)
    stats = TouchStats.fit(ds, index, "ft+tactile")
    ep = EpisodeDataset(
        ds, index, k=3, modality="ft+tactile", stats=stats, augment=True, turns=True, seed=2
    )
    size = ds.image.shape[1:3]
    seen_turns: set[int] = set()
    n_checked = 0
    for i in range(len(ep)):
        k = ep.turns(i)
        e = ep.episode(i)
        if int(ds.action[e["query"]]) == S.ACTION_GRASP:
            assert k == 0  # the fixed closing axis does not turn with the scene
            continue
        seen_turns.add(k)
        if k == 0 or n_checked >= 60:
            continue
        assert ep.flips(i) == (False, False)  # tactile episodes are never mirrored
        item = ep[i]
        samples = [e["query"], *e["supports"]]
        poses = ds.pose[samples].astype(np.float64)
        poses[:, :2] = turn_points(poses[:, :2], k, size)
        poses[:, 2] -= k * np.pi / 2
        points = turn_points(ds.point[samples], k, size).astype(np.float64)
        obj = ds.object_names[int(ds.config_object[ds.config[samples[0]]])]
        angle = np.array(
            [sim.action_angle(obj, p, 1, q) for p, q in zip(poses, points, strict=True)]
        )
        trial = sim.try_batch(
            int(ds.config[samples[0]]),
            1,
            poses,
            points,
            angle,
            TrialNoise.noise_free(uniforms[samples]),
        )
        j = int(item["affordance"].argmax())
        labels = affordance_labels(np.ones(len(samples)), trial.outcome)[:, j]
        assert item["label"].item() == labels[0]
        assert item["support_label"].numpy().tolist() == labels[1:].tolist()
        assert item["query_point"].numpy() == pytest.approx(points[0], abs=1e-4)
        got_angle = np.array([item["query_angle"].item(), *item["support_angle"].tolist()])
        assert np.abs(np.angle(np.exp(1j * (got_angle - angle)))).max() < 1e-4
        raw = item["support_touch"].numpy() * stats.std + stats.mean  # F/T then tactile
        np.testing.assert_allclose(raw[:, :6], trial.ft[1:], atol=1e-4)
        np.testing.assert_allclose(raw[:, 6:], trial.tactile[1:, TACTILE_FRAME], atol=1e-4)
        shown = np.rint(item["query_image"].numpy().transpose(1, 2, 0) * 255).astype(np.uint8)
        assert np.array_equal(shown, np.rot90(ds.image[e["query"]], k, axes=(0, 1)))
        n_checked += 1
    assert n_checked >= 30 and seen_turns == {0, 1, 2, 3}
