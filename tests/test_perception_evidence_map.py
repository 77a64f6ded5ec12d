"""The world-frame evidence map: log-odds accumulation, forgetting, view weights, pose."""
from __future__ import annotations

import numpy as np
import pytest

from perception.evidence_map import EvidenceMap, view_weights


def small_map(**kw) -> EvidenceMap:
    return EvidenceMap(x_min=0.0, y_min=0.0, resolution_m=1.0, shape=(4, 3), **kw)


def test_evidence_adds_up_over_views():
    m = small_map(forgetting=1.0)
    for _ in range(3):
        m.observe(np.array([[0.5, 0.5]]), np.array([0.8]))
    assert m.log_odds[0, 0] == pytest.approx(3 * np.log(4.0))
    assert m.probability()[0, 0] == pytest.approx(64 / 65, rel=1e-6)  # odds 4^3
    assert m.views[0, 0] == 3 and np.isnan(m.probability()[1, 1])  # unseen stays unknown


def test_many_weak_views_outweigh_one_confident_wrong_one():
    m = small_map(forgetting=1.0)
    m.observe(np.array([[1.5, 1.5]]), np.array([0.05]))
    for _ in range(20):
        m.observe(np.array([[1.5, 1.5]]), np.array([0.7]))
    assert m.probability()[1, 1] > 0.99


def test_forgetting_lets_the_map_follow_a_change():
    kept, forgetful = small_map(forgetting=1.0), small_map(forgetting=0.5)
    for m in (kept, forgetful):
        for _ in range(10):
            m.observe(np.array([[0.5, 0.5]]), np.array([0.9]))
        for _ in range(3):
            m.observe(np.array([[0.5, 0.5]]), np.array([0.1]))
    assert kept.probability()[0, 0] > 0.5 > forgetful.probability()[0, 0]
    last = small_map(forgetting=0.0)
    last.observe(np.array([[0.5, 0.5]]), np.array([0.9]))
    last.observe(np.array([[0.5, 0.5]]), np.array([0.3]))
    assert last.probability()[0, 0] == pytest.approx(0.3, abs=1e-6)  # forgetting 0: the last view


def test_a_weighted_view_counts_its_share_and_unseen_points_are_skipped():
    m = small_map(forgetting=1.0)
    n = m.observe(
        np.array([[0.5, 0.5], [2.5, 0.5], [9.0, 9.0]]), np.array([0.8, np.nan, 0.8]), np.array([0.25, 1.0, 1.0])
    )
    assert n == 1  # NaN and off-grid points change nothing
    assert m.log_odds[0, 0] == pytest.approx(0.25 * np.log(4.0))
    assert m.views[2, 0] == 0


def test_view_weights_fall_with_range_and_grazing_angle():
    w = view_weights(np.array([1.0, 4.0, 8.0, 16.0]), camera_height_m=1.0, reference_distance_m=4.0)
    np.testing.assert_allclose(w[:2], 1.0)
    assert 1.0 > w[2] > w[3] > 0
    # beyond the reference the weight falls faster than 1 / r^2: the view also grows more grazing
    assert w[3] < (4.0 / 16.0) ** 2


def test_observe_grid_places_base_cells_by_the_pose():
    m = EvidenceMap(x_min=-5.0, y_min=-5.0, resolution_m=1.0, shape=(10, 10), forgetting=1.0)
    base_xy = np.array([[[2.0, 0.0]]])  # one cell 2 m ahead
    m.observe_grid(np.array([[0.9]]), base_xy, pose=(1.0, 1.0, np.pi / 2), camera_xy=np.zeros(2),
                   camera_height_m=1.0, reference_distance_m=4.0)
    i, j, _ = m.cells(np.array([[1.0, 3.0]]))  # facing +y: 2 m ahead is (1, 3)
    assert m.views[i[0], j[0]] == 1 and m.views.sum() == 1


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="forgetting"):
        small_map(forgetting=1.5)
    with pytest.raises(ValueError, match="xy must be"):
        small_map().observe(np.zeros((2, 3)), np.zeros(2))
    with pytest.raises(ValueError, match="weights"):
        small_map().observe(np.zeros((1, 2)), np.array([0.5]), np.array([-1.0]))
