"""The clustering methods INBC is measured against, each with its settings stated.

Every peer is a :class:`Peer`: ``peer.fit_predict(X, k, seed)`` returns one cluster index per row of
``X`` (rows in the order given: the benchmark shuffles them, which matters for the streaming peer).
``k`` is the true number of classes; only the oracle peers (k-means, Gaussian mixture) read it.

Settings (also in ``docs/bench-clustering.md``):

- ``KMeans``: scikit-learn, ``n_clusters=k``, ``n_init=10``, k-means++ (given the true k).
- ``GMM``: scikit-learn ``GaussianMixture``, ``n_components=k``, full covariances, k-means
  initialisation, ``max_iter=500`` (an oracle: it is told k).
- ``BGMM``: scikit-learn ``BayesianGaussianMixture`` with a Dirichlet-process prior
  (``weight_concentration_prior_type="dirichlet_process"``), ``n_components=20`` (an upper bound:
  twice the largest true k here, about three times S1-S3's 7; not read from the labels),
  ``weight_concentration_prior=1.0`` (the DP concentration, the same alpha INBC uses), full
  covariances, ``max_iter=100`` (scikit-learn's default), k-means initialisation. Clusters found =
  distinct predicted labels. A larger bound (30) left nearly every component in use and scored
  lower on seed1's S1/S2/S3 (0.34/0.79/0.30 against 0.48/0.89/0.41 with 20, 3 seeds).
- ``AP``: scikit-learn ``AffinityPropagation``, ``damping=0.9``, ``max_iter=1000``,
  ``convergence_iter=50``, preference = the median similarity (scikit-learn's default).
- ``DBSTREAM``: river's ``cluster.DBSTREAM`` fed one point at a time in the presentation order,
  then asked ``predict_one`` for every point. ``clustering_threshold`` r by a fixed label-free rule,
  :func:`dbstream_threshold`: the median distance from a point to its (2d)-th nearest neighbour
  (the "MinPts = 2 x dimension" k-distance rule of Sander et al. 1998 for DBSCAN's eps). The other
  settings are river's defaults (``fading_factor=0.01, cleanup_interval=2, minimum_weight=1,
  intersection_factor=0.3``). The defaults of the DBSTREAM authors' R package ``stream``
  (lambda 0.001, gaptime 1000, Cm 3, alpha 0.1) were also tried at the same threshold and scored
  lower on 12 of the 13 sets (mean ARI 0.44 against 0.54 over 5 orders), so river's stand.
"""
from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

BGMM_MAX_COMPONENTS = 20
BGMM_MAX_ITER = 100  # scikit-learn's default (it may stop before converging; the warning is silenced)
DBSTREAM_SETTINGS = {
    "fading_factor": 0.01,
    "cleanup_interval": 2,
    "minimum_weight": 1.0,
    "intersection_factor": 0.3,
}  # river's defaults
DBSTREAM_GRID = (0.5, 0.75, 1.0, 1.5)  # multiples of the rule's threshold, for the label-tuned upper bound


@dataclass(frozen=True)
class Peer:
    """A named clusterer: ``fit_predict(X, k, seed) -> labels (n,)``."""

    name: str
    fit_predict: Callable[[np.ndarray, int, int], np.ndarray]
    settings: str
    uses_true_k: bool = False
    streaming: bool = False  # order-dependent: the benchmark runs it on every presentation order
    deterministic: bool = False  # same result for any seed and order: one run is enough
    params: dict = field(default_factory=dict)


def kmeans(X: np.ndarray, k: int, seed: int) -> np.ndarray:
    from sklearn.cluster import KMeans

    return KMeans(n_clusters=k, n_init=10, random_state=seed).fit_predict(X)


def gmm(X: np.ndarray, k: int, seed: int) -> np.ndarray:
    from sklearn.mixture import GaussianMixture

    return GaussianMixture(n_components=k, covariance_type="full", max_iter=500, random_state=seed).fit(X).predict(X)


def bgmm(X: np.ndarray, k: int, seed: int, n_components: int = BGMM_MAX_COMPONENTS) -> np.ndarray:
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import BayesianGaussianMixture

    model = BayesianGaussianMixture(
        n_components=min(n_components, X.shape[0]),
        weight_concentration_prior_type="dirichlet_process",
        weight_concentration_prior=1.0,
        covariance_type="full",
        max_iter=BGMM_MAX_ITER,
        random_state=seed,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return model.fit(X).predict(X)


def affinity_propagation(X: np.ndarray, k: int, seed: int) -> np.ndarray:
    from sklearn.cluster import AffinityPropagation
    from sklearn.exceptions import ConvergenceWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return AffinityPropagation(damping=0.9, max_iter=1000, convergence_iter=50, random_state=seed).fit_predict(X)


def dbstream_threshold(X: np.ndarray) -> float:
    """Label-free rule for DBSTREAM's radius: median distance to the (2d)-th nearest neighbour."""
    from sklearn.neighbors import NearestNeighbors

    n, d = X.shape
    kth = min(2 * d, n - 1)
    dist, _ = NearestNeighbors(n_neighbors=kth + 1).fit(X).kneighbors(X)
    return float(np.median(dist[:, kth]))


def dbstream(X: np.ndarray, k: int, seed: int, threshold: float | None = None) -> np.ndarray:
    """river's DBSTREAM, one pass over the rows in order, then ``predict_one`` on every row."""
    from river import cluster

    r = dbstream_threshold(X) if threshold is None else threshold
    model = cluster.DBSTREAM(clustering_threshold=r, **DBSTREAM_SETTINGS)
    rows = [dict(enumerate(x)) for x in X.tolist()]
    for row in rows:
        model.learn_one(row)
    return np.array([model.predict_one(row) for row in rows], dtype=np.int64)


PEERS: dict[str, Peer] = {
    "KMeans": Peer("KMeans", kmeans, "sklearn KMeans, n_clusters=true k, n_init=10", uses_true_k=True),
    "GMM": Peer("GMM", gmm, "sklearn GaussianMixture, n_components=true k, full cov (oracle)", uses_true_k=True),
    "BGMM": Peer(
        "BGMM",
        bgmm,
        f"sklearn BayesianGaussianMixture, dirichlet_process, n_components={BGMM_MAX_COMPONENTS}, "
        f"weight_concentration_prior=1.0, full cov, max_iter={BGMM_MAX_ITER}",
        params={"n_components": BGMM_MAX_COMPONENTS, "weight_concentration_prior": 1.0, "max_iter": BGMM_MAX_ITER},
    ),
    "AP": Peer(
        "AP",
        affinity_propagation,
        "sklearn AffinityPropagation, damping=0.9, max_iter=1000, preference=median similarity",
        deterministic=True,
    ),
    "DBSTREAM": Peer(
        "DBSTREAM",
        dbstream,
        "river DBSTREAM, r = median distance to the (2d)-th nearest neighbour, "
        "river's defaults otherwise "
        "(fading_factor=0.01, cleanup_interval=2, minimum_weight=1, intersection_factor=0.3)",
        streaming=True,
        params=dict(DBSTREAM_SETTINGS, threshold_rule="median (2d)-NN distance"),
    ),
}
