"""The location classifier: region types by hand, crops pixel by pixel, the grid map, training
on image-position pairs, accuracy on held-out objects, checkpoints."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from tests.test_dqn import one_thread  # noqa: F401  (fixture)
from tests.test_transitions import FakeSimulator
from vtdata.errors import VtError
from vtmodels.location import (
    REGIONS,
    LocationConfig,
    LocationTrainConfig,
    RegionLabeler,
    build_classifier,
    cell_region_types,
    centred_crops,
    grid_centres,
    load_location,
    train_location,
)


def paint(cells: list[tuple[int, int]], cell_px: int = 10, origin: int = 10) -> np.ndarray:
    """A cell map [88, 88] with axis-aligned square cells (col, row), -1 elsewhere."""
    m = np.full((88, 88), -1, dtype=np.int16)
    for i, (c, r) in enumerate(cells):
        y0, x0 = origin + r * cell_px, origin + c * cell_px
        m[y0 : y0 + cell_px, x0 : x0 + cell_px] = i
    return m


def names(types: dict[int, int]) -> list[str]:
    return [REGIONS[types[i]] for i in sorted(types)]


@pytest.mark.parametrize(
    ("cells", "expected"),
    [
        ([(0, 0), (1, 0), (2, 0), (3, 0)], ["end", "straight", "straight", "end"]),  # I
        ([(0, 0), (1, 0), (2, 0), (1, 1)], ["end", "junction", "end", "end"]),  # T
        ([(0, 0), (0, 1), (0, 2), (1, 2)], ["end", "straight", "corner", "end"]),  # L
        ([(1, 0), (0, 1), (1, 1), (2, 1), (1, 2)], ["end", "end", "cross", "end", "end"]),  # X
        ([(0, 0), (1, 0), (0, 1), (1, 1)], ["corner"] * 4),  # square
        ([(0, 0), (1, 1)], ["end", "end"]),  # touching at a corner only: not neighbours
    ],
)
def test_region_types_by_hand(cells: list[tuple[int, int]], expected: list[str]) -> None:
    assert names(cell_region_types(paint(cells))) == expected


def test_region_map_follows_the_cell_map() -> None:
    sim = FakeSimulator()
    pose = np.array([44.0, 44.0, 0.0], dtype=np.float32)
    regions = RegionLabeler(sim).region_map("bar", pose)
    # The bar spans columns 24..63, rows 39..48: cells end, straight, straight, end.
    assert regions[44, 25] == REGIONS.index("end") and regions[44, 62] == REGIONS.index("end")
    assert regions[44, 40] == REGIONS.index("straight") and regions[10, 10] == 0
    assert regions.dtype == np.uint8


def test_centred_crops_pixel_by_pixel() -> None:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (88, 88, 3), dtype=np.uint8)
    crops = centred_crops(image, np.array([[10.0, 20.0], [87.0, 0.0]]))
    assert crops.shape == (2, 3, 88, 88) and crops.dtype == torch.float32
    c = crops[0].numpy()
    np.testing.assert_allclose(c[:, 44, 44], image[20, 10] / 255.0, rtol=1e-6)
    np.testing.assert_allclose(c[:, 44 + 5, 44 + 3], image[25, 13] / 255.0, rtol=1e-6)
    assert not c[:, 0, 0].any()  # (row -24, column -34) lies outside the image: zero
    np.testing.assert_allclose(crops[1].numpy()[:, 44, 44], image[0, 87] / 255.0, rtol=1e-6)
    assert not crops[1].numpy()[:, 44, 45:].any()  # right of column 87: outside


def test_location_map_takes_the_nearest_grid_label(monkeypatch: pytest.MonkeyPatch) -> None:
    model = build_classifier(LocationConfig(hidden=8), seed=0)
    # A stand-in classifier whose label is the grid centre's column band (0..3 across 88 px).
    monkeypatch.setattr(
        model, "classify", lambda image, points: (points[:, 0] // 22).astype(np.int64)
    )
    m = model.location_map(np.zeros((88, 88, 3), np.uint8), grid_px=8)
    centres = grid_centres(8)
    assert centres.shape == (121, 2) and centres[0].tolist() == [3.5, 3.5]
    for col in (0, 7, 8, 43, 44, 87):
        nearest = centres[np.argmin(np.abs(centres[:11, 0] - col)), 0]
        assert m[5, col] == nearest // 22, col


class TwoBars(FakeSimulator):
    """Two objects: the 4-cell bar and a 3-cell bar (held out)."""

    def __init__(self) -> None:
        super().__init__()
        self.object_names = ["bar", "short"]

    def cell_map(self, object_name: str, pose: np.ndarray) -> np.ndarray:
        m = super().cell_map(object_name, pose)
        if object_name == "short":
            m = np.where(m == 3, -1, m).astype(np.int16)
        return m


@pytest.mark.usefixtures("one_thread")
def test_training_learns_regions_and_reports_held_out_objects(tmp_path: Path) -> None:
    sim = TwoBars()
    cfg = LocationTrainConfig(
        n_poses=24,
        n_points=24,
        n_test_poses=2,
        epochs=6,
        batch_size=32,
        lr=3e-4,
        grid_px=8,
        test_objects=("short",),
    )
    run = train_location(sim, tmp_path / "loc", cfg, LocationConfig(hidden=128))
    model, meta = load_location(run)
    hist = meta["history"]
    assert hist[-1]["loss"] < hist[0]["loss"]
    seen = meta["metrics"]["held_out_poses"]
    unseen = meta["metrics"]["held_out_objects"]
    # The bar covers 400 of 7744 pixels (5 %): predicting background everywhere scores 0 on
    # object pixels; chance among the two object regions (end, straight) is 0.5.
    assert seen["object_accuracy"] > 0.6, seen
    assert seen["per_region_recall"]["background"] > 0.85, seen
    assert seen["mean_iou"] > seen["all_background"]["mean_iou"] + 0.1, seen
    assert set(unseen["per_object"]) == {"short"}
    assert 0.0 <= unseen["accuracy"] <= 1.0
    # The run folder loads back with the same weights.
    again, _ = load_location(run)
    x = centred_crops(np.zeros((88, 88, 3), np.uint8), np.array([[44.0, 44.0]]))
    with torch.no_grad():
        assert torch.equal(model(x), again(x))


def test_bad_inputs(tmp_path: Path) -> None:
    with pytest.raises(VtError, match="not objects of this dataset"):
        train_location(FakeSimulator(), tmp_path / "x", LocationTrainConfig(test_objects=("Q",)))
    with pytest.raises(VtError, match="every object is held out"):
        train_location(FakeSimulator(), tmp_path / "x", LocationTrainConfig(test_objects=("bar",)))
    with pytest.raises(VtError, match="not a location-classifier run"):
        load_location(tmp_path)


def test_region_iou_and_mean_iou_by_hand() -> None:
    from vtmodels.location import mean_iou, region_iou

    # truth rows, predicted columns; regions background, end, straight (others absent)
    conf = np.zeros((6, 6), dtype=np.int64)
    conf[0, 0], conf[0, 1] = 80, 4  # background: 80 right, 4 called end
    conf[1, 1], conf[1, 2] = 6, 2  # end: 6 right, 2 called straight
    conf[2, 2], conf[2, 0] = 5, 3  # straight: 5 right, 3 missed as background
    iou = region_iou(conf)
    assert iou["background"] == pytest.approx(80 / (83 + 84 - 80))
    assert iou["end"] == pytest.approx(6 / (10 + 8 - 6))
    assert iou["straight"] == pytest.approx(5 / (7 + 8 - 5))
    assert iou["corner"] is None
    assert mean_iou(conf) == pytest.approx(np.mean([80 / 87, 6 / 12, 5 / 10]))
    # every pixel called background: the background's IoU shared among the regions present
    bg = np.zeros_like(conf)
    bg[:, 0] = conf.sum(axis=1)
    assert mean_iou(bg) == pytest.approx((84 / 100) / 3)
