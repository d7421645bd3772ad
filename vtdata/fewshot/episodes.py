"""Few-shot episodes: a query sample plus k previous explorations of the same configuration.

Paper section III-A, DESIGN section 6. An *episode* is

* a **query**: one sample ``q`` (its image, its manipulation point) and an **affordance** ``a``
  that applies to its action (``grasp`` for a grasp sample; ``push_translate``, ``push_cw``,
  ``push_ccw`` for a push sample); its label is the query's success for ``a``
  (:func:`vtdata.store.affordance_labels`);
* ``k`` **supports**: other samples of the same configuration and the same action (never ``q``
  itself), all from the same part of a fold (training or test). Each support image carries its
  manipulation location as a filled disk of radius :data:`schema.MASK_RADIUS_PX` px, green
  ``(0, 1, 0)`` when the support succeeded for ``a`` and red ``(1, 0, 0)`` when it failed; its
  exploration mask (the sample's own mask, else the same disk) is the attention target, and its
  touch vector (:mod:`vtdata.fewshot.touch`) is standardised with statistics of the fold's training
  part only.

Training draws fresh supports every epoch from ``(seed, epoch)`` (:meth:`EpisodeDataset.set_epoch`);
evaluation uses a fixed :class:`EpisodeList` per (fold, setting, k), saved as JSON with its sha256,
so that every model is scored on the same episodes.

**Flips** (``augment=True``; paper III-A "horizontal and vertical flips";
:mod:`vtdata.fewshot.flips`) are symmetries of the whole episode, drawn once per episode and applied
to the query and every support alike. Pixel centres sit at integer coordinates (the convention of
:func:`vtdata.store.disk_masks`), so for an image of ``H`` rows and ``W`` columns

* horizontal flip (columns reversed): ``x -> W - 1 - x``, ``angle -> pi - angle``;
* vertical flip (rows reversed): ``y -> H - 1 - y``, ``angle -> -angle``;

angles are then wrapped to ``[-pi, pi)``. A direction ``(cos a, sin a)`` in image axes (x right,
y down) maps to ``(-cos a, sin a)`` under the horizontal flip and ``(cos a, -sin a)`` under the
vertical one. The disk is drawn before the flip; because the disk is symmetric about its centre
this equals drawing it at the flipped point. A mirror of the scene also

* turns clockwise into counter-clockwise: after one flip (not two) a ``push_cw`` episode is a
  ``push_ccw`` episode with the same labels, and the other way round, so such an episode is
  mirrored only where the other rotation is among the selected affordances (a model of
  ``push_cw`` alone, as the baseline is, would otherwise learn ccw labels as cw ones);
* mirrors the wrist F/T in the tool frame (x along the closing axis or push direction, z down):
  ``(Fx, -Fy, Fz, -Tx, Ty, -Tz)`` (:data:`FT_MIRROR`). Where the dataset closes every grasp along
  one fixed axis (:func:`vtdata.protocol.closing_axis`) and the mirror reverses that axis, the
  mirrored grasp is the same grasp with the tool turned by pi, which negates Fx, Fy, Tx and Ty
  again (:data:`FT_TURN`), and its angle stays the fixed axis. A single flip of a grasp episode is
  made only when it maps the fixed axis onto itself (an axis at a multiple of pi/2); two flips, a
  half turn of the scene, always are.

Both rules were derived and are tested on mirrored scenes in the simulator (the polyomino
mirrored, L becoming J, its pose mirrored and the mirrored action tried:
``tests/test_mirror.py``). The tactile arrays cannot be mirrored faithfully: the taxels' cross-axis
coupling is not mirror-symmetric, and a mirror across the closing axis's normal swaps the two
fingers, of which the dataset records one. Episodes whose touch vector holds tactile readings
(modalities ``tactile`` and ``ft+tactile``) are therefore never flipped. With ``turns=True``
push episodes, tactile ones included, are also turned (:func:`vtdata.fewshot.flips.turn_episodes`).

The :class:`EpisodeDataset` holds the part's images (float32 ``[n, 3, H, W]`` in ``[0, 1]``),
disks, masks, labels and standardised touch in memory, computed once; an episode is a few array
operations. Safe with several DataLoader workers (:func:`episode_loader`), which only read them.
"""

from __future__ import annotations

import logging
import random
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Sampler, default_collate
from torch.utils.data import Dataset as TorchDataset

from vtdata import schema as S
from vtdata.errors import VtError
from vtdata.fewshot.episode_list import EpisodeList
from vtdata.fewshot.flips import (
    MIRRORED_AFFORDANCE,
    flip_angles,
    flip_points,
    ft_flip_signs,
    onto_axis,
    single_flips_keep_axis,
    turn_episodes,
)
from vtdata.fewshot.touch import TOUCH_DIM, TouchStats, as_index, check_modality, touch_vectors
from vtdata.protocol import closing_axis
from vtdata.segment import object_mask, tables_around
from vtdata.store import Dataset, affordance_labels, disk_masks, exploration_masks

log = logging.getLogger(__name__)

POSITIVE_RGB = (0.0, 1.0, 0.0)  # support succeeded for the queried affordance
NEGATIVE_RGB = (1.0, 0.0, 0.0)  # support failed for the queried affordance


def _affordance_indices(ds: Dataset, affordances: Sequence[str] | None) -> list[int]:
    names = list(ds.affordances) if affordances is None else list(affordances)
    for a in names:
        if a not in S.AFFORDANCES:
            raise VtError(
                f"affordance {a!r} is unknown: expected one of {', '.join(S.AFFORDANCES)}"
            )
    if not names:
        raise VtError(f"dataset {ds.name!r}: no affordance selected")
    return sorted({S.AFFORDANCES.index(a) for a in names})


def _episode_pairs(labels: np.ndarray, affordance_idx: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """(query position, affordance index) of every episode, sample-major, affordance order."""
    sel = np.asarray(affordance_idx, dtype=np.int64)
    rows, cols = np.nonzero(labels[:, sel] >= 0)
    return rows.astype(np.int64), sel[cols]


def _group_keys(ds: Dataset, idx: np.ndarray) -> np.ndarray:
    """One key per (configuration, action) for each sample at ``idx``."""
    return ds.config[idx].astype(np.int64) * len(S.ACTIONS) + ds.action[idx].astype(np.int64)


def _draw_supports(
    ds: Dataset, idx: np.ndarray, query_pos: np.ndarray, k: int, rng: np.random.Generator
) -> np.ndarray:
    """For each query (a position in ``idx``), ``k`` distinct positions in ``idx`` of the same
    configuration and action, never the query itself; int64 ``[E, k]``.

    Within a group of ``m`` samples every query gets ``m`` iid uniform keys, its own set to 2
    (above every other), and its supports are the ``k`` smallest: a uniform random k-subset of
    the other ``m - 1`` samples in a uniform random order.
    """
    keys = _group_keys(ds, idx)
    supports = np.empty((query_pos.size, k), dtype=np.int64)
    query_keys = keys[query_pos]
    for g in np.unique(query_keys):
        members = np.flatnonzero(keys == g)  # positions in idx, ascending
        m = members.size
        if m - 1 < k:
            c, a = divmod(int(g), len(S.ACTIONS))
            raise VtError(
                f"dataset {ds.name!r}: configuration {ds.config_names[c]!r} has {m}"
                f" {S.ACTIONS[a]} samples in this part, but k = {k} supports need at least {k + 1}:"
                " choose a smaller k"
            )
        which = np.flatnonzero(query_keys == g)
        own = np.searchsorted(members, query_pos[which])  # the query's place in its group
        r = rng.random((which.size, m))
        r[np.arange(which.size), own] = 2.0
        supports[which] = members[np.argsort(r, axis=1, kind="stable")[:, :k]]
    return supports


def make_eval_episodes(
    ds: Dataset,
    index: np.ndarray | Sequence[int],
    *,
    k: int,
    affordances: Sequence[str] | None = None,
    seed: int = 0,
    meta: dict[str, Any] | None = None,
) -> EpisodeList:
    """The fixed evaluation episodes of one part (a fold's test part): one per (query sample,
    applicable affordance) in ``index``, each with ``k`` supports of the query's configuration and
    action drawn from ``index`` (never the query), from ``numpy.random.default_rng(seed)``.
    """
    if k < 0:
        raise VtError(f"k = {k}: expected 0 (the image alone) or more supports")
    idx = as_index(ds, index)
    labels = affordance_labels(ds.action[idx], ds.outcome[idx])
    query_pos, aff = _episode_pairs(labels, _affordance_indices(ds, affordances))
    supports = _draw_supports(ds, idx, query_pos, k, np.random.default_rng(seed))
    episodes = [
        {"query": int(idx[q]), "supports": idx[s].tolist(), "affordance": S.AFFORDANCES[a]}
        for q, s, a in zip(query_pos.tolist(), supports, aff.tolist(), strict=True)
    ]
    log.debug(
        "%d evaluation episodes over %d samples, k = %d, seed %d", len(episodes), idx.size, k, seed
    )
    return EpisodeList(episodes=episodes, k=k, seed=seed, meta=dict(meta or {}))


# --------------------------------------------------------------------------------------------
# The torch Dataset


class EpisodeDataset(TorchDataset[dict[str, torch.Tensor]]):
    """Episodes over the samples at ``index`` (one part of a fold), as tensors (see the Batch
    layout in the module docstring of :mod:`vtdata.fewshot.episodes` and the project's contract).

    ``episodes=None`` (training): one episode per (query sample, applicable affordance) in
    ``index``; supports and flips are drawn from ``(seed, epoch)``, redrawn by :meth:`set_epoch`.
    ``episodes`` given (evaluation): that fixed list; every episode is checked to lie within
    ``index`` with supports of the query's configuration and action, never the query.

    Item ``i`` (unbatched; the loader stacks a leading ``B``):

    ==============  ======================  =====================================================
    query_image     float32 [3, H, W]       RGB in [0, 1], after flips
    query_point     float32 [2]             (x = column, y = row) px, after flips
    query_angle     float32 []              rad, after flips (``[-pi, pi)``)
    affordance      float32 [4]             one-hot over ``schema.AFFORDANCES``
    label           float32 []              1 success / 0 failure of the query for the affordance
    query_labels    float32 [4]             the query's label for each asked affordance of its
                                            action (-1 for the others), after flips
    support_image   float32 [K, 3, H, W]    RGB in [0, 1] with the location disk drawn in green
                                            (success) or red (failure), after flips
    support_mask    float32 [K, H, W]       exploration mask in {0, 1}, after flips
    support_touch   float32 [K, D]          standardised touch, ``D = TOUCH_DIM[modality]``
    support_label   float32 [K]             1 positive / 0 negative support
    support_angle   float32 [K]             rad, after flips
    support_point   float32 [K, 2]          (x, y) px, after flips
    support_labels  float32 [K, 4]          each support's label for every affordance of its
                                            action (-1 for the others), after flips: a push
                                            that failed to turn cw may have turned ccw
    support_valid   float32 [K]             1 for a support the episode has, 0 for a slot
                                            left empty (training with ``k_min < k``)
    query_object    float32 [H, W]          1 on the query image's object
                                            (:func:`vtdata.segment.object_mask`), after flips
    support_object  float32 [K, H, W]       the same for each support image (before its disk
                                            is drawn), after flips
    query_table     float32 [H, W]          only with ``table_margin``: 1 on the query image's
                                            plain table, farther than ``table_margin`` px from
                                            the object (:func:`vtdata.segment.table_masks`),
                                            after flips
    ==============  ======================  =====================================================
    """

    def __init__(
        self,
        ds: Dataset,
        index: np.ndarray | Sequence[int],
        *,
        k: int,
        modality: str,
        stats: TouchStats,
        affordances: Sequence[str] | None = None,
        augment: bool = False,
        seed: int = 0,
        episodes: EpisodeList | None = None,
        table_margin: int | None = None,
        turns: bool = False,
        k_min: int | None = None,
    ) -> None:
        check_modality(modality)
        if k < 0:
            raise VtError(f"k = {k}: expected 0 (the image alone) or more supports")
        k_min = k if k_min is None else k_min
        if not 0 <= k_min <= k or (episodes is not None and k_min != k):
            raise VtError(
                f"k_min = {k_min}: expected 0 to k = {k}, and k itself for a fixed episode list"
            )
        if stats.dim != TOUCH_DIM[modality]:
            raise VtError(
                f"touch statistics have {stats.dim} components, modality {modality!r} has"
                f" {TOUCH_DIM[modality]}: fit them with the same modality"
            )
        self.ds = ds
        self.index = as_index(ds, index)
        self.k = k
        self.k_min = k_min  # training: each episode keeps k_min..k of its k supports
        self.modality = modality
        self.augment = augment
        self.quarter_turns = turns  # with augment: push episodes turned too (flips.turn_episodes)
        self.seed = seed
        self.epoch = 0
        n = self.index.size
        h, w = ds.image.shape[1:3]
        self.size = (int(h), int(w))
        self._pos = np.full(ds.n_samples, -1, dtype=np.int64)
        self._pos[self.index] = np.arange(n)

        # Everything an episode needs, computed once for the part.
        self._image = np.ascontiguousarray(
            ds.image[self.index].transpose(0, 3, 1, 2), dtype=np.float32
        )  # (n, 3, H, W)
        self._image /= np.float32(255.0)  # as torchvision to_tensor: x / 255
        points = ds.point[self.index].astype(np.float32)
        self._disk = disk_masks(points, self.size).astype(bool)  # (n, H, W)
        self._mask = exploration_masks(
            points, self.size, None if ds.mask is None else ds.mask[self.index]
        )  # (n, H, W) uint8
        self._object = np.stack([object_mask(im) for im in ds.image[self.index]]).reshape(
            n, h, w
        )  # (n, H, W) bool: the object's pixels
        self._table = (
            None if table_margin is None else tables_around(self._object, table_margin)
        )  # (n, H, W) bool: plain table around the object, or None
        self._point = points
        self._angle = ds.angle[self.index].astype(np.float32)
        self._grasp = ds.action[self.index] == S.ACTION_GRASP
        self._axis = closing_axis(ds)
        self._stats = stats
        self._labels = affordance_labels(ds.action[self.index], ds.outcome[self.index])  # (n, 4)
        self._touch = stats.standardize(touch_vectors(ds, self.index, modality))  # (n, D)
        self._onehot = np.eye(len(S.AFFORDANCES), dtype=np.float32)
        self._colours = np.array([NEGATIVE_RGB, POSITIVE_RGB], dtype=np.float32)  # by label

        self.fixed = episodes is not None
        self._allowed = np.asarray(_affordance_indices(ds, affordances), dtype=np.int64)
        self._asked = np.isin(np.arange(len(S.AFFORDANCES)), self._allowed)  # (4,) bool
        if episodes is None:
            self._query, self._aff = _episode_pairs(self._labels, list(self._allowed))
            if self._query.size == 0:
                raise VtError(f"dataset {ds.name!r}: this part has no episodes to draw")
            self._supports = np.zeros((self._query.size, k), dtype=np.int64)
        else:
            self._query, self._aff, self._supports = self._check_episodes(episodes, affordances)
        self._flips = np.zeros((self._query.size, 2), dtype=bool)
        self._turns = np.zeros(self._query.size, dtype=np.int64)
        self._valid = np.ones((self._query.size, k), dtype=np.float32)
        self.set_epoch(0)

    def _check_episodes(
        self, episodes: EpisodeList, affordances: Sequence[str] | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions of the list's queries, affordances and supports; refuse a list that breaks
        the episode rules for this part."""
        ds, k = self.ds, self.k
        where = f"episode list {episodes.sha256[:12]}"
        if episodes.k != k:
            raise VtError(f"{where}: has k = {episodes.k}, this dataset was asked for k = {k}")
        if len(episodes) == 0:
            raise VtError(f"{where}: holds no episodes")
        q = np.array([e["query"] for e in episodes.episodes], dtype=np.int64)
        s = np.array([e["supports"] for e in episodes.episodes], dtype=np.int64)
        s = s.reshape(len(q), k)
        aff = np.array([S.AFFORDANCES.index(e["affordance"]) for e in episodes.episodes])
        allowed = _affordance_indices(ds, affordances)
        for name, v in (("query", q), ("supports", s)):
            bad = (v < 0) | (v >= ds.n_samples)
            bad |= np.where(bad, True, self._pos[np.clip(v, 0, ds.n_samples - 1)] < 0)
            if bad.any():
                i = int(np.argmax(bad.reshape(bad.shape[0], -1).any(axis=1)))
                raise VtError(
                    f"{where}: episodes[{i}].{name} is not a sample of this part"
                    " (a support from the training part, or another split?)"
                )
        qk, sk = _group_keys(ds, q), _group_keys(ds, s.reshape(-1)).reshape(s.shape)
        rules = [
            ((sk != qk[:, None]).any(axis=1), "has a support of another configuration or action"),
            ((s == q[:, None]).any(axis=1), "uses its query as a support"),
            ((np.diff(np.sort(s, axis=1), axis=1) == 0).any(axis=1), "repeats a support"),
            (~np.isin(aff, allowed), "asks for an affordance that was not selected"),
        ]
        qp = self._pos[q]
        rules.append((self._labels[qp, aff] < 0, "asks for an affordance its query's action lacks"))
        for bad, what in rules:
            if bad.any():
                raise VtError(f"{where}: episodes[{int(np.argmax(bad))}] {what}")
        return qp, aff.astype(np.int64), self._pos[s]

    def __len__(self) -> int:
        return int(self._query.size)

    def set_epoch(self, epoch: int) -> None:
        """Redraw supports (training) and flips (``augment``) from ``(seed, epoch)``.

        Call it before iterating the loader for that epoch; :func:`episode_loader` starts fresh
        workers every epoch, so they see the new draw.
        """
        self.epoch = int(epoch)
        rng = np.random.default_rng([self.seed, self.epoch])
        if not self.fixed:
            self._supports = _draw_supports(self.ds, self.index, self._query, self.k, rng)
            if self.k_min < self.k:  # k drawn per episode, uniform over k_min..k
                count = rng.integers(self.k_min, self.k + 1, self._query.size)
                self._valid = (np.arange(self.k)[None] < count[:, None]).astype(np.float32)
        if self.augment:
            self._flips = rng.random((self._query.size, 2)) < 0.5
            if "tactile" in self.modality:  # not mirrored faithfully (module docstring)
                self._flips[:] = False
            else:
                single = self._flips[:, 0] ^ self._flips[:, 1]
                # A mirror turns a cw episode into a ccw one: only where that one was asked for
                # (a one-affordance model is never shown the other affordance's labels).
                off = ~np.isin(MIRRORED_AFFORDANCE[self._aff], self._allowed)
                if not single_flips_keep_axis(self._axis):
                    off |= self._grasp[self._query]
                self._flips[single & off] = False
        else:
            self._flips[:] = False
        if self.augment and self.quarter_turns:
            push = ~self._grasp[self._query]
            self._turns = np.where(push, rng.integers(0, 4, self._query.size), 0)

    def episode(self, i: int) -> dict[str, Any]:
        """Episode ``i`` as in an :class:`EpisodeList` (dataset sample indices)."""
        return {
            "query": int(self.index[self._query[i]]),
            "supports": self.index[self._supports[i]].tolist(),
            "affordance": S.AFFORDANCES[int(self._aff[i])],
        }

    def flips(self, i: int) -> tuple[bool, bool]:
        """Episode ``i``'s (horizontal, vertical) flips in the current epoch."""
        return bool(self._flips[i, 0]), bool(self._flips[i, 1])

    def turns(self, i: int) -> int:
        """Episode ``i``'s quarter turns (after its flips) in the current epoch, 0..3."""
        return int(self._turns[i])

    def episode_list(self, meta: dict[str, Any] | None = None) -> EpisodeList:
        """The current epoch's episodes as an :class:`EpisodeList`."""
        return EpisodeList(
            episodes=[self.episode(i) for i in range(len(self))],
            k=self.k,
            seed=self.seed,
            meta=dict(meta or {}),
        )

    def assemble(self, ids: Sequence[int] | np.ndarray) -> dict[str, np.ndarray]:
        """Episodes ``ids`` as a batch of numpy arrays (the Batch layout, leading ``B``).

        Vectorised over the batch: one gather per field, the disks painted in place, and the
        flips applied to the episodes of each flip by reversing rows and/or columns.
        """
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        q, a, s = self._query[ids], self._aff[ids], self._supports[ids]  # (B,), (B,), (B, K)
        flip_h, flip_v = self._flips[ids, 0], self._flips[ids, 1]  # (B,)

        support_label = self._labels[s, a[:, None]]  # (B, K) in {0, 1}
        valid = self._valid[ids]  # (B, K)
        colour = self._colours[support_label]  # (B, K, 3)
        support_image = self._image[s]  # (B, K, 3, H, W), a copy
        np.copyto(support_image, colour[..., None, None], where=self._disk[s][:, :, None])
        support_mask = self._mask[s].astype(np.float32)  # (B, K, H, W)
        query_image = self._image[q]  # (B, 3, H, W)
        table = {} if self._table is None else {"query_table": self._table[q].astype(np.float32)}
        query_object = self._object[q].astype(np.float32)  # (B, H, W)
        support_object = self._object[s].astype(np.float32)  # (B, K, H, W)
        arrays = [query_image, support_image, support_mask, query_object, support_object]
        arrays += list(table.values())
        for on, axis in ((flip_h, -1), (flip_v, -2)):
            if on.any():
                for arr in arrays:
                    arr[on] = np.flip(arr[on], axis=axis)
        points = np.concatenate([self._point[q][:, None], self._point[s]], axis=1)  # (B, 1+K, 2)
        points = flip_points(points, flip_h[:, None], flip_v[:, None], self.size)
        angles = np.concatenate([self._angle[q][:, None], self._angle[s]], axis=1)  # (B, 1+K)
        angles = flip_angles(angles, flip_h[:, None], flip_v[:, None])
        grasp = np.concatenate([self._grasp[q][:, None], self._grasp[s]], axis=1)  # (B, 1+K)
        turned, angles = onto_axis(angles, grasp, self._axis)
        odd = flip_h ^ flip_v  # the scene is mirrored: cw <-> ccw, F/T mirrored
        shown = np.where(odd[:, None], self._labels[q][:, MIRRORED_AFFORDANCE], self._labels[q])
        support_labels = np.where(
            odd[:, None, None], self._labels[s][:, :, MIRRORED_AFFORDANCE], self._labels[s]
        )  # (B, K, 4)
        touch = self._touch[s]  # (B, K, D), a copy
        if self.modality == "ft" and (odd.any() or turned.any()):
            mean, std = self._stats.mean, self._stats.std
            raw = touch * std + mean
            raw *= ft_flip_signs(odd[:, None], turned[:, 1:])
            touch = ((raw - mean) / std).astype(np.float32)
        batch = {
            **table,
            "query_image": query_image,
            "query_point": np.ascontiguousarray(points[:, 0]),
            "query_angle": np.ascontiguousarray(angles[:, 0]),
            "affordance": self._onehot[np.where(odd, MIRRORED_AFFORDANCE[a], a)],
            "label": self._labels[q, a].astype(np.float32),
            "query_labels": np.where(self._asked, shown, -1).astype(np.float32),
            "support_image": support_image,
            "support_mask": support_mask,
            "support_touch": touch,
            "support_label": support_label.astype(np.float32),
            "support_angle": np.ascontiguousarray(angles[:, 1:]),
            "support_point": np.ascontiguousarray(points[:, 1:]),
            "support_labels": support_labels.astype(np.float32),
            "support_valid": valid.copy(),
            "query_object": query_object,
            "support_object": support_object,
        }
        turn_episodes(batch, self._turns[ids], self.size)
        return batch

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {k: torch.from_numpy(np.asarray(v[0])) for k, v in self.assemble([i]).items()}

    def __getitems__(self, ids: list[int]) -> list[dict[str, torch.Tensor]]:
        """A batch assembled at once; the items are views into it, and :func:`episode_loader`'s
        collate function returns the whole batch without copying it again."""
        batch = {k: torch.from_numpy(v) for k, v in self.assemble(ids).items()}
        items = _AssembledBatch({k: v[j] for k, v in batch.items()} for j in range(len(ids)))
        items.batch = batch
        return items


class _AssembledBatch(list[dict[str, torch.Tensor]]):
    """Items of one batch that also carry the batch they are views of."""

    batch: dict[str, torch.Tensor]


def collate_episodes(items: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Stack items into a batch; a batch from :meth:`EpisodeDataset.__getitems__` as it is."""
    if isinstance(items, _AssembledBatch):
        return items.batch
    return default_collate(items)


# --------------------------------------------------------------------------------------------
# The loader


class EpisodeSampler(Sampler[int]):
    """The episode order of one epoch: a permutation drawn from ``(seed, dataset.epoch)`` when
    ``shuffle``, else ``0..n-1``; with ``world_size > 1``, rank ``r`` takes every
    ``world_size``-th item from ``r`` (shuffled: cut to the same length on every rank).

    The order depends on the epoch number, not on how many epochs were iterated before, so a
    resumed run sees the same order as an uninterrupted one.
    """

    def __init__(
        self,
        dataset: EpisodeDataset,
        shuffle: bool,
        seed: int,
        rank: int = 0,
        world_size: int = 1,
    ) -> None:
        if world_size < 1 or not 0 <= rank < world_size:
            raise VtError(f"rank {rank} is outside world size {world_size}")
        self.dataset = dataset
        self.shuffle = shuffle
        self.seed = seed
        self.rank = rank
        self.world_size = world_size

    def _order(self) -> list[int]:
        n = len(self.dataset)
        if self.shuffle:
            state = np.random.SeedSequence([self.seed, self.dataset.epoch]).generate_state(2)
            g = torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))
            order = torch.randperm(n, generator=g).tolist()
            per_rank = n // self.world_size
            return order[self.rank :: self.world_size][:per_rank]
        return list(range(n))[self.rank :: self.world_size]

    def __iter__(self) -> Iterator[int]:
        return iter(self._order())

    def __len__(self) -> int:
        n = len(self.dataset)
        if self.shuffle:
            return n // self.world_size
        return len(range(self.rank, n, self.world_size))


def _seed_worker(worker_id: int) -> None:
    """Seed a worker's global generators from its torch seed (set by the loader's generator).

    Episodes draw nothing in workers; this keeps any library that uses global randomness
    deterministic too (PyTorch's reproducibility recipe).
    """
    seed = torch.initial_seed() % 2**32
    np.random.seed(seed)  # noqa: NPY002 - the global generator is what third-party code uses
    random.seed(seed)


def episode_loader(
    dataset: EpisodeDataset,
    batch_size: int,
    shuffle: bool,
    seed: int,
    num_workers: int = 0,
    *,
    drop_last: bool = False,
    rank: int = 0,
    world_size: int = 1,
    pin_memory: bool = False,
) -> DataLoader[dict[str, torch.Tensor]]:
    """A DataLoader of batches in the Batch layout (each field with a leading ``B``).

    Deterministic given ``seed`` and the dataset's epoch (:class:`EpisodeSampler`), whatever
    ``num_workers``. Workers are forked fresh for every epoch (not persistent), so they see the
    supports drawn by :meth:`EpisodeDataset.set_epoch`; they share the in-memory arrays and are
    seeded from a ``torch.Generator`` seeded with ``seed``.
    """
    if batch_size < 1:
        raise VtError(f"batch size {batch_size}: expected at least 1")
    return DataLoader(
        dataset,
        batch_size=batch_size,
        sampler=EpisodeSampler(dataset, shuffle, seed, rank, world_size),
        num_workers=num_workers,
        worker_init_fn=_seed_worker if num_workers > 0 else None,
        generator=torch.Generator().manual_seed(seed),
        collate_fn=collate_episodes,
        drop_last=drop_last,
        pin_memory=pin_memory,
        persistent_workers=False,
    )
