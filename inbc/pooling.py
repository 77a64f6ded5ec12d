"""Pooling INBC models learned on different drives into one (the fleet model).

A cluster enters the posterior only through its sufficient statistics (count, mean, scatter), so
the clusters of several models can be pooled exactly: the merged model holds every model's held
points, each model's clusters become clusters of the merged model (statistics recomputed from
their members, the prior re-derived from the pooled data as a refresh would), and then the merge
test (eq. 20) runs over every pair of the pooled clusters, cascading while a pair has
``R_m < 1``. No point is reallocated, so every input cluster goes whole into one merged cluster
and its samples' labels (their counts per cluster) carry over unchanged.

The points must live in one feature space: the models' own held points when they share it, or
the caller's re-projection of them (``points``).
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from inbc.clusterer import INBC
from inbc.split_merge import merge_test


class Pooled(NamedTuple):
    """The merged model; per input model, the merged model's id of each of its held points (in
    the order of its ``point_ids_``) and the merged cluster of each of its clusters."""

    model: INBC
    ids: list[np.ndarray]
    clusters: list[np.ndarray]


def merge_models(models: Sequence[INBC], points: Sequence[np.ndarray] | None = None, **params) -> Pooled:
    """Pool the clusters of ``models`` and run the merge test across them.

    Args:
        models: fitted INBC models of the same dimension (at least one holding points).
        points: optional, per model, its held points ``(N_i, d)`` in the order of its
            ``point_ids_`` in a common feature space (default: the points each model holds).
        **params: hyperparameters of the merged model (default: the first model's).

    Returns:
        :class:`Pooled`. The merged model's point ids are ``0..N-1``, model after model.
    """
    if not models:
        raise ValueError("merge_models needs at least one model")
    if points is not None and len(points) != len(models):
        raise ValueError(f"points has {len(points)} entries for {len(models)} models")
    Xs, labs, offset = [], [], 0
    for i, m in enumerate(models):
        n_i = len(m.point_ids_)
        if points is not None:
            X = np.asarray(points[i], dtype=np.float64)
            if X.ndim != 2 or X.shape[0] != n_i:
                raise ValueError(f"points[{i}] has shape {X.shape}, model {i} holds {n_i} points")
        else:
            X = m.store_.host(m.store_.alive()) if n_i else np.zeros((0, 0))
        Xs.append(X)
        labs.append(m.labels_ + offset)
        offset += m.n_clusters_
    dims = {X.shape[1] for X in Xs if len(X)}
    if not dims:
        raise ValueError("none of the models holds points")
    if len(dims) > 1:
        raise ValueError(f"the models live in spaces of different dimensions {sorted(dims)}")
    X_all = np.vstack([X for X in Xs if len(X)])
    merged = INBC.from_partition(X_all, np.concatenate(labs), **(params or models[0].get_params()))
    merge_test(merged.posterior_, merged.store_, merged.alpha, dirty_only=False, at_most_one=False)
    final = merged.labels_  # of the points 0..N-1, in the order they were pooled
    ids, clusters, start = [], [], 0
    for m in models:
        n_i = len(m.point_ids_)
        rows = np.arange(start, start + n_i, dtype=np.int64)
        cl = np.full(m.n_clusters_, -1, dtype=np.int64)
        cl[m.labels_] = final[rows]
        ids.append(rows)
        clusters.append(cl)
        start += n_i
    return Pooled(merged, ids, clusters)
