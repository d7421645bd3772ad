"""Affordance metrics: AUROC of one fold and its mean ± sd across folds (paper section IV-B).

Score of a test episode: the predicted affordance map at the query's manipulation point; label:
the query's success (1) or failure (0) for the queried affordance. The AUROC of a fold is
``sklearn.metrics.roc_auc_score(labels, scores)`` over that fold's episodes, the probability that
a random positive query scores above a random negative one (ties count one half).

A fold whose episodes hold only one class has no ROC curve: its AUROC is recorded as NaN (``null``
in JSON) and left out of the mean and sd, and :class:`FoldSummary` says how many folds were used.

The paper reports "mean and standard deviation (SD) ... across all folds" without saying which
sd. We use the sample standard deviation, ``ddof = 1`` (divide by ``n - 1``): the folds are a
sample of the ways the data could have been split, and ``n - 1`` is the usual estimator for so few
(five) values; ``ddof = 0`` would report an sd smaller by a factor sqrt(4/5) = 0.894 at n = 5.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sklearn.metrics import roc_auc_score, roc_curve

log = logging.getLogger(__name__)

DDOF = 1  # sample standard deviation across folds, see the module docstring
METRIC_AUROC = "auroc"


def auroc(labels: Sequence[int] | np.ndarray, scores: Sequence[float] | np.ndarray) -> float:
    """Area under the ROC curve of ``scores`` (any real values) for binary ``labels`` (0/1).

    Returns NaN when the labels hold fewer than two classes (no ROC curve exists; logged at INFO,
    a small fold's normal case, counted in the evaluation summary) or any score is not finite
    (logged as a warning); never raises for those cases.
    """
    y = np.asarray(labels).astype(np.int64).ravel()
    s = np.asarray(scores, dtype=np.float64).ravel()
    if y.shape != s.shape:
        raise ValueError(f"labels {y.shape} and scores {s.shape} differ in length")
    if not np.isin(y, (0, 1)).all():
        raise ValueError("labels must be 0 or 1")
    n_pos = int(y.sum())
    if n_pos == 0 or n_pos == y.size:
        log.info(
            "AUROC undefined: %d episodes, %d positive (one class only); recorded as NaN",
            y.size,
            n_pos,
        )
        return math.nan
    if not np.isfinite(s).all():
        log.warning(
            "AUROC undefined: %d scores are not finite; recorded as NaN",
            int((~np.isfinite(s)).sum()),
        )
        return math.nan
    return float(roc_auc_score(y, s))


@dataclass(frozen=True)
class FoldSummary:
    """Mean and sd of one metric over folds.

    ``mean`` and ``std`` are over the ``n_folds`` folds whose value is defined (not NaN); ``std``
    uses ``ddof`` and is NaN when ``n_folds <= ddof``; ``n_undefined`` folds were left out.
    """

    mean: float
    std: float
    ddof: int
    n_folds: int
    n_undefined: int

    @property
    def display(self) -> str:
        """``"0.842 ± 0.013"``; ``"n/a"`` for a part that is undefined."""
        return format_mean_sd(self.mean, self.std)


def summarize_folds(values: Sequence[float] | np.ndarray, ddof: int = DDOF) -> FoldSummary:
    """Mean and standard deviation of per-fold values, NaN folds left out.

    ``mean = sum(v) / n``, ``std = sqrt(sum((v - mean)^2) / (n - ddof))`` over the defined values.
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    defined = v[~np.isnan(v)]
    n = int(defined.size)
    mean = float(defined.mean()) if n else math.nan
    std = float(defined.std(ddof=ddof)) if n > ddof else math.nan
    return FoldSummary(mean=mean, std=std, ddof=ddof, n_folds=n, n_undefined=int(v.size - n))


def format_mean_sd(mean: float, std: float, digits: int = 3) -> str:
    """``"0.842 ± 0.013"`` (the leaderboard's ``display``); ``n/a`` stands for NaN."""
    m = "n/a" if math.isnan(mean) else f"{mean:.{digits}f}"
    if math.isnan(mean):
        return m
    s = "n/a" if math.isnan(std) else f"{std:.{digits}f}"
    return f"{m} ± {s}"


def roc_points(
    labels: Sequence[int] | np.ndarray, scores: Sequence[float] | np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """(false positive rate, true positive rate) of the ROC curve, or None when undefined."""
    y = np.asarray(labels).astype(np.int64).ravel()
    s = np.asarray(scores, dtype=np.float64).ravel()
    if y.size == 0 or y.min() == y.max() or not np.isfinite(s).all():
        return None
    fpr, tpr, _ = roc_curve(y, s)
    return fpr, tpr


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a success rate (Wilson 1927), ``(low, high)`` in [0, 1]:

        centre = (p + z^2 / 2n) / (1 + z^2 / n),
        half   = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / 4n^2),

    with ``p = successes / n`` and ``z`` the two-sided normal quantile of ``confidence``
    (1.960 for 95 %). Unlike the normal approximation it stays inside [0, 1] and is not empty at
    0 or n successes. NaN for ``n = 0``."""
    if n <= 0:
        return math.nan, math.nan
    if not 0 <= successes <= n:
        raise ValueError(f"successes = {successes} is outside 0..{n}")
    from statistics import NormalDist

    z = NormalDist().inv_cdf(0.5 + confidence / 2)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)
