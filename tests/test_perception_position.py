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


# -- the ground-distance block ----------------------------------------------------------------------


def _car():
    from perception.geometry import CameraModel

    return CameraModel.from_params(640, 480, 400.0, translation=(0.3, 0.0, 1.0), rpy_deg=(0.0, 17.0, 0.0))


def _cameras():
    """The simulated car's camera, the small robot's (0.5 m high), and a low, steep, distorted
    320x240 one with another lens."""
    from perception.geometry import CameraModel

    small = CameraModel.from_params(640, 480, 400.0, translation=(0.2, 0.0, 0.5), rpy_deg=(0.0, 17.0, 0.0))
    other = CameraModel.from_params(320, 240, 260.0, cx=150.0, cy=130.0, dist=[-0.05, 0.01, 0.0, 0.0, 0.0],
                                    translation=(0.5, 0.1, 0.35), rpy_deg=(0.0, 25.0, 3.0))
    return _car(), small, other


def test_two_cameras_give_the_same_block_for_the_same_ground():
    from perception.position import ground_distance_histograms

    ground = np.array([[x, y] for x in np.geomspace(0.6, 40.0, 30) for y in (-0.6, 0.0, 0.4)])
    blocks, seen = [], []
    for camera in _cameras():
        pixels, valid = camera.ground_to_pixels(ground)
        blocks.append(ground_distance_histograms(camera, pixels, bins=4, near_m=1.0, far_m=20.0))
        seen.append(valid)
    both = seen[0] & seen[1] & seen[2]
    assert both.sum() >= 20  # the comparison covers near and far ground
    assert ground[both, 0].min() < 2.0 and ground[both, 0].max() > 20.0
    np.testing.assert_allclose(blocks[1][both], blocks[0][both], atol=1e-6)
    np.testing.assert_allclose(blocks[2][both], blocks[0][both], atol=1e-4)  # through the distortion
    # while the same ground lies on other rows of the two 640x480 images (the image-row block differs)
    rows = [camera.ground_to_pixels(ground[both])[0][:, 1] for camera in _cameras()[:2]]
    assert np.abs(position_histograms(rows[0], 480, 4) - position_histograms(rows[1], 480, 4)).max() > 0.3


def test_the_distance_is_binned_softly_on_a_log_scale():
    from perception.position import ground_distance_histograms

    camera = _cameras()[1]  # the small robot's: its bottom row sees the ground 0.65 m ahead
    ahead = np.array([0.8, 1.0, np.sqrt(20.0), 20.0, 35.0])  # metres ahead of base, on its x axis
    pixels, valid = camera.ground_to_pixels(np.c_[ahead, np.zeros(5)])
    assert valid.all()
    p = ground_distance_histograms(camera, pixels, bins=2, near_m=1.0, far_m=20.0)
    np.testing.assert_allclose(p, [[1, 0], [1, 0], [0.5, 0.5], [0, 1], [0, 1]], atol=1e-6)
    # 3 bins: centred on 1, 4.47 and 20 m; between two centres the weight goes by the log distance
    p3 = ground_distance_histograms(camera, pixels[1:], bins=3, near_m=1.0, far_m=20.0)
    np.testing.assert_allclose(p3[:3], np.eye(3), atol=1e-6)
    mid = camera.ground_to_pixels(np.array([[20.0 ** 0.25, 0.0]]))[0]
    np.testing.assert_allclose(ground_distance_histograms(camera, mid, 3, 1.0, 20.0), [[0.5, 0.5, 0]], atol=1e-6)


def test_at_or_above_the_horizon_a_centroid_goes_to_the_far_bin_which_receding_ground_reaches():
    from perception.position import ground_distance_histograms

    camera = _car()
    horizon = 239.5 - 400.0 * np.tan(np.radians(17.0))  # the row of rays level with the ground
    up = np.c_[np.full(5, 100.0), [0.0, 40.0, horizon - 5, horizon - 0.5, horizon]]
    assert not camera.pixels_to_ground(up)[1][:-1].any()
    np.testing.assert_allclose(ground_distance_histograms(camera, up, bins=4), np.tile([0, 0, 0, 1], (5, 1)))
    # just below the horizon the ground is far: the block moves continuously into the far bin
    below = np.c_[np.full(4, 100.0), horizon + np.array([40.0, 10.0, 3.0, 0.5])]
    far_weight = ground_distance_histograms(camera, below, bins=4, near_m=1.0, far_m=20.0)[:, 3]
    assert (np.diff(far_weight) >= 0).all() and far_weight[0] < 0.5 and far_weight[-1] == 1.0


def test_with_ground_position_appends_the_block():
    from perception.position import ground_distance_histograms, with_ground_position

    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    labels = (np.arange(480)[:, None] // 60 * 8 + np.arange(640)[None, :] // 80).astype(np.int32)
    feat = superpixel_features(img, labels, FeatureConfig())
    camera = _car()
    out = with_ground_position(feat, camera, bins=3, near_m=1.0, far_m=30.0)
    D = feat.hist.shape[1]
    assert out.block_slices["position"] == slice(D, D + 3)
    np.testing.assert_array_equal(out.hist[:, :D], feat.hist)
    np.testing.assert_allclose(out.hist[:, D:], ground_distance_histograms(camera, feat.centroids, 3, 1.0, 30.0))
    np.testing.assert_allclose(out.hist[:16, D + 2], 1.0)  # the top two tile rows lie above the horizon
    # the bottom one is ground 1.3 m ahead: mostly the near bin (centred on 1 m), the rest the middle one
    np.testing.assert_allclose(out.hist[-8:, D:], np.tile([0.84, 0.16, 0.0], (8, 1)), atol=0.01)


@pytest.mark.parametrize("centroids, bins, near, far, match", [
    (np.zeros(4), 2, 1.0, 20.0, "shape"),
    (np.array([[np.nan, 1.0]]), 2, 1.0, 20.0, "NaN"),
    (np.zeros((1, 2)), 0, 1.0, 20.0, "bins"),
    (np.zeros((1, 2)), 2, 0.0, 20.0, "near_m"),
    (np.zeros((1, 2)), 2, 20.0, 20.0, "near_m < far_m"),
])
def test_bad_ground_arguments_are_named(centroids, bins, near, far, match):
    from perception.position import ground_distance_histograms

    with pytest.raises(ValueError, match=match):
        ground_distance_histograms(_car(), centroids, bins, near, far)
