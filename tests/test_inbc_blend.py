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
