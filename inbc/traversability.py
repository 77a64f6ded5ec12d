"""The contract of inbc's traversability classifiers: scikit-learn's binary classifier.

Labels: ``1`` traversable, ``0`` non-traversable, ``-1`` unknown (a sample or cluster with no
label, accepted in training data where a classifier says so). ``classes_`` is ``[0, 1]``,
``predict_proba(X)`` is ``(n, 2)`` with its columns in that order (non-traversable,
traversable), and :func:`p_traversable` takes the traversable column of any fitted binary
classifier, scikit-learn's own included.

Inputs are histograms (non-negative bins, per block), so the scikit-learn tags say
``positive_only`` and binary only.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils.multiclass import type_of_target
from sklearn.utils.validation import column_or_1d

__all__ = ["CLASSES", "NON_TRAVERSABLE", "TRAVERSABLE", "UNKNOWN", "TraversabilityClassifier", "check_labels",
           "p_traversable"]

TRAVERSABLE = 1
NON_TRAVERSABLE = 0
UNKNOWN = -1
CLASSES = np.array([NON_TRAVERSABLE, TRAVERSABLE], dtype=np.int64)


class TraversabilityClassifier(ClassifierMixin, BaseEstimator):
    """A binary traversability classifier on histograms: subclasses compute p(traversable)
    ``(n,)`` in ``_p_traversable(X)`` and set ``classes_`` (:data:`CLASSES`) in ``fit``; this gives
    ``predict_proba`` and ``predict``."""

    def _p_traversable(self, X: Any) -> np.ndarray:
        raise NotImplementedError

    def predict_proba(self, X: Any) -> np.ndarray:
        """``(n, 2)`` float64: p(non-traversable), p(traversable) of each row of ``X (n, B)``
        (columns ``classes_``)."""
        p = self._p_traversable(X)
        return np.column_stack((1.0 - p, p))

    def predict(self, X: Any, threshold: float = 0.5) -> np.ndarray:
        """``(n,)`` int64: 1 where p(traversable) ``>= threshold``, else 0."""
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"threshold must be in [0, 1], got {threshold}")
        return (self._p_traversable(X) >= threshold).astype(np.int64)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.positive_only = True
        tags.classifier_tags.multi_class = False
        return tags


def check_labels(y: Any, n_samples: int, allowed: tuple[int, ...], rule: str, name: str = "y") -> np.ndarray:
    """``y`` as an ``(n_samples,)`` array of labels among ``allowed``, or one ``ValueError`` (with
    scikit-learn's wording for a missing, continuous or multiclass target; ``rule`` says which
    labels are allowed). A column vector is taken, with scikit-learn's ``DataConversionWarning``."""
    if y is None:
        raise ValueError("this classifier requires y to be passed, but the target y is None")
    labels = np.asarray(y.detach().cpu().numpy() if hasattr(y, "detach") else y)
    if labels.ndim == 2 and labels.shape[1] == 1:
        labels = column_or_1d(labels, warn=True)
    if labels.shape != (n_samples,):
        raise ValueError(f"{name} must be ({n_samples},) to match X, got shape {labels.shape}")
    if labels.size and labels.dtype.kind == "f" and type_of_target(labels) == "continuous":
        raise ValueError(f"Unknown label type: continuous. {rule}")
    if not np.isin(labels, allowed).all():
        raise ValueError(f"Only binary classification is supported. {rule}")
    return labels


def p_traversable(clf: Any, X: Any) -> np.ndarray:
    """``(n,)`` p(traversable) of ``X`` by a fitted binary classifier ``clf``: the column of
    ``clf.predict_proba(X)`` whose class in ``clf.classes_`` is :data:`TRAVERSABLE`."""
    proba = clf.predict_proba(X)  # first: an unfitted classifier raises NotFittedError
    classes = list(np.asarray(clf.classes_).tolist())
    if TRAVERSABLE not in classes:
        raise ValueError(f"{type(clf).__name__} has classes {classes}, none of them {TRAVERSABLE} (traversable)")
    return np.ascontiguousarray(proba[:, classes.index(TRAVERSABLE)])
