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
from vtmodels.rl.location import (
    REGIONS,
    LocationConfig,
    RegionLabeler,
    build_classifier,
    cell_region_types,
    centred_crops,
    grid_centres,
)
from vtmodels.rl.location_train import LocationTrainConfig, load_location, train_location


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
    np.testing.assert_allclose(c[:, 44, 44], image[20, 10] / 255.0, atol=1e-5)
    np.testing.assert_allclose(c[:, 44 + 5, 44 + 3], image[25, 13] / 255.0, atol=1e-5)
    assert np.abs(c[:, 0, 0]).max() < 1e-5  # (row -24, column -34) lies outside: zero
    np.testing.assert_allclose(crops[1].numpy()[:, 44, 44], image[0, 87] / 255.0, atol=1e-5)
    assert np.abs(crops[1].numpy()[:, 44, 45:]).max() < 1e-5  # right of column 87: outside


def test_turned_mirrored_and_zoomed_crops_by_hand() -> None:
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, (88, 88, 3), dtype=np.uint8)
    px, py = 40, 50
    quarter = centred_crops(image, np.array([[px, py]]), angles=np.array([np.pi / 2]))[0]
    flipped = centred_crops(image, np.array([[px, py]]), flips=np.array([True]))[0]
    zoomed = centred_crops(image, np.array([[px, py]]), window_px=44)[0]
    for r, c in ((44, 44), (44, 50), (30, 47), (60, 39)):
        # turned by +90 degrees: crop offset (c - 44, r - 44) samples image (-(r - 44), c - 44)
        np.testing.assert_allclose(
            quarter[:, r, c].numpy(), image[py + c - 44, px - (r - 44)] / 255.0, atol=1e-5
        )
        np.testing.assert_allclose(
            flipped[:, r, c].numpy(), image[py + r - 44, px - (c - 44)] / 255.0, atol=1e-5
        )
    # two crop pixels per image pixel: even offsets land on pixels, odd ones halfway between
    np.testing.assert_allclose(zoomed[:, 44, 46].numpy(), image[py, px + 1] / 255.0, atol=1e-5)
    np.testing.assert_allclose(zoomed[:, 40, 44].numpy(), image[py - 2, px] / 255.0, atol=1e-5)
    halfway = (image[py, px + 1].astype(float) + image[py, px + 2]) / 2 / 255.0
    np.testing.assert_allclose(zoomed[:, 44, 47].numpy(), halfway, atol=1e-5)


def test_shuffled_channels_are_each_crops_own_channels_in_every_order() -> None:
    from vtmodels.rl.location_train import shuffle_channels

    crops = torch.rand(600, 3, 4, 4)
    out = shuffle_channels(crops, np.random.default_rng(0))
    orders = set()
    for a, b in zip(crops, out, strict=True):
        order = tuple(int((a == b[k]).all(dim=(1, 2)).nonzero()[0, 0]) for k in range(3))
        assert sorted(order) == [0, 1, 2]
        orders.add(order)
    assert len(orders) == 6


class LongBar(FakeSimulator):
    """A bar of 6 cells: 2 ends, 4 straight cells."""

    def cell_map(self, object_name: str, pose: np.ndarray) -> np.ndarray:
        x0, y0 = float(pose[0]) - 30, float(pose[1]) - 5
        cols, rows = np.arange(88)[None, :], np.arange(88)[:, None]
        inside = (cols >= x0) & (cols < x0 + 60) & (rows >= y0) & (rows < y0 + 10)
        cell = np.broadcast_to(np.floor((cols - x0) / 10), inside.shape)
        return np.where(inside, cell, -1).astype(np.int16)

    def sample_pose(self, rng: np.random.Generator) -> np.ndarray:
        return np.array([rng.uniform(32, 56), rng.uniform(10, 78), 0.0], dtype=np.float32)


@pytest.mark.parametrize("balance", [False, True])
def test_pairs_sample_the_object_its_rim_and_the_image(balance: bool) -> None:
    from vtmodels.rl.location_train import make_location_samples

    sim = LongBar()
    rng = np.random.default_rng(0)
    n_poses = 60
    pairs = make_location_samples(sim, ["bar"], n_poses, 32, rng, 0.25, 6, balance)
    assert pairs.images.shape == (n_poses, 88, 88, 3) and pairs.labels.shape == (n_poses * 32,)
    groups = np.arange(n_poses * 32) % 32  # per image: 16 on the object, 8 on its rim, 8 anywhere
    on = pairs.labels[groups < 16]
    assert (on > 0).all()
    ends = float(np.mean(on == REGIONS.index("end")))
    # uniform over pixels: 2 of 6 cells are ends; balanced over regions: half
    assert ends == pytest.approx(0.5 if balance else 1 / 3, abs=0.05), ends
    for i in range(n_poses):
        bar = pairs.images[i, :, :, 0] == 200  # the fake render paints the bar (200, 160, 60)
        obj = np.argwhere(bar)
        rim = pairs.points[np.flatnonzero(pairs.image_index == i)[16:24]].astype(int)
        for x, y in rim:
            chebyshev = np.abs(obj - [y, x]).max(axis=1).min()
            assert not bar[y, x] and 1 <= chebyshev <= 6, (x, y, chebyshev)


def test_location_map_takes_the_nearest_grid_label(monkeypatch: pytest.MonkeyPatch) -> None:
    model = build_classifier(LocationConfig(hidden=8), seed=0)
    # A stand-in classifier whose label is the grid centre's column band (0..3 across 88 px).
    monkeypatch.setattr(
        model, "classify", lambda image, points: (points[:, 0] // 22).astype(np.int64)
    )
    m = model.location_map(np.zeros((88, 88, 3), np.uint8), grid_px=8, refine_px=0)
    centres = grid_centres(8)
    assert centres.shape == (121, 2) and centres[0].tolist() == [3.5, 3.5]
    for col in (0, 7, 8, 43, 44, 87):
        nearest = centres[np.argmin(np.abs(centres[:11, 0] - col)), 0]
        assert m[5, col] == nearest // 22, col


def test_refined_map_is_exact_on_a_disc_and_cheaper_than_a_fine_grid(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    model = build_classifier(LocationConfig(hidden=8), seed=0)
    calls: list[int] = []

    def disc(image: np.ndarray, points: np.ndarray) -> np.ndarray:
        # label 2 inside a disc of radius 14 px about (30.3, 40.8), 1 in a bar to its right
        calls.append(len(points))
        x, y = points[:, 0], points[:, 1]
        inside = (x - 30.3) ** 2 + (y - 40.8) ** 2 <= 14.0**2
        bar = (x >= 60) & (x <= 72) & (y >= 20) & (y <= 50)
        return np.where(inside, 2, np.where(bar, 1, 0)).astype(np.int64)

    monkeypatch.setattr(model, "classify", disc)
    blank = np.zeros((88, 88, 3), np.uint8)
    m = model.location_map(blank, grid_px=8, refine_px=1)
    ys, xs = np.mgrid[0:88, 0:88]
    truth = disc(blank, np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float64)).reshape(88, 88)
    calls.pop()  # the truth's own call
    assert m.dtype == np.uint8 and (m == truth).all()
    # 121 coarse centres, then 64 per refined block: far fewer than the 7744 of a 1 px grid
    assert calls[0] == 121 and calls[1] % 64 == 0 and sum(calls) < 7744 / 2, calls
    coarse = model.location_map(blank, grid_px=8, refine_px=0)
    assert (coarse != truth).sum() > 100  # what refinement fixed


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
        epochs=8,
        batch_size=32,
        lr=3e-4,
        grid_px=8,
        # 144 steps end while AlexNet from scratch is still leaving its all-background plateau:
        # cosine decay or rotated crops (defaults, for a run of thousands) would hold it there
        augment=False,
        cosine=False,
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
    with pytest.raises(VtError, match="window 0 px must be >= 1"):
        train_location(FakeSimulator(), tmp_path / "x", config=LocationConfig(window_px=0))
    with pytest.raises(VtError, match=r"near_share 0\.7"):
        train_location(FakeSimulator(), tmp_path / "x", LocationTrainConfig(near_share=0.7))
    with pytest.raises(VtError, match="not a location-classifier run"):
        load_location(tmp_path)


def test_region_iou_and_mean_iou_by_hand() -> None:
    from vtmodels.rl.location_train import mean_iou, region_iou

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
