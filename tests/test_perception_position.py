"""The image-row block (perception.position) and the benchmark's horizon rule that uses it."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.features import FeatureConfig, superpixel_features
from perception.position import position_histograms, with_position


def test_two_bins_split_the_weight_by_distance_to_the_band_centres():
    H = 100  # pixel i spans [i - 0.5, i + 0.5]: the band centres are at rows 24.5 and 74.5
    p = position_histograms(np.array([0.0, 24.5, 49.5, 74.5, 99.0]), H, bins=2)
    np.testing.assert_allclose(p, [[1, 0], [1, 0], [0.5, 0.5], [0, 1], [0, 1]], atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(rows=st.lists(st.floats(0, 543), min_size=1, max_size=30), bins=st.integers(1, 9))
def test_rows_sum_to_one_and_the_mean_band_follows_the_row(rows, bins):
    r = np.sort(np.asarray(rows))
    p = position_histograms(r, 544, bins)
    assert p.shape == (r.size, bins) and p.dtype == np.float32
    np.testing.assert_allclose(p.sum(1), 1.0, atol=1e-6)
    assert (p >= 0).all() and ((p > 0).sum(1) <= 2).all()  # at most the two nearest bands
    mean_band = p @ np.arange(bins)
    assert (np.diff(mean_band) >= -1e-6).all()  # lower in the image -> lower band, continuously


def test_with_position_appends_a_block_and_keeps_the_others():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (64, 48, 3), dtype=np.uint8)
    labels = (np.arange(64)[:, None] // 16 * 3 + np.arange(48)[None, :] // 16).astype(np.int32)  # 4 x 3 tiles
    feat = superpixel_features(img, labels, FeatureConfig())
    out = with_position(feat, img.shape[0], bins=4)
    D = feat.hist.shape[1]
    assert out.hist.shape == (12, D + 4)
    np.testing.assert_array_equal(out.hist[:, :D], feat.hist)
    assert out.block_slices["position"] == slice(D, D + 4)
    assert {k: v for k, v in out.block_slices.items() if k != "position"} == feat.block_slices
    # tile row r of 4 is centred in band r: the block is one-hot on it
    np.testing.assert_allclose(out.hist[:, D:], np.eye(4)[np.arange(12) // 3], atol=1e-6)
    with pytest.raises(ValueError, match="already"):
        with_position(out, img.shape[0])


@pytest.mark.parametrize("rows, height, bins, match", [
    (np.zeros((2, 2)), 10, 2, "shape"),
    (np.array([np.nan]), 10, 2, "NaN"),
    (np.array([1.0]), 0, 2, "height"),
    (np.array([1.0]), 10, 0, "bins"),
])
def test_bad_arguments_are_named(rows, height, bins, match):
    with pytest.raises(ValueError, match=match):
        position_histograms(rows, height, bins)


def _frame_set(n_rows: int = 10, n_cols: int = 10):
    """A one-frame FrameSet of a 10 x 10 grid of superpixels on a 100 x 100 image."""
    from bench.ycor_clustering import FrameSet

    yy, xx = np.divmod(np.arange(n_rows * n_cols), n_cols)
    S = yy.size
    gt = np.full(S, 1)  # smooth trail
    gt[yy == 0] = 8  # sky on the top row
    gt[(yy == 1) & (xx == 0)] = 0  # one void superpixel under it
    foot = ((yy >= 8) & (xx >= 4) & (xx <= 5)).astype(np.float32)
    return FrameSet(size=10, resolution=(100, 100), frame=np.zeros(S, np.int64), hist=np.ones((S, 2), np.float32),
                    block_slices=[(0, 2)], gt=gt, class_counts=np.zeros((S, 9), np.int32), pixels=np.full(S, 100),
                    centroid=np.c_[xx * 10 + 4.5, yy * 10 + 4.5].astype(np.float32), footprint=foot,
                    band=np.zeros(S, np.float32))


def test_horizon_rule_draws_non_void_superpixels_above_the_line_as_negatives():
    from bench.ycor_learning import Settings, training_samples

    fs = _frame_set()
    rows = np.arange(fs.gt.size)
    st_ = Settings(horizon=0.2, horizon_samples=8, event_rate=0.0, hood="gt")
    got, lab = training_samples(fs, rows, np.random.default_rng(0), st_)
    neg = got[lab == 0]
    assert set(got[lab == 1]) == set(np.flatnonzero(fs.footprint >= 0.5))
    assert neg.size == 8 and np.unique(neg).size == 8
    assert (fs.centroid[neg, 1] < 20).all() and (fs.gt[neg] != 0).all()  # rows 0-1 of the grid, never void
    # every candidate is drawn when fewer than asked; none without the rule
    got, lab = training_samples(
        fs, rows, np.random.default_rng(0), Settings(horizon=0.2, horizon_samples=50, event_rate=0.0, hood="gt")
    )
    assert (lab == 0).sum() == 19  # 20 superpixels centred above 20 px, one of them void
    got, lab = training_samples(fs, rows, np.random.default_rng(0), Settings(horizon=0.0, event_rate=0.0, hood="gt"))
    assert (lab == 0).sum() == 0


def test_learner_features_append_the_position_block_only_when_asked():
    from bench.ycor_learning import Settings, learner_features

    fs = _frame_set()
    hist, blocks = learner_features(fs, Settings(position_bins=3))
    assert hist.shape == (100, 5) and blocks == [(0, 2), (2, 5)]
    np.testing.assert_allclose(hist[:, 2:], position_histograms(fs.centroid[:, 1], 100, 3))
    hist, blocks = learner_features(fs, Settings(position_bins=0))
    assert hist is fs.hist and blocks == [(0, 2)]
