"""inbc.LogOddsBlend: fitted classifiers combined in log-odds, weights checked."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.special import logit

from inbc import p_traversable
from inbc.blend import LogOddsBlend


class Fixed:
    """A fitted classifier that answers ``p`` whatever it is asked (classes in the order given)."""

    def __init__(self, p, classes=(0, 1)):
        self.p, self.classes_ = np.asarray(p, np.float64), np.asarray(classes)

    def predict_proba(self, X):
        cols = {1: self.p, 0: 1 - self.p}
        return np.column_stack([cols[int(c)] for c in self.classes_])


def test_the_blend_is_the_weighted_sum_of_log_odds_clipped():
    a, b = Fixed([0.9, 0.5, 0.0]), Fixed([0.3, 0.8, 0.6], classes=(1, 0))  # b's columns the other way round
    blend = LogOddsBlend([a, b], [0.25, 0.75])
    X = np.zeros((3, 2))
    want = 0.25 * logit(np.clip(a.p, 1e-4, 1 - 1e-4)) + 0.75 * logit(b.p)  # b.p is its traversable column
    np.testing.assert_allclose(blend.decision_function(X), want)
    p = p_traversable(blend, X)
    np.testing.assert_allclose(logit(p), want)
    assert blend.predict_proba(X).sum(1) == pytest.approx(np.ones(3))
    np.testing.assert_allclose(p_traversable(LogOddsBlend([a, b], [1.0, 0.0]), X), np.clip(a.p, 1e-4, 1 - 1e-4))


@pytest.mark.parametrize("weights, match", [([1.0], "one weight per estimator"), ([0.0, 0.0], "not all 0"),
                                            ([-1.0, 2.0], ">= 0"), ([np.nan, 1.0], "finite")])
def test_bad_weights_are_refused(weights, match):
    with pytest.raises(ValueError, match=match):
        LogOddsBlend([Fixed([0.5]), Fixed([0.5])], weights)


def _hists(rng, centre, n):
    """``(n, 8)`` histograms of two 4-bin blocks drawn around ``centre``."""
    c = np.asarray(centre, np.float64)
    return np.concatenate([rng.dirichlet(60 * c[:4], n), rng.dirichlet(60 * c[4:], n)], 1)


ROAD = [0.7, 0.1, 0.1, 0.1, 0.4, 0.3, 0.2, 0.1]
BRUSH = [0.1, 0.1, 0.1, 0.7, 0.1, 0.2, 0.3, 0.4]
BLOCKS = [slice(0, 4), slice(4, 8)]


def test_the_look_alike_share_tells_a_wide_road_from_a_trail_through_vegetation():
    """The share of unlabelled ground whose nearest footprint sample is as near as footprint
    samples are to each other (in median, so about half of ground drawn like the footprint): much
    of a road's verge, little of the brush beside a trail."""
    from inbc.blend import footprint_look_alike_share

    rng = np.random.default_rng(0)
    foot = _hists(rng, ROAD, 120)
    road_verge = np.r_[_hists(rng, ROAD, 80), _hists(rng, BRUSH, 20)]
    trail_side = np.r_[_hists(rng, ROAD, 10), _hists(rng, BRUSH, 90)]
    wide = footprint_look_alike_share(foot, road_verge, BLOCKS)
    narrow = footprint_look_alike_share(foot, trail_side, BLOCKS)
    assert 0.25 < wide < 0.55 and narrow < 0.1 and wide > 4 * narrow
    assert footprint_look_alike_share(foot, foot[:30], BLOCKS) == 1.0  # the footprint itself
    assert footprint_look_alike_share(foot, np.zeros((0, 8)), BLOCKS) is None
    assert footprint_look_alike_share(foot[:1], trail_side, BLOCKS) is None
    # at most cap rows of each side, evenly spaced: the same share as those rows alone
    pick = np.linspace(0, len(foot) - 1, 16).astype(np.int64)
    assert footprint_look_alike_share(foot, road_verge, BLOCKS, cap=16) == footprint_look_alike_share(
        foot[pick], road_verge[np.linspace(0, len(road_verge) - 1, 16).astype(np.int64)], BLOCKS)
    with pytest.raises(ValueError, match="cap"):
        footprint_look_alike_share(foot, road_verge, BLOCKS, cap=1)


def test_the_adaptive_weight_is_the_gained_share_clipped_and_falls_back_without_one():
    from inbc.blend import WEIGHT_RANGE, adaptive_knn_weight

    assert adaptive_knn_weight(0.1, 3.0, 0.5) == pytest.approx(0.3)
    assert adaptive_knn_weight(0.5, 3.0, 0.5) == WEIGHT_RANGE[1]
    assert adaptive_knn_weight(0.0, 3.0, 0.5) == WEIGHT_RANGE[0]
    assert adaptive_knn_weight(None, 3.0, 0.4) == 0.4
