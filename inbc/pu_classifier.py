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
superpixel) there is nothing to rank against: p(traversable) is ``prior`` (0.5) for every query.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse
from sklearn.linear_model import LogisticRegression
from sklearn.utils.validation import check_is_fitted

from inbc.classifier import Blocks, _block_slices
from inbc.traversability import CLASSES, NON_TRAVERSABLE, TRAVERSABLE, UNKNOWN, TraversabilityClassifier, check_labels

POSITIVE, NEGATIVE, UNLABELLED = TRAVERSABLE, NON_TRAVERSABLE, UNKNOWN


def hellinger_embedding(X: Any, blocks: Blocks = None) -> np.ndarray:
    """``(n, D)`` float64 ``sqrt(h / sum h)`` per block of the ``(n, D)`` non-negative histograms ``X``."""
    if scipy.sparse.issparse(X):
        raise ValueError("sparse input is not supported; histograms are dense (n, D) arrays")
    X = np.asarray(X)
    if np.iscomplexobj(X):
        raise ValueError("Complex data not supported: histograms must hold real bins")
    try:
        X = X.astype(np.float64, copy=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"histograms must be numeric: {exc}") from None
    if X.ndim != 2:
        raise ValueError(f"histograms must be (n, D), got shape {X.shape}. Reshape your data with "
                         "X.reshape(1, -1) for one histogram")
    if not np.isfinite(X).all():
        raise ValueError("histograms must be finite and non-negative (no NaN or inf)")
    if (X < 0).any():
        raise ValueError("Negative values in data: histograms must be finite and non-negative")
    if X.shape[1] == 0:
        raise ValueError(f"histograms have no bins: found array with 0 feature(s) (shape={X.shape}) while a "
                         "minimum of 1 is required.")
    out = np.empty_like(X)
    for s in _block_slices(blocks, X.shape[1]):
        mass = X[:, s].sum(1, keepdims=True)
        if (mass <= 0).any():
            raise ValueError(f"a histogram has no mass in block {s.start}:{s.stop}")
        out[:, s] = np.sqrt(X[:, s] / mass)
    return out


class PULogistic(TraversabilityClassifier):
    """Positive-unlabelled logistic traversability classifier (a scikit-learn binary classifier:
    ``classes_`` ``[0, 1]``, ``predict_proba`` ``(n, 2)``, ``decision_function`` ``(n,)``).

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
        if Z.shape[0] == 0:
            raise ValueError(f"PULogistic found array with 0 sample(s) (shape={Z.shape}) while a minimum of 1 is "
                             "required.")
        y = check_labels(y, Z.shape[0], (POSITIVE, NEGATIVE, UNLABELLED),
                         "labels must be 1 (traversable), 0 (non-traversable) or -1 (unlabelled)", name="labels")
        weight = np.where(y == UNLABELLED, self.unlabelled_weight, 1.0)
        target = (y == POSITIVE).astype(np.int64)
        pos, rest = weight[target == 1].sum(), weight[target == 0].sum()
        self.n_features_in_, self.classes_ = Z.shape[1], CLASSES.copy()
        if pos <= 0 or rest <= 0:  # nothing to rank against
            self.coef_, self.intercept_ = np.zeros(Z.shape[1]), None
            return self
        weight = np.where(target == 1, weight * (rest / pos), weight)  # both sides weigh the same
        # Newton-Cholesky: exact Newton steps on a small dense problem, 2-5 iterations, a fraction
        # of lbfgs's time on these sizes (docs/inbc.md)
        model = LogisticRegression(C=self.C, solver="newton-cholesky", max_iter=100).fit(
            Z, target, sample_weight=weight / weight.mean()
        )
        self.coef_, self.intercept_ = model.coef_[0].copy(), float(model.intercept_[0])
        return self

    def decision_function(self, X: Any) -> np.ndarray:
        """``(n,)`` the log-odds of "labelled traversable" of ``X (n, D)`` (0 when the fit had one side only)."""
        check_is_fitted(self, "coef_")
        n_features = np.shape(X)[-1] if np.ndim(X) == 2 else None
        if n_features is not None and n_features != self.n_features_in_:
            raise ValueError(f"X has {n_features} features, but PULogistic is expecting {self.n_features_in_} "
                             "features as input (histogram bins)")
        Z = hellinger_embedding(X, self.blocks)
        if self.intercept_ is None:
            return np.zeros(Z.shape[0])
        return Z @ self.coef_ + self.intercept_

    def _p_traversable(self, X: Any) -> np.ndarray:
        """``(n,)`` p(traversable): the balanced logistic posterior, or ``prior`` after a one-sided fit."""
        score = self.decision_function(X)
        if self.intercept_ is None:
            return np.full(score.shape, float(self.prior))
        return 1.0 / (1.0 + np.exp(-score))

    def state_dict(self) -> dict[str, np.ndarray]:
        """Arrays that :meth:`load_state_dict` restores (for safetensors model files)."""
        check_is_fitted(self, "coef_")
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
        self.classes_ = CLASSES.copy()
        return self
