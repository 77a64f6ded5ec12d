"""Fitted traversability classifiers combined in log-odds (``learner.classifier = "knn_pu"``).

    logit p(x) = sum_i w_i logit p_i(x),     p_i clipped to [eps, 1 - eps]

With the Bhattacharyya kNN on INBC's clusters and the PU learner, the kNN carries what the
labelled samples say and the PU learner what the unlabelled near field says against them
(docs/ycor-benchmarks.md, "INBC at the centre").

The kNN's weight can follow the ground: :func:`footprint_look_alike_share` is the share of the
unlabelled near field that looks like the ground the robot drove (its nearest traversable sample
as near as the traversable samples' own nearest neighbours are to each other, in median), and
:func:`adaptive_knn_weight` turns it into the kNN's weight. The PU learner takes the unlabelled
near field as weighted negatives, which is right on a narrow trail through vegetation and wrong on
a wide road whose verges look like the footprint; there the kNN, which never sees the unlabelled
ground, is trusted instead.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.special import expit, logit

from inbc.traversability import NON_TRAVERSABLE, TRAVERSABLE, p_traversable

__all__ = ["EPS", "LOOK_ALIKE_CAP", "WEIGHT_RANGE", "LogOddsBlend", "adaptive_knn_weight", "blend_log_odds",
           "footprint_look_alike_share"]

#: each p is clipped to [EPS, 1 - EPS] before its logit
EPS = 1e-4


def blend_log_odds(ps: Sequence[np.ndarray], weights: Sequence[float] | np.ndarray, eps: float = EPS) -> np.ndarray:
    """``(n,)`` ``sum_i w_i logit(clip(p_i))`` of the ``(n,)`` p(traversable) arrays ``ps`` (an
    estimator of weight 0 is skipped)."""
    out = np.zeros(len(ps[0]))
    for w, p in zip(weights, ps):
        if w > 0:
            out += w * logit(np.clip(p, eps, 1 - eps))
    return out


#: the most rows of each side :func:`footprint_look_alike_share` compares (evenly spaced)
LOOK_ALIKE_CAP = 256
#: the range :func:`adaptive_knn_weight` clips the kNN's weight to: neither learner is left out
WEIGHT_RANGE = (0.05, 0.95)


def _evenly(rows: np.ndarray, cap: int) -> np.ndarray:
    return rows if len(rows) <= cap else rows[np.linspace(0, len(rows) - 1, cap).astype(np.int64)]


def footprint_look_alike_share(traversable: np.ndarray, unlabelled: np.ndarray, blocks: Any = None,
                               cap: int = LOOK_ALIKE_CAP) -> float | None:
    """The share of ``unlabelled`` ``(m, B)`` histograms whose nearest row of ``traversable``
    ``(n, B)`` is at most as far (Bhattacharyya distance over ``blocks``,
    :func:`inbc.classifier.bhattacharyya_distance`) as the median distance of a traversable row to
    its nearest other one. At most ``cap`` rows of each, evenly spaced, are compared (two
    ``cap x cap`` distance matrices). Ground drawn like the footprint counts about half (its
    nearest-sample distances fall either side of the median), ground unlike it nearly none. None
    when there is no unlabelled row or fewer than two traversable ones."""
    import torch

    from inbc.classifier import bhattacharyya_distance

    if cap < 2:
        raise ValueError(f"cap must be >= 2, got {cap}")
    if len(unlabelled) == 0 or len(traversable) < 2:
        return None
    pos = torch.from_numpy(np.ascontiguousarray(_evenly(np.asarray(traversable), cap), dtype=np.float32))
    unl = torch.from_numpy(np.ascontiguousarray(_evenly(np.asarray(unlabelled), cap), dtype=np.float32))
    among = np.asarray(bhattacharyya_distance(pos, pos, blocks))  # tensors in: float32 tensors out
    np.fill_diagonal(among, np.inf)
    scale = float(np.median(among.min(1)))
    return float((np.asarray(bhattacharyya_distance(unl, pos, blocks)).min(1) <= scale).mean())


def adaptive_knn_weight(share: float | None, gain: float, fallback: float) -> float:
    """The kNN's log-odds weight ``clip(gain * share, *WEIGHT_RANGE)``; ``fallback`` when the
    share is None (no unlabelled ground, or under two traversable samples)."""
    if share is None:
        return fallback
    return float(np.clip(gain * share, *WEIGHT_RANGE))


class LogOddsBlend:
    """``estimators``: fitted binary classifiers (``predict_proba`` and ``classes_`` holding
    :data:`~inbc.traversability.TRAVERSABLE`), ``weights``: one per estimator, >= 0, not all 0;
    ``eps``: the clip of each p before the logit, so one confident estimator cannot outvote the
    others without bound."""

    def __init__(self, estimators: Sequence[Any], weights: Sequence[float], eps: float = EPS) -> None:
        w = np.asarray(weights, np.float64)
        if len(estimators) == 0 or w.shape != (len(estimators),):
            raise ValueError(f"one weight per estimator: {len(estimators)} estimators, weights of shape {w.shape}")
        if (w < 0).any() or not np.isfinite(w).all() or w.sum() <= 0:
            raise ValueError(f"weights must be finite, >= 0 and not all 0, got {list(w)}")
        if not 0.0 < eps < 0.5:
            raise ValueError(f"eps must be in (0, 0.5), got {eps}")
        self.estimators, self.weights, self.eps = list(estimators), w, float(eps)
        self.classes_ = np.array([NON_TRAVERSABLE, TRAVERSABLE])

    def decision_function(self, X: Any) -> np.ndarray:
        """``(n,)`` the weighted sum of the estimators' log-odds of traversable."""
        used = [(w, est) for w, est in zip(self.weights, self.estimators) if w > 0]
        return blend_log_odds([p_traversable(est, X) for _, est in used], [w for w, _ in used], self.eps)

    def predict_proba(self, X: Any) -> np.ndarray:
        """``(n, 2)``: p(non-traversable), p(traversable) (columns ``classes_``)."""
        p = expit(self.decision_function(X))
        return np.column_stack((1.0 - p, p))
