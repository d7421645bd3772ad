"""The spatial soft-argmax of vtmodels.nets.keypoints against values computed by hand."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.test_models import make_batch
from vtdata.errors import VtError
from vtmodels.nets.keypoints import (
    MAX_KEYPOINTS,
    MAX_LINES,
    KeypointLines,
    KeypointOffsets,
    check_keypoints,
    region_centre,
)
from vtmodels.registry import build_tiny


def block_with_logits(logits: np.ndarray) -> tuple[KeypointOffsets, torch.Tensor]:
    """A block whose 1x1 convolution copies channel k of the features into logit map k, and the
    features that hold ``logits`` (n, H, W)."""
    n = logits.shape[0]
    block = KeypointOffsets(n, n)
    assert block.to_logits is not None
    with torch.no_grad():
        block.to_logits.weight.copy_(torch.eye(n)[:, :, None, None])
        assert block.to_logits.bias is not None
        block.to_logits.bias.zero_()
    return block, torch.tensor(logits, dtype=torch.float32)[None]


def test_keypoints_are_the_softmax_weighted_mean_of_cell_coordinates() -> None:
    rng = np.random.default_rng(0)
    h, w = 5, 7
    logits = rng.normal(0.0, 2.0, (3, h, w))
    block, features = block_with_logits(logits)
    points = block.points(features)[0].detach().numpy()  # (3, 2)
    xs = np.linspace(-1, 1, w)[None, :].repeat(h, 0)
    ys = np.linspace(-1, 1, h)[:, None].repeat(w, 1)
    for k in range(3):
        p = np.exp(logits[k] - logits[k].max())
        p /= p.sum()
        np.testing.assert_allclose(points[k], [(p * xs).sum(), (p * ys).sum()], atol=1e-6)


def test_a_peaked_logit_map_puts_the_keypoint_on_its_cell_and_offsets_are_from_it() -> None:
    logits = np.zeros((1, 5, 5))
    logits[0, 1, 4] = 60.0  # row 1, column 4: x = 1, y = -0.5
    block, features = block_with_logits(logits)
    np.testing.assert_allclose(
        block.points(features)[0, 0].detach().numpy(), [1.0, -0.5], atol=1e-6
    )
    offsets = block(features)[0].detach().numpy()  # (2, 5, 5): dx, then dy
    assert offsets.shape == (2, 5, 5)
    np.testing.assert_allclose(offsets[0, 3, 0], -1.0 - 1.0, atol=1e-6)  # column 0: x = -1
    np.testing.assert_allclose(offsets[1, 3, 0], 0.5 + 0.5, atol=1e-6)  # row 3: y = 0.5
    np.testing.assert_allclose(offsets[:, 1, 4], [0.0, 0.0], atol=1e-6)


def test_flipping_the_features_flips_the_keypoints_and_their_offsets() -> None:
    rng = np.random.default_rng(1)
    block, features = block_with_logits(rng.normal(0.0, 1.0, (2, 6, 6)))
    offsets = block(features)
    flipped = block(torch.flip(features, dims=[-1]))
    # a horizontal flip negates x offsets and mirrors them; y offsets are only mirrored
    torch.testing.assert_close(flipped[:, :2], -torch.flip(offsets[:, :2], dims=[-1]))
    torch.testing.assert_close(flipped[:, 2:], torch.flip(offsets[:, 2:], dims=[-1]))


def test_no_keypoints_give_no_channels_and_the_count_is_checked() -> None:
    block = KeypointOffsets(8, 0)
    assert block(torch.zeros(2, 8, 4, 4)).shape == (2, 0, 4, 4)
    check_keypoints(MAX_KEYPOINTS)
    with pytest.raises(VtError, match="keypoints"):
        check_keypoints(MAX_KEYPOINTS + 1)


def test_lines_are_the_dot_products_of_coefficients_and_offsets() -> None:
    rng = np.random.default_rng(2)
    block = KeypointLines(3, 2, 5)
    features = torch.tensor(rng.normal(0.0, 1.0, (1, 3, 4, 6)), dtype=torch.float32)
    offsets = torch.tensor(rng.normal(0.0, 1.0, (1, 4, 4, 6)), dtype=torch.float32)
    out = block(features, offsets).detach().numpy()[0]  # (3 + 5, 4, 6)
    assert block.to_coefficients is not None
    weight = block.to_coefficients.weight.detach().numpy()[:, :, 0, 0]  # (5·4, 3)
    assert block.to_coefficients.bias is not None
    bias = block.to_coefficients.bias.detach().numpy()
    f, o = features.numpy()[0], offsets.numpy()[0]
    np.testing.assert_allclose(out[:3], f)
    for i, j in ((0, 0), (2, 5), (3, 1)):  # a few cells by hand
        coef = (weight @ f[:, i, j] + bias).reshape(5, 4)
        np.testing.assert_allclose(out[3:, i, j], coef @ o[:, i, j], rtol=1e-5, atol=1e-6)


def test_lines_need_keypoints_and_the_dense_pathway() -> None:
    check_keypoints(4, 8, "dense")
    for n, lines, pathway in ((0, 8, "dense"), (4, 8, "spatial"), (4, MAX_LINES + 1, "dense")):
        with pytest.raises(VtError, match="keypoint_lines"):
            check_keypoints(n, lines, pathway)


def test_region_centre_is_the_non_table_pixels_centroid_in_cell_coordinates() -> None:
    table = np.ones((2, 88, 88), dtype=np.float32)
    table[0, 10:20, 30:50] = 0.0  # rows 10..19, columns 30..49: centroid (39.5, 14.5) px
    got = region_centre(torch.from_numpy(table), 44).numpy()
    # pixel p lies at cell (p + 0.5) 44 / 88 - 0.5, cell j at 2 j / 43 - 1
    want_x = 2 * ((39.5 + 0.5) / 2 - 0.5) / 43 - 1
    want_y = 2 * ((14.5 + 0.5) / 2 - 0.5) / 43 - 1
    np.testing.assert_allclose(got[0], [want_x, want_y], atol=1e-6)
    np.testing.assert_allclose(got[1], [0.0, 0.0])  # all table: the centre
    full = np.zeros((1, 88, 88), dtype=np.float32)  # no table at all: the image's centre
    np.testing.assert_allclose(
        region_centre(torch.from_numpy(full), 44).numpy(), [[0, 0]], atol=1e-6
    )


def test_keypoint_anchor_adds_the_squared_distance_of_keypoint_0_from_the_centre() -> None:
    model = build_tiny("agn-t", keypoints=2, keypoint_anchor=0.5)
    batch = make_batch(b=2, k=3, seed=7)
    with torch.no_grad():
        plain, _ = model.loss(batch)  # no query_table: no term
        table = np.ones((2, 88, 88), dtype=np.float32)
        table[0, 40:60, 10:30] = 0.0
        table[1, 0:8, 80:88] = 0.0
        batch["query_table"] = torch.from_numpy(table)
        loss, metrics = model.loss(batch)
        k0 = model(batch)["keypoints"][:, 0].numpy()  # (2, 2)
    centre = region_centre(batch["query_table"], 44).numpy()
    want = float(((k0 - centre) ** 2).sum(1).mean())
    assert metrics["keypoint_anchor"] == pytest.approx(want, rel=1e-5)
    assert float(loss) == pytest.approx(float(plain) + 0.5 * want, rel=1e-5)


def test_keypoint_anchor_needs_a_keypoint() -> None:
    with pytest.raises(VtError, match="keypoint_anchor"):
        build_tiny("agn-t", keypoint_anchor=1.0)
    with pytest.raises(VtError, match="keypoint_anchor"):
        build_tiny("agn-t", keypoints=1, keypoint_anchor=-1.0)
