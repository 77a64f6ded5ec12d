"""Spreading scores over look-alike superpixels (perception.feature_spreading)."""
from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from perception.feature_spreading import DENSE_MAX, look_alike_graph, spread_scores, spreading_solver


def two_terrains(n: int = 30, seed: int = 0) -> np.ndarray:
    """``(2n, 3)`` features: two tight, well separated clusters (trail, then vegetation)."""
    rng = np.random.default_rng(seed)
    return np.r_[rng.normal(0.0, 0.05, (n, 3)), rng.normal(1.0, 0.05, (n, 3))]


def test_graph_links_look_alikes_symmetrically():
    Z = two_terrains()
    W = look_alike_graph(Z, k=5)
    assert W.shape == (60, 60)
    assert abs(W - W.T).max() == 0.0 and W.diagonal().max() == 0.0
    assert ((W > 0).sum(1) >= 5).all()  # each superpixel keeps its k neighbours
    dense = W.toarray()
    assert dense[:30, 30:].max() == 0.0 and dense[30:, :30].max() == 0.0  # no edge across the terrains
    assert 0.0 < dense.max() <= 1.0


@pytest.mark.parametrize("n", [60, 1100])  # one block of rows, and more than one (_KNN_ROWS)
def test_graph_neighbours_are_scikit_learns(n):
    """The brute-force search picks the neighbours and distances of scikit-learn's (no ties in
    random data), one block of rows at a time or several."""
    from sklearn.neighbors import NearestNeighbors

    Z = np.random.default_rng(n).random((n, 8))
    dist, idx = NearestNeighbors(n_neighbors=6).fit(Z).kneighbors(Z)
    dist, idx = dist[:, 1:], idx[:, 1:]  # without the point itself
    scale = np.median(dist)
    expected = np.zeros((n, n))
    expected[np.repeat(np.arange(n), 5), idx.ravel()] = np.exp(-((dist / scale) ** 2)).ravel()
    np.testing.assert_allclose(look_alike_graph(Z, k=5).toarray(), np.maximum(expected, expected.T), rtol=1e-9)


def test_graph_of_duplicates_and_tiny_frames():
    W = look_alike_graph(np.zeros((5, 2)), k=3)  # identical features: all at distance 0
    assert W.diagonal().max() == 0.0 and (W.toarray() == 1.0).sum() >= 5 * 3 - 2
    assert look_alike_graph(np.zeros((1, 4)), k=10).shape == (1, 1)
    assert look_alike_graph(np.zeros((3, 4)), k=10).nnz == 6  # k capped at N - 1
    with pytest.raises(ValueError, match="embedding"):
        look_alike_graph(np.zeros(4), k=3)
    with pytest.raises(ValueError, match="finite"):
        look_alike_graph(np.array([[np.nan, 0.0], [0.0, 0.0]]), k=1)
    with pytest.raises(ValueError, match="k must"):
        look_alike_graph(np.zeros((4, 2)), k=0)


def test_spreading_pulls_a_misjudged_superpixel_to_its_look_alikes():
    solver = spreading_solver(look_alike_graph(two_terrains(), k=5), alpha=0.9)
    p = np.r_[np.full(30, 0.6), np.full(30, 0.4)]
    p[3], p[40] = 0.1, 0.9  # a trail superpixel scored as vegetation, and the reverse
    y = np.r_[np.ones(30), np.zeros(30)]
    q = spread_scores(p, solver, weight=0.5)
    assert roc_auc_score(y, p) < roc_auc_score(y, q)
    assert q[3] > p[3] and q[40] < p[40]
    assert roc_auc_score(y, spread_scores(p, solver, weight=1.0)) == 1.0  # the spread seeds alone
    # the seeds are the median split, so a learner's calibration does not matter: any
    # increasing map of p spreads to the same seeds
    np.testing.assert_array_equal(spread_scores(p ** 3, solver, 1.0), spread_scores(p, solver, 1.0))


def test_the_solve_is_label_spreading():
    """f = (1 - alpha) (I - alpha D^-1 W)^-1 y0, Zhou et al.'s fixed point with the row-normalised
    graph: the factorised solve, dense or sparse, against the plain dense inverse."""
    import scipy.sparse as sp
    from scipy.special import logit

    rng = np.random.default_rng(3)
    W = look_alike_graph(rng.random((40, 6)), k=4)
    p = rng.random(40)
    S = np.diag(1 / W.toarray().sum(1)) @ W.toarray()
    f = 0.3 * np.linalg.solve(np.eye(40) - 0.7 * S, (p >= np.median(p)).astype(float))
    expected = logit(np.clip(f, 1e-4, 1 - 1e-4))
    np.testing.assert_allclose(logit(spread_scores(p, spreading_solver(W, 0.7), 1.0)), expected, rtol=1e-9)
    big = sp.block_diag([W] * (DENSE_MAX // 40 + 1)).tocsr()  # above DENSE_MAX: the sparse LU
    q = spread_scores(np.tile(p, DENSE_MAX // 40 + 1), spreading_solver(big, 0.7), 1.0)
    np.testing.assert_allclose(logit(q[:40]), expected, rtol=1e-9)


def test_spreading_limits():
    W = look_alike_graph(two_terrains(), k=5)
    p = np.linspace(0.05, 0.95, 60)
    np.testing.assert_allclose(spread_scores(p, spreading_solver(W, 0.9), weight=0.0), p)  # weight 0: p itself
    # alpha 0: every superpixel keeps its seed, clipped: weight 1 gives the seeds
    seeds = spread_scores(p, spreading_solver(W, 0.0), weight=1.0)
    np.testing.assert_allclose(seeds, np.where(p >= np.median(p), 1 - 1e-4, 1e-4))
    q = spread_scores(p, spreading_solver(W, 0.99))
    assert ((0.0 < q) & (q < 1.0)).all()


def test_an_isolated_superpixel_keeps_its_seed():
    import scipy.sparse as sp

    W = sp.csr_matrix(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    q = spread_scores(np.array([0.2, 0.3, 0.9]), spreading_solver(W, 0.9), weight=1.0)
    assert q[2] == pytest.approx(1 - 1e-4)  # no neighbour: its seed (1) unchanged, not shrunk


def test_spreading_rejects_bad_input():
    import scipy.sparse as sp

    solver = spreading_solver(look_alike_graph(two_terrains(5), k=3), 0.9)
    with pytest.raises(ValueError, match="for 10 superpixels, p has 9"):
        spread_scores(np.full(9, 0.5), solver)
    with pytest.raises(ValueError, match="weight"):
        spread_scores(np.full(10, 0.5), solver, weight=1.5)
    with pytest.raises(ValueError, match="p must"):
        spread_scores(np.full((10, 1), 0.5), solver)
    with pytest.raises(ValueError, match="alpha"):
        spreading_solver(sp.csr_matrix((3, 3)), alpha=1.0)
    with pytest.raises(ValueError, match="non-negative"):
        spreading_solver(sp.csr_matrix(-np.ones((2, 2))), alpha=0.5)
    with pytest.raises(ValueError, match="graph must"):
        spreading_solver(sp.csr_matrix((2, 3)), alpha=0.5)


def test_dense_and_sparse_paths_agree(monkeypatch):
    import perception.feature_spreading as F

    rng = np.random.default_rng(5)
    Z, p = rng.random((60, 4)), rng.random(60)
    W = F.look_alike_graph(Z, k=6)
    q = F.spread_scores(p, F.spreading_solver(W, 0.95), 0.5)
    monkeypatch.setattr(F, "DENSE_MAX", 10)  # 60 superpixels now take the sparse steps
    W_sparse = F.look_alike_graph(Z, k=6)
    assert abs(W_sparse - W).max() < 1e-15 and W_sparse.diagonal().max() == 0.0
    np.testing.assert_allclose(F.spread_scores(p, F.spreading_solver(W_sparse, 0.95), 0.5), q, rtol=1e-10)
