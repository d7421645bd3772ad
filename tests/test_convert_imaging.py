"""Image geometry of the converters: point and angle scaling, OpenCV's area weights, and the
area preimage the raw writers use."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vtdata.convert.imaging import (
    Window,
    _area_weights,
    area_preimage,
    image_window,
    resize_area,
    sample_angle,
    sample_image,
    sample_points,
    scale_angle,
    scale_points,
)
from vtdata.errors import VtDataError


def test_scale_points_maps_pixel_centres_and_edges() -> None:
    # 320 px -> 88 px: pixel edges map to edges, so -0.5 -> -0.5 and 319.5 -> 87.5, and the
    # centre of pixel 0 (0.0) lands at 0.5 * 88 / 320 - 0.5.
    pts = np.array([[-0.5, -0.5], [319.5, 319.5], [0.0, 159.5]])
    got = scale_points(pts, (320, 320), (88, 88))
    want = np.array([[-0.5, -0.5], [87.5, 87.5], [0.5 * 88 / 320 - 0.5, 43.5]])
    np.testing.assert_allclose(got, want, atol=1e-12)
    # non-square: columns and rows scale apart (x by 88/640, y by 88/480)
    got = scale_points(np.array([[639.5, 0.0]]), (480, 640), (88, 88))
    np.testing.assert_allclose(got, [[87.5, 0.5 * 88 / 480 - 0.5]], atol=1e-12)


def test_scale_angle_unchanged_when_isotropic_and_follows_the_stretch() -> None:
    a = np.array([0.0, 0.3, -2.0])
    np.testing.assert_array_equal(scale_angle(a, (320, 320), (88, 88)), a)
    # 45 degrees in a 640x480 image resized to a square: x shrinks more (88/640 vs 88/480)
    got = scale_angle(np.array([np.pi / 4]), (480, 640), (88, 88))
    want = np.arctan2(88 / 480, 88 / 640)
    np.testing.assert_allclose(got, [want])
    assert got[0] > np.pi / 4  # the direction turns towards the less shrunk axis


def test_area_weights_are_what_cv2_computes() -> None:
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 255, (320, 256)).astype(np.float32)
    dr = _area_weights(320, 88)
    dc = _area_weights(256, 88)
    np.testing.assert_allclose(dr.sum(axis=1), 1.0, atol=1e-6)
    ours = dr @ x.astype(np.float64) @ dc.T
    theirs = cv2.resize(x, (88, 88), interpolation=cv2.INTER_AREA)
    np.testing.assert_allclose(ours, theirs, atol=1e-3)
    # integer factor: each output is the plain mean of its 4x4 block
    block = _area_weights(352, 88)
    np.testing.assert_allclose(block[3, 12:16], 0.25)
    assert block[3].sum() == pytest.approx(1.0) and np.count_nonzero(block[3]) == 4


def test_resize_area_matches_block_means_by_hand() -> None:
    img = np.zeros((176, 176, 3), dtype=np.uint8)
    img[0, 0] = (4, 8, 12)  # one pixel of the top-left 2x2 block
    img[2:4, 2:4] = 200  # a whole block
    small = resize_area(img, (88, 88))
    assert small.shape == (88, 88, 3)
    np.testing.assert_array_equal(small[0, 0], (1, 2, 3))
    np.testing.assert_array_equal(small[1, 1], (200, 200, 200))
    assert int(small.sum()) == 1 + 2 + 3 + 600


@pytest.mark.parametrize("size", [320, 480, 88 * 4])
def test_area_preimage_round_trips_exactly_without_clipping(size: int) -> None:
    rng = np.random.default_rng(size)
    # a smooth image with a soft edge, values kept away from 0 and 255
    yy, xx = np.mgrid[0:88, 0:88]
    base = 128 + 60 * np.sin(xx / 9.0) * np.cos(yy / 13.0)
    img = np.clip(base[..., None] + rng.normal(0, 4, (88, 88, 3)), 30, 225).astype(np.uint8)
    up = area_preimage(img, (size, size))
    assert up.shape == (size, size, 3) and up.dtype == np.uint8
    back = cv2.resize(up, (88, 88), interpolation=cv2.INTER_AREA)
    np.testing.assert_array_equal(back, img)


def test_area_preimage_error_only_where_it_clips() -> None:
    # black and white neighbours cannot both come back: the shared border pixel would have to
    # be 0 and 255 at once; the error stays at those pixels
    img = np.full((88, 88, 3), 128, dtype=np.uint8)
    img[:, 40:44] = 255
    img[:, 44:48] = 0
    up = area_preimage(img, (320, 320))
    back = cv2.resize(up, (88, 88), interpolation=cv2.INTER_AREA)
    err = np.abs(back.astype(int) - img)
    assert err[:, :38].max() == 0 and err[:, 50:].max() == 0
    assert err.max() > 0  # the hard edge itself cannot be exact


def test_area_preimage_refuses_downscaling() -> None:
    with pytest.raises(ValueError, match="upscales only"):
        area_preimage(np.zeros((88, 88, 3), np.uint8), (40, 40))


def test_image_rule_on_a_portrait_frame_by_hand() -> None:
    # 240 wide, 320 high: the centred square is rows 40..279
    crop = image_window(240, 320)
    assert crop == Window(0, 40, 240, 240)
    assert image_window(240, 320, "stretch") == Window(0, 0, 240, 320)
    got = sample_points(np.array([10.0, 50.0]), crop, 88)
    np.testing.assert_allclose(got, [10.5 * 88 / 240 - 0.5, 10.5 * 88 / 240 - 0.5])
    got = sample_points(np.array([10.0, 50.0]), Window(0, 0, 240, 320), 88)
    np.testing.assert_allclose(got, [10.5 * 88 / 240 - 0.5, 50.5 * 88 / 320 - 0.5])
    assert float(sample_angle(0.7, crop, 88)) == pytest.approx(0.7)
    assert not crop.contains(10.0, 39.0) and crop.contains(10.0, 39.5)
    img = np.zeros((320, 240, 3), np.uint8)
    img[40:280] = 77
    np.testing.assert_array_equal(sample_image(img, crop, 88), 77)
    with pytest.raises(ValueError, match="exceeds the 240x320 px frame"):
        sample_image(img, Window(10, 40, 240, 240), 88)
    with pytest.raises(VtDataError, match="expected crop or stretch"):
        image_window(240, 320, "pad")
