"""The YCOR benchmark's learners on INBC's clusters of labelled and unlabelled superpixels."""
from __future__ import annotations

import numpy as np

from bench.ycor_cluster_pu import cluster_pu_knn_scores, cluster_pu_scores, held_clusters, pu_inbc_scores
from bench.ycor_learning import Settings


def two_terrains():
    """A real INBC on 2-D points of trail (footprint at a rate of 0.25, the rest unlabelled) and of
    vegetation (unlabelled but for 5 negatives), and histograms of the same superpixels (two 2-bin
    blocks, the first telling the terrains apart) for the kNN and the logistic learners."""
    from inbc import INBC

    rng = np.random.default_rng(0)
    trail = rng.normal([0.0, 0.0], 0.3, size=(80, 2))
    veg = rng.normal([4.0, 4.0], 0.3, size=(80, 2))
    X = np.r_[trail, veg]
    model = INBC(alpha=1.0, random_state=0).partial_fit(X)
    labels = np.full(160, -1)
    labels[:20] = 1
    labels[80:85] = 0
    is_trail = np.r_[np.ones(80), np.zeros(80)]
    hist = np.c_[is_trail * 0.8 + 0.1, 1 - (is_trail * 0.8 + 0.1), rng.uniform(0.4, 0.6, 160)[:, None] * [1, 1]]
    hist[:, 3] = 1 - hist[:, 2]
    held = {"ids": np.asarray(model.last_ids_, np.int64), "labels": labels, "rows": np.arange(160)}
    return model, X, hist, held, is_trail


class _Identity:
    """Stands in for the projector: the points INBC holds for the rows asked."""

    def __init__(self, X):
        self.X = X

    def transform(self, H):
        return self.X[np.asarray(self._rows)]


def test_held_clusters_follow_inbc_ids():
    model, X, _, held, is_trail = two_terrains()
    cluster = held_clusters(model, held)
    assert cluster.shape == (160,)
    assert set(cluster[:80]).isdisjoint(cluster[80:])  # two far terrains never share a cluster


def test_each_learner_puts_trail_above_vegetation():
    model, X, hist, held, is_trail = two_terrains()
    rows = np.r_[np.arange(0, 80, 8), np.arange(80, 160, 8)]
    projector = _Identity(X)
    projector._rows = rows
    st = Settings(learner="cluster_pu")
    p = cluster_pu_scores(st, model, hist, [(0, 2), (2, 4)], held, rows, None, projector=projector)
    assert p[:10].min() > 0.7 and p[10:].max() < 0.2  # the trail cluster is labelled near the rate
    q = cluster_pu_knn_scores(Settings(learner="cluster_pu_knn", k=5), model, hist, [(0, 2), (2, 4)], held, rows, None)
    assert q[:10].min() > q[10:].max()
    projector._rows = np.r_[held["rows"], rows]
    r = pu_inbc_scores(
        Settings(learner="pu_inbc"), model, hist, [(0, 2), (2, 4)], held, rows, None, projector=projector
    )
    assert r[:10].min() > r[10:].max()


def test_the_knn_pu_blend_weighs_the_two_learners_log_odds(monkeypatch):
    import bench.ycor_learning as yl

    knn, pu = np.array([0.9, 0.5, 0.2]), np.array([0.3, 0.8, 0.2])
    monkeypatch.setattr(yl, "knn_scores", lambda *a, **k: knn)
    monkeypatch.setattr(yl, "pu_scores", lambda *a, **k: pu)
    logit = lambda p: np.log(p / (1 - p))
    for w in (0.0, 0.1, 0.5, 1.0):
        fixed = Settings(learner="knn_pu", knn_weight=w, knn_weight_gain=0.0)
        p = yl.LEARNERS["knn_pu"](fixed, None, None, None, {}, np.arange(3), None)
        np.testing.assert_allclose(logit(p), w * logit(knn) + (1 - w) * logit(pu), atol=1e-9)
    assert "knn x0.1 + pu" in Settings(learner="knn_pu", knn_weight=0.1, knn_weight_gain=0.0).tag()
    assert "knn adaptive x3 + pu" in Settings().tag()  # the default


def test_the_adaptive_knn_pu_blend_weighs_by_the_footprint_look_alike_share(monkeypatch):
    """``Settings(knn_weight_gain=g)``: the kNN's weight is ``g`` times the share of the memory's
    unlabelled near field that looks like its footprint samples, clipped."""
    import bench.ycor_learning as yl
    from inbc.blend import adaptive_knn_weight, footprint_look_alike_share

    rng = np.random.default_rng(5)
    hist = np.concatenate([rng.dirichlet([30, 3, 3, 3], 60), rng.dirichlet([3, 3, 3, 30], 60)], 1)
    hist[40:, :4] = rng.dirichlet([3, 3, 3, 30], 20)  # unlabelled rows unlike the footprint
    held = {"rows": np.arange(30), "labels": np.ones(30, np.int64), "frame_rows": np.arange(60)}
    knn, pu = np.array([0.9, 0.5, 0.2]), np.array([0.3, 0.8, 0.2])
    monkeypatch.setattr(yl, "knn_scores", lambda *a, **k: knn)
    monkeypatch.setattr(yl, "pu_scores", lambda *a, **k: pu)
    monkeypatch.setattr(yl, "unlabelled_near_field", lambda fs, seen, labelled: np.setdiff1d(seen, labelled))
    blocks = [(0, 4), (4, 8)]
    p = yl.LEARNERS["knn_pu"](Settings(learner="knn_pu", knn_weight_gain=2.0), None, hist, blocks, held,
                              np.arange(3), None)
    share = footprint_look_alike_share(hist[:30], hist[30:], blocks)
    w = adaptive_knn_weight(share, 2.0, 0.5)
    assert 0.05 < w < 0.95
    logit = lambda q: np.log(q / (1 - q))
    np.testing.assert_allclose(logit(p), w * logit(knn) + (1 - w) * logit(pu), atol=1e-9)
    assert "knn adaptive x2 + pu" in Settings(learner="knn_pu", knn_weight_gain=2.0).tag()
