"""The INBC density-ratio learner of the YCOR benchmark: the class densities are mixtures of the
clusters' predictives weighted by each class's share, on hand-built clusters and on a real INBC."""
from __future__ import annotations

import numpy as np

from bench.ycor_learning import Settings, class_density_log_ratio, density_scores


def test_the_ratio_weighs_each_cluster_by_its_share_of_the_class():
    # two clusters; the query's predictive is 1 under the first, e^-2 under the second
    log_pred = np.array([[0.0, -2.0], [-2.0, 0.0]])
    # cluster 0 holds 9 traversable and 1 non-traversable sample, cluster 1 the other way round
    got = class_density_log_ratio(log_pred, np.array([9, 1]), np.array([1, 9]))
    want0 = np.log((0.9 * 1 + 0.1 * np.exp(-2)) / (0.1 * 1 + 0.9 * np.exp(-2)))
    assert np.allclose(got, [want0, -want0])
    # the rare class is not penalised for being rare: 100 positives to 10 negatives, same shares
    assert np.allclose(class_density_log_ratio(log_pred, np.array([90, 10]), np.array([1, 9])), got)
    # a cluster with -inf predictive (underflow) and a class that holds nothing there
    assert np.isfinite(class_density_log_ratio(np.array([[0.0, -np.inf]]), np.array([0, 5]), np.array([5, 0]))).all()


def test_with_no_negatives_every_query_is_even():
    log_pred = np.random.default_rng(0).normal(size=(4, 3))
    assert np.array_equal(class_density_log_ratio(log_pred, np.array([3, 2, 1]), np.zeros(3)), np.zeros(4))


def test_density_scores_on_a_real_inbc_rank_each_class_near_its_clusters():
    from inbc import INBC

    rng = np.random.default_rng(0)
    pos = rng.normal([0.0, 0.0], 0.3, size=(60, 2))
    neg = rng.normal([4.0, 4.0], 0.3, size=(30, 2))
    X = np.r_[pos, neg]
    model = INBC(alpha=1.0, random_state=0).partial_fit(X)
    held = {
        "ids": np.asarray(model.last_ids_, np.int64),
        "labels": np.r_[np.ones(60, np.int64), np.zeros(30, np.int64)],
    }
    queries = np.array([[0.1, -0.1], [3.9, 4.1], [2.0, 2.0]])
    p = density_scores(Settings(learner="density", n_components=0), model, queries, None, held, np.arange(3), None)
    assert p[0] > 0.99 and p[1] < 0.01 and 0.0 < p[2] < 1.0
