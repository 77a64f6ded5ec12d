"""HSV and LBP histograms per superpixel, the skimage-exact LBP, and the feature projection."""
from __future__ import annotations

import math
import warnings

import cv2
import kornia
import numpy as np
import pytest
import torch
from skimage.feature import local_binary_pattern
from sklearn.decomposition import PCA

from datasets import ycor
from perception.features import (
    SKIMAGE_LBP_METHOD,
    FeatureConfig,
    hsv_histograms,
    hsv_n_bins,
    lbp_codes,
    lbp_histograms,
    lbp_n_bins,
    rgb_to_tensor,
    superpixel_features,
    to_gray_levels,
)
from perception.projection import FeatureProjector
from perception.superpixels import segment

MAPPINGS = sorted(SKIMAGE_LBP_METHOD)


@pytest.fixture(scope="module")
def frame(shared_data) -> tuple[np.ndarray, np.ndarray]:
    """A real YCOR crop (trail, grass, trees, sky) and its SLIC superpixels."""
    rgb, _ = ycor.load_frame(shared_data / "ycor" / "train", 5, size=(256, 136))
    return rgb, segment(rgb, size=16, iterations=5)


def gray_images(rgb: np.ndarray) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(7)
    steps = np.repeat(np.repeat(rng.integers(0, 4, (6, 8)) * 60, 5, axis=0), 5, axis=1)  # flat patches: ties
    ramp = np.add.outer(np.arange(30), np.arange(41)).astype(np.uint8)  # b = x and a + d = 2x ties
    real = to_gray_levels(rgb_to_tensor(rgb))[0, 0].numpy().astype(np.uint8)
    return {
        "real": real,
        "noise": rng.integers(0, 256, (37, 53)).astype(np.uint8),
        "steps": steps.astype(np.uint8),
        "ramp": ramp,
        "tiny": np.array([[3, 3], [3, 9]], np.uint8),
    }


@pytest.mark.parametrize("mapping", MAPPINGS)
def test_lbp_equals_scikit_image_pixel_for_pixel(frame, mapping):
    for name, gray in gray_images(frame[0]).items():
        ours = lbp_codes(torch.from_numpy(gray).view(1, 1, *gray.shape), mapping)
        assert ours.dtype == torch.int64 and ours.shape == (1, 1, *gray.shape)
        ref = local_binary_pattern(gray, P=8, R=1, method=SKIMAGE_LBP_METHOD[mapping])
        mismatch = int((ours[0, 0].numpy() != ref).sum())
        assert mismatch == 0, f"{name}: {mismatch} pixels differ from skimage {SKIMAGE_LBP_METHOD[mapping]}"


def test_lbp_equals_scikit_image_on_float_images_and_batches():
    rng = np.random.default_rng(3)
    stack = rng.random((2, 23, 31))
    ours = lbp_codes(torch.from_numpy(stack).unsqueeze(1), "riu2")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # skimage warns about float images
        for b in range(2):
            assert np.array_equal(ours[b, 0].numpy(), local_binary_pattern(stack[b], 8, 1, "uniform"))


def test_lbp_value_ranges():
    rng = np.random.default_rng(0)
    gray = torch.from_numpy(rng.integers(0, 256, (1, 1, 40, 40)).astype(np.float32))
    assert set(lbp_codes(gray, "riu2").unique().tolist()) <= set(range(10))
    assert lbp_codes(gray, "uniform").max() <= 58
    assert lbp_n_bins("riu2") == 10 and lbp_n_bins("uniform") == 59
    assert lbp_n_bins("ri") == 36 and lbp_n_bins("default") == 256


def test_nearest_lbp_is_the_classic_3x3_operator():
    rng = np.random.default_rng(5)
    gray = rng.integers(0, 256, (9, 11)).astype(np.float64)
    padded = np.pad(gray, 1)
    # neighbour p at angle 2*pi*p/8 counter-clockwise from the right: (drow, dcol)
    order = [(0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1), (1, 0), (1, 1)]
    expected = np.zeros(gray.shape, np.int64)
    for r in range(gray.shape[0]):
        for c in range(gray.shape[1]):
            for p, (dr, dc) in enumerate(order):
                expected[r, c] |= int(padded[r + 1 + dr, c + 1 + dc] >= gray[r, c]) << p
    ours = lbp_codes(torch.from_numpy(gray).view(1, 1, 9, 11), "default", interpolation="nearest")
    assert np.array_equal(ours[0, 0].numpy(), expected)
    as_uint8 = lbp_codes(torch.from_numpy(gray.astype(np.uint8)).view(1, 1, 9, 11), "default", interpolation="nearest")
    assert np.array_equal(as_uint8[0, 0].numpy(), expected)


def test_histogram_blocks_sum_to_one(frame):
    rgb, labels = frame
    feats = superpixel_features(rgb, labels)
    n = labels.max() + 1
    assert feats.hist.shape == (n, FeatureConfig().dim) and feats.hist.dtype == np.float32
    for name, cols in feats.block_slices.items():
        np.testing.assert_allclose(feats.hist[:, cols].sum(axis=1), 1.0, atol=1e-5, err_msg=name)
    assert feats.pixel_counts.sum() == labels.size
    np.testing.assert_array_equal(feats.pixel_counts, np.bincount(labels.ravel()))


@pytest.mark.parametrize("layout", ["hs+v", "h+s+v", "hsv"])
def test_hsv_histograms_match_a_per_superpixel_loop(frame, layout):
    rgb, labels = frame
    bins = (6, 3, 4)
    image_t = rgb_to_tensor(rgb)
    n = labels.max() + 1
    ours = hsv_histograms(image_t, labels, n, bins, layout).numpy()
    assert ours.shape == (n, hsv_n_bins(bins, layout))

    hsv = kornia.color.rgb_to_hsv(image_t)[0].numpy()
    h = np.minimum((hsv[0] * bins[0] / (2 * math.pi)).astype(int), bins[0] - 1)
    s = np.minimum((hsv[1] * bins[1]).astype(int), bins[1] - 1)
    v = np.minimum((hsv[2] * bins[2]).astype(int), bins[2] - 1)
    for sp in range(0, n, 7):
        m = labels == sp
        if layout == "hsv":
            ref = np.bincount(((h * bins[1] + s) * bins[2] + v)[m], minlength=np.prod(bins)) / m.sum()
        else:
            parts = [(h * bins[1] + s, bins[0] * bins[1]), (v, bins[2])] if layout == "hs+v" else [
                (h, bins[0]), (s, bins[1]), (v, bins[2])]
            ref = np.concatenate([np.bincount(b[m], minlength=w) / m.sum() / len(parts) for b, w in parts])
        np.testing.assert_allclose(ours[sp], ref, atol=1e-6)


@pytest.mark.parametrize("backend", ["kornia", "opencv"])
def test_hsv_bins_of_known_colours(backend):
    img = np.zeros((4, 6, 3), np.uint8)
    img[:, :3] = (255, 0, 0)  # pure red: hue 0, saturation 1, value 1
    img[:, 3:] = (0, 0, 255)  # pure blue: hue 240 deg -> sector 5 of 8
    labels = np.zeros((4, 6), np.int64)
    labels[:, 3:] = 1
    hist = hsv_histograms(rgb_to_tensor(img), labels, 2, (8, 4, 8), "hs+v", backend).numpy()
    expected = np.zeros((2, 40), np.float32)
    expected[0, 0 * 4 + 3] = expected[1, 5 * 4 + 3] = 0.5  # joint H x S cell
    expected[:, 32 + 7] = 0.5  # brightest V bin
    np.testing.assert_allclose(hist, expected, atol=1e-6)


def test_opencv_color_backend_agrees_with_kornia(frame):
    rgb, labels = frame
    n = labels.max() + 1
    fast = superpixel_features(rgb, labels, FeatureConfig(color_backend="opencv")).hist
    ref = superpixel_features(rgb, labels).hist
    assert fast.shape == ref.shape == (n, 50)
    # only pixels within 1/256 of a bin edge (HSV) or with a grey level rounded the other way
    # (LBP) may move: little histogram mass changes bins
    for cols in (slice(0, 40), slice(40, 50)):
        l1 = np.abs(fast[:, cols] - ref[:, cols]).sum(axis=1)
        assert l1.mean() < 0.05 and l1.max() < 0.3


def test_lbp_histograms_match_skimage_codes(frame):
    rgb, labels = frame
    gray = to_gray_levels(rgb_to_tensor(rgb))
    n = labels.max() + 1
    for mapping in ("riu2", "ri"):
        ours = lbp_histograms(gray, labels, n, mapping).numpy()
        codes = local_binary_pattern(gray[0, 0].numpy().astype(np.uint8), 8, 1, SKIMAGE_LBP_METHOD[mapping])
        # the 36 rotation-invariant patterns: the smallest of each bit pattern's 8 rotations
        minima = sorted({min(((c >> k) | (c << (8 - k))) & 255 for k in range(8)) for c in range(256)})
        assert len(minima) == 36
        bins = np.searchsorted(np.arange(10) if mapping == "riu2" else np.array(minima), codes)
        assert ours.shape == (n, lbp_n_bins(mapping))
        for sp in range(0, n, 5):
            m = labels == sp
            ref = np.bincount(bins[m].astype(int), minlength=lbp_n_bins(mapping)) / m.sum()
            np.testing.assert_allclose(ours[sp], ref, atol=1e-6)


def test_centroids_and_counts_of_a_hand_built_label_map():
    img = np.full((4, 6, 3), 100, np.uint8)
    labels = np.zeros((4, 6), np.int64)
    labels[:, 4:] = 1  # columns 4..5
    labels[3, :4] = 2  # bottom row, columns 0..3
    feats = superpixel_features(img, labels)
    np.testing.assert_array_equal(feats.pixel_counts, [12, 8, 4])
    np.testing.assert_allclose(feats.centroids, [[1.5, 1.0], [4.5, 1.5], [1.5, 3.0]])  # (x, y)


def test_feature_errors_are_clear(frame):
    rgb, labels = frame
    with pytest.raises(ValueError, match="labels must be an array of shape"):
        superpixel_features(rgb, labels[:-1])
    with pytest.raises(ValueError, match="labels must lie in"):
        superpixel_features(rgb, labels, n=int(labels.max()))
    with pytest.raises(ValueError, match="integer superpixel ids"):
        hsv_histograms(rgb_to_tensor(rgb), labels.astype(np.float32), int(labels.max()) + 1)
    with pytest.raises(ValueError, match="dtype uint8"):
        superpixel_features(rgb.astype(np.float64), labels)
    with pytest.raises(ValueError, match="mapping"):
        lbp_codes(torch.zeros(1, 1, 4, 4), "rotation")
    with pytest.raises(ValueError, match=r"\(B, 1, H, W\)"):
        lbp_codes(torch.zeros(4, 4))
    with pytest.raises(ValueError, match="empty"):
        lbp_codes(torch.zeros(1, 1, 0, 4))
    with pytest.raises(ValueError, match="interpolation"):
        lbp_codes(torch.zeros(1, 1, 4, 4), interpolation="cubic")
    with pytest.raises(ValueError, match="hsv backend"):
        superpixel_features(rgb, labels, FeatureConfig(color_backend="pillow"))
    with pytest.raises(ValueError, match="layout"):
        hsv_histograms(rgb_to_tensor(rgb), labels, int(labels.max()) + 1, layout="lab")


# ------------------------------------------------------------------------------ projection


@pytest.fixture(scope="module")
def histograms(frame) -> np.ndarray:
    rgb, labels = frame
    return superpixel_features(rgb, labels).hist


def test_projection_equals_batch_pca_of_hellinger_histograms(histograms):
    proj = FeatureProjector(n_components=5)
    for chunk in np.array_split(histograms, 4):  # on-line, in pieces
        proj.partial_fit(chunk)
    z = proj.transform(histograms)
    assert z.shape == (len(histograms), 5) and z.dtype == np.float32
    ref = PCA(n_components=5).fit(np.sqrt(histograms.astype(np.float64)))
    np.testing.assert_allclose(
        proj.explained_variance_.numpy(), ref.explained_variance_ * (len(histograms) - 1) / len(histograms), rtol=1e-6
    )
    zr = ref.transform(np.sqrt(histograms.astype(np.float64)))
    np.testing.assert_allclose(np.abs(z), np.abs(zr), atol=1e-4)  # equal up to each axis's sign


def test_projection_state_round_trip(tmp_path, histograms):
    proj = FeatureProjector(n_components=4, forgetting=0.9).partial_fit(histograms[:40]).partial_fit(histograms[40:])
    path = tmp_path / "projector.safetensors"
    proj.save(path)
    again = FeatureProjector.load(path)
    np.testing.assert_allclose(again.transform(histograms), proj.transform(histograms), atol=1e-6)
    assert again.forgetting == 0.9 and again.n_components == 4
    # both continue identically
    np.testing.assert_allclose(
        again.partial_fit(histograms[:10]).transform(histograms),
        proj.partial_fit(histograms[:10]).transform(histograms),
        atol=1e-6,
    )


def test_forgetting_follows_the_recent_data(histograms):
    rng = np.random.default_rng(0)
    old = rng.dirichlet(np.ones(50), 200)
    proj = FeatureProjector(n_components=2, hellinger=False, forgetting=0.5)
    proj.partial_fit(old)
    for _ in range(20):
        proj.partial_fit(histograms)
    np.testing.assert_allclose(proj.mean_.numpy(), histograms.astype(np.float64).mean(axis=0), atol=1e-5)


def test_projection_bad_input_is_refused_and_changes_nothing(histograms):
    with pytest.raises(ValueError, match="not fitted"):
        FeatureProjector().transform(histograms)
    proj = FeatureProjector(n_components=3).fit(histograms)
    before = proj.transform(histograms)
    bad = histograms.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        proj.partial_fit(bad)
    with pytest.raises(ValueError, match="features"):
        proj.partial_fit(histograms[:, :10])
    with pytest.raises(ValueError, match="negative"):
        proj.partial_fit(-histograms)
    with pytest.raises(ValueError, match="non-empty"):
        proj.partial_fit(histograms[:0])
    assert proj.n_samples_seen_ == len(histograms)
    np.testing.assert_array_equal(proj.transform(histograms), before)
    with pytest.raises(ValueError, match="n_components"):
        FeatureProjector(n_components=80).fit(histograms)


@pytest.mark.parametrize(
    "config",
    [
        FeatureConfig(),
        FeatureConfig(hsv_bins=(16, 8, 8), hsv_layout="h+s+v", lbp_mapping="uniform"),
        FeatureConfig(hsv_bins=(6, 3, 4), hsv_layout="hsv", lbp_mapping="ri", lbp_interpolation="nearest"),
        FeatureConfig(color_backend="opencv", hsv_layout="hsv", hsv_bins=(8, 4, 4), lbp_mapping="default"),
        FeatureConfig(color_backend="opencv", hsv_layout="h+s+v"),
        FeatureConfig.realtime(),
    ],
)
def test_superpixel_features_equals_the_separate_histograms(frame, config):
    rgb, labels = frame
    n = labels.max() + 1
    feats = superpixel_features(rgb, labels, config)
    image_t = rgb_to_tensor(rgb)
    hsv = hsv_histograms(image_t, labels, n, config.hsv_bins, config.hsv_layout, config.color_backend)
    if config.color_backend == "opencv":
        gray = torch.from_numpy(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)).view(1, 1, *rgb.shape[:2])
    else:
        gray = to_gray_levels(image_t)
    lbp = lbp_histograms(gray, labels, n, config.lbp_mapping, config.lbp_interpolation)
    np.testing.assert_allclose(feats.hist, torch.cat([hsv, lbp], dim=1).numpy(), atol=1e-6)
    assert feats.hist.shape[1] == config.dim == feats.block_slices["lbp"].stop
