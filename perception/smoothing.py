"""Spatial smoothing of per-superpixel traversability over the superpixel adjacency graph.

The kNN classifier scores every superpixel on its own, so a superpixel of trail whose histogram
happens to resemble vegetation stands out as a red speck on a green road. Terrain is spatially
coherent: neighbouring superpixels are usually the same kind of ground. :func:`smooth_probabilities`
lets each superpixel's probability lean toward its neighbours' by iterating
``q <- (1 - w) p + w A q`` (``A`` the boundary-weighted, row-normalised adjacency), the
"label spreading" fixed-point of Zhou et al. 2004 restricted to a few steps. It is a cheap
stand-in for a CRF: no pairwise model to fit, one sparse product per step, and the original
score keeps weight ``1 - w`` so a large, distinct region is not washed out.

Measured in docs/ycor-benchmarks.md ("Smoothing the map"): on the real YCOR frames it helps at
s = 30, costs a little at s = 100 and 150, and takes a few milliseconds per frame.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["superpixel_adjacency", "smooth_probabilities"]


def superpixel_adjacency(labels: np.ndarray, n: int | None = None) -> sp.csr_matrix:
    """Boundary lengths between superpixels.

    Args:
        labels: ``(H, W)`` integer superpixel ids ``0..S-1``.
        n: number of superpixels S (default ``labels.max() + 1``).

    Returns:
        ``(S, S)`` symmetric float64 CSR matrix, zero diagonal: entry ``(i, j)`` counts the
        4-neighbour pixel pairs with one pixel in ``i`` and the other in ``j``.
    """
    labels = np.asarray(labels)
    if labels.ndim != 2 or labels.size == 0:
        raise ValueError(f"labels must be a non-empty (H, W) array, got shape {labels.shape}")
    if not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(f"labels must be integer superpixel ids, got dtype {labels.dtype}")
    n = int(labels.max()) + 1 if n is None else int(n)
    if labels.min() < 0 or labels.max() >= n:
        raise ValueError(f"labels must lie in 0..{n - 1}, got {labels.min()}..{labels.max()}")
    pairs = []
    for first, second in ((labels[:, 1:], labels[:, :-1]), (labels[1:, :], labels[:-1, :])):
        cut = first != second  # the pixel pairs across a boundary, horizontal then vertical
        pairs.append(first[cut].astype(np.int64) * n + second[cut])
    # one key per (i, j) pair: unique over the few boundary pairs is cheaper than COO's summing
    keys, counts = np.unique(np.concatenate(pairs), return_counts=True)
    adj = sp.csr_matrix((counts.astype(np.float64), (keys // n, keys % n)), shape=(n, n))
    return (adj + adj.T).tocsr()


def smooth_probabilities(
    p: np.ndarray, adjacency: sp.spmatrix | np.ndarray, weight: float = 0.5, iterations: int = 3
) -> np.ndarray:
    """Let each superpixel's p(traversable) lean toward its neighbours'.

    ``q_0 = p``, ``q_{t+1} = (1 - weight) * p + weight * A q_t`` with ``A`` the adjacency divided
    by each row's total boundary, for ``iterations`` steps. A superpixel with no neighbour keeps
    its ``p``. The result stays in the range of ``p`` (each step is a convex combination).

    Args:
        p: ``(S,)`` probabilities.
        adjacency: ``(S, S)`` non-negative weights, e.g. :func:`superpixel_adjacency`.
        weight: share of the neighbours in ``[0, 1)``; 0 returns ``p`` unchanged.
        iterations: steps (>= 1); each reaches one ring of neighbours further.

    Returns:
        ``(S,)`` float64 smoothed probabilities.
    """
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 1:
        raise ValueError(f"p must have shape (S,), got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("p contains NaN or inf")
    if adjacency.shape != (p.size, p.size):
        raise ValueError(f"adjacency must be ({p.size}, {p.size}), got {adjacency.shape}")
    if not 0.0 <= float(weight) < 1.0:
        raise ValueError(f"weight must be in [0, 1), got {weight}")
    if int(iterations) < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    if weight == 0.0 or p.size == 0:
        return p.copy()
    adjacency = sp.csr_matrix(adjacency, dtype=np.float64)
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    if (adjacency.data < 0).any():
        raise ValueError("adjacency has negative weights")
    isolated = degree == 0
    inv = np.where(isolated, 0.0, 1.0 / np.where(isolated, 1.0, degree))
    # an isolated superpixel's "neighbour mean" is itself, so it keeps p
    q = p
    for _ in range(int(iterations)):
        neighbours = inv * (adjacency @ q)
        neighbours[isolated] = q[isolated]
        q = (1.0 - weight) * p + weight * neighbours
    return q
