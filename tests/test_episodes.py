"""Episodes: supports from the same part, configuration and action (never the query), disks and
flips checked pixel by pixel against hand-built expectations, touch standardised with the
training part's statistics (checked against sklearn), determinism, and the loader."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from sklearn.preprocessing import StandardScaler
from torch.utils.data import DataLoader

from tests.test_splits import catalogue_dataset, check_split_rules
from vtdata import schema as S
from vtdata.errors import VtError
from vtdata.fewshot.episodes import (
    EpisodeDataset,
    EpisodeList,
    EpisodeSampler,
    episode_loader,
    make_eval_episodes,
)
from vtdata.fewshot.flips import flip_angles, flip_points
from vtdata.fewshot.touch import MODALITIES, TOUCH_DIM, TouchStats, touch_vectors
from vtdata.segment import table_masks
from vtdata.sim import simulate
from vtdata.splits import Splits, make_splits, splits_from_dict
from vtdata.store import Dataset, affordance_labels

BATCH_KEYS = {
    "query_image": (3, 88, 88),
    "query_point": (2,),
    "affordance": (4,),
    "label": (),
    "support_image": ("K", 3, 88, 88),
    "support_mask": ("K", 88, 88),
    "support_touch": ("K", "D"),
    "support_label": ("K",),
}


def check_episode_rules(ds: Dataset, index: np.ndarray, episodes: list[dict], k: int) -> None:
    """Every support lies in ``index``, shares the query's configuration and action, is not the
    query, and is not repeated; the affordance applies to the query's action."""
    part = set(index.tolist())
    for e in episodes:
        q, s = e["query"], e["supports"]
        assert q in part and len(s) == k and len(set(s)) == k and q not in s
        assert all(x in part for x in s)
        assert all(ds.config[x] == ds.config[q] and ds.action[x] == ds.action[q] for x in s)
        assert S.AFFORDANCE_RULES[e["affordance"]][0] == ds.action[q]


def expected_episode_count(ds: Dataset, index: np.ndarray) -> int:
    n_grasp = int((ds.action[index] == S.ACTION_GRASP).sum())
    return n_grasp + 3 * (index.size - n_grasp)


def _splits(ds: Dataset, **kw: object) -> Splits:
    return splits_from_dict(make_splits(ds, **kw))  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------
# Episode rules per fold


def test_fold_episodes_obey_the_rules() -> None:
    ds = catalogue_dataset([3] * 5, n_per_config=14, image=False)
    splits = _splits(ds)
    for setting in ("seen", "unseen"):
        for fold in range(5):
            train = splits.sample_index(ds, setting, fold, "train")
            test = splits.sample_index(ds, setting, fold, "test")
            el = make_eval_episodes(ds, test, k=5, seed=fold)
            assert len(el) == expected_episode_count(ds, test)
            check_episode_rules(ds, test, el.episodes, 5)
            stats = TouchStats.fit(ds, train, "ft")
            tr = EpisodeDataset(ds, train, k=5, modality="ft", stats=stats, seed=1)
            assert len(tr) == expected_episode_count(ds, train)
            for epoch in (0, 3):
                tr.set_epoch(epoch)
                check_episode_rules(ds, train, tr.episode_list().episodes, 5)


def test_supports_are_uniform_over_the_others() -> None:
    # One configuration, 8 grasps: over many epochs every other sample is a support of query 0
    # about equally often (5 of 7 each time), and query 0 never is.
    ds = catalogue_dataset([2], n_per_config=[16, 2], image=False)
    grasps = np.flatnonzero((ds.config == 0) & (ds.action == 0))
    ep = EpisodeDataset(ds, grasps, k=5, modality="none", stats=TouchStats.fit(ds, grasps, "none"))
    counts = np.zeros(ds.n_samples)
    n_epochs = 700
    for epoch in range(n_epochs):
        ep.set_epoch(epoch)
        counts[ep.episode(0)["supports"]] += 1
    assert counts[grasps[0]] == 0
    expected = n_epochs * 5 / 7  # 500
    others = counts[grasps[1:]]
    assert np.all(np.abs(others - expected) < 4 * math.sqrt(expected * 2 / 7))


def test_too_few_samples_for_k_names_the_configuration() -> None:
    ds = catalogue_dataset([2], n_per_config=[8, 10], image=False)  # o0/w0: 4 grasps, 4 pushes
    with pytest.raises(VtError, match=r"'o0/w0' has 4 grasp samples .* k = 5 .* at least 6"):
        make_eval_episodes(ds, np.arange(ds.n_samples), k=5)


def test_affordance_selection() -> None:
    ds = catalogue_dataset([2], n_per_config=14, image=False)
    idx = np.arange(ds.n_samples)
    el = make_eval_episodes(ds, idx, k=3, affordances=["push_cw"])
    assert {e["affordance"] for e in el.episodes} == {"push_cw"}
    assert len(el) == int((ds.action == 1).sum())
    with pytest.raises(VtError, match="affordance 'lift' is unknown"):
        make_eval_episodes(ds, idx, k=3, affordances=["lift"])


# --------------------------------------------------------------------------------------------
# One episode, pixel by pixel


def _hand_dataset() -> Dataset:
    """One configuration with 6 grasps (so every query's supports are the other 5) and 6
    pushes; known images, fractional points, known angles, outcomes and F/T."""
    ds = catalogue_dataset([2], n_per_config=[12, 2], seed=5)
    ds.point[:12] = np.array(
        [[20.3, 40.7], [5.0, 6.0], [60.5, 12.25], [44.0, 44.0], [0.0, 87.0], [80.6, 3.4]] * 2,
        dtype=np.float32,
    )
    ds.angle[:12] = np.array([0.3, -1.2, 2.9, -3.0, 1.5708, 0.0] * 2, dtype=np.float32)
    ds.action[:12] = np.array([0] * 6 + [1] * 6, dtype=np.int8)
    ds.outcome[:12] = np.array([1, 0, 1, 0, 0, 1, 1, 2, 3, 0, 2, 2], dtype=np.int8)
    ds.ft[:] = np.arange(ds.ft.size, dtype=np.float32).reshape(ds.ft.shape) % 7 + ds.ft
    return ds


def _expected_support_image(
    image_u8: np.ndarray, point: np.ndarray, success: bool, flip_h: bool, flip_v: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel by pixel: output pixel (r, c) shows the source pixel it was flipped from, unless it
    lies within 5 px of the flipped point, where it is pure green (success) or red (failure).
    Returns the image [3, 88, 88] and the disk [88, 88] in {0, 1}."""
    out = np.zeros((3, 88, 88), np.float32)
    disk = np.zeros((88, 88), np.float32)
    px = 87 - point[0] if flip_h else point[0]
    py = 87 - point[1] if flip_v else point[1]
    colour = [0.0, 1.0, 0.0] if success else [1.0, 0.0, 0.0]
    for r in range(88):
        for c in range(88):
            if (c - px) ** 2 + (r - py) ** 2 <= 25:
                out[:, r, c] = colour
                disk[r, c] = 1
            else:
                sr = 87 - r if flip_v else r
                sc = 87 - c if flip_h else c
                out[:, r, c] = image_u8[sr, sc] / np.float32(255)
    return out, disk


def test_one_episode_pixel_by_pixel_after_flips() -> None:
    ds = _hand_dataset()
    part = np.arange(12)  # the six grasps and six pushes of o0/w0
    train = np.arange(12, ds.n_samples)  # the training part: fit statistics here only
    stats = TouchStats.fit(ds, train, "ft")
    scaler = StandardScaler().fit(ds.ft[train].astype(np.float64))
    np.testing.assert_allclose(stats.mean, scaler.mean_, rtol=1e-6)
    np.testing.assert_allclose(stats.std, scaler.scale_, rtol=1e-6)

    ep = EpisodeDataset(ds, part, k=5, modality="ft", stats=stats, augment=True, seed=11)
    seen_flips: set[tuple[bool, bool]] = set()
    checked_labels: set[tuple[int, bool]] = set()  # (action, mirrored) of the checked queries
    for epoch in range(6):
        ep.set_epoch(epoch)
        for i in range(len(ep)):
            e = ep.episode(i)
            q, s = e["query"], e["supports"]
            a = S.AFFORDANCES.index(e["affordance"])
            item = ep[i]
            x, y = ds.point[q]
            qp = item["query_point"].numpy()
            flip_h = bool(np.isclose(qp[0], 87 - x)) and not np.isclose(x, 43.5)
            flip_v = bool(np.isclose(qp[1], 87 - y)) and not np.isclose(y, 43.5)
            # Every affordance the query's outcome decides, in the shown scene (by hand).
            o = int(ds.outcome[q])
            if ds.action[q] == 0:
                want_labels = [float(o == 1), -1.0, -1.0, -1.0]
            else:
                cw, ccw = (o == 3, o == 2) if flip_h != flip_v else (o == 2, o == 3)
                want_labels = [-1.0, float(o == 1), float(cw), float(ccw)]
            assert item["query_labels"].tolist() == want_labels
            checked_labels.add((int(ds.action[q]), flip_h != flip_v))
            if (flip_h, flip_v) in seen_flips:
                continue
            seen_flips.add((flip_h, flip_v))
            # Points: x -> 87 - x, y -> 87 - y, by hand.
            assert qp.tolist() == pytest.approx([87 - x if flip_h else x, 87 - y if flip_v else y])
            # Angles: horizontal a -> pi - a, vertical a -> -a, wrapped to [-pi, pi).
            for got, src in zip(
                [item["query_angle"].item(), *item["support_angle"].tolist()],
                [q, *s],
                strict=True,
            ):
                want = float(ds.angle[src])
                if flip_h:
                    want = math.pi - want
                if flip_v:
                    want = -want
                want = (want + math.pi) % (2 * math.pi) - math.pi
                assert got == pytest.approx(want, abs=1e-5)
            labels = affordance_labels(ds.action, ds.outcome)
            assert item["label"].item() == labels[q, a]
            # One mirror turns cw into ccw (same labels); two flips are a half turn.
            mirrored = flip_h != flip_v
            swap = {"push_cw": "push_ccw", "push_ccw": "push_cw"}
            shown = swap.get(e["affordance"], e["affordance"]) if mirrored else e["affordance"]
            assert item["affordance"].tolist() == [float(name == shown) for name in S.AFFORDANCES]
            for j, src in enumerate(s):
                success = bool(labels[src, a] == 1)
                assert item["support_label"][j].item() == float(success)
                want_img, want_disk = _expected_support_image(
                    ds.image[src], ds.point[src], success, flip_h, flip_v
                )
                assert np.array_equal(item["support_image"][j].numpy(), want_img)
                # No own mask: the exploration mask is exactly the drawn disk's pixels.
                assert np.array_equal(item["support_mask"][j].numpy(), want_disk)
            want_q = ds.image[q].transpose(2, 0, 1) / np.float32(255)
            if flip_h:
                want_q = want_q[:, :, ::-1]
            if flip_v:
                want_q = want_q[:, ::-1, :]
            assert np.array_equal(item["query_image"].numpy(), want_q)
            # Touch: mirrored with the scene (Fx, -Fy, Fz, -Tx, Ty, -Tz; this dataset keeps its
            # recorded angles), standardised with the training part's statistics (sklearn).
            signs = np.array([1, -1, 1, -1, 1, -1]) if mirrored else np.ones(6)
            want_touch = scaler.transform(ds.ft[s].astype(np.float64) * signs)
            np.testing.assert_allclose(
                item["support_touch"].numpy(), want_touch, rtol=1e-5, atol=1e-5
            )
    assert seen_flips == {(False, False), (True, False), (False, True), (True, True)}
    assert checked_labels == {(0, False), (0, True), (1, False), (1, True)}


def test_query_labels_only_for_the_affordances_asked_for() -> None:
    ds = _hand_dataset()
    part = np.arange(12)
    stats = TouchStats.fit(ds, part, "ft")
    ep = EpisodeDataset(ds, part, k=5, modality="ft", stats=stats, affordances=["push_cw"])
    batch = ep.assemble(np.arange(len(ep)))
    pushes = np.arange(6, 12)  # every query is a push, queried for cw only
    assert sorted(ep.index[ep._query].tolist()) == pushes.tolist()
    outcome = ds.outcome[ep.index[ep._query]]
    want = np.stack(
        [np.full(len(ep), -1.0), np.full(len(ep), -1.0), outcome == 2, np.full(len(ep), -1.0)], 1
    )
    np.testing.assert_array_equal(batch["query_labels"], want)


def test_own_mask_is_used_and_flipped() -> None:
    ds = _hand_dataset()
    rng = np.random.default_rng(0)
    ds.mask = rng.integers(0, 2, (ds.n_samples, 88, 88), dtype=np.uint8)
    part = np.arange(6)
    ep = EpisodeDataset(
        ds, part, k=5, modality="none", stats=TouchStats.fit(ds, part, "none"), augment=True
    )
    for epoch in range(4):
        ep.set_epoch(epoch)
        item, e = ep[0], ep.episode(0)
        qp = item["query_point"].numpy()
        x, y = (float(v) for v in ds.point[e["query"]])
        want = ds.mask[e["supports"]].astype(np.float32)
        if np.isclose(qp[0], 87 - x):
            want = want[:, :, ::-1]
        if np.isclose(qp[1], 87 - y):
            want = want[:, ::-1, :]
        assert np.array_equal(item["support_mask"].numpy(), want)


def test_query_table_is_the_flipped_query_images_table() -> None:
    """With ``table_margin`` each episode carries its query image's plain table, flipped with
    the image: the same as segmenting the flipped image itself."""
    ds = simulate("sim-vtgp", seed=3, scale=0.05)
    part = np.arange(ds.n_samples)
    stats = TouchStats.fit(ds, part, "ft")
    ep = EpisodeDataset(ds, part, k=2, modality="ft", stats=stats, augment=True, table_margin=3)
    plain = EpisodeDataset(ds, part, k=2, modality="ft", stats=stats, augment=True)
    batch = ep.assemble(np.arange(64))
    assert "query_table" not in plain.assemble(np.arange(4))
    shown = np.round(batch["query_image"].transpose(0, 2, 3, 1) * 255).astype(np.uint8)
    assert np.array_equal(batch["query_table"] > 0, table_masks(shown, 3))
    assert any(any(ep.flips(i)) for i in range(64))
    assert 0.5 < batch["query_table"].mean() < 0.95  # the object and its margin are left out


def test_flip_helpers_by_hand() -> None:
    pts = np.array([[0.0, 0.0], [87.0, 10.5]], np.float32)
    assert flip_points(pts, True, False, (88, 88)).tolist() == [[87.0, 0.0], [0.0, 10.5]]
    assert flip_points(pts, False, True, (88, 88)).tolist() == [[0.0, 87.0], [87.0, 76.5]]
    a = np.array([0.0, math.pi / 2, -math.pi / 4, 3.0])
    np.testing.assert_allclose(
        flip_angles(a, True, False),
        [-math.pi, math.pi / 2, -3 * math.pi / 4, math.pi - 3.0],
        atol=1e-6,
    )
    np.testing.assert_allclose(
        flip_angles(a, False, True), [0.0, -math.pi / 2, math.pi / 4, -3.0], atol=1e-6
    )
    # A flipped direction vector equals the vector of the flipped angle.
    for ang in np.linspace(-3.1, 3.1, 13):
        h = flip_angles(np.array([ang]), True, False)[0]
        v = flip_angles(np.array([ang]), False, True)[0]
        assert [math.cos(h), math.sin(h)] == pytest.approx(
            [-math.cos(ang), math.sin(ang)], abs=1e-6
        )
        assert [math.cos(v), math.sin(v)] == pytest.approx(
            [math.cos(ang), -math.sin(ang)], abs=1e-6
        )


# --------------------------------------------------------------------------------------------
# Touch


def test_touch_vectors_select_the_modality() -> None:
    ds = _hand_dataset()
    idx = np.array([3, 0, 7])
    assert touch_vectors(ds, idx, "none").shape == (3, 0)
    np.testing.assert_array_equal(touch_vectors(ds, idx, "ft"), ds.ft[idx])
    np.testing.assert_array_equal(touch_vectors(ds, idx, "tactile"), ds.tactile[idx, 1])
    np.testing.assert_array_equal(
        touch_vectors(ds, idx, "ft+tactile"), np.concatenate([ds.ft[idx], ds.tactile[idx, 1]], 1)
    )
    for m in MODALITIES:
        assert touch_vectors(ds, idx, m).shape == (3, TOUCH_DIM[m])
    with pytest.raises(VtError, match="modality 'vision' is unknown"):
        touch_vectors(ds, idx, "vision")


def test_nan_tactile_is_a_clear_error_and_none_works() -> None:
    ds = _hand_dataset()
    ds.tactile[:] = np.nan  # as on YCBUSR
    part = np.arange(12)
    for m in ("tactile", "ft+tactile"):
        with pytest.raises(VtError, match=r"/samples/tactile is not recorded \(NaN\) for 12 of 12"):
            TouchStats.fit(ds, part, m)
    for m in ("none", "ft"):
        ep = EpisodeDataset(ds, part, k=5, modality=m, stats=TouchStats.fit(ds, part, m))
        assert ep[0]["support_touch"].shape == (5, TOUCH_DIM[m])
        assert torch.isfinite(ep[0]["support_touch"]).all()


def test_constant_component_is_not_divided_by_zero() -> None:
    ds = _hand_dataset()
    ds.ft[:, 2] = 9.81
    stats = TouchStats.fit(ds, np.arange(ds.n_samples), "ft")
    assert stats.std[2] == 1.0
    z = stats.standardize(ds.ft[:4])
    assert np.isfinite(z).all() and np.all(z[:, 2] == 0)
    back = TouchStats.from_dict(json.loads(json.dumps(stats.to_dict())))
    assert np.array_equal(back.mean, stats.mean) and np.array_equal(back.std, stats.std)
    with pytest.raises(VtError, match="6 components, modality 'tactile' has 48"):
        EpisodeDataset(ds, np.arange(12), k=5, modality="tactile", stats=stats)


# --------------------------------------------------------------------------------------------
# Determinism, lists and the loader


def test_same_seed_same_episodes() -> None:
    ds = catalogue_dataset([3] * 5, n_per_config=14)
    idx = np.arange(0, ds.n_samples, 2)
    idx = idx[np.isin(ds.config[idx], [0, 1, 2])]
    a = make_eval_episodes(ds, idx, k=4, seed=3)
    b = make_eval_episodes(ds, idx, k=4, seed=3)
    assert a.to_json() == b.to_json() and a.sha256 == b.sha256
    assert make_eval_episodes(ds, idx, k=4, seed=4).sha256 != a.sha256
    stats = TouchStats.fit(ds, idx, "ft")
    e1 = EpisodeDataset(ds, idx, k=4, modality="ft", stats=stats, augment=True, seed=9)
    e2 = EpisodeDataset(ds, idx, k=4, modality="ft", stats=stats, augment=True, seed=9)
    e1.set_epoch(2)
    e2.set_epoch(1)
    e2.set_epoch(2)
    assert e1.episode_list().sha256 == e2.episode_list().sha256
    for key, v in e1[5].items():
        assert torch.equal(v, e2[5][key])
    e2.set_epoch(3)
    assert e1.episode_list().sha256 != e2.episode_list().sha256


def test_episode_list_round_trip_and_refusals(tmp_path: Path) -> None:
    ds = catalogue_dataset([3] * 5, n_per_config=14, image=False)
    splits = _splits(ds)
    test = splits.sample_index(ds, "seen", 0, "test")
    train = splits.sample_index(ds, "seen", 0, "train")
    meta = {"split_sha256": splits.sha256, "setting": "seen", "fold": 0}
    el = make_eval_episodes(ds, test, k=5, seed=0, meta=meta)
    path = el.save(tmp_path / "episodes.json")
    back = EpisodeList.load(path)
    assert back.sha256 == el.sha256 and back.episodes == el.episodes and back.meta == meta
    stats = TouchStats.fit(ds, train, "ft")
    ev = EpisodeDataset(ds, test, k=5, modality="ft", stats=stats, episodes=back)
    assert len(ev) == len(el) and ev.episode_list(meta).sha256 == el.sha256

    doc = json.loads(path.read_text())
    doc["episodes"][0]["supports"][0] = doc["episodes"][1]["query"]
    (tmp_path / "edited.json").write_text(json.dumps(doc))
    with pytest.raises(VtError, match=r"edited\.json: field sha256 .* edited or corrupted"):
        EpisodeList.load(tmp_path / "edited.json")
    # The list of the test part used with the training part: its samples are not there.
    with pytest.raises(VtError, match=r"episodes\[0\]\.query is not a sample of this part"):
        EpisodeDataset(ds, train, k=5, modality="ft", stats=stats, episodes=el)
    # A support from the training part slipped into a test episode.
    bad = [dict(e) for e in el.episodes]
    bad[3] = dict(bad[3], supports=[int(train[0]), *bad[3]["supports"][1:]])
    with pytest.raises(VtError, match=r"episodes\[3\]\.supports is not a sample of this part"):
        EpisodeDataset(ds, test, k=5, modality="ft", stats=stats, episodes=EpisodeList(bad, k=5))
    # The query as its own support.
    bad = [dict(e) for e in el.episodes]
    bad[2] = dict(bad[2], supports=[bad[2]["query"], *bad[2]["supports"][1:]])
    with pytest.raises(VtError, match=r"episodes\[2\] uses its query as a support"):
        EpisodeDataset(ds, test, k=5, modality="ft", stats=stats, episodes=EpisodeList(bad, k=5))
    # A support of another configuration (still in the test part), and a repeated support.
    bad = [dict(e) for e in el.episodes]
    foreign = int(test[ds.config[test] != ds.config[bad[4]["query"]]][0])
    bad[4] = dict(bad[4], supports=[foreign, *bad[4]["supports"][1:]])
    with pytest.raises(VtError, match=r"episodes\[4\] has a support of another configuration"):
        EpisodeDataset(ds, test, k=5, modality="ft", stats=stats, episodes=EpisodeList(bad, k=5))
    bad = [dict(e) for e in el.episodes]
    bad[1] = dict(bad[1], supports=[bad[1]["supports"][1], *bad[1]["supports"][1:]])
    with pytest.raises(VtError, match=r"episodes\[1\] repeats a support"):
        EpisodeDataset(ds, test, k=5, modality="ft", stats=stats, episodes=EpisodeList(bad, k=5))
    with pytest.raises(VtError, match="has k = 5, this dataset was asked for k = 4"):
        EpisodeDataset(ds, test, k=4, modality="ft", stats=stats, episodes=el)


def test_loader_layout_and_determinism_with_workers() -> None:
    ds = catalogue_dataset([3] * 5, n_per_config=12)
    idx = np.flatnonzero(ds.config < 6)
    stats = TouchStats.fit(ds, idx, "ft+tactile")
    ep = EpisodeDataset(ds, idx, k=5, modality="ft+tactile", stats=stats, augment=True, seed=2)
    ep.set_epoch(1)
    plain = list(episode_loader(ep, batch_size=32, shuffle=True, seed=5, num_workers=0))
    forked = list(episode_loader(ep, batch_size=32, shuffle=True, seed=5, num_workers=2))
    assert len(plain) == len(forked) == math.ceil(len(ep) / 32)
    for b1, b2 in zip(plain, forked, strict=True):
        assert b1.keys() == b2.keys()
        for key in b1:
            assert torch.equal(b1[key], b2[key])
    b = plain[0]
    for key, shape in BATCH_KEYS.items():
        want = tuple({"K": 5, "D": 54}[d] if isinstance(d, str) else d for d in shape)
        assert b[key].dtype == torch.float32 and tuple(b[key].shape) == (32, *want), key
    assert set(b["label"].unique().tolist()) <= {0.0, 1.0}
    assert torch.all(b["affordance"].sum(dim=1) == 1)
    # The order depends on (seed, epoch) only.
    again = list(episode_loader(ep, batch_size=32, shuffle=True, seed=5))
    assert torch.equal(again[0]["query_image"], plain[0]["query_image"])
    # A plain DataLoader (default collate) and single items agree with the batched path.
    ordered = next(iter(episode_loader(ep, batch_size=8, shuffle=False, seed=0)))
    plain_dl = next(iter(DataLoader(ep, batch_size=8)))
    items = [ep[i] for i in range(8)]
    for key in ordered:
        assert torch.equal(ordered[key], plain_dl[key])
        assert torch.equal(ordered[key], torch.stack([it[key] for it in items]))
    order = list(EpisodeSampler(ep, True, 5))
    assert sorted(order) == list(range(len(ep)))
    assert list(EpisodeSampler(ep, True, 6)) != order
    assert list(EpisodeSampler(ep, False, 5)) == list(range(len(ep)))
    # Sharded for two ranks: disjoint equal parts of the same permutation.
    r0, r1 = (list(EpisodeSampler(ep, True, 5, rank=r, world_size=2)) for r in (0, 1))
    assert len(r0) == len(r1) == len(ep) // 2 and not set(r0) & set(r1)
    assert set(r0) | set(r1) <= set(order)


def test_none_modality_batches() -> None:
    ds = catalogue_dataset([2], n_per_config=12)
    idx = np.arange(ds.n_samples)
    ep = EpisodeDataset(ds, idx, k=5, modality="none", stats=TouchStats.fit(ds, idx, "none"))
    b = next(iter(episode_loader(ep, 4, False, 0)))
    assert tuple(b["support_touch"].shape) == (4, 5, 0)


# --------------------------------------------------------------------------------------------
# Built-in simulator profiles


@pytest.mark.parametrize("profile", ["sim-ycbusr", "sim-vtgp"])
def test_sim_profiles_splits_and_episodes(profile: str) -> None:
    ds = simulate(profile, seed=0, scale=0.05)
    splits = _splits(ds, n_folds=5, seed=0)
    check_split_rules(ds, splits)
    modality = "ft+tactile" if profile == "sim-vtgp" else "ft"
    for setting in ("seen", "unseen"):
        for fold in range(5):
            train = splits.sample_index(ds, setting, fold, "train")
            test = splits.sample_index(ds, setting, fold, "test")
            el = make_eval_episodes(ds, test, k=5, seed=0)
            assert len(el) == expected_episode_count(ds, test)
            check_episode_rules(ds, test, el.episodes, 5)
            stats = TouchStats.fit(ds, train, modality)
            tr = EpisodeDataset(ds, train, k=5, modality=modality, stats=stats, augment=True)
            check_episode_rules(ds, train, tr.episode_list().episodes, 5)
            ev = EpisodeDataset(ds, test, k=5, modality=modality, stats=stats, episodes=el)
            item = ev[len(ev) - 1]
            assert torch.isfinite(item["support_touch"]).all()
    if profile == "sim-ycbusr":
        with pytest.raises(VtError, match="tactile is not recorded"):
            TouchStats.fit(ds, np.arange(ds.n_samples), "tactile")
