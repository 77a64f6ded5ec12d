"""Positive-unlabelled traversability in INBC's own terms: each cluster's share of traversable ground.

INBC clusters the labelled and the unlabelled superpixels alike. Only a fraction of the traversable
ground is ever labelled (the footprint covers a strip of it), so a cluster's share of labelled
traversable members is not its traversability. Elkan and Noto (KDD 2008) relate the two through
the labelling rate ``c = p(labelled | traversable)``: ``p(traversable | x) = p(labelled | x) / c``.
Here that holds per cluster, with the counts giving its uncertainty:

- the members of cluster ``k``: ``n_k`` in all, ``l_k`` labelled traversable, ``m_k`` labelled
  non-traversable; the ``n_k - m_k`` others may be traversable, each labelled with probability
  ``c`` if it is, so ``l_k ~ Binomial(n_k - m_k, c theta_k)`` for the share ``theta_k`` of
  traversable ground among them;
- ``c`` is Elkan and Noto's first estimator at the cluster level, the mean of
  ``g_k = l_k / (n_k - m_k)`` over the labelled traversable samples (``label_rate``: a fixed value
  instead);
- ``theta_k``'s posterior under a ``Beta(a, b)`` prior and that likelihood is evaluated on a grid
  of ``GRID`` points (it is not conjugate in ``theta`` once ``c < 1``): its mean and standard
  deviation are the cluster's traversability and uncertainty, and the cluster's p(traversable) is
  ``theta_k (n_k - m_k) / n_k`` (its known negatives are not).

A new superpixel is classified through INBC's posterior predictive responsibilities:
``p(traversable | x) = sum_k p(k | x) p_k``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from sklearn.utils.validation import check_is_fitted

from inbc.classifier import Blocks
from inbc.pu_classifier import NEGATIVE, POSITIVE, UNLABELLED, hellinger_embedding
from inbc.traversability import CLASSES, TraversabilityClassifier, check_labels

__all__ = ["ClusterPU", "ClusterTraversability", "cluster_traversability", "labelling_rate"]

GRID = 201  # points of the theta grid in [0, 1]


@dataclass(frozen=True)
class ClusterTraversability:
    """Per cluster (``(K,)`` each): ``p`` p(traversable) of a member, ``theta`` the posterior mean
    share of traversable ground among its not-known-negative members, ``std`` its posterior
    standard deviation; ``label_rate`` the ``c`` used."""

    p: np.ndarray
    theta: np.ndarray
    std: np.ndarray
    label_rate: float


def labelling_rate(n_pos: np.ndarray, n_open: np.ndarray) -> float:
    """Elkan and Noto's ``e1`` at the cluster level: the mean, over the labelled traversable
    samples, of their cluster's labelled share ``g_k = l_k / (n_k - m_k)``; NaN with no positive."""
    n_pos, n_open = np.asarray(n_pos, np.float64), np.asarray(n_open, np.float64)
    total = n_pos.sum()
    if total <= 0:
        return float("nan")
    g = np.divide(n_pos, n_open, out=np.zeros_like(n_pos), where=n_open > 0)
    return float((n_pos * g).sum() / total)


def cluster_traversability(n_pos: Any, n_neg: Any, n_all: Any, label_rate: float | None = None,
                           prior: tuple[float, float] = (1.0, 1.0)) -> ClusterTraversability:
    """PU estimate of each cluster's traversability from its member counts (module docstring).

    Args:
        n_pos, n_neg, n_all: ``(K,)`` labelled traversable, labelled non-traversable and all
            members of each cluster.
        label_rate: ``c`` in ``(0, 1]``; None estimates it (:func:`labelling_rate`).
        prior: ``(a, b)`` of the Beta prior on each cluster's share.
    """
    k, m, n = (np.asarray(v, np.float64).ravel() for v in (n_pos, n_neg, n_all))
    if not (k.shape == m.shape == n.shape):
        raise ValueError(f"n_pos, n_neg, n_all must have one shape, got {k.shape}, {m.shape}, {n.shape}")
    if (k < 0).any() or (m < 0).any() or (k + m > n).any():
        raise ValueError("counts must be >= 0 with n_pos + n_neg <= n_all in every cluster")
    a, b = prior
    if not (a > 0 and b > 0):
        raise ValueError(f"prior must be two positive numbers, got {prior}")
    open_ = n - m
    c = labelling_rate(k, open_) if label_rate is None else float(label_rate)
    if not np.isfinite(c):  # no labelled traversable sample: the prior alone
        c = 1.0
    if not 0.0 < c <= 1.0:
        raise ValueError(f"label_rate must be in (0, 1], got {c}")
    theta = np.linspace(0.0, 1.0, GRID)[None, :]
    q = np.clip(c * theta, 1e-12, 1.0 - 1e-12)
    log_post = ((a - 1) * np.log(np.clip(theta, 1e-12, None)) + (b - 1) * np.log(np.clip(1 - theta, 1e-12, None))
                + k[:, None] * np.log(q) + (open_ - k)[:, None] * np.log1p(-q))
    w = np.exp(log_post - log_post.max(1, keepdims=True))
    w /= w.sum(1, keepdims=True)
    mean = (w * theta).sum(1)
    std = np.sqrt(np.maximum((w * theta ** 2).sum(1) - mean ** 2, 0.0))
    p = np.divide(mean * open_, n, out=np.full_like(mean, a / (a + b)), where=n > 0)
    return ClusterTraversability(p=p, theta=mean, std=std, label_rate=c)


class ClusterPU(TraversabilityClassifier):
    """INBC clusters of labelled and unlabelled histograms, each cluster's traversability estimated
    positive-unlabelled (scikit-learn estimator API; ``predict_proba`` returns ``(n, 2)``).

    The histograms are mapped to their Hellinger embedding (per block), projected to
    ``n_components`` by a PCA fitted on the first batch, and clustered by ``inbc.INBC``.

    Args:
        n_components: PCA dimensions INBC clusters (0: the whole embedding).
        alpha: INBC's concentration.
        label_rate: the labelling rate ``c``; None estimates it from the counts.
        prior: Beta prior ``(a, b)`` on a cluster's traversable share.
        blocks: the histogram blocks (as ``inbc.bhattacharyya_distance`` takes them).
        random_state: INBC's and the PCA's seed.
    """

    # the fitted parts, set by the first partial_fit
    _pca: Any
    _inbc: Any
    _labels: np.ndarray
    _ids: np.ndarray

    def __init__(self, n_components: int = 8, alpha: float = 1.0, label_rate: float | None = None,
                 prior: tuple[float, float] = (1.0, 1.0), blocks: Blocks = None, random_state: int = 0):
        self.n_components = n_components
        self.alpha = alpha
        self.label_rate = label_rate
        self.prior = prior
        self.blocks = blocks
        self.random_state = random_state

    def _check(self, X: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
        width = getattr(X, "shape", (0, None))[-1] if getattr(X, "ndim", 2) == 2 else None
        if hasattr(self, "n_features_in_") and width is not None and width != self.n_features_in_:
            raise ValueError(f"X has {width} features, but {type(self).__name__} is expecting "
                             f"{self.n_features_in_} features as input")
        E = hellinger_embedding(X, self.blocks)
        labels = check_labels(y, E.shape[0], (POSITIVE, NEGATIVE, UNLABELLED),
                              "labels must be 1 (traversable), 0 (non-traversable) or -1 (unlabelled)")
        return E, labels.astype(np.int64)

    def _project(self, E: np.ndarray) -> np.ndarray:
        return E if self._pca is None else self._pca.transform(E)

    def fit(self, X: Any, y: Any) -> ClusterPU:
        """Forget everything, then :meth:`partial_fit` ``X (n, D)`` with labels ``y (n,)`` (1, 0, -1)."""
        for name in ("n_features_in_", "classes_", "_pca", "_inbc", "_labels", "_ids"):
            self.__dict__.pop(name, None)
        return self.partial_fit(X, y)

    def partial_fit(self, X: Any, y: Any, classes: Any = None) -> ClusterPU:
        """Add ``X (n, D)`` with labels ``y (n,)`` to the clustering and re-estimate every cluster.
        A failed call leaves the fitted state as it was. ``classes``: scikit-learn's argument,
        which can only be ``[0, 1]`` here (the traversability classes)."""
        if classes is not None and not np.array_equal(np.sort(np.asarray(classes)), CLASSES):
            raise ValueError(f"classes must be [0, 1] (non-traversable, traversable), got {classes!r}")
        from sklearn.decomposition import PCA

        from inbc import INBC

        E, y = self._check(X, y)
        first = not hasattr(self, "_inbc")
        if first:
            k = min(self.n_components, E.shape[1], E.shape[0])
            pca = PCA(k, random_state=self.random_state).fit(E) if 0 < k < E.shape[1] else None
            model = INBC(alpha=self.alpha, random_state=self.random_state)
        else:
            pca, model = self._pca, self._inbc
        self._pca = pca
        Z = self._project(E)
        model.partial_fit(Z)  # all or nothing (INBC's contract)
        self._inbc = model
        self.n_features_in_ = E.shape[1]
        self.classes_ = CLASSES
        self._labels = y if first else np.r_[self._labels, y]
        self._ids = np.asarray(model.last_ids_, np.int64) if first else np.r_[self._ids, model.last_ids_]
        self._estimate()
        return self

    def _estimate(self) -> None:
        ids, cluster = np.asarray(self._inbc.point_ids_), np.asarray(self._inbc.labels_)
        order = np.argsort(ids, kind="stable")
        of_sample = cluster[order][np.searchsorted(ids[order], self._ids)]
        K = self._inbc.n_clusters_
        count = lambda mask: np.bincount(of_sample[mask], minlength=K)
        est = cluster_traversability(count(self._labels == POSITIVE), count(self._labels == NEGATIVE),
                                     count(np.ones_like(self._labels, bool)), self.label_rate, self.prior)
        self.cluster_p_, self.cluster_theta_, self.cluster_std_, self.label_rate_ = (
            est.p,
            est.theta,
            est.std,
            est.label_rate,
        )

    def cluster_responsibilities(self, X: Any) -> np.ndarray:
        """``(n, K)`` INBC's posterior probability of each cluster for each histogram of ``X``."""
        check_is_fitted(self, "_inbc")
        E, _ = self._check(X, np.full(np.asarray(X).shape[0], UNLABELLED))
        return self._inbc.predict_proba(self._project(E))

    def _p_traversable(self, X: Any) -> np.ndarray:
        """``(n,)`` p(traversable) through the responsibilities."""
        return np.clip(self.cluster_responsibilities(X) @ self.cluster_p_, 0.0, 1.0)
