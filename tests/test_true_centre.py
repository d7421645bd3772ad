"""bench/true_centre.py (``bench/learn.py --true-centre``): the query's true centre of mass in its
image, through flips and turns, and a keypoint model that takes it as its first keypoint."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch

from tests.bench_support import load_bench
from tests.test_models import make_batch
from vtdata.fewshot.episodes import EpisodeDataset, make_eval_episodes
from vtdata.fewshot.touch import TouchStats
from vtdata.sim import simulate
from vtdata.sim.simulator import Simulator, to_object_frame
from vtmodels.nets.keypoints import offsets_from_points, pixels_to_keypoints, region_centre
from vtmodels.registry import build_tiny

true_centre = load_bench("true_centre")


# bench/learn.py's CentredEpisodes, without importing learn.py
Centred = type("Centred", (true_centre.TrueCentre, EpisodeDataset), {})


@pytest.fixture(scope="module")
def vtgp():
    return simulate("sim-vtgp", seed=0, scale=0.05)


def centred(ds, index, augment: bool, modality: str = "ft") -> Any:
    stats = TouchStats.fit(ds, index, modality)
    episodes = make_eval_episodes(ds, index, k=2, seed=0)
    data = Centred(
        ds, index, k=2, modality=modality, stats=stats, episodes=episodes, augment=augment,
        seed=5, table_margin=0, turns=augment,
    )  # fmt: skip
    data.set_epoch(3)
    return data


def test_pixels_to_keypoints_by_hand() -> None:
    got = pixels_to_keypoints(torch.tensor([0.0, 87.0, 43.5]), 44, 88)
    # pixel 0 -> cell 0.5 * 44 / 88 - 0.5 = -0.25 -> 2 * -0.25 / 43 - 1; pixel 87 -> cell 43.25
    expected = torch.tensor([2 * -0.25 / 43 - 1, 2 * 43.25 / 43 - 1, 0.0])
    torch.testing.assert_close(got, expected, atol=1e-6, rtol=0)


@pytest.mark.parametrize("grid", [11, 44])
def test_pixels_land_where_region_centre_puts_a_one_pixel_region(grid: int) -> None:
    for x, y in [(0, 0), (87, 0), (13, 61), (44, 43), (87, 87)]:
        table = torch.ones(1, 88, 88)
        table[0, y, x] = 0.0  # the only non-table pixel
        expected = region_centre(table, grid)[0]
        got = pixels_to_keypoints(torch.tensor([float(x), float(y)]), grid, 88)
        torch.testing.assert_close(got, expected, atol=1e-6, rtol=0)


def test_offsets_from_points_by_hand() -> None:
    offsets = offsets_from_points(torch.tensor([[[0.5, -0.5]]]), 3, 3)[0]  # cells at -1, 0, 1
    assert offsets.shape == (2, 3, 3)
    assert offsets[0, 0, 2].item() == pytest.approx(1.0 - 0.5)  # row 0, column 2: x = 1
    assert offsets[1, 0, 2].item() == pytest.approx(-1.0 + 0.5)  # y = -1
    assert offsets[0, 2, 0].item() == pytest.approx(-1.0 - 0.5)


def test_the_centre_is_the_configurations_com_in_the_object_frame(vtgp) -> None:
    index = np.arange(vtgp.n_samples)
    data = centred(vtgp, index, augment=False)
    ids = np.arange(min(len(data), 40))
    batch = data.assemble(ids)
    rows = np.array([data.episode(int(i))["query"] for i in ids])
    sim = Simulator.from_dataset(vtgp)
    back = to_object_frame(
        batch["query_centre"].astype(np.float64),
        vtgp.pose[rows].astype(np.float64),
        sim.profile.camera.m_per_px,
    )[0]
    np.testing.assert_allclose(back, sim.config_com()[vtgp.config[rows]], atol=1e-5)


def test_the_centre_moves_with_the_image_under_flips_and_turns(vtgp) -> None:
    index = np.arange(vtgp.n_samples)
    plain, moved = centred(vtgp, index, augment=False), centred(vtgp, index, augment=True)
    ids = np.arange(len(plain))
    assert moved._flips[ids].any() and (moved._turns[ids] > 0).any()  # both were drawn

    def from_object(batch) -> np.ndarray:  # the centre's distance from the object's centroid
        region = 1.0 - batch["query_table"]
        ys, xs = np.mgrid[0:88, 0:88]
        total = region.sum((1, 2))
        cx, cy = (region * xs).sum((1, 2)) / total, (region * ys).sum((1, 2)) / total
        return np.hypot(batch["query_centre"][:, 0] - cx, batch["query_centre"][:, 1] - cy)

    a, b = from_object(plain.assemble(ids)), from_object(moved.assemble(ids))
    assert np.median(a) > 5.0  # the hidden weights move the mass well off the centroid
    np.testing.assert_allclose(b, a, atol=1e-3)


def test_a_keypoint_model_takes_the_centre_as_its_first_keypoint() -> None:
    model = build_tiny("agn-t-keypoints").eval()
    true_centre.give_true_centre(model, 88)
    batch = make_batch(b=2, touch_dim=54)
    centre = torch.tensor([[10.0, 70.0], [50.0, 20.0]])
    batch["query_centre"] = centre
    with torch.no_grad():
        out = model(batch)
    grid = 44  # the dense pathway's map
    torch.testing.assert_close(out["keypoints"][:, 0], pixels_to_keypoints(centre, grid, 88))
    del batch["query_centre"]  # without one, the learned keypoint
    with torch.no_grad():
        learned = model(batch)["keypoints"][:, 0]
    assert not torch.allclose(learned, out["keypoints"][:, 0])


def test_a_model_without_keypoints_is_refused(capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        true_centre.give_true_centre(build_tiny("agn-t"), 88)
    assert stop.value.code == 2
    assert "keypoint model" in capsys.readouterr().err
