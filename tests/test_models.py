"""Every registered affordance model at its tiny size: forward, backward, loss, edge cases."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator

import numpy as np
import pytest
import torch
from sklearn.metrics import roc_auc_score

from vtdata.errors import VtError
from vtdata.schema import AFFORDANCES, MASK_RADIUS_PX
from vtdata.store import disk_masks
from vtmodels.nets.agn import (
    AGN,
    AGNConfig,
    group_means,
    reduce_channels_by_interpolation,
)
from vtmodels.nets.map_loss import pixel_auroc, value_at_points
from vtmodels.registry import (
    MODELS,
    AffordanceModel,
    build_model,
    build_tiny,
    canonical_name,
    config_from_dict,
    config_to_dict,
    model_entry,
)


@pytest.fixture(autouse=True)
def one_torch_thread() -> Iterator[None]:
    """Tiny networks gain nothing from a second thread, and on the shared 2-core machine a
    second OpenMP thread mostly spin-waits; restored after each test."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def make_batch(
    b: int = 3, k: int = 5, touch_dim: int = 54, seed: int = 0, support_label=None
) -> dict[str, torch.Tensor]:
    """A synthetic batch in the Batch layout of the contract (dtypes, shapes, value ranges):
    support images carry their location disk in green (success) or red (failure)."""
    rng = np.random.default_rng(seed)
    points = rng.uniform(6, 82, (b, k, 2)).astype(np.float32)
    masks = disk_masks(points.reshape(-1, 2), (88, 88)).reshape(b, k, 88, 88)
    labels = (
        rng.integers(0, 2, (b, k)).astype(np.float32)
        if support_label is None
        else np.broadcast_to(np.float32(support_label), (b, k)).copy()
    )
    images = rng.uniform(0, 1, (b, k, 3, 88, 88)).astype(np.float32)
    colour = np.where(labels[..., None] > 0, [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]).astype(np.float32)
    images = np.where(masks[:, :, None] > 0, colour[..., None, None], images)
    return {
        "query_image": torch.from_numpy(rng.uniform(0, 1, (b, 3, 88, 88)).astype(np.float32)),
        "query_point": torch.from_numpy(rng.uniform(0, 87, (b, 2)).astype(np.float32)),
        "query_angle": torch.zeros(b),  # a grasp's closing axis along x
        "affordance": torch.from_numpy(np.eye(4, dtype=np.float32)[rng.integers(0, 4, b)]),
        "label": torch.from_numpy(rng.integers(0, 2, b).astype(np.float32)),
        "support_image": torch.from_numpy(images),
        "support_mask": torch.from_numpy(masks.astype(np.float32)),
        "support_touch": torch.from_numpy(rng.normal(0, 1, (b, k, touch_dim)).astype(np.float32)),
        "support_label": torch.from_numpy(labels),
        "support_angle": torch.from_numpy(rng.uniform(-np.pi, np.pi, (b, k)).astype(np.float32)),
        "support_point": torch.from_numpy(points),
        "support_labels": torch.from_numpy(
            np.where(np.arange(4) == 2, labels[..., None], 0).astype(np.float32)
        ),  # every support a push: cw as its label says, the others failed
        "support_valid": torch.ones(b, k),
        "query_object": torch.from_numpy(_blob((b,), rng)),
        "support_object": torch.from_numpy(_blob((b, k), rng)),
    }


def _blob(shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """Object masks float32 [*shape, 88, 88]: a rectangle at a random place."""
    out = np.zeros((*shape, 88, 88), np.float32)
    for i in np.ndindex(*shape):
        x, y = rng.integers(20, 50, 2)
        w, h = rng.integers(10, 30, 2)
        out[(*i, slice(y, y + h), slice(x, x + w))] = 1.0
    return out


def tiny_batch_for(model: AffordanceModel, **kw) -> dict[str, torch.Tensor]:
    return make_batch(touch_dim=model.config.touch_dim, **kw)


@pytest.mark.parametrize("name", list(MODELS))
def test_every_model_forward_backward(name: str) -> None:
    model = build_tiny(name)
    batch = tiny_batch_for(model)
    out = model(batch)
    m = out["map"].detach()
    assert m.shape == (3, 1, 88, 88) and m.dtype == torch.float32
    assert float(m.min()) >= 0.0 and float(m.max()) <= 1.0
    if isinstance(model, AGN):
        att = out["attention"].detach()
        assert att.shape == (3, 5, 88, 88)
        assert 0.0 <= float(att.min()) <= float(att.max()) <= 1.0
    loss, metrics = model.loss(batch)
    assert loss.ndim == 0 and math.isfinite(loss.item())
    assert metrics["loss"] == pytest.approx(loss.item())
    loss.backward()
    for pname, p in model.named_parameters():
        assert p.grad is not None, f"{name}: {pname} got no gradient"
        assert torch.isfinite(p.grad).all(), f"{name}: {pname} has a non-finite gradient"
        assert float(p.grad.abs().sum()) > 0, f"{name}: {pname} has an all-zero gradient"


@pytest.mark.parametrize("name", list(MODELS))
@pytest.mark.parametrize("support_label", [0.0, 1.0])
def test_no_positive_or_no_negative_support_gives_no_nan(name: str, support_label: float) -> None:
    model = build_tiny(name)
    batch = tiny_batch_for(model, support_label=support_label)
    loss, _ = model.loss(batch)
    loss.backward()
    assert math.isfinite(loss.item())
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)


def test_group_means_by_hand() -> None:
    z = torch.tensor([[[1.0, 2.0], [3.0, 4.0], [5.0, 9.0]], [[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]])
    lab = torch.tensor([[1.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    pos, neg = group_means(z, lab)
    assert torch.equal(pos, torch.tensor([[3.0, 5.5], [0.0, 0.0]]))  # empty group -> zeros
    assert torch.equal(neg, torch.tensor([[3.0, 4.0], [2.0, 2.0]]))


def test_value_at_points_is_the_nearest_pixel() -> None:
    maps = torch.arange(2 * 88 * 88, dtype=torch.float32).reshape(2, 1, 88, 88)
    pts = torch.tensor([[10.4, 20.6], [-3.0, 100.0]])  # x = column, y = row; clamped
    v = value_at_points(maps, pts)
    assert v.tolist() == [21 * 88 + 10, 88 * 88 + 87 * 88 + 0]


def test_literal_channel_interpolation_keeps_every_third_channel() -> None:
    x = torch.randn(2, 192, 11, 11)
    y = reduce_channels_by_interpolation(x, 64)
    assert torch.allclose(y, x[:, 1::3], atol=1e-6)


def test_loss_matches_an_independent_computation() -> None:
    model = build_tiny("agn-t", attention_weight=0.7, consistency_weight=0.0)  # eq. 1 alone
    batch = make_batch(b=2, k=3, seed=4)
    with torch.no_grad():
        out = model(batch)
        loss, metrics = model.loss(batch)
    m = out["map"][:, 0].double().numpy()
    pts = batch["query_point"].numpy()
    t = batch["label"].numpy()
    bce = 0.0
    for i in range(2):
        p = m[i, int(np.floor(pts[i, 1] + 0.5)), int(np.floor(pts[i, 0] + 0.5))]
        bce -= t[i] * np.log(p) + (1 - t[i]) * np.log(1 - p)
    bce /= 2
    a = out["attention"].double().numpy()
    y = batch["support_mask"].double().numpy()
    mse = ((a - y) ** 2).sum(axis=(2, 3)) / (88 * 88)  # (B, K): (1/N) sum_j
    expected = bce + 0.7 * mse.sum(axis=1).mean()
    assert float(loss) == pytest.approx(expected, rel=1e-5)
    assert metrics["bce"] == pytest.approx(bce, rel=1e-5)
    with torch.no_grad():  # the supports' consistency term adds its weight times itself
        checked = build_tiny("agn-t", attention_weight=0.7, consistency_weight=0.3)
        out = checked(batch)
        loss, metrics = checked.loss(batch)
    term = float(out["support_consistency"])
    assert metrics["support_consistency"] == pytest.approx(term, rel=1e-6)
    assert float(loss) == pytest.approx(
        metrics["bce"] + 0.7 * metrics["attention_mse"] + 0.3 * term
    )


@pytest.mark.parametrize("name", ["agn-t", "baseline"])
def test_table_term_matches_an_independent_computation(name: str) -> None:
    """With ``table_weight`` w the loss gains w times the mean of -log(1 - M) over the batch's
    table pixels; without ``query_table`` in the batch, or at w = 0, it is the paper's loss."""
    model = build_tiny(name, table_weight=0.4)
    batch = make_batch(b=2, k=3, seed=5, touch_dim=model.config.touch_dim)
    with torch.no_grad():
        plain, _ = model.loss(batch)
        table = np.zeros((2, 88, 88), dtype=np.float32)
        table[0, :10] = 1.0  # the first ten rows of one image, a column of the other
        table[1, :, 80:] = 1.0
        batch["query_table"] = torch.from_numpy(table)
        loss, metrics = model.loss(batch)
        m = model(batch)["map"][:, 0].double().numpy()
    expected = -np.log(1 - m[table > 0]).mean()
    assert metrics["table_bce"] == pytest.approx(expected, rel=1e-4)
    assert float(loss) == pytest.approx(float(plain) + 0.4 * expected, rel=1e-4)
    with torch.no_grad():
        assert float(build_tiny(name).loss(batch)[0]) == pytest.approx(float(plain), rel=1e-6)


def test_label_all_maps_reads_every_decided_map_at_the_point() -> None:
    """With ``label_all_maps`` the BCE is the mean over the (episode, map) pairs the query's
    outcome decides, each map read at the query's point; without ``query_labels`` in the batch,
    or without the field, it is eq. 1's BCE of the queried map alone."""
    model = build_tiny("agn-t", label_all_maps=True)
    batch = make_batch(b=3, k=3, seed=6)
    with torch.no_grad():
        plain, plain_metrics = model.loss(batch)
        labels = np.array([[1, -1, -1, -1], [-1, 0, 1, 0], [-1, 1, 0, 0]], dtype=np.float32)
        batch["query_labels"] = torch.from_numpy(labels)
        loss, metrics = model.loss(batch)
        maps = torch.sigmoid(model(batch)["logits"]).double().numpy()  # (B, 4, 88, 88)
    pts = batch["query_point"].numpy()
    terms = []
    for i in range(3):
        row, col = int(np.floor(pts[i, 1] + 0.5)), int(np.floor(pts[i, 0] + 0.5))
        for j in range(4):
            if labels[i, j] >= 0:
                p = maps[i, j, row, col]
                terms.append(-(labels[i, j] * np.log(p) + (1 - labels[i, j]) * np.log(1 - p)))
    assert len(terms) == 7
    assert metrics["bce"] == pytest.approx(float(np.mean(terms)), rel=1e-5)
    assert float(loss) - metrics["bce"] == pytest.approx(
        float(plain) - plain_metrics["bce"], rel=1e-5
    )  # the attention term is unchanged
    with torch.no_grad():
        eq1 = build_tiny("agn-t").loss(batch)[1]["bce"]
    assert eq1 == pytest.approx(plain_metrics["bce"], rel=1e-6)


def test_masks_in_the_batch_factory_are_the_papers_disks() -> None:
    b = make_batch(b=1, k=1)
    area = float(b["support_mask"].sum())
    assert abs(area - math.pi * MASK_RADIUS_PX**2) < 8  # 81 px for radius 5


def test_full_size_models_have_the_papers_shapes() -> None:
    model = build_model("agn-t")
    assert isinstance(model, AGN)
    fc = model.query_fc  # the fc per cell: a 1x1 convolution 64 -> 64
    assert isinstance(fc, torch.nn.Conv2d) and fc.weight.shape == (64, 64, 1, 1)
    tiled = build_model("agn-t-tiled").query_fc  # the literal fc over the flattened map
    assert isinstance(tiled, torch.nn.Linear) and tiled.weight.shape == (64, 64 * 11 * 11)
    assert model.touch_mlp is not None and model.touch_mlp[0].in_features == 54
    assert model.affordance_mlp[0].in_features == len(AFFORDANCES)
    query = model.query_cnn(torch.zeros(1, 3, 88, 88))  # the dense pathway: 64 x 44 x 44
    assert query.shape == (1, 64, 44, 44)
    assert not [m for m in model.modules() if isinstance(m, torch.nn.ConvTranspose2d)]
    spatial = build_model("agn-t-spatial")
    assert spatial.query_cnn(torch.zeros(1, 3, 88, 88)).shape == (1, 64, 11, 11)
    convt = [m for m in spatial.usb.modules() if isinstance(m, torch.nn.ConvTranspose2d)]
    assert [(c.kernel_size, c.stride, c.padding, c.output_padding) for c in convt] == [
        ((6, 6), (2, 2), (2, 2), (0, 0))
    ] * 3
    k5 = build_model("agn-t-k5")
    convt = [m for m in k5.modules() if isinstance(m, torch.nn.ConvTranspose2d)]
    assert {(c.kernel_size, c.output_padding) for c in convt} == {((5, 5), (1, 1))}


def test_bf16_autocast_keeps_outputs_and_loss_in_fp32() -> None:
    model = build_tiny("agn-t").to(memory_format=torch.channels_last)
    batch = make_batch()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = model(batch)
        loss, _ = model.loss(batch)
    assert out["map"].dtype == torch.float32 and loss.dtype == torch.float32
    assert math.isfinite(loss.item())


def test_same_seed_same_weights_other_seed_other_weights() -> None:
    a, b, c = build_tiny("agn", seed=3), build_tiny("agn", seed=3), build_tiny("agn", seed=4)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[key], sb[key]) for key in sa)
    assert not torch.equal(sa["query_fc.weight"], sc["query_fc.weight"])


def test_registry_names_and_errors() -> None:
    for name in ("baseline", "agn", "agn-t", "agn-tactile", "agn-vision"):
        assert name in MODELS
    assert {MODELS[n][1].modality for n in ("agn", "agn-t", "agn-tactile", "agn-vision")} == {
        "ft",
        "ft+tactile",
        "tactile",
        "none",
    }
    with pytest.raises(VtError, match=r"unknown model 'agn-x'.*agn-t"):
        model_entry("agn-x")
    with pytest.raises(VtError, match="no field colour"):
        build_model("agn", colour=1)
    with pytest.raises(VtError, match="upsample_kernel 4"):
        AGNConfig(upsample_kernel=4)
    with pytest.raises(VtError, match="modality"):
        build_model("agn", modality="sound")
    agn = MODELS["agn"][1]
    assert isinstance(agn, AGNConfig)
    assert canonical_name("agn", dataclasses.replace(agn, modality="ft+tactile")) == "agn-t"
    assert canonical_name("agn", AGNConfig(modality="ft+tactile")) == "agn-t-peb"
    assert canonical_name("agn", dataclasses.replace(agn, attention_weight=2.0)) == "agn"


@pytest.mark.parametrize("name", list(MODELS))
def test_config_round_trips_through_json_values(name: str) -> None:
    _, config = model_entry(name)
    back = config_from_dict(name, config_to_dict(config.tiny()))
    assert back == config.tiny()
    with pytest.raises(VtError, match="no field"):
        config_from_dict(name, {**config_to_dict(config), "extra": 1})


def test_cnn_pools_before_relu_exactly_like_relu_before_pool() -> None:
    cnn = build_tiny("agn").support_cnn  # the paper's CNN (the query's is dense)
    convs = [m for m in cnn.modules() if isinstance(m, torch.nn.Conv2d)]
    x = torch.from_numpy(np.random.default_rng(0).uniform(0, 1, (4, 3, 88, 88)).astype(np.float32))
    weights = torch.linspace(-1, 1, 4 * 16 * 11 * 11).reshape(4, 16, 11, 11)

    def grads(out: torch.Tensor) -> list[torch.Tensor]:
        cnn.zero_grad()
        (out * weights).sum().backward()
        return [c.weight.grad.clone() for c in convs]  # type: ignore[union-attr]

    def paper_order(x: torch.Tensor) -> torch.Tensor:  # conv, ReLU, max pooling
        for conv in convs:
            x = torch.max_pool2d(torch.relu(conv(x)), 2)
        return x

    assert torch.equal(cnn(x), paper_order(x))
    assert all(torch.equal(a, b) for a, b in zip(grads(cnn(x)), grads(paper_order(x)), strict=True))


@pytest.mark.parametrize("name", ["baseline", "agn", "agn-t"])
def test_tiled_maps_repeat_with_the_upsampling_stride_and_spatial_maps_do_not(name: str) -> None:
    """With a tiled query every USB input cell is the same vector, so away from the borders the
    map repeats every 8 px exactly; the dense and spatial query maps break that on any input."""
    variants = ((name, False), (f"{name}-spatial", False), (f"{name}-tiled", True))
    for model_name, periodic in variants:
        model = build_tiny(model_name)
        with torch.no_grad():
            m = model(make_batch(b=2, seed=5, touch_dim=model.config.touch_dim))["logit"][:, 0]
        inner, shifted = m[:, 24:56, 24:56], m[:, 32:64, 32:64]
        assert torch.equal(inner, shifted) is periodic, model_name


def test_dense_query_features_shift_with_the_image_in_2_px_steps() -> None:
    """Shifting the image by 2 px shifts the dense query CNN's features by one 44-grid cell,
    exactly, away from the borders (a large image, so that an interior exists beyond the
    receptive field); the paper's CNN, with 8 px cells, has no such shift for 2 px."""
    rng = np.random.default_rng(7)
    x = torch.from_numpy(rng.uniform(0, 1, (1, 3, 256, 256)).astype(np.float32))
    shifted = torch.roll(x, (2, 2), (2, 3))
    with torch.no_grad():
        dense = build_tiny("agn-t").query_cnn
        a, b = dense(x)[..., 40:88, 40:88], dense(shifted)[..., 41:89, 41:89]
        assert torch.allclose(a, b, atol=1e-5, rtol=0)
        paper = build_tiny("agn-t-spatial").query_cnn
        c, d = paper(x)[..., 10:22, 10:22], paper(shifted)[..., 10:22, 10:22]
        assert not torch.allclose(c, d, atol=1e-2, rtol=0)
        assert (a.abs().max() > 0.1) and (c.abs().max() > 0.1)  # not an all-zero comparison


def test_affordance_heads_read_the_queried_affordances_map() -> None:
    """With ``affordance_heads`` the USB draws one map per affordance and the output is the
    queried one's: the same logits as the head's channel, for every affordance of a batch."""
    model = build_tiny("agn-peb", affordance_heads=True).eval()
    batch = tiny_batch_for(model, b=4, seed=2)
    batch["affordance"] = torch.eye(4)
    with torch.no_grad():
        got = model(batch)["logit"]
        heads: dict[str, torch.Tensor] = {}
        model.usb.register_forward_hook(lambda m, i, o: heads.update(out=o))
        model(batch)
    assert heads["out"].shape == (4, 4, 88, 88)
    for a in range(4):
        assert torch.equal(got[a, 0], heads["out"][a, a].float())
    registered = build_tiny("agn").eval()  # its maps add the push head and the rule's term
    with torch.no_grad():
        out = registered(batch)
    for a in range(4):
        assert torch.equal(out["logit"][a, 0], out["logits"][a, a])


def test_pixel_auroc_is_sklearns_with_ties() -> None:
    rng = np.random.default_rng(3)
    labels = rng.random((2, 3, 88, 88)) < 0.02
    scores = np.round(rng.random(labels.shape) + 0.3 * labels, 2)  # rounded: many ties
    got = pixel_auroc(torch.from_numpy(scores).float(), torch.from_numpy(labels).float())
    want = roc_auc_score(labels.ravel(), np.float32(scores).ravel())
    assert got == pytest.approx(want, abs=1e-12)
    assert math.isnan(pixel_auroc(torch.ones(4), torch.zeros(4)))


def test_attention_auroc_is_reported_in_eval_mode_only() -> None:
    model = build_tiny("agn-t")
    batch = make_batch()
    _, train_metrics = model.loss(batch)
    model.eval()
    with torch.no_grad():
        out = model(batch)
        _, eval_metrics = model.loss_from_outputs(out, batch)
    assert "attention_auroc" not in train_metrics
    assert eval_metrics["attention_auroc"] == pixel_auroc(out["attention"], batch["support_mask"])


@pytest.mark.parametrize("name", ["baseline-spatial", "agn-t-spatial"])
@pytest.mark.parametrize("context", [0, 3])
def test_context_convolutions_let_the_far_corner_of_the_query_reach_the_map(
    name: str, context: int
) -> None:
    """Without ``context`` a query pixel reaches the map only within the CNN and USB's receptive
    field (well under the 88 px image); three dilated 3x3 convolutions on the 11 x 11 map let the
    top-left 8 x 8 px of the query image change the map at the bottom-right corner."""
    model = build_tiny(name, context=context).eval()
    batch = tiny_batch_for(model, b=1, seed=4)
    changed = {k: v.clone() for k, v in batch.items()}
    changed["query_image"][:, :, :8, :8] = 1.0 - changed["query_image"][:, :, :8, :8]
    with torch.no_grad():
        a, b = model(batch)["logit"][0, 0], model(changed)["logit"][0, 0]
    assert not torch.equal(a[:8, :8], b[:8, :8])  # the near corner moves either way
    assert torch.equal(a[-8:, -8:], b[-8:, -8:]) is (context == 0)


def test_context_is_checked() -> None:
    with pytest.raises(VtError, match="context 4"):
        AGNConfig(context=4)
