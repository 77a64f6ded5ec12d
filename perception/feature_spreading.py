"""Spreading a frame's traversability scores over a graph of look-alike superpixels.

A learner scores each superpixel on its own. Within one frame, superpixels that look alike are
mostly the same terrain, wherever they lie in the image: the grass the robot never drove on
looks like the grass beside the trail, not like the low vegetation further off. This module
makes each superpixel's score lean toward its look-alikes' scores. It uses a transductive step over
the frame's own superpixels and no labels: label spreading (Zhou et al. 2004, "Learning with
local and global consistency") on a k-nearest-neighbour graph in the feature space.

- :func:`look_alike_graph`: the ``(N, N)`` symmetric kNN graph of the frame's superpixels in the
  Hellinger embedding of their histograms, Gaussian weights ``exp(-(d / median d)^2)``. It
  depends on the features only, so the runtime builds it on its worker thread beside the
  features.
- :func:`spreading_solver`: the factorised linear system of the spreading for that graph and a
  given ``alpha`` (``D - alpha W``, symmetric positive definite: a dense Cholesky factor up to
  ``DENSE_MAX`` superpixels, a sparse LU above). Built ahead with the graph, so that spreading
  each learner's scores costs two triangular solves on the pipeline thread.
- :func:`spread_scores`: the frame's scores split at their median into seeds 1 / 0, spread
  ``f = (1 - alpha) (I - alpha D^-1 W)^-1 y0 = (1 - alpha) (D - alpha W)^-1 D y0``, and mixed
  with the scores in log-odds: ``expit((1 - weight) logit p + weight logit f)``. The median
  split makes the seeds independent of the learner's calibration, which drifts between frames
  and environments.

Why not ``sklearn.semi_supervised.LabelSpreading``: its ``"knn"`` kernel weighs every
neighbour 1, which ranked worse on the YCOR frames than the Gaussian weights. Given this module's
graph as a callable kernel it ranks the same, but it builds the graph and iterates inside
``fit``, on the pipeline thread; here the graph and the factor are built ahead on the worker.
Measured in docs/ycor-benchmarks.md ("Spreading over look-alike superpixels").
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

import numpy as np
import scipy.sparse as sp
from scipy.linalg import cho_solve
from scipy.sparse.linalg import splu
from scipy.special import expit, logit

__all__ = ["DENSE_MAX", "SpreadingSolver", "look_alike_graph", "spreading_solver", "spread_scores"]

_EPS = 1e-4  # scores are clipped to [EPS, 1 - EPS] before their log-odds
# superpixels up to which the system is factorised dense: at a frame's few hundred superpixels the
# dense Cholesky is faster than the sparse LU (fill-in); dense memory and time grow as N^2 and N^3
DENSE_MAX = 1500
_KNN_ROWS = 1024  # rows of the distance matrix the neighbour search holds at once


def _nearest_others(Z: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``(N, k)`` Euclidean distances and indices of each row's ``k`` nearest other rows (itself
    excluded by index, so a duplicate of it is a neighbour at distance 0).

    Brute force in two matrix products: for a frame's few hundred superpixels this is ~10x
    cheaper than ``NearestNeighbors(algorithm="brute")``, whose validation and dispatch cost more
    than the distances, and it holds the interpreter lock only between numpy's kernels.
    """
    sq = np.einsum("ij,ij->i", Z, Z)
    dist = np.empty((Z.shape[0], k))
    idx = np.empty((Z.shape[0], k), dtype=np.intp)
    for r0 in range(0, Z.shape[0], _KNN_ROWS):  # rows in blocks: the distances of a block at a time
        rows = slice(r0, r0 + _KNN_ROWS)
        d2 = Z[rows] @ Z.T
        d2 *= -2.0
        d2 += sq[rows, None]
        d2 += sq[None, :]
        np.maximum(d2, 0.0, out=d2)  # rounding can take a tiny distance below zero
        d2[np.arange(d2.shape[0]), np.arange(r0, r0 + d2.shape[0])] = np.inf  # not itself
        nearest = np.argpartition(d2, k - 1, axis=1)[:, :k]
        idx[rows] = nearest
        dist[rows] = np.sqrt(np.take_along_axis(d2, nearest, axis=1))
    return dist, idx


def look_alike_graph(embedding: np.ndarray, k: int = 10) -> sp.csr_matrix:
    """Symmetric k-nearest-neighbour graph of a frame's superpixels in feature space.

    Args:
        embedding: ``(N, D)`` finite features of the frame's superpixels (for histograms, the
            Hellinger embedding ``inbc.pu_classifier.hellinger_embedding``: Euclidean distance
            there is the Hellinger distance).
        k: neighbours per superpixel (at most ``N - 1``).

    Returns:
        ``(N, N)`` float64 CSR matrix, zero diagonal: ``w_ij = exp(-(d_ij / s)^2)`` where ``j`` is
        among ``i``'s ``k`` nearest neighbours or ``i`` among ``j``'s, ``s`` the median
        neighbour distance of the frame.
    """
    Z = np.asarray(embedding, dtype=np.float64)
    if Z.ndim != 2:
        raise ValueError(f"embedding must be (N, D), got shape {Z.shape}")
    if not np.isfinite(Z).all():
        raise ValueError("embedding must be finite")
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    n = Z.shape[0]
    if n < 2:
        return sp.csr_matrix((n, n))
    k = min(k, n - 1)
    dist, idx = _nearest_others(Z, k)
    scale = float(np.median(dist))
    w = np.exp(-((dist / scale) ** 2)) if scale > 0 else (dist == 0).astype(np.float64)
    if n <= DENSE_MAX:  # symmetrised in a dense (N, N) array: faster than sparse steps at these sizes
        D = np.zeros((n, n))
        D[np.repeat(np.arange(n), k), idx.ravel()] = w.ravel()
        return sp.csr_matrix(np.maximum(D, D.T))
    W = sp.csr_matrix((w.ravel(), (np.repeat(np.arange(n), k), idx.ravel())), shape=(n, n))
    return W.maximum(W.T).tocsr()


@dataclass(frozen=True, eq=False)
class SpreadingSolver:
    """The spreading's linear system for one frame's graph and ``alpha``, factorised.

    ``degree``: ``(N,)`` row sums of the graph, an isolated superpixel counted with a self-loop
    of weight 1 (it keeps its seed); ``solve(b)``: ``(D - alpha W)^-1 b`` for an ``(N,)`` ``b``.
    """

    alpha: float
    degree: np.ndarray = field(repr=False)
    solve: Callable[[np.ndarray], np.ndarray] = field(repr=False)

    @property
    def n(self) -> int:
        return int(self.degree.size)


def spreading_solver(graph: sp.spmatrix, alpha: float = 0.99) -> SpreadingSolver:
    """Factorise ``D - alpha W`` for :func:`spread_scores`.

    Args:
        graph: ``(N, N)`` non-negative symmetric weights ``W`` (:func:`look_alike_graph`).
        alpha: how far the seeds spread, in ``[0, 1)`` (0: each superpixel keeps its seed).

    Returns:
        A :class:`SpreadingSolver`.
    """
    if not 0.0 <= alpha < 1.0:
        raise ValueError(f"alpha must be in [0, 1), got {alpha}")
    if graph.ndim != 2 or graph.shape[0] != graph.shape[1]:
        raise ValueError(f"graph must be (N, N), got {graph.shape}")
    n = graph.shape[0]
    # D - alpha W is symmetric and strictly diagonally dominant for alpha < 1; an isolated
    # superpixel gets a self-loop of weight 1: (D - alpha W)_ii = 1 - alpha, so f_i = y0_i
    if n <= DENSE_MAX:  # dense numpy throughout: faster than sparse steps at these sizes
        W = graph.toarray() if sp.issparse(graph) else np.array(graph, dtype=np.float64)
        if (W < 0).any():
            raise ValueError("graph weights must be non-negative")
        W[np.diag_indices(n)] += W.sum(1) <= 0
        degree = W.sum(1)
        system = -alpha * W
        system[np.diag_indices(n)] += degree
        # numpy's Cholesky lets go of the interpreter lock (scipy's cho_factor holds it, and on a
        # busy machine a worker preempted inside it stops every driver thread: bench.gil)
        solve = partial(cho_solve, (np.linalg.cholesky(system), True), check_finite=False)
        return SpreadingSolver(float(alpha), degree, solve)
    W = sp.csr_matrix(graph, dtype=np.float64)
    if W.nnz and (W.data < 0).any():
        raise ValueError("graph weights must be non-negative")
    W = W + sp.diags((np.asarray(W.sum(1)).ravel() <= 0).astype(np.float64))
    degree = np.asarray(W.sum(1)).ravel()
    return SpreadingSolver(float(alpha), degree, splu((sp.diags(degree) - alpha * W).tocsc()).solve)


def spread_scores(p: np.ndarray, solver: SpreadingSolver, weight: float = 0.5) -> np.ndarray:
    """Lean each superpixel's score toward its look-alikes'.

    Args:
        p: ``(N,)`` p(traversable) of the frame's superpixels.
        solver: the frame's :func:`spreading_solver`.
        weight: share of the spread seeds in the result's log-odds, in ``[0, 1]`` (0: ``p``).
            0.5 is this library's default (the YCOR benchmark's setting); the onboard pipeline
            passes ``perception.spreading_weight``.

    Returns:
        ``(N,)`` float64 ``expit((1 - weight) logit p + weight logit f)``, ``f`` the spread of the
        seeds ``y0 = [p >= median p]`` over the row-normalised graph (a superpixel with no
        neighbour keeps its seed).
    """
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 1:
        raise ValueError(f"p must be (N,), got shape {p.shape}")
    if solver.n != p.size:
        raise ValueError(f"the solver is for {solver.n} superpixels, p has {p.size}")
    if not 0.0 <= weight <= 1.0:
        raise ValueError(f"weight must be in [0, 1], got {weight}")
    if p.size < 2 or weight == 0.0:
        return p.copy()
    seeds = (p >= np.median(p)).astype(np.float64)
    f = (1.0 - solver.alpha) * solver.solve(solver.degree * seeds)
    logits = (1.0 - weight) * logit(np.clip(p, _EPS, 1 - _EPS)) + weight * logit(np.clip(f, _EPS, 1 - _EPS))
    return expit(logits)
