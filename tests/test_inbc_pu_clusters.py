"""Positive-unlabelled traversability of INBC's clusters: the counts' estimate and the estimator."""
from __future__ import annotations

import numpy as np
import pytest

from inbc.pu_clusters import ClusterPU, cluster_traversability, labelling_rate


def test_labelling_rate_is_elkan_and_noto_e1_at_the_cluster_level():
    # cluster 0: 20 labelled of 100 open members, cluster 1: 10 of 20, cluster 2: none of 50
    c = labelling_rate([20, 10, 0], [100, 20, 50])
    assert c == pytest.approx((20 * 0.2 + 10 * 0.5) / 30)
    assert np.isnan(labelling_rate([0, 0], [5, 5]))


def test_a_cluster_labelled_at_the_labelling_rate_is_traversable():
    """Two clusters of 100: one with 25 footprint samples (the labelling rate of 0.25 of ground that is
    all traversable), one with none. The first is near 1, the second near 0, and the estimate
    is about the ground's share, not the labelled share."""
    est = cluster_traversability([25, 0], [0, 0], [100, 100], label_rate=0.25)
    assert est.p[0] > 0.8 and est.p[1] < 0.05  # the mean of a posterior that piles up at 1
    half = cluster_traversability([12, 0], [0, 0], [100, 100], label_rate=0.25)
    assert half.p[0] == pytest.approx(0.48, abs=0.05)  # 12 / (0.25 * 100): about half traversable


def test_uncertainty_shrinks_with_the_counts():
    small = cluster_traversability([1], [0], [8], label_rate=0.25)  # labelled share 1/8: theta about 1/2
    large = cluster_traversability([25], [0], [200], label_rate=0.25)
    assert small.std[0] > 2 * large.std[0]
    assert small.theta[0] == pytest.approx(large.theta[0], abs=0.15)


def test_known_negatives_are_not_traversable():
    est = cluster_traversability([10, 10], [0, 30], [40, 40], label_rate=0.25)
    assert est.p[1] < est.p[0]
    assert est.p[1] <= (40 - 30) / 40 + 1e-9  # at most its open share


def test_estimated_rate_needs_no_setting():
    est = cluster_traversability([30, 0, 5], [0, 10, 0], [120, 40, 100])
    assert 0 < est.label_rate <= 1 and est.p[0] > est.p[2] > est.p[1]


def test_bad_counts_name_the_problem():
    with pytest.raises(ValueError, match="n_pos \\+ n_neg <= n_all"):
        cluster_traversability([5], [6], [10])
    with pytest.raises(ValueError, match="one shape"):
        cluster_traversability([1, 2], [0], [5, 5])
    with pytest.raises(ValueError, match="label_rate"):
        cluster_traversability([1], [0], [5], label_rate=1.5)


def two_terrains(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Histograms (two 4-bin blocks) of trail (0) and vegetation (1), and the kind of each."""
    kind = rng.integers(0, 2, n)
    centre = np.where(kind[:, None] == 0, [[6, 2, 1, 1, 1, 1, 2, 6]], [[1, 1, 2, 6, 6, 2, 1, 1]]).astype(float)
    return rng.gamma(centre * 4.0) + 1e-3, kind


def test_the_estimator_learns_trail_from_footprint_and_unlabelled_alone():
    """Trail labelled at a rate of 0.2, everything else unlabelled, no negative: vegetation ends up
    below trail, through INBC's responsibilities."""
    rng = np.random.default_rng(0)
    X, kind = two_terrains(rng, 400)
    y = np.where((kind == 0) & (rng.random(400) < 0.2), 1, -1)
    clf = ClusterPU(n_components=4, blocks=[(0, 4), (4, 8)]).fit(X, y)
    Xq, kq = two_terrains(rng, 200)
    proba = clf.predict_proba(Xq)
    assert proba.shape == (200, 2)
    np.testing.assert_allclose(proba.sum(1), 1.0)
    assert proba[kq == 0, 1].mean() > proba[kq == 1, 1].mean() + 0.4
    assert (clf.predict(Xq) == (kq == 0)).mean() > 0.9
    assert 0.1 < clf.label_rate_ < 0.5


def test_partial_fit_adds_to_the_clusters_and_refuses_bad_input():
    rng = np.random.default_rng(1)
    X, kind = two_terrains(rng, 300)
    y = np.where((kind == 0) & (rng.random(300) < 0.3), 1, -1)
    clf = ClusterPU(n_components=4, blocks=[(0, 4), (4, 8)]).partial_fit(X[:150], y[:150])
    before = clf.cluster_p_.copy()
    clf.partial_fit(X[150:], y[150:])
    assert clf._inbc.point_ids_.size == 300
    state = clf.cluster_p_.copy()
    with pytest.raises(ValueError, match="labels must be"):
        clf.partial_fit(X[:5], np.full(5, 2))
    with pytest.raises(ValueError, match="X has 6 features, but ClusterPU is expecting"):
        clf.partial_fit(X[:5, :6], np.full(5, -1))
    np.testing.assert_array_equal(clf.cluster_p_, state)  # a refused call changed nothing
    assert before.size >= 1
    with pytest.raises(ValueError, match="not fitted"):
        ClusterPU().predict_proba(X[:3])
