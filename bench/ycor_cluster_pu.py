"""The YCOR benchmark's learners built on INBC's clusters of labelled and unlabelled superpixels.

With ``Settings.learner`` in :data:`CLUSTERS_UNLABELLED`, :func:`bench.ycor_learning.run_environment`
feeds INBC the frame's unlabelled near-field superpixels beside its labelled samples (label -1 in
the memory), so each cluster holds both. Then, per frame:

- ``"cluster_pu"``: each cluster's traversability estimated positive-unlabelled from its members
  (:func:`inbc.pu_clusters.cluster_traversability`: the footprint share against the labelling rate,
  Elkan and Noto at the cluster level), and a superpixel's p the responsibility-weighted mean
  over the clusters (INBC's posterior predictive responsibilities);
- ``"cluster_pu_knn"``: the same cluster estimates, a superpixel's p the distance-weighted mean of
  its ``Settings.k`` nearest held members' cluster p (Bhattacharyya distance on the histograms);
- ``"pu_inbc"``: the logistic PU learner (:class:`inbc.PULogistic`) with INBC's responsibilities
  appended as one more block of its input: INBC's clusters as part of that model's representation.
"""
from __future__ import annotations

import numpy as np

CLUSTERS_UNLABELLED = ("cluster_pu", "cluster_pu_knn", "pu_inbc")


def held_clusters(model, held: dict) -> np.ndarray:
    """``(n_held,)`` INBC cluster index of each held sample (by its INBC id)."""
    ids, cluster = np.asarray(model.point_ids_), np.asarray(model.labels_)
    order = np.argsort(ids, kind="stable")
    return cluster[order][np.searchsorted(ids[order], held["ids"])]


def cluster_estimates(model, held: dict):
    """:func:`inbc.pu_clusters.cluster_traversability` of the clusters of the held samples."""
    from inbc.pu_clusters import cluster_traversability

    cluster, labels, K = held_clusters(model, held), held["labels"], model.n_clusters_
    count = lambda mask: np.bincount(cluster[mask], minlength=K)
    return cluster, cluster_traversability(count(labels == 1), count(labels == 0), count(labels > -2))


def responsibilities(model, hist: np.ndarray, rows: np.ndarray, projector) -> np.ndarray:
    """``(len(rows), K)`` INBC's posterior probability of each cluster, in the projection it clusters."""
    Z = hist[rows] if projector is None else projector.transform(hist[rows])
    return model.predict_proba(np.asarray(Z, dtype=np.float64))


def cluster_pu_scores(st, model, hist, blocks, held, rows, fs, prior=None, projector=None) -> np.ndarray:
    """p(traversable) of ``hist[rows]``: responsibilities times each cluster's PU estimate."""
    _, est = cluster_estimates(model, held)
    return np.clip(responsibilities(model, hist, rows, projector) @ est.p, 0.0, 1.0)


def cluster_pu_knn_scores(st, model, hist, blocks, held, rows, fs, prior=None, projector=None) -> np.ndarray:
    """p(traversable) of ``hist[rows]``: the ``st.k`` nearest held members' cluster PU estimates,
    weighted by ``1 / (d + eps)`` (Bhattacharyya distance of eq. 23)."""
    from inbc import bhattacharyya_distance

    cluster, est = cluster_estimates(model, held)
    D = np.asarray(bhattacharyya_distance(hist[rows], hist[held["rows"]], blocks=blocks), np.float64)
    k = min(st.k, D.shape[1])
    near = np.argpartition(D, k - 1, axis=1)[:, :k]
    d = np.take_along_axis(D, near, 1)
    w = 1.0 / (d + 1e-3)
    return (w * est.p[cluster[near]]).sum(1) / w.sum(1)


def pu_inbc_scores(st, model, hist, blocks, held, rows, fs, prior=None, projector=None) -> np.ndarray:
    """p(traversable) of ``hist[rows]`` by :class:`inbc.PULogistic` on the histograms plus INBC's
    responsibilities as one more block (every held sample, unlabelled ones as -1)."""
    from inbc import PULogistic, p_traversable

    fit_rows = held["rows"]
    R = responsibilities(model, hist, np.r_[fit_rows, rows], projector) + 1e-9
    X = np.c_[np.r_[hist[fit_rows], hist[rows]], R]
    D = hist.shape[1]
    clf = PULogistic(st.unlabelled_weight, st.pu_c, blocks=list(blocks) + [(D, D + R.shape[1])])
    clf.fit(X[: fit_rows.size], held["labels"])
    return p_traversable(clf, X[fit_rows.size:])


LEARNERS = {"cluster_pu": cluster_pu_scores, "cluster_pu_knn": cluster_pu_knn_scores, "pu_inbc": pu_inbc_scores}
