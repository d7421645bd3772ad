"""The loss terms and scores that every affordance model shares (:mod:`vtmodels.nets.agn`,
:mod:`vtmodels.nets.baseline`): the map at the query's point, its BCE, the plain-table term, and the
AUROC of a map's pixels."""

from __future__ import annotations

import torch
import torch.nn.functional as F

TABLE_MARGIN_PX = 3  # table pixels this close to the object are not supervised (pushes touch it)

Batch = dict[str, torch.Tensor]


def value_at_points(maps: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """The map's value at each point's nearest pixel: maps (B, 1, H, W) or (B, H, W), points
    (B, 2) as (x = column, y = row) px -> (B,). Pixel centres are at integer coordinates."""
    flat = maps.reshape(maps.shape[0], -1)  # (B, H·W)
    h, w = maps.shape[-2:]
    col = torch.round(points[:, 0]).long().clamp(0, w - 1)
    row = torch.round(points[:, 1]).long().clamp(0, h - 1)
    return flat.gather(1, (row * w + col)[:, None])[:, 0]


def point_bce(logits: torch.Tensor, batch: Batch) -> torch.Tensor:
    """BCE of the map at the query's point against the query's label, in fp32. logits (B,1,H,W)."""
    at_point = value_at_points(logits.float(), batch["query_point"])  # (B,)
    return F.binary_cross_entropy_with_logits(at_point, batch["label"].float())


def decided_bce(logits: torch.Tensor, batch: Batch) -> torch.Tensor:
    """BCE at the query's point of every map whose affordance the query's outcome decides, in
    fp32: logits (B, A, H, W), one map per affordance, ``batch["query_labels"]`` (B, A) with -1
    where undecided. The mean over the decided (episode, map) pairs: a push that turned cw is a
    success of the ``push_cw`` map and a failure of ``push_translate`` and ``push_ccw`` at once."""
    labels = batch["query_labels"].float()  # (B, A)
    points = batch["query_point"]
    at_point = torch.stack(
        [value_at_points(logits[:, j].float(), points) for j in range(logits.shape[1])], 1
    )  # (B, A)
    decided = (labels >= 0).float()
    bce = F.binary_cross_entropy_with_logits(at_point, labels.clamp(min=0.0), reduction="none")
    return (bce * decided).sum() / decided.sum().clamp(min=1.0)


def pixel_auroc(scores: torch.Tensor, labels: torch.Tensor) -> float:
    """AUROC of per-pixel ``scores`` for binary ``labels`` (same shape, any layout): the
    Mann-Whitney statistic ``(R_pos - n_pos (n_pos + 1) / 2) / (n_pos n_neg)`` over ranks with
    ties averaged, as ``sklearn.metrics.roc_auc_score``. NaN when one class is absent."""
    s = scores.detach().reshape(-1).double()
    y = labels.detach().reshape(-1) > 0.5
    n_pos = int(y.sum())
    n_neg = y.numel() - n_pos
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    _, inverse, counts = torch.unique(s, sorted=True, return_inverse=True, return_counts=True)
    last = counts.cumsum(0).double()  # 1-based rank of each distinct value's last copy
    mid_rank = last - (counts.double() - 1) / 2  # the average rank of its copies
    rank_sum = float(mid_rank[inverse][y].sum())
    return (rank_sum - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg)


def table_bce(logits: torch.Tensor, batch: Batch) -> torch.Tensor:
    """Mean BCE of the map against failure over the query images' plain-table pixels
    (``query_table``, :class:`vtdata.fewshot.episodes.EpisodeDataset` with ``table_margin``),
    fp32."""
    table = batch["query_table"].float()[:, None]  # (B, 1, H, W)
    return (F.softplus(logits.float()) * table).sum() / table.sum().clamp(min=1.0)


def add_table_term(
    loss: torch.Tensor, metrics: dict[str, float], logits: torch.Tensor, batch: Batch, weight: float
) -> torch.Tensor:
    """``loss + weight * table_bce`` where the weight is set and the batch carries
    ``query_table`` (``metrics["table_bce"]`` then holds the term), else ``loss`` unchanged."""
    if not weight or "query_table" not in batch:
        return loss
    table = table_bce(logits, batch)
    metrics["table_bce"] = table.item()
    return loss + weight * table


def table_margin(config: object) -> int | None:
    """The ``table_margin`` an :class:`~vtdata.fewshot.episodes.EpisodeDataset` needs for a model of
    ``config``: :data:`TABLE_MARGIN_PX` where its loss has the plain-table term, else None."""
    return TABLE_MARGIN_PX if getattr(config, "table_weight", 0.0) > 0 else None


__all__ = [
    "TABLE_MARGIN_PX",
    "Batch",
    "add_table_term",
    "decided_bce",
    "pixel_auroc",
    "point_bce",
    "table_bce",
    "table_margin",
    "value_at_points",
]
