"""The support-reading rule: the floor for a map that reads its explorations (DESIGN section 6).

It reads the explorations the way the ``centroid`` rule reads the image, with no training and
no pose: each support's object mask is registered to the query's
(:func:`vtdata.registration.register`, every equally good rotation of a symmetric shape kept
with equal weight), its line (the push direction, or a grasp's closing axis, through its point)
is carried into the query's frame, and its outcome votes on where the hidden mass lies, for
each object pixel ``x`` of the query with moment arm ``tau(x)`` about the line
(:func:`vtmodels.nets.mass_belief.moment_arms`, px, positive clockwise):

    push turned cw      tau(x) > 0            push translated   |tau(x)| <= 2.5 px
    push turned ccw     tau(x) < 0            stable grasp      |tau(x)| <= 5 px
    mixed push, failed grasp: no vote

The mass estimate is the mean of the object pixels with the most votes, and the episode is
scored by the ``centroid`` rule (:func:`vtmodels.evaluation.reference.centroid_scores`) about it
instead of about the centroid. With no supports every pixel ties and the rule is ``centroid``. It
needs only images, points, angles and outcomes, so it is computable on real data too.
"""

from __future__ import annotations

import numpy as np
import torch

from vtdata.registration import mask_centroids, register, to_query_frame
from vtdata.segment import object_mask
from vtdata.store import Dataset, affordance_labels
from vtmodels.nets.mass_belief import moment_arms, rule_votes

BATCH = 64  # episodes registered at once


def voted_centres(
    query_masks: np.ndarray,
    support_masks: np.ndarray,
    points: np.ndarray,
    angles: np.ndarray,
    labels: np.ndarray,
) -> np.ndarray:
    """The rule's mass estimate (x, y) px for episodes: query masks bool [B, H, W], support masks
    [B, K, H, W], support points [B, K, 2] px, angles [B, K] rad, labels [B, K, 4] (1, 0, -1 as
    :func:`vtdata.store.affordance_labels`); float64 [B, 2]."""
    q = torch.from_numpy(np.asarray(query_masks, np.float32))
    w = q.shape[-1]
    k = support_masks.shape[1]
    if k == 0:
        return mask_centroids(q).double().numpy()
    s = torch.from_numpy(np.asarray(support_masks, np.float32))
    registration = register(q, s)
    p, a = to_query_frame(
        torch.from_numpy(np.asarray(points, np.float32)),
        torch.from_numpy(np.asarray(angles, np.float32)),
        registration,
    )
    xs = torch.arange(w, dtype=torch.float32)
    tau = moment_arms(p, a, xs)  # (B, K, R, H, W)
    votes = rule_votes(torch.from_numpy(np.asarray(labels, np.float32))[:, :, None], tau)
    total = (registration.weight[..., None, None] * votes).sum(
        (1, 2)
    ) * q  # (B, H, W), object pixels only
    best = total.flatten(1).amax(1)[:, None, None]
    chosen = (total >= best - 1e-6) & (q > 0)
    return mask_centroids(chosen.float()).double().numpy()


def episode_centres(ds: Dataset, queries: np.ndarray, supports: np.ndarray) -> np.ndarray:
    """The rule's mass estimate (x, y) px for episodes of ``ds`` (query samples [n], support
    samples [n, k]); float64 [n, 2]. :func:`vtmodels.evaluation.reference.reference_scores` scores
    about it."""
    queries = np.asarray(queries, np.int64)
    supports = np.asarray(supports, np.int64).reshape(queries.size, -1)
    labels_all = affordance_labels(ds.action, ds.outcome)
    needed = np.unique(np.concatenate([queries, supports.reshape(-1)]))
    masks = {int(i): object_mask(ds.image[i]) for i in needed}
    size = ds.image.shape[1:3]
    centres = np.empty((queries.size, 2))
    for lo in range(0, queries.size, BATCH):
        q, s = queries[lo : lo + BATCH], supports[lo : lo + BATCH]
        support_masks = np.stack([masks[int(j)] for j in s.reshape(-1)] or [np.zeros(size)])
        centres[lo : lo + BATCH] = voted_centres(
            np.stack([masks[int(i)] for i in q]),
            support_masks[: s.size].reshape(len(q), s.shape[1], *size),
            ds.point[s],
            ds.angle[s],
            labels_all[s],
        )
    return centres


__all__ = ["episode_centres", "voted_centres"]
