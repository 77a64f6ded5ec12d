"""inbc.PULogistic: positive-unlabelled scores on hand-built clusters, no negatives, persistence."""
from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from inbc import PULogistic, hellinger_embedding, p_traversable

BLOCKS = [(0, 4), (4, 8)]


def _cluster(rng, centre, n):
    """``(n, 8)`` histograms of two 4-bin blocks drawn around ``centre`` (Dirichlet)."""
    out = np.concatenate(
        [rng.dirichlet(50 * np.asarray(centre[:4]), n), rng.dirichlet(50 * np.asarray(centre[4:]), n)], 1
    )
    return out.astype(np.float32)


TRAIL = [0.7, 0.1, 0.1, 0.1, 0.4, 0.3, 0.2, 0.1]
GRASS = [0.1, 0.7, 0.1, 0.1, 0.1, 0.2, 0.3, 0.4]
SKY = [0.1, 0.1, 0.1, 0.7, 0.25, 0.25, 0.25, 0.25]


def test_hellinger_embedding_gives_the_bhattacharyya_geometry():
    from inbc import bhattacharyya_distance

    rng = np.random.default_rng(0)
    P, Q = _cluster(rng, TRAIL, 5), _cluster(rng, GRASS, 5)
    zp, zq = hellinger_embedding(P, BLOCKS), hellinger_embedding(Q, BLOCKS)
    # per block, |sqrt p - sqrt q|^2 = 2 (1 - BC) = 2 d^2
    d = bhattacharyya_distance(P[:, :4], Q[:, :4])
    np.testing.assert_allclose(((zp[:, None, :4] - zq[None, :, :4]) ** 2).sum(-1), 2 * d**2, atol=1e-5)
    with pytest.raises(ValueError, match="no mass in block 4:8"):
        hellinger_embedding(np.r_[P[:1, :4], np.zeros((1, 4))].reshape(1, 8), BLOCKS)


def test_unlabelled_ground_that_looks_like_the_footprint_ranks_above_what_does_not():
    rng = np.random.default_rng(1)
    foot = _cluster(rng, TRAIL, 60)
    horizon = _cluster(rng, SKY, 20)
    unlabelled = np.r_[_cluster(rng, TRAIL, 40), _cluster(rng, GRASS, 40)]  # grass never labelled
    X = np.r_[foot, horizon, unlabelled]
    y = np.r_[np.ones(60), np.zeros(20), -np.ones(80)].astype(int)
    clf = PULogistic(blocks=BLOCKS).fit(X, y)
    test_trail, test_grass, test_sky = _cluster(rng, TRAIL, 50), _cluster(rng, GRASS, 50), _cluster(rng, SKY, 50)
    p = p_traversable(clf, np.r_[test_trail, test_grass, test_sky])
    truth = np.r_[np.ones(50), np.zeros(100)]
    assert roc_auc_score(truth, p) > 0.95
    assert p[:50].mean() > 0.5 > p[50:].mean()
    np.testing.assert_array_equal(clf.predict(test_trail), (p_traversable(clf, test_trail) >= 0.5).astype(int))


def test_with_no_negatives_the_unlabelled_ground_is_the_contrast():
    rng = np.random.default_rng(2)
    X = np.r_[_cluster(rng, TRAIL, 50), _cluster(rng, TRAIL, 30), _cluster(rng, GRASS, 30)]
    y = np.r_[np.ones(50), -np.ones(60)].astype(int)
    clf = PULogistic(blocks=BLOCKS).fit(X, y)
    p_trail, p_grass = p_traversable(clf, _cluster(rng, TRAIL, 30)), p_traversable(clf, _cluster(rng, GRASS, 30))
    assert p_trail.min() > p_grass.max()
    # only footprint, nothing else: nothing to rank against, every query gets the prior
    only = PULogistic(blocks=BLOCKS, prior=0.5).fit(X[:50], y[:50])
    np.testing.assert_array_equal(p_traversable(only, X), 0.5)
    # unlabelled weight 0 and no negatives: the same
    zero = PULogistic(unlabelled_weight=0.0, blocks=BLOCKS).fit(X, y)
    np.testing.assert_array_equal(p_traversable(zero, X), 0.5)


def test_state_dict_round_trip_through_safetensors(tmp_path):
    from safetensors.numpy import load_file, save_file

    rng = np.random.default_rng(3)
    X = np.r_[_cluster(rng, TRAIL, 40), _cluster(rng, GRASS, 40)]
    y = np.r_[np.ones(40), -np.ones(40)].astype(int)
    clf = PULogistic(unlabelled_weight=0.3, C=2.0, blocks=BLOCKS).fit(X, y)
    save_file(clf.state_dict(), tmp_path / "pu.safetensors")
    back = PULogistic(blocks=BLOCKS).load_state_dict(load_file(tmp_path / "pu.safetensors"))
    np.testing.assert_allclose(p_traversable(back, X), p_traversable(clf, X))
    assert (back.unlabelled_weight, back.C) == (0.3, 2.0)
    one_sided = PULogistic(blocks=BLOCKS).fit(X[:40], y[:40])
    again = PULogistic(blocks=BLOCKS).load_state_dict(one_sided.state_dict())
    np.testing.assert_array_equal(p_traversable(again, X), 0.5)
    with pytest.raises(ValueError, match="not a PULogistic state"):
        PULogistic().load_state_dict({"coef": np.zeros(3)})


@pytest.mark.parametrize("kwargs, X, y, match", [
    ({}, np.ones((3, 8)), np.array([1, 0, 2]), "labels must be 1"),
    ({}, np.ones((3, 8)), np.array([1, 0]), "labels must be"),
    ({}, -np.ones((2, 8)), np.array([1, 0]), "non-negative"),
    ({"C": 0.0}, np.ones((2, 8)), np.array([1, 0]), "C must be"),
    ({"unlabelled_weight": -1.0}, np.ones((2, 8)), np.array([1, 0]), "unlabelled_weight"),
])
def test_bad_input_raises_one_clear_error(kwargs, X, y, match):
    with pytest.raises(ValueError, match=match):
        PULogistic(blocks=BLOCKS, **kwargs).fit(X, y)


def test_a_failed_fit_keeps_the_fitted_state_and_unfitted_use_is_an_error():
    with pytest.raises(ValueError, match="not fitted"):
        PULogistic().predict_proba(np.ones((1, 8)))
    rng = np.random.default_rng(4)
    X = np.r_[_cluster(rng, TRAIL, 20), _cluster(rng, GRASS, 20)]
    clf = PULogistic(blocks=BLOCKS).fit(X, np.r_[np.ones(20), np.zeros(20)].astype(int))
    before = p_traversable(clf, X)
    with pytest.raises(ValueError):
        clf.fit(X, np.full(40, 7))
    np.testing.assert_array_equal(p_traversable(clf, X), before)
    with pytest.raises(ValueError, match="bins"):
        p_traversable(clf, np.ones((1, 4)))
