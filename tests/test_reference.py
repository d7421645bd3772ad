"""The reference rows: chance, centroid (recomputed by hand from the query images) and oracle."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from tests.conftest import run_vt
from vtdata import schema as S
from vtdata.fewshot.episodes import EpisodeList
from vtdata.segment import table_masks
from vtdata.sim.simulate import simulate
from vtdata.splits import Splits, make_splits, splits_from_dict, write_splits
from vtdata.store import Dataset, affordance_labels, file_sha256, write_dataset
from vtmodels.evaluation.reference import (
    centroid_scores,
    object_centroid,
    references_for,
    score_reference,
)
from vtmodels.evaluation.scoring import eval_episodes
from vtmodels.results import load_result, result_file_name, write_result


def test_object_centroid_ignores_the_shadow() -> None:
    table = np.array([178, 172, 160], dtype=np.float64)
    img = np.tile(table, (88, 88, 1))
    img[40:52, 22:30] *= 0.65  # a shadow: the table, darker
    img[20:50, 10:26] = (40, 150, 70)  # the object: rows 20..49, columns 10..25
    centre = object_centroid(np.clip(img, 0, 255).astype(np.uint8))
    assert centre.tolist() == pytest.approx([17.5, 34.5])


def test_table_masks_by_hand() -> None:
    table = np.array([178, 172, 160], dtype=np.float64)
    img = np.tile(table, (2, 88, 88, 1))
    img[0, 20:50, 10:26] = (40, 150, 70)  # rows 20..49, columns 10..25
    img[1, 30:34, 40:44] = (200, 40, 40)
    got = table_masks(img.astype(np.uint8), margin_px=2)
    expected = np.ones((2, 88, 88), dtype=bool)
    expected[0, 18:52, 8:28] = False  # the object and two pixels around it, corners included
    expected[1, 28:36, 38:46] = False
    assert np.array_equal(got, expected)


def test_centroid_rule_by_hand() -> None:
    # centroid at the origin; a point 10 px right of it pushed down (+y, angle pi/2): its moment
    # about the centroid turns +x towards +y, clockwise in the image.
    point = np.array([[10.0, 0.0], [10.0, 0.0], [10.0, 0.0], [3.0, 4.0]])
    angle = np.array([math.pi / 2] * 3 + [0.0])
    centre = np.zeros((4, 2))
    got = centroid_scores(point, angle, centre, ["push_cw", "push_ccw", "push_translate", "grasp"])
    assert got.tolist() == pytest.approx([10.0, -10.0, -10.0, -5.0])


@pytest.fixture(scope="module")
def sim_results(tmp_path_factory: pytest.TempPathFactory) -> tuple[Dataset, Splits, Path]:
    ds = simulate("sim-vtgp", seed=0, scale=0.1)
    splits = splits_from_dict(make_splits(ds, n_folds=5, seed=0))
    out = tmp_path_factory.mktemp("ref")
    for name in references_for(ds):
        for fold in (0, 1):
            lists = {5: eval_episodes(ds, splits, "seen", fold, 5)}
            r = score_reference(name, ds, splits, fold, "seen", lists)
            write_result(r, out / result_file_name(name, "seen", fold))
    return ds, splits, out


def test_centroid_row_recomputed_from_the_poses(sim_results: tuple) -> None:
    """The simulator's pose is the object's area centroid in the image: the rule applied to it,
    AUROC by sklearn, agrees with the row computed from the segmented query images."""
    ds, splits, _ = sim_results
    lists = {5: eval_episodes(ds, splits, "seen", 0, 5)}
    episodes = lists[5].episodes
    q = np.array([e["query"] for e in episodes])
    aff = [e["affordance"] for e in episodes]
    seg = np.stack([object_centroid(ds.image[i]) for i in np.unique(q)])
    assert np.abs(seg - ds.pose[np.unique(q), :2]).max() < 1.0  # px
    result = score_reference("centroid", ds, splits, 0, "seen", lists)
    labels = affordance_labels(ds.action, ds.outcome)
    cols = np.array([S.AFFORDANCES.index(a) for a in aff])
    y = labels[q, cols]
    by_hand = centroid_scores(ds.point[q], ds.angle[q].astype(np.float64), ds.pose[q, :2], aff)
    for m in result["metrics"]:
        on = np.array([a == m["affordance"] for a in aff])
        want = roc_auc_score(y[on], by_hand[on])
        assert m["value"] == pytest.approx(want, abs=0.02), m["affordance"]
    cw = next(m["value"] for m in result["metrics"] if m["affordance"] == "push_cw")
    assert cw > 0.7  # the vision prior is informative for rotations


def test_chance_and_oracle_rows(sim_results: tuple) -> None:
    ds, splits, _ = sim_results
    lists = {5: eval_episodes(ds, splits, "seen", 1, 5)}
    chance = score_reference("chance", ds, splits, 1, "seen", lists)
    assert {m["value"] for m in chance["metrics"]} == {0.5}
    oracle = score_reference("oracle", ds, splits, 1, "seen", lists)
    for m in oracle["metrics"]:
        assert m["value"] >= 0.95, m


def test_leaderboard_compare_prints_the_reference_rows(
    sim_results: tuple, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    _, _, out = sim_results
    code, stdout, _ = run_vt(capsys, monkeypatch, "leaderboard", "show", str(out), "--compare")
    assert code == 0
    header = stdout.splitlines()
    for name in ("chance", "centroid", "oracle"):
        assert any(name in line for line in header), name


def test_converted_data_has_no_oracle() -> None:
    from tests.conftest import make_dataset

    ds = make_dataset()
    ds.source = "ycbusr"
    assert references_for(ds) == ("chance", "centroid", "supports")


def test_vt_score_runs_a_reference(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    ds = simulate("sim-vtgp", seed=1, scale=0.05)
    data = tmp_path / "d.h5"
    write_dataset(ds, data)
    split_doc = make_splits(ds, n_folds=5, seed=0, dataset_sha256=file_sha256(data))
    write_splits(split_doc, tmp_path / "s.json")
    out = tmp_path / "res"
    args = ["score", "centroid", str(data), "--splits", str(tmp_path / "s.json")]
    args += ["--fold", "2", "--setting", "unseen", "--k", "5", "-o", str(out)]
    code, _, err = run_vt(capsys, monkeypatch, *args)
    assert code == 0, err
    got = load_result(out / result_file_name("centroid", "unseen", 2))
    splits = splits_from_dict(split_doc)
    want = score_reference(
        "centroid",
        ds,
        splits,
        2,
        "unseen",
        {5: EpisodeList.load(next((out / "episodes").glob("*.json")))},
    )
    assert got["metrics"] == want["metrics"]
    assert got["episodes_sha256"] == want["episodes_sha256"]


def test_vt_score_knows_the_reference_names() -> None:
    from vtcli.score import REFERENCE_NAMES

    from vtmodels.evaluation.reference import REFERENCES

    assert REFERENCE_NAMES == REFERENCES
