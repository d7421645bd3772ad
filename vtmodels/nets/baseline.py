"""The comparison model of the paper (Veres et al. 2020), reconstructed from the two papers.

Veres et al. (RA-L 2020, "Incorporating object intrinsic features within deep grasp affordance
prediction") predict a grasp affordance map from a query image and previous explorations (images
with their grasp point and outcome, and the wrist F/T reading). The AGN paper (section III-A, IV)
describes AGN as that network plus an affordance-type branch and a channel attention module with
its attention loss. We therefore reconstruct the baseline as the AGN of
:mod:`vtmodels.nets.agn` with those two parts removed, and nothing else changed (same CNNs, fc
layers, touch MLP, group means, channel reduction and USB), so that a difference in score is the
difference the paper studies:

    query image (B,3,88,88) --dense CNN--> (B,64,44,44) --fc as 1x1 conv--> (B,64,44,44)
    support images (B·K,3,88,88) --CNN--> (B·K,64,11,11) --fc--> (B·K,64) ┐
    F/T (B·K,6) --MLP--> (B·K,64) ───────────────────────────────────────┴ merge --> (B,K,64)
    positive mean, negative mean --> 2 x (B,64), tiled
    concat (B,192,44,44) --conv1x1--> (B,64,44,44) --USB--> (B,1,88,88) --sigmoid--> M

    L = BCE(M(p_q), t)   (+ the plain-table term of vtmodels.nets.agn where a recipe sets it)

Without the affordance input the network answers one affordance: it is trained and scored on
episodes of ``config.affordance`` only ("one affordance at a time"). Vision + F/T is the
published setting (``modality="ft"``); the layer widths are those of :class:`AGNConfig`, as
Veres et al.'s exact widths are not restated in the AGN paper. The query pathway is the AGN's:
dense by default (see :mod:`vtmodels.nets.agn`), the paper's 11x11 map and up-sampling block as
``query_pathway="spatial"`` (``baseline-spatial``), the literal tiled vector as
``query_pathway="tiled"`` (``baseline-tiled``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
from torch import nn

from vtdata.errors import VtError
from vtdata.fewshot.touch import MODALITIES, TOUCH_DIM
from vtdata.schema import AFFORDANCES
from vtmodels.nets.agn import UPSAMPLE_KERNELS
from vtmodels.nets.blocks import (
    FEATURE_GRID,
    ContextBlock,
    ImageCNN,
    check_context,
    check_query_pathway,
    dense,
    dense_per_cell,
    group_means,
    init_parameters,
    normalisation,
    query_blocks,
    tile,
)
from vtmodels.nets.keypoints import KeypointLines, KeypointOffsets, check_keypoints
from vtmodels.nets.map_loss import Batch, add_table_term, point_bce


@dataclass(frozen=True)
class BaselineConfig:
    """Hyper-parameters of :class:`Baseline` (widths as :class:`vtmodels.nets.agn.AGNConfig`)."""

    affordance: str = "grasp"  # the one affordance this model is trained and scored on
    modality: str = "ft"  # Veres et al.: vision + wrist F/T
    query_pathway: str = "dense"  # as AGNConfig.query_pathway: dense | spatial | tiled
    norm: str = "none"  # as AGNConfig.norm: none | batch
    conv_channels: tuple[int, int] = (16, 32)
    feature_dim: int = 64
    upsample_kernel: int = 6
    table_weight: float = 0.0  # as AGNConfig.table_weight
    context: int = 0  # as AGNConfig.context
    keypoints: int = 0  # as AGNConfig.keypoints
    keypoint_lines: int = 0  # as AGNConfig.keypoint_lines

    def __post_init__(self) -> None:
        if self.affordance not in AFFORDANCES:
            raise VtError(f"affordance {self.affordance!r} is not one of {', '.join(AFFORDANCES)}")
        if self.modality not in MODALITIES:
            raise VtError(f"modality {self.modality!r} is not one of {', '.join(MODALITIES)}")
        check_query_pathway(self.query_pathway)
        normalisation(self.norm, 1)
        check_context(self.context)
        check_keypoints(self.keypoints, self.keypoint_lines, self.query_pathway)
        if self.upsample_kernel not in UPSAMPLE_KERNELS:
            raise VtError(f"upsample_kernel {self.upsample_kernel} must be 5 or 6")
        if self.feature_dim % 4:
            raise VtError(f"feature_dim {self.feature_dim} must be divisible by 4")

    @property
    def touch_dim(self) -> int:
        return TOUCH_DIM[self.modality]

    def tiny(self) -> BaselineConfig:
        """The same network with a handful of channels, for fast tests."""
        return replace(self, conv_channels=(4, 8), feature_dim=16)


class Baseline(nn.Module):
    """Veres et al. 2020 as reconstructed in the module docstring."""

    def __init__(self, config: BaselineConfig, generator: torch.Generator | None = None) -> None:
        super().__init__()
        self.config = config
        d = config.feature_dim
        cells = d * FEATURE_GRID * FEATURE_GRID
        lines = KeypointLines(d, config.keypoints, config.keypoint_lines)
        cnn, fc, head = query_blocks(
            config.query_pathway, config.conv_channels, d, config.norm, config.upsample_kernel, 1,
            lines.lines,
        )  # fmt: skip
        self.query_cnn, self.query_fc, self.lines = cnn, fc, lines
        self.support_cnn = ImageCNN(config.conv_channels, d, config.norm)
        self.support_fc = nn.Linear(cells, d)
        self.touch_mlp = dense(config.touch_dim, d) if config.touch_dim else None
        self.support_merge = dense(2 * d if self.touch_mlp else d, d)
        self.keypoints = KeypointOffsets(d, config.keypoints)
        self.reduce = dense_per_cell(3 * d + 2 * config.keypoints, d, config.norm)
        self.context = ContextBlock(d, config.context, config.norm)
        self.usb = head
        init_parameters(self, generator or torch.Generator().manual_seed(0))

    @property
    def affordances(self) -> tuple[str, ...] | None:
        """The one affordance the model answers."""
        return (self.config.affordance,)

    def forward(self, batch: Batch) -> dict[str, torch.Tensor]:
        """Returns ``map`` (B, 1, 88, 88) in [0, 1] and its ``logit`` (fp32)."""
        support = batch["support_image"]  # (B, K, 3, 88, 88)
        b, k = support.shape[:2]
        query = self.query_fc(self.query_cnn(batch["query_image"]))  # (B, 64, g, g), g = 44 or 11
        vision = self.support_fc(self.support_cnn(support.flatten(0, 1)).flatten(1))  # (B·K, 64)
        if self.touch_mlp is not None:
            touch = self.touch_mlp(batch["support_touch"].flatten(0, 1))  # (B·K, 64)
            vision = torch.cat([vision, touch], 1)  # (B·K, 128)
        supports = self.support_merge(vision).reshape(b, k, self.config.feature_dim)  # (B, K, 64)
        positive, negative = group_means(
            supports, batch["support_label"], batch.get("support_valid")
        )  # 2 x (B, 64)
        grid = query.shape[-1]
        offsets = self.keypoints(query)  # (B, 2n, g, g): each cell's offset from n keypoints
        supports_tiled = [tile(positive, grid), tile(negative, grid)]
        fused = torch.cat([query, *supports_tiled, offsets], 1)  # (B, 192 + 2n, g, g)
        fused = self.lines(self.context(self.reduce(fused)), offsets)  # (B, 64 + lines, g, g)
        logit = self.usb(fused).float()  # (B, 1, 88, 88)
        return {"map": torch.sigmoid(logit), "logit": logit}

    def loss(self, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        """``BCE(M(p_q), t)`` in fp32."""
        return self.loss_from_outputs(self(batch), batch)

    def loss_from_outputs(
        self, out: dict[str, torch.Tensor], batch: Batch
    ) -> tuple[torch.Tensor, dict[str, float]]:
        bce = point_bce(out["logit"], batch)
        metrics = {"bce": bce.item()}
        loss = add_table_term(bce, metrics, out["logit"], batch, self.config.table_weight)
        metrics["loss"] = loss.item()
        return loss, metrics
