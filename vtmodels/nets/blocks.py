"""The building blocks of the affordance networks (:mod:`vtmodels.nets.agn`,
:mod:`vtmodels.nets.baseline`): the image CNNs, the map heads, the channel attention module, the
group means and the initialisation. Each block's docstring gives its shapes;
:mod:`vtmodels.nets.agn` says which paper section each one implements and where the paper is
silent.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from vtdata.errors import VtError
from vtdata.schema import IMAGE_SIZE

FEATURE_GRID = IMAGE_SIZE // 8  # 88 -> 44 -> 22 -> 11 after three 2x2 max poolings
QUERY_PATHWAYS = ("spatial", "tiled", "dense")
NORMS = ("none", "batch")
MAX_CONTEXT = 3  # dilations 1, 2, 4 already span the 11 x 11 grid


class ImageCNN(nn.Module):
    """Three 5x5 convolutions (stride 1, padding 2), each with ReLU and 2x2 max pooling.

    (N, 3, 88, 88) -> (N, c1, 44, 44) -> (N, c2, 22, 22) -> (N, feature_dim, 11, 11).
    The ReLU is applied after the pooling: ReLU and max pooling commute (``relu`` is monotone,
    ties resolve to the same first maximum), so values and gradients are those of conv -> ReLU
    -> pool, with the ReLU and its backward on a quarter of the pixels (memory-bound work that
    dominates a bf16 step).

    With ``norm="batch"`` a BatchNorm2d sits between the pooling and the ReLU (on the pooled
    quarter of the pixels): conv -> pool -> BN -> ReLU.
    """

    def __init__(
        self, conv_channels: tuple[int, int], feature_dim: int, norm: str = "none"
    ) -> None:
        super().__init__()
        c1, c2 = conv_channels
        layers: list[nn.Module] = []
        for c_in, c_out in ((3, c1), (c1, c2), (c2, feature_dim)):
            layers += [nn.Conv2d(c_in, c_out, 5, stride=1, padding=2), nn.MaxPool2d(2)]
            layers += [*normalisation(norm, c_out), nn.ReLU()]
        self.layers = nn.Sequential(*layers)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.layers(image)


class DenseCNN(nn.Module):
    """The query CNN with one pooling: a 5x5 convolution and 2x2 max pooling (88 -> 44), then
    four convolutions at 44 x 44 with dilations 1, 2, 4, 8 (5x5, 5x5, 3x3, 3x3), so a pixel's
    features see about 40 px to each side and shift with the image in steps of 2 px.
    (N, 3, 88, 88) -> (N, feature_dim, 44, 44)."""

    def __init__(
        self, conv_channels: tuple[int, int], feature_dim: int, norm: str = "none"
    ) -> None:
        super().__init__()
        c1, c2 = conv_channels
        d = feature_dim
        layers: list[nn.Module] = [nn.Conv2d(3, c1, 5, padding=2), nn.MaxPool2d(2)]
        layers += [*normalisation(norm, c1), nn.ReLU()]
        for c_in, c_out, k, dil in ((c1, c2, 5, 1), (c2, d, 5, 2), (d, d, 3, 4), (d, d, 3, 8)):
            layers += [nn.Conv2d(c_in, c_out, k, padding=dil * (k // 2), dilation=dil)]
            layers += [*normalisation(norm, c_out), nn.ReLU()]
        self.layers = nn.Sequential(*layers)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.layers(image)


class DenseHead(nn.Module):
    """44 x 44 features -> relu(conv1x1) to half the channels -> conv1x1 -> bilinear, 88 x 88."""

    def __init__(self, channels: int, norm: str, maps: int, extra: int = 0) -> None:
        super().__init__()
        self.layers = nn.Sequential(
            *dense_per_cell(channels + extra, channels // 2, norm),
            nn.Conv2d(channels // 2, maps, 1),
        )

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        logits = self.layers(features)
        size = (IMAGE_SIZE, IMAGE_SIZE)
        return F.interpolate(logits, size=size, mode="bilinear", align_corners=False)


def dense(n_in: int, n_out: int) -> nn.Sequential:
    """One hidden layer: ``relu(W x + b)``."""
    return nn.Sequential(nn.Linear(n_in, n_out), nn.ReLU())


def normalisation(norm: str, channels: int) -> list[nn.Module]:
    """The normalisation layer after a convolution: none (``[]``) or ``[BatchNorm2d]``."""
    if norm not in NORMS:
        raise VtError(f"norm {norm!r} is not one of {', '.join(NORMS)}")
    return [nn.BatchNorm2d(channels)] if norm == "batch" else []


def dense_per_cell(n_in: int, n_out: int, norm: str = "none") -> nn.Sequential:
    """:func:`dense` applied at every cell of a map: ``relu(conv1x1(x))`` (a BatchNorm2d before
    the ReLU with ``norm="batch"``), (B, n_in, H, W) -> (B, n_out, H, W)."""
    return nn.Sequential(nn.Conv2d(n_in, n_out, 1), *normalisation(norm, n_out), nn.ReLU())


def check_context(n: int) -> None:
    if not 0 <= n <= MAX_CONTEXT:
        raise VtError(f"context {n}: expected 0 to {MAX_CONTEXT} dilated convolutions")


class ContextBlock(nn.Module):
    """``n`` residual 3x3 convolutions on the fused map (11 or 44 px grid), dilations 1, 2, 4,
    ...: ``x <- relu(x + BN(conv(x)))`` (no BN with ``norm="none"``), channels and size kept.

    Each widens the receptive field by ``dilation`` cells (8 px) on every side. A query pixel in
    the image's corner changes the map up to 43 px away without them, 67 px with two and across
    the whole 88 x 88 image with three (``tests/test_models.py``; see the module docstring).
    """

    def __init__(self, channels: int, n: int, norm: str = "none") -> None:
        super().__init__()
        check_context(n)
        self.layers = nn.ModuleList(
            nn.Sequential(
                nn.Conv2d(channels, channels, 3, padding=2**i, dilation=2**i),
                *normalisation(norm, channels),
            )
            for i in range(n)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self.layers:
            x = F.relu(x + layer(x))
        return x


def check_query_pathway(pathway: str) -> None:
    if pathway not in QUERY_PATHWAYS:
        raise VtError(f"query_pathway {pathway!r} is not one of {', '.join(QUERY_PATHWAYS)}")


class TiledQueryFC(nn.Linear):
    """The CQB's fc read literally: one vector from the whole map, tiled back over the grid.

    (B, C, 11, 11) --flatten--> (B, C·121) --Linear--> (B, C) --tile--> (B, C, 11, 11), every
    cell the same vector.
    """

    def __init__(self, channels: int) -> None:
        super().__init__(channels * FEATURE_GRID * FEATURE_GRID, channels)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return tile(super().forward(features.flatten(1)), features.shape[-1])


def query_fc(pathway: str, channels: int) -> nn.Module:
    """The CQB's fc for ``pathway``: ``dense`` and ``spatial``, a 1x1 convolution (the fc's
    per-cell form, (B, C, g, g) -> (B, C, g, g)); ``tiled``, :class:`TiledQueryFC`."""
    check_query_pathway(pathway)
    if pathway == "tiled":
        return TiledQueryFC(channels)
    return nn.Conv2d(channels, channels, 1)


def query_blocks(
    pathway: str,
    conv_channels: tuple[int, int],
    d: int,
    norm: str,
    kernel: int,
    maps: int,
    extra: int = 0,
) -> tuple[nn.Module, nn.Module, nn.Module]:
    """Query CNN, CQB fc and map head: DenseCNN + DenseHead if dense, else ImageCNN + the USB."""
    fc = query_fc(pathway, d)
    if pathway == "dense":
        return DenseCNN(conv_channels, d, norm), fc, DenseHead(d, norm, maps, extra)
    return ImageCNN(conv_channels, d, norm), fc, UpSamplingBlock(d, kernel, norm, maps)


class ChannelAttention(nn.Module):
    """Squeeze-and-excitation channel weights, then a spatial attention map (see module docs).

    ``w = sigmoid(W2 relu(W1 mean_hw(F)))``, ``G = F * w``, ``a = conv1x1(G)``, output
    ``G * sigmoid(a)``. Returns the output (N, C, 11, 11) and the logits ``a`` (N, 1, 11, 11).
    """

    def __init__(self, channels: int, reduction: int) -> None:
        super().__init__()
        self.squeeze = nn.Sequential(
            nn.Linear(channels, channels // reduction),
            nn.ReLU(),
            nn.Linear(channels // reduction, channels),
            nn.Sigmoid(),
        )
        self.to_map = nn.Conv2d(channels, 1, 1)

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        weights = self.squeeze(features.mean(dim=(2, 3)))  # (N, C)
        gated = features * weights[:, :, None, None]  # (N, C, 11, 11)
        logits = self.to_map(gated)  # (N, 1, 11, 11)
        return gated * torch.sigmoid(logits), logits


class UpSamplingBlock(nn.Module):
    """USB: three groups of ConvTranspose (stride 2, padding 2, channels kept, size doubled) and a
    conv; the first two convs are 3x3 and halve the channels, the last is 1x1 to ``maps`` channels.

    (B, C, 11, 11) -> (B, C/2, 22, 22) -> (B, C/4, 44, 44) -> (B, maps, 88, 88) logits (no
    sigmoid).
    With ``norm="batch"`` every layer but the last 1x1 conv is followed by a BatchNorm2d before
    its ReLU.
    """

    def __init__(self, channels: int, kernel: int, norm: str = "none", maps: int = 1) -> None:
        super().__init__()
        output_padding = 6 - kernel  # out = 2 * in - 6 + kernel + output_padding

        def up(c: int) -> list[nn.Module]:
            convt = nn.ConvTranspose2d(c, c, kernel, 2, 2, output_padding)
            return [convt, *normalisation(norm, c), nn.ReLU()]

        def halve(c: int) -> list[nn.Module]:
            return [nn.Conv2d(c, c // 2, 3, 1, 1), *normalisation(norm, c // 2), nn.ReLU()]

        c = channels
        self.layers = nn.Sequential(
            *up(c), *halve(c),  # (B, C/2, 22, 22)
            *up(c // 2), *halve(c // 2),  # (B, C/4, 44, 44)
            *up(c // 4), nn.Conv2d(c // 4, maps, 1, 1, 0),  # (B, maps, 88, 88)
        )  # fmt: skip

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.layers(features)


def tile(vector: torch.Tensor, size: int = FEATURE_GRID) -> torch.Tensor:
    """Repeat (B, C) over height and width: (B, C, size, size)."""
    return vector[:, :, None, None].expand(-1, -1, size, size)


def group_means(
    vectors: torch.Tensor, labels: torch.Tensor, valid: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean of the positive and of the negative supports' vectors, (B, K, C) -> 2 x (B, C).

    ``pos = sum_i v_i l_i z_i / max(1, sum_i v_i l_i)``, ``neg`` likewise with ``1 - l_i``, ``v_i``
    the support's ``valid`` flag (1 when not given): an empty group gives the zero vector (no
    0/0).
    """
    label = labels.to(vectors.dtype)[:, :, None]  # (B, K, 1)
    v = 1.0 if valid is None else valid.to(vectors.dtype)[:, :, None]
    pos_w = label * v
    neg_w = (1.0 - label) * v
    pos = (vectors * pos_w).sum(1) / pos_w.sum(1).clamp(min=1.0)
    neg = (vectors * neg_w).sum(1) / neg_w.sum(1).clamp(min=1.0)
    return pos, neg


def reduce_channels_by_interpolation(features: torch.Tensor, n_out: int) -> torch.Tensor:
    """The paper's literal reading: linear interpolation along the channel axis, (B, C, H, W) ->
    (B, n_out, H, W), ``align_corners=False``. For C = 3 * n_out this keeps channels 3c + 1."""
    b, c, h, w = features.shape
    flat = features.reshape(b, 1, c, h * w)  # (B, 1, C, H·W): channels as an image axis
    out = F.interpolate(flat, size=(n_out, h * w), mode="bilinear", align_corners=False)
    return out.reshape(b, n_out, h, w)


def init_parameters(module: nn.Module, generator: torch.Generator) -> None:
    """He initialisation for ReLU networks, drawn from ``generator``: every conv and linear weight
    uniform in ``+-sqrt(6 / fan_in)`` (``kaiming_uniform_``, ``nonlinearity="relu"``), biases 0.

    The paper does not give its initialisation. PyTorch's default (gain ``1/sqrt(3)``) shrinks
    the signal's second moment about 6x per ReLU layer, and an image passes 12 layers on its way
    to the map; He initialisation keeps it constant (He et al. 2015).
    """
    for m in module.modules():
        if isinstance(m, nn.Conv2d | nn.ConvTranspose2d | nn.Linear):
            nn.init.kaiming_uniform_(m.weight, nonlinearity="relu", generator=generator)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
