"""Scoring the pipeline's maps against ground truth (simulation and labelled recordings).

An :class:`Evaluator` observes the pipeline's feed (``Pipeline(..., observers=[Evaluator...])``,
attached where truth exists: the simulated drive, labelled recordings): it keeps the last few
:class:`~onboard.core.frames.FrameResult`s, and a :class:`FrameTruth` (sent right after its frame)
is scored against the one it belongs to, giving :class:`FrameMetrics`: ROC AUC per learner on
superpixels, sky ignored, over the scored region (the near field: centroids below the image row
of flat ground ``score_max_distance_m`` ahead) and over the whole frame. :func:`roc_auc` is the project's one ROC
AUC.
"""
from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from onboard.core.frames import IGNORE, FrameMetrics, FrameResult, FrameTruth
from perception.geometry import CameraModel

__all__ = ["Evaluator", "PooledROC", "finite_auc", "near_field_row", "roc_auc", "superpixel_truth"]

def superpixel_truth(segments: np.ndarray, traversable: np.ndarray, n: int) -> np.ndarray:
    """``(n,)`` int8 per-superpixel truth: majority of its non-ignored pixels (ties traversable),
    ``IGNORE`` when most of its pixels are ignored (sky)."""
    return _majority(truth_counts(segments, traversable, n))


def truth_counts(segments: np.ndarray, traversable: np.ndarray, n: int) -> np.ndarray:
    """``(n, 3)`` int64 pixel counts per superpixel of truth -1 (ignored), 0 and 1: one
    ``bincount`` of ``3 * segment + truth + 1`` instead of one weighted pass per class."""
    seg = np.asarray(segments).ravel()
    t = np.asarray(traversable).ravel()
    if t.shape != seg.shape:
        raise ValueError(f"traversable has {t.size} pixels but segments have {seg.size}")
    if t.dtype.kind not in "iub":
        raise ValueError(f"traversable must be an integer mask (-1, 0, 1), got dtype {t.dtype}")
    if t.size and (int(t.min()) < IGNORE or int(t.max()) > 1):
        raise ValueError(f"traversable must hold -1 (ignored), 0 or 1, got {int(t.min())}..{int(t.max())}")
    code = seg.astype(np.intp) * 3
    code += t
    code += 1
    return np.bincount(code, minlength=3 * n).reshape(n, 3)


def _majority(counts: np.ndarray) -> np.ndarray:
    ignored, pos = counts[:, 0], counts[:, 2]
    total = counts.sum(1)
    valid = total - ignored
    out = np.where(pos >= 0.5 * valid, 1, 0).astype(np.int8)
    out[ignored > 0.5 * total] = IGNORE
    return out


def roc_auc(y: np.ndarray, score: np.ndarray) -> float:
    """ROC AUC of ``score`` for the binary truth ``y`` (1 positive, 0 negative), ties counted half.

    The Mann-Whitney form: the positives' mid-ranks (``scipy.stats.rankdata``), so one sort
    instead of the ROC curve ``sklearn.metrics.roc_auc_score`` builds (with its input checks, it
    was the pipeline's largest simulation-only cost); equal to it to
    rounding (tested to 1e-12, ties included). Rank sums are exact in float64, so the only
    rounding is the final division.

    Raises:
        ValueError: when ``y`` holds other values than 0 and 1, or only one of them, or the
            shapes differ.
    """
    from scipy.stats import rankdata

    y = np.asarray(y)
    score = np.asarray(score, dtype=np.float64)
    if y.shape != score.shape or y.ndim != 1:
        raise ValueError(f"y and score must be 1-D of one length, got {y.shape} and {score.shape}")
    pos = y == 1
    n_pos = int(pos.sum())
    n_neg = int((y == 0).sum())
    if n_pos + n_neg != y.size:
        raise ValueError("y must hold 0 (negative) and 1 (positive) only")
    if n_pos == 0 or n_neg == 0:
        raise ValueError("ROC AUC needs both classes in y")
    rank_sum = float(rankdata(score)[pos].sum())
    return (rank_sum - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg)


def finite_auc(y: np.ndarray, p: np.ndarray) -> float | None:
    """:func:`roc_auc` over the finite scores; None when they hold fewer than two classes."""
    keep = np.isfinite(p)
    y, p = y[keep], p[keep]
    if y.size == 0 or y.min() == y.max():
        return None
    return roc_auc(y, p)


class PooledROC:
    """The pooled ROC of scores in [0, 1] from per-bin counts of each class, so that a run of any
    length keeps ``2 * bins`` counts instead of every scored superpixel.

    Scores in one bin count as ties (half a pair each), so the AUC is exact when the scores are
    distinct bins apart and otherwise differs from :func:`roc_auc` by at most half the share of
    positive-negative pairs that share a bin (within 1e-3 of it for 20,000 continuous scores at
    4096 bins, tested). Non-finite scores are left out, as :func:`finite_auc` leaves them.
    """

    def __init__(self, bins: int = 4096) -> None:
        if bins < 2:
            raise ValueError(f"bins must be >= 2, got {bins}")
        self.bins = bins
        self.counts = np.zeros((2, bins), np.int64)  # [negatives, positives] per bin

    @property
    def n(self) -> int:
        return int(self.counts.sum())

    def add(self, y: np.ndarray, p: np.ndarray) -> None:
        """Count ``(n,)`` truths (0, 1) and scores ``(n,)``; scores outside [0, 1] go to the end bins."""
        y, p = np.asarray(y), np.asarray(p, dtype=np.float64)
        if y.shape != p.shape:
            raise ValueError(f"y and p must have one shape, got {y.shape} and {p.shape}")
        keep = np.isfinite(p) & ((y == 0) | (y == 1))
        b = np.clip((p[keep] * self.bins).astype(np.int64), 0, self.bins - 1)
        self.counts += np.bincount(y[keep].astype(np.int64) * self.bins + b, minlength=2 * self.bins).reshape(2, -1)

    def merge(self, other: PooledROC) -> None:
        """Add the counts of ``other`` (the same bins): the ROC of both sets of scores pooled."""
        if other.bins != self.bins:
            raise ValueError(f"cannot merge {other.bins} bins into {self.bins}")
        self.counts += other.counts

    def auc(self) -> float | None:
        """ROC AUC, ties within a bin counted half; None without both classes."""
        neg, pos = self.counts
        n_neg, n_pos = int(neg.sum()), int(pos.sum())
        if n_neg == 0 or n_pos == 0:
            return None
        below = np.cumsum(neg) - neg  # negatives in lower bins
        return float((pos * (below + 0.5 * neg)).sum() / (n_pos * n_neg))

    def roc(self) -> tuple[np.ndarray, np.ndarray]:
        """``(fpr, tpr)`` from the highest threshold down, starting at (0, 0)."""
        neg, pos = self.counts[:, ::-1]
        used = (neg + pos) > 0
        fpr = np.r_[0.0, np.cumsum(neg[used]) / max(int(neg.sum()), 1)]
        tpr = np.r_[0.0, np.cumsum(pos[used]) / max(int(pos.sum()), 1)]
        return fpr, tpr


class Evaluator:
    """Scores frames against their ground truth: an observer of the pipeline's feed
    (``onboard.core.pipeline.FeedObserver``) that holds the last ``keep`` frame results and
    scores each truth that follows one."""

    def __init__(self, camera: CameraModel, score_max_distance_m: float, keep: int = 16) -> None:
        self._recent: deque[FrameResult] = deque(maxlen=keep)
        self._score_row = near_field_row(camera, score_max_distance_m)
        self._row_of_pixel = np.repeat(np.arange(camera.height, dtype=np.float64), camera.width)

    @classmethod
    def for_config(cls, config: Any, camera: CameraModel) -> Evaluator:
        """The evaluator of a :class:`~onboard.config.vehicle.Config`: its near field is
        ``perception.score_max_distance_m`` ahead."""
        return cls(camera, config.perception.score_max_distance_m)

    def observe(self, message: Any, outputs: list[Any], /) -> list[FrameMetrics]:
        """Keep the frame results among ``outputs``; a ``FrameTruth`` gives its frame's metrics
        (nothing when that frame is not held)."""
        for out in outputs:
            if isinstance(out, FrameResult):
                self.add(out)
        if isinstance(message, FrameTruth):
            metrics = self.score(message)
            return [] if metrics is None else [metrics]
        return []

    def add(self, result: FrameResult) -> None:
        self._recent.append(result)

    def score(self, truth: FrameTruth) -> FrameMetrics | None:
        """The metrics of the held frame ``truth`` belongs to; None when it is not held."""
        result = next((r for r in self._recent if r.frame_id == truth.frame_id), None)
        if result is None:
            return None
        n = len(next(iter(result.p.values())))
        counts = truth_counts(result.segments, truth.traversable, n)
        y_all = _majority(counts)
        known = y_all != IGNORE
        full = {name: finite_auc(y_all[known], p[known]) for name, p in result.p.items()}
        keep = known
        if self._score_row is not None:
            # centroid row of each superpixel (row sums are whole numbers: exact in any order)
            rows = np.bincount(result.segments.ravel(), weights=self._row_of_pixel, minlength=n)
            keep = known & (rows / np.maximum(counts.sum(1), 1) >= self._score_row)
        y = y_all[keep]
        ps = {name: p[keep] for name, p in result.p.items()}
        return FrameMetrics(frame_id=truth.frame_id, t=result.t, environment=truth.environment, y=y, p=ps,
                            auc={name: finite_auc(y, p) for name, p in ps.items()}, auc_full=full)


def near_field_row(camera: CameraModel, distance_m: float) -> float | None:
    """Image row (centre column) of flat ground ``distance_m`` ahead of the camera; superpixels
    whose centroid lies below it are scored (None: score the whole frame)."""
    if distance_m <= 0:
        return None
    cam = camera.position
    pixels, valid = camera.ground_to_pixels(np.array([[cam[0] + distance_m, cam[1]]]))
    return float(pixels[0, 1]) if valid[0] else None
