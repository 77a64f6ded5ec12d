"""The fleet model: INBC models from different drives pooled into one (inbc.pooling)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from inbc import INBC, cluster_labels
from inbc.pooling import merge_models

CENTERS = np.array([[0.0, 0.0, 0.0], [8.0, 0.0, 0.0], [0.0, 8.0, 0.0]])


def _drive(seed: int, shift: float = 0.0, n: int = 600) -> tuple[np.ndarray, np.ndarray]:
    """Points of one drive and their labels (1 traversable for the first blob's terrain, else 0)."""
    rng = np.random.default_rng(seed)
    y = rng.integers(0, 3, n)
    return CENTERS[y] + rng.normal(size=(n, 3)) + shift, (y == 0).astype(np.int64)


def test_merging_a_model_with_itself_gives_the_same_clusters_with_doubled_counts() -> None:
    X, y = _drive(0)
    a = INBC(random_state=1).fit(X)
    pooled = merge_models([a, a])
    m = pooled.model
    assert m.n_clusters_ == a.n_clusters_
    np.testing.assert_array_equal(pooled.clusters[0], pooled.clusters[1])
    order = pooled.clusters[0]
    np.testing.assert_array_equal(m.cluster_sizes_[order], 2 * a.cluster_sizes_)
    np.testing.assert_allclose(m.cluster_means_[order], a.cluster_means_, atol=1e-9)
    np.testing.assert_allclose(m.cluster_scatters_[order], 2 * a.cluster_scatters_, rtol=1e-9, atol=1e-9)
    # each cluster's label counts double too
    labels = np.concatenate([y[a.point_ids_], y[a.point_ids_]])
    before = cluster_labels(a.labels_, y[a.point_ids_], n_clusters=a.n_clusters_)
    after = cluster_labels(m.labels_, labels, n_clusters=m.n_clusters_)
    np.testing.assert_array_equal(after.counts[order], 2 * before.counts)
    np.testing.assert_array_equal(after.labels[order], before.labels)
    np.testing.assert_allclose(after.nontraversable_fraction[order], before.nontraversable_fraction)


def test_models_of_disjoint_terrains_keep_both_terrains_clusters_and_labels() -> None:
    (Xa, ya), (Xb, yb) = _drive(1), _drive(2, shift=60.0)
    a, b = INBC(random_state=1).fit(Xa), INBC(random_state=2).fit(Xb)
    pooled = merge_models([a, b])
    m = pooled.model
    assert m.n_clusters_ == a.n_clusters_ + b.n_clusters_
    assert set(pooled.clusters[0]).isdisjoint(pooled.clusters[1])
    labels = np.concatenate([ya[a.point_ids_], yb[b.point_ids_]])
    merged = cluster_labels(m.labels_, labels, n_clusters=m.n_clusters_)
    for model, y, cl in ((a, ya, pooled.clusters[0]), (b, yb, pooled.clusters[1])):
        own = cluster_labels(model.labels_, y[model.point_ids_], n_clusters=model.n_clusters_)
        np.testing.assert_array_equal(merged.labels[cl], own.labels)
        np.testing.assert_array_equal(merged.counts[cl], own.counts)
        np.testing.assert_allclose(merged.nontraversable_fraction[cl], own.nontraversable_fraction)


def test_overlapping_drives_merge_across_models() -> None:
    """Two drives of the same terrain: their clusters pool into the terrain's, not twice as many."""
    (Xa, _), (Xb, _) = _drive(3), _drive(4)
    a, b = INBC(random_state=1).fit(Xa), INBC(random_state=2).fit(Xb)
    assert a.n_clusters_ == b.n_clusters_ == 3
    m = merge_models([a, b]).model
    assert m.n_clusters_ == 3 and m.n_merges_ == 0  # the pooling's merges are not the model's own
    assert sorted(m.cluster_sizes_.tolist()) == sorted((np.bincount(m.labels_)).tolist())


def test_the_merged_model_saves_loads_and_keeps_learning(tmp_path) -> None:
    (Xa, _), (Xb, _) = _drive(5), _drive(6, shift=60.0)
    pooled = merge_models([INBC(random_state=1).fit(Xa), INBC(random_state=2).fit(Xb)])
    path = pooled.model.save(tmp_path / "fleet.safetensors")
    loaded = INBC.load(path)
    sa, sb = pooled.model.state_dict(), loaded.state_dict()
    assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
    loaded.partial_fit(_drive(7)[0][:50])
    assert len(loaded.point_ids_) == len(Xa) + len(Xb) + 50


def test_points_in_a_common_space_and_bad_inputs() -> None:
    X, _ = _drive(8)
    a = INBC(random_state=1).fit(X)
    same = merge_models([a], points=[X[a.point_ids_]]).model
    np.testing.assert_allclose(same.cluster_means_, a.cluster_means_, atol=1e-9)
    with pytest.raises(ValueError, match="at least one"):
        merge_models([])
    with pytest.raises(ValueError, match="holds 600 points"):
        merge_models([a], points=[X[:10]])
    with pytest.raises(ValueError, match="different dimensions"):
        merge_models([a, INBC().fit(np.random.default_rng(0).normal(size=(50, 2)))])


def test_the_pooling_benchmark_runs_and_pools_the_shared_terrains() -> None:
    from bench.clustering_pooling import TERRAINS, run

    rows = run([2, 4], n=150, d=3)
    assert [r["models"] for r in rows] == [2, 4] and [r["points"] for r in rows] == [300, 600]
    for r in rows:
        assert r["clusters_out"] <= min(r["clusters_in"], TERRAINS) and r["file_bytes"] > 0
