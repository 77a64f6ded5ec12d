"""Spatial smoothing of superpixel probabilities over the adjacency graph."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.smoothing import smooth_probabilities, superpixel_adjacency


def grid_labels(rows: int, cols: int, cell: int = 4) -> np.ndarray:
    """(rows*cell, cols*cell) ids of a grid of square superpixels, row-major."""
    ids = np.arange(rows * cols).reshape(rows, cols)
    return np.kron(ids, np.ones((cell, cell), np.int64))


def test_adjacency_counts_shared_boundary_pixels():
    # 0 | 1 on top (2 rows), 2 across the bottom (1 row)
    labels = np.array([[0, 0, 1, 1], [0, 0, 1, 1], [2, 2, 2, 2]])
    adj = superpixel_adjacency(labels).toarray()
    np.testing.assert_array_equal(adj, [[0, 2, 2], [2, 0, 2], [2, 2, 0]])
    # a superpixel id with no pixels is a row of zeros
    assert superpixel_adjacency(labels, n=5).shape == (5, 5)
    assert superpixel_adjacency(labels, n=5).toarray()[3:].sum() == 0


def test_an_isolated_outlier_is_pulled_toward_its_neighbours():
    labels = grid_labels(3, 3)
    p = np.full(9, 0.9)
    p[4] = 0.1  # the centre cell disagrees with its 4 neighbours
    q = smooth_probabilities(p, superpixel_adjacency(labels), weight=0.5, iterations=3)
    assert q[4] > 0.4  # pulled up
    assert np.all(q[[1, 3, 5, 7]] < 0.9) and np.all(q[[1, 3, 5, 7]] > 0.7)  # its neighbours a little down
    np.testing.assert_allclose(q[[0, 2, 6, 8]], q[0])  # the corners alike, by symmetry


def test_weight_zero_and_uniform_p_are_unchanged():
    adj = superpixel_adjacency(grid_labels(2, 5))
    p = np.linspace(0.0, 1.0, 10)
    np.testing.assert_array_equal(smooth_probabilities(p, adj, weight=0.0), p)
    np.testing.assert_allclose(smooth_probabilities(np.full(10, 0.3), adj, 0.7, 5), 0.3)


def test_isolated_superpixel_keeps_its_probability():
    labels = np.zeros((4, 4), np.int64)  # one superpixel; id 1 has no pixels
    q = smooth_probabilities(np.array([0.2, 0.8]), superpixel_adjacency(labels, n=2), weight=0.5)
    np.testing.assert_allclose(q, [0.2, 0.8])


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=12, max_size=12), st.floats(0.0, 0.95), st.integers(1, 6))
def test_result_stays_within_the_range_of_p(values, weight, iterations):
    p = np.asarray(values)
    q = smooth_probabilities(p, superpixel_adjacency(grid_labels(3, 4)), weight, iterations)
    assert q.min() >= p.min() - 1e-12 and q.max() <= p.max() + 1e-12


def test_bad_arguments_are_rejected():
    adj = superpixel_adjacency(grid_labels(2, 2))
    p = np.full(4, 0.5)
    with pytest.raises(ValueError, match="shape"):
        smooth_probabilities(p[None], adj)
    with pytest.raises(ValueError, match="NaN"):
        smooth_probabilities(np.array([0.5, np.nan, 0.5, 0.5]), adj)
    with pytest.raises(ValueError, match="adjacency"):
        smooth_probabilities(np.full(3, 0.5), adj)
    with pytest.raises(ValueError, match="weight"):
        smooth_probabilities(p, adj, weight=1.0)
    with pytest.raises(ValueError, match="iterations"):
        smooth_probabilities(p, adj, iterations=0)
    with pytest.raises(ValueError, match="integer"):
        superpixel_adjacency(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="0..1"):
        superpixel_adjacency(np.full((3, 3), 4), n=2)
