"""The extra per-superpixel descriptors: shapes, invariances, and textures only they tell apart."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from datasets import ycor
from perception.descriptors import (
    DESCRIPTORS,
    contrast_histograms,
    descriptor_widths,
    lab_histograms,
    opponent_histograms,
    oriented_energy,
    scaled_lbp_histograms,
    superpixel_descriptors,
)
from perception.features import lbp_codes, lbp_n_bins, rgb_to_tensor, superpixel_features, to_gray_levels
from perception.superpixels import segment


@pytest.fixture(scope="module")
def frame(shared_data) -> tuple[np.ndarray, np.ndarray]:
    rgb, _ = ycor.load_frame(shared_data / "ycor" / "train", 5, size=(256, 136))
    return rgb, segment(rgb, size=16, iterations=5)


def halves(height: int = 64, width: int = 96) -> np.ndarray:
    """Two superpixels: the left half (0) and the right half (1)."""
    labels = np.zeros((height, width), np.int32)
    labels[:, width // 2:] = 1
    return labels


def gray_rgb(gray: np.ndarray) -> np.ndarray:
    return np.repeat(np.asarray(gray, np.uint8)[..., None], 3, axis=2)


def old_distance(image: np.ndarray, labels: np.ndarray) -> float:
    """Largest bin difference between the two halves in today's HSV + LBP histograms."""
    h = superpixel_features(image, labels).hist
    return float(np.abs(h[0] - h[1]).max())


def test_every_block_has_its_width_and_rows_sum_to_one(frame):
    rgb, labels = frame
    n = int(labels.max()) + 1
    got = superpixel_descriptors(rgb, labels)
    assert list(got) == list(DESCRIPTORS)
    for name, block in got.items():
        assert block.shape == (n, descriptor_widths()[name]) and block.dtype == np.float32, name
        np.testing.assert_allclose(block.sum(1), 1.0, atol=1e-5, err_msg=name)
        assert (block >= 0).all(), name


def test_a_superpixel_with_no_pixel_gets_a_uniform_row(frame):
    rgb, labels = frame
    n = int(labels.max()) + 2  # one id no pixel carries
    for name, block in superpixel_descriptors(rgb, labels, n=n).items():
        np.testing.assert_allclose(block[-1], 1.0 / block.shape[1], atol=1e-6, err_msg=name)


def test_bad_input_names_the_problem(frame):
    rgb, labels = frame
    with pytest.raises(ValueError, match="unknown descriptor"):
        superpixel_descriptors(rgb, labels, ["gabor"])
    with pytest.raises(ValueError, match="labels must"):
        superpixel_descriptors(rgb, labels[:-1])
    with pytest.raises(ValueError, match="labels must lie"):
        opponent_histograms(rgb_to_tensor(rgb), labels, 3)


def test_opponent_colour_ignores_shading_where_the_hsv_value_block_does_not(frame):
    rgb, labels = frame
    n = int(labels.max()) + 1
    dark = rgb // 2  # at most 127, so twice it stays in uint8
    bright = dark * 2  # exactly twice the dark image: same chromaticity, twice the intensity
    a = opponent_histograms(rgb_to_tensor(dark), labels, n).numpy()
    b = opponent_histograms(rgb_to_tensor(bright), labels, n).numpy()
    np.testing.assert_allclose(a, b, atol=1e-6)
    v = superpixel_features(dark, labels).block_slices["hsv"]
    assert (
        np.abs(superpixel_features(dark, labels).hist[:, v] - superpixel_features(bright, labels).hist[:, v]).max()
        > 0.3
    )


def test_lab_block_counts_opencv_lab_pixels():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (20, 30, 3)).astype(np.uint8)
    labels = np.zeros((20, 30), np.int64)
    lab = cv2.cvtColor(image, cv2.COLOR_RGB2LAB).astype(np.int64)
    a = np.clip((lab[..., 1] - 96) * 6 // 64, 0, 5)
    b = np.clip((lab[..., 2] - 96) * 6 // 64, 0, 5)
    expected = np.bincount((a * 6 + b).ravel(), minlength=36) / a.size
    np.testing.assert_allclose(lab_histograms(image, labels, 1).numpy()[0], expected, atol=1e-6)


def test_texture_blocks_ignore_a_brightness_offset(frame):
    rgb, labels = frame
    n = int(labels.max()) + 1
    gray = to_gray_levels(rgb_to_tensor(rgb)).clamp(0, 200)
    for fn in (lambda g: contrast_histograms(g, labels, n), lambda g: oriented_energy(g, labels, n),
               lambda g: scaled_lbp_histograms(g, labels, n, 2), lambda g: scaled_lbp_histograms(g, labels, n, 4)):
        np.testing.assert_allclose(fn(gray).numpy(), fn(gray + 40.0).numpy(), atol=1e-5)


def test_scaled_lbp_is_the_riu2_lbp_of_the_averaged_image():
    rng = np.random.default_rng(3)
    gray = rng.integers(0, 256, (32, 48)).astype(np.float32)
    small = np.round(cv2.resize(gray, (24, 16), interpolation=cv2.INTER_AREA))
    codes = lbp_codes(torch.from_numpy(small).view(1, 1, 16, 24), "riu2", "nearest").numpy().ravel()
    expected = np.bincount(codes, minlength=lbp_n_bins("riu2")) / codes.size
    got = scaled_lbp_histograms(torch.from_numpy(gray).view(1, 1, 32, 48), np.zeros((32, 48), np.int64), 1, 2)
    np.testing.assert_allclose(got.numpy()[0], expected, atol=1e-6)


def test_oriented_energy_turns_with_the_image():
    rng = np.random.default_rng(1)
    gray = torch.from_numpy(rng.integers(0, 256, (40, 40)).astype(np.float32)).view(1, 1, 40, 40)
    gray = torch.nn.functional.avg_pool2d(gray, (1, 5), stride=1, padding=(0, 2))  # streaks along x
    labels = np.zeros((40, 40), np.int64)
    e = oriented_energy(gray, labels, 1, n_orientations=4).numpy()[0]
    turned = oriented_energy(torch.rot90(gray, 1, (2, 3)), labels, 1, n_orientations=4).numpy()[0]
    assert e[2] > 2 * e[0]  # intensity changes across the streaks (along y): theta = pi / 2
    np.testing.assert_allclose(turned[[2, 3, 0, 1]], e, atol=0.02)  # a quarter turn moves it by two steps


def test_orientation_separates_stripes_that_colour_and_riu2_lbp_cannot():
    """Vertical against horizontal stripes of the same two grey levels: identical HSV and
    rotation-invariant LBP histograms, opposite oriented energy."""
    x = np.arange(96)
    stripes = np.where((x // 3) % 2 == 0, 90, 160)
    image = np.empty((64, 96), np.uint8)
    image[:, :48] = stripes[None, :48]
    image[:, 48:] = np.where((np.arange(64) // 3) % 2 == 0, 90, 160)[:, None]
    labels = halves()
    assert old_distance(gray_rgb(image), labels) < 0.05
    got = superpixel_descriptors(gray_rgb(image), labels, ["orient", "orient2"])
    for block in got.values():
        # cos^2 tuning: a pure x derivative puts 1/2, 1/4, 0, 1/4 of its energy at 0, 45, 90, 135 deg
        np.testing.assert_allclose(block[0], [0.5, 0.25, 0.0, 0.25], atol=0.03)  # left: changes along x
        np.testing.assert_allclose(block[1], [0.0, 0.25, 0.5, 0.25], atol=0.03)  # right: along y


def test_contrast_separates_faint_from_strong_texture_that_colour_and_lbp_cannot():
    """A checkerboard of 98 / 102 grey against one of 98 / 126: the same HSV bins (one value bin)
    and the same LBP codes (the same signs), a different gradient magnitude."""
    yy, xx = np.mgrid[0:64, 0:96]
    checker = ((yy // 2 + xx // 2) % 2).astype(np.int64)
    image = np.where(xx < 48, 98 + 4 * checker, 98 + 28 * checker).astype(np.uint8)
    labels = halves()
    assert old_distance(gray_rgb(image), labels) < 0.05
    block = superpixel_descriptors(gray_rgb(image), labels, ["contrast"])["contrast"]
    assert np.abs(block[0] - block[1]).sum() > 1.0  # the two halves share almost no magnitude bin


def test_with_descriptors_appends_named_blocks_and_keeps_the_others(frame):
    from perception.descriptors import with_descriptors

    rgb, labels = frame
    feat = superpixel_features(rgb, labels)
    got = with_descriptors(feat, rgb, labels, ["lbp2", "contrast"])
    D = feat.hist.shape[1]
    np.testing.assert_array_equal(got.hist[:, :D], feat.hist)
    assert got.block_slices["lbp2"] == slice(D, D + 10) and got.block_slices["contrast"] == slice(D + 10, D + 18)
    with pytest.raises(ValueError, match="already"):
        with_descriptors(got, rgb, labels, ["lbp2"])
