"""The pipeline's simulation-only metrics, vectorized: the rank-based ROC AUC equals sklearn's and
the per-superpixel truth equals a plain majority count."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.metrics import roc_auc_score

from onboard.core.scoring import roc_auc, superpixel_truth


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 400), levels=st.sampled_from([2, 3, 10, 0]),
       share=st.floats(0.02, 0.98))
def test_roc_auc_equals_sklearn_with_and_without_ties(seed, n, levels, share):
    rng = np.random.default_rng(seed)
    y = (rng.random(n) < share).astype(np.int8)
    y[0], y[1] = 0, 1  # both classes
    rng.shuffle(y)
    # levels > 0: scores on a few values, so most of them tie (as kNN votes do); 0: continuous
    score = rng.integers(0, levels, n) / max(levels - 1, 1) if levels else rng.random(n)
    assert abs(roc_auc(y, score) - roc_auc_score(y, score)) <= 1e-12


def test_roc_auc_known_values():
    assert roc_auc(np.array([0, 0, 1, 1]), np.array([0.1, 0.2, 0.3, 0.4])) == 1.0
    assert roc_auc(np.array([0, 0, 1, 1]), np.array([0.4, 0.3, 0.2, 0.1])) == 0.0
    assert roc_auc(np.array([0, 1]), np.array([0.5, 0.5])) == 0.5  # a tie counts half
    # one positive above one of two negatives, tied with the other: (1 + 0.5) / 2
    assert roc_auc(np.array([0, 0, 1]), np.array([0.1, 0.7, 0.7])) == 0.75


def test_roc_auc_rejects_bad_input():
    with pytest.raises(ValueError, match="both classes"):
        roc_auc(np.array([1, 1, 1]), np.array([0.1, 0.2, 0.3]))
    with pytest.raises(ValueError, match="0 .* and 1"):
        roc_auc(np.array([0, 1, 2]), np.array([0.1, 0.2, 0.3]))
    with pytest.raises(ValueError, match="1-D of one length"):
        roc_auc(np.array([0, 1]), np.array([0.1, 0.2, 0.3]))


def _truth_by_loop(seg: np.ndarray, trav: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros(n, np.int8)
    for i in range(n):
        t = trav[seg == i]
        ignored, pos = int((t == -1).sum()), int((t == 1).sum())
        out[i] = 1 if pos >= 0.5 * (t.size - ignored) else 0
        if ignored > 0.5 * t.size:
            out[i] = -1
    return out


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 30))
def test_superpixel_truth_equals_a_majority_per_superpixel(seed, n):
    rng = np.random.default_rng(seed)
    seg = rng.integers(0, n, (12, 16)).astype(np.int32)
    # each superpixel leans one way so majorities, ties and sky-dominated ones all occur
    lean = rng.random((n, 3))
    p = lean[seg] / lean[seg].sum(-1, keepdims=True)
    trav = (np.argmax(rng.random((12, 16, 1)) < np.cumsum(p, -1), axis=-1) - 1).astype(np.int8)
    assert np.array_equal(superpixel_truth(seg, trav, n), _truth_by_loop(seg, trav, n))


def test_superpixel_truth_rejects_bad_masks():
    seg = np.zeros((2, 3), np.int32)
    with pytest.raises(ValueError, match="-1 \\(ignored\\), 0 or 1"):
        superpixel_truth(seg, np.full((2, 3), 2, np.int8), 1)
    with pytest.raises(ValueError, match="pixels"):
        superpixel_truth(seg, np.zeros((2, 2), np.int8), 1)
    with pytest.raises(ValueError, match="integer mask"):
        superpixel_truth(seg, np.zeros((2, 3), np.float32), 1)


def test_pooled_roc_is_exact_on_distinct_bins_and_close_on_continuous_scores():
    from sklearn.metrics import roc_curve

    from onboard.core.scoring import PooledROC

    rng = np.random.default_rng(0)
    # scores on the bin grid (ties between equal scores, none between bins): exact, and the same curve
    y = rng.integers(0, 2, 3000).astype(np.int8)
    p = (rng.integers(0, 64, y.size) + 0.5 * y + 0.25) / 64
    roc = PooledROC(bins=128)
    roc.add(y[:1000], p[:1000])
    roc.add(y[1000:], p[1000:])  # pooled over two frames as over one
    assert roc.n == y.size and roc.auc() == pytest.approx(roc_auc(y, p), abs=1e-12)
    fpr, tpr = roc.roc()
    want_fpr, want_tpr, _ = roc_curve(y, p, drop_intermediate=False)
    assert np.allclose(fpr, want_fpr) and np.allclose(tpr, want_tpr)
    # continuous scores: within 1e-3 at the default 4096 bins
    y = rng.integers(0, 2, 20000).astype(np.int8)
    p = 1 / (1 + np.exp(-(rng.normal(size=y.size) + 1.2 * y)))
    roc = PooledROC()
    roc.add(y, p)
    assert abs(roc.auc() - roc_auc(y, p)) < 1e-3
    assert PooledROC(bins=8).auc() is None  # nothing counted: no AUC


def test_pooled_roc_leaves_out_what_finite_auc_leaves_out():
    from onboard.core.scoring import PooledROC, finite_auc

    roc = PooledROC()
    y = np.array([0, 1, 1, 0, 1], np.int8)
    p = np.array([0.1, 0.9, np.nan, 0.95, 0.3])
    roc.add(y, p)
    assert roc.n == 4 and roc.auc() == pytest.approx(finite_auc(y, p))
    one_class = PooledROC()
    one_class.add(np.ones(5, np.int8), np.linspace(0, 1, 5))
    assert one_class.auc() is None
    with pytest.raises(ValueError, match="one shape"):
        roc.add(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="cannot merge"):
        roc.merge(PooledROC(bins=8))
    pooled = PooledROC()
    pooled.merge(roc)
    pooled.merge(one_class)  # the ROC of both sets of scores pooled
    assert pooled.n == 9 and pooled.auc() == pytest.approx(finite_auc(np.r_[y, np.ones(5, np.int8)],
                                                                      np.r_[p, np.linspace(0, 1, 5)]), abs=1e-3)
