"""A positive-unlabelled traversability classifier on the Hellinger embedding of the histograms.

The robot's labels are lopsided: dense positives (its footprint), sparse negatives (events, the
horizon rule) and, in every frame, many superpixels it has seen but not labelled. A kNN on the
labelled samples alone turns this into a distance to the driven ground. :class:`PULogistic` uses
the unlabelled superpixels too: it is a logistic regression of "labelled traversable" against
"labelled non-traversable or unlabelled" (the biased-classifier form of positive-unlabelled
learning, Elkan and Noto, KDD 2008): when the footprint samples are a fair draw of the traversable
ground, ``p(labelled | x)`` is a constant times ``p(traversable | x)``, so it ranks the way the
posterior does. The unlabelled samples get a smaller weight than the negatives
(``unlabelled_weight``): they are mostly traversable ground the robot has not driven yet.

Inputs are the per-block-normalised histograms of the Bhattacharyya kNN (``(n, D)``, blocks as
``inbc.classifier.bhattacharyya_distance`` takes them). They are mapped to ``sqrt(h / sum_block h)``
per block, the Hellinger embedding, where the Euclidean distance is the Bhattacharyya (Hellinger)
distance of eq. 23 per block: a linear model there is a learned direction in the same geometry
the kNN uses. The logistic regression is scikit-learn's (``newton-cholesky``, L2 penalty ``1 / C``); positives
and the rest weigh the same in total (``class_weight``-style balancing on the sample weights).

With no sample of one side (no footprint yet, or nothing but footprint and no unlabelled
superpixel) there is nothing to rank against: ``predict_proba`` returns ``prior`` (0.5) for
every query.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.linear_model import LogisticRegression

from inbc.classifier import Blocks, _block_slices

POSITIVE, NEGATIVE, UNLABELLED = 1, 0, -1


def hellinger_embedding(H: Any, blocks: Blocks = None) -> np.ndarray:
    """``(n, D)`` float64 ``sqrt(h / sum h)`` per block of the ``(n, D)`` non-negative histograms."""
    H = np.asarray(H, dtype=np.float64)
    if H.ndim != 2:
        raise ValueError(f"histograms must be (n, D), got shape {H.shape}")
    if not np.isfinite(H).all() or (H < 0).any():
        raise ValueError("histograms must be finite and non-negative")
    out = np.empty_like(H)
    for s in _block_slices(blocks, H.shape[1]):
        mass = H[:, s].sum(1, keepdims=True)
        if (mass <= 0).any():
            raise ValueError(f"a histogram has no mass in block {s.start}:{s.stop}")
        out[:, s] = np.sqrt(H[:, s] / mass)
    return out


class PULogistic:
    """Positive-unlabelled logistic traversability classifier (scikit-learn estimator API).

    Args:
        unlabelled_weight: weight of an unlabelled sample relative to a labelled negative (0: the
            unlabelled samples are ignored, a plain positive-negative logistic regression).
        C: inverse L2 penalty of the logistic regression.
        blocks: the histogram blocks (as ``bhattacharyya_distance`` takes them; None: one block).
        prior: p(traversable) returned when one side has no sample.
    """

    def __init__(self, unlabelled_weight: float = 0.5, C: float = 1.0, blocks: Blocks = None, prior: float = 0.5):
        self.unlabelled_weight = unlabelled_weight
        self.C = C
        self.blocks = blocks
        self.prior = prior

    def _check_params(self) -> None:
        if not (np.isfinite(self.unlabelled_weight) and self.unlabelled_weight >= 0):
            raise ValueError(f"unlabelled_weight must be >= 0, got {self.unlabelled_weight}")
        if not (np.isfinite(self.C) and self.C > 0):
            raise ValueError(f"C must be > 0, got {self.C}")
        if not 0.0 <= self.prior <= 1.0:
            raise ValueError(f"prior must be in [0, 1], got {self.prior}")

    def fit(self, X: Any, y: Any) -> PULogistic:
        """Fit on ``(n, D)`` histograms with labels ``(n,)``: 1 traversable, 0 non-traversable,
        -1 unlabelled. A failed fit leaves the fitted state as it was."""
        self._check_params()
        Z = hellinger_embedding(X, self.blocks)
        y = np.asarray(y)
        if y.shape != (Z.shape[0],):
            raise ValueError(f"labels must be ({Z.shape[0]},), got shape {y.shape}")
        if not np.isin(y, (POSITIVE, NEGATIVE, UNLABELLED)).all():
            raise ValueError("labels must be 1 (traversable), 0 (non-traversable) or -1 (unlabelled)")
        weight = np.where(y == UNLABELLED, self.unlabelled_weight, 1.0)
        target = (y == POSITIVE).astype(np.int64)
        pos, rest = weight[target == 1].sum(), weight[target == 0].sum()
        self.n_features_in_ = Z.shape[1]
        if pos <= 0 or rest <= 0:  # nothing to rank against
            self.coef_, self.intercept_ = np.zeros(Z.shape[1]), None
            return self
        weight = np.where(target == 1, weight * (rest / pos), weight)  # both sides weigh the same
        # Newton-Cholesky: exact Newton steps on a small dense problem, 2-5 iterations, about a
        # quarter of lbfgs's time here (8 against 35 ms for 3,000 x 52, one thread)
        model = LogisticRegression(C=self.C, solver="newton-cholesky", max_iter=100).fit(Z, target, sample_weight=weight / weight.mean())
        self.coef_, self.intercept_ = model.coef_[0].copy(), float(model.intercept_[0])
        return self

    def decision_function(self, X: Any) -> np.ndarray:
        """``(n,)`` the log-odds of "labelled traversable" (0 when the fit had one side only)."""
        if not hasattr(self, "coef_"):
            raise ValueError("PULogistic is not fitted; call fit first")
        Z = hellinger_embedding(X, self.blocks)
        if Z.shape[1] != self.n_features_in_:
            raise ValueError(f"histograms have {Z.shape[1]} bins, the classifier was fitted on {self.n_features_in_}")
        if self.intercept_ is None:
            return np.zeros(Z.shape[0])
        return Z @ self.coef_ + self.intercept_

    def predict_proba(self, X: Any) -> np.ndarray:
        """``(n,)`` p(traversable): the balanced logistic posterior, or ``prior`` after a one-sided fit."""
        score = self.decision_function(X)
        if self.intercept_ is None:
            return np.full(score.shape, float(self.prior))
        return 1.0 / (1.0 + np.exp(-score))

    def predict(self, X: Any, threshold: float = 0.5) -> np.ndarray:
        """``(n,)`` int64: 1 where ``p(traversable) >= threshold``, else 0."""
        return (self.predict_proba(X) >= threshold).astype(np.int64)

    def state_dict(self) -> dict[str, np.ndarray]:
        """Arrays that :meth:`load_state_dict` restores (for safetensors model files)."""
        if not hasattr(self, "coef_"):
            raise ValueError("PULogistic is not fitted; call fit first")
        fitted = self.intercept_ is not None
        return {"coef": np.asarray(self.coef_, np.float64),
                "intercept": np.array([self.intercept_ if fitted else 0.0]),
                "fitted_both_sides": np.array([1.0 if fitted else 0.0]),
                "params": np.array([self.unlabelled_weight, self.C, self.prior], np.float64)}

    def load_state_dict(self, state: dict[str, Any]) -> PULogistic:
        """Restore a :meth:`state_dict` (the blocks are the caller's, as at construction)."""
        try:
            coef = np.asarray(state["coef"], np.float64).ravel()
            intercept = float(np.asarray(state["intercept"]).ravel()[0])
            both = bool(np.asarray(state["fitted_both_sides"]).ravel()[0])
            self.unlabelled_weight, self.C, self.prior = (float(v) for v in np.asarray(state["params"]).ravel()[:3])
        except (KeyError, IndexError, ValueError) as exc:
            raise ValueError(f"not a PULogistic state: {exc}") from None
        if not np.isfinite(coef).all():
            raise ValueError("PULogistic state: coef is not finite")
        self.coef_, self.intercept_, self.n_features_in_ = coef, (intercept if both else None), coef.size
        return self
