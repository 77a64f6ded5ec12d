"""Fitted traversability classifiers combined in log-odds (``learner.classifier = "knn_pu"``).

    logit p(x) = sum_i w_i logit p_i(x),     p_i clipped to [eps, 1 - eps]

With the Bhattacharyya kNN on INBC's clusters and the PU learner, the kNN carries what the
labelled samples say and the PU learner what the unlabelled near field says against them
(docs/ycor-benchmarks.md, "INBC at the centre").
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.special import expit, logit

from inbc.traversability import NON_TRAVERSABLE, TRAVERSABLE, p_traversable

__all__ = ["EPS", "LogOddsBlend", "blend_log_odds"]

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
