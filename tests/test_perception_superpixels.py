"""Superpixels: contiguous ids covering the image, connected regions, every backend, clear errors."""
from __future__ import annotations

import numpy as np
import pytest
from skimage.measure import label as connected_label

from datasets import ycor
from perception.superpixels import fast_slic_available, relabel_connected, segment

BACKENDS = [
    ("slic", 10),
    ("seeds", 4),
    pytest.param(
        "fast-slic",
        10,
        marks=pytest.mark.skipif(not fast_slic_available(), reason="optional fast-slic is not installed"),
    ),
]


@pytest.fixture(scope="module")
def crop(shared_data) -> np.ndarray:
    """A real YCOR frame (gravel road, vegetation, sky) at 200x106."""
    rgb, _ = ycor.load_frame(shared_data / "ycor" / "train", 300, size=(200, 106))
    return rgb


def two_halves(height: int = 60, width: int = 90, boundary: int = 37) -> np.ndarray:
    rng = np.random.default_rng(1)
    img = np.empty((height, width, 3), np.uint8)
    img[:, :boundary] = (200, 40, 40)
    img[:, boundary:] = (30, 60, 210)
    noise = rng.integers(-6, 7, img.shape)
    return np.clip(img.astype(int) + noise, 0, 255).astype(np.uint8)


def assert_valid_labels(labels: np.ndarray, shape: tuple[int, int]) -> int:
    assert labels.shape == shape
    assert labels.dtype == np.int32
    n = int(labels.max()) + 1
    # contiguous ids 0..S-1, every one used (so together they cover the image)
    assert labels.min() == 0
    assert np.array_equal(np.unique(labels), np.arange(n))
    # each superpixel is one 4-connected region: splitting by connectivity adds no region
    assert connected_label(labels, background=-1, connectivity=1).max() == n
    return n


@pytest.mark.parametrize("backend,iterations", BACKENDS)
def test_real_crop_ids_contiguous_and_connected(crop, backend, iterations):
    labels = segment(crop, size=15, iterations=iterations, backend=backend)
    n = assert_valid_labels(labels, crop.shape[:2])
    expected = crop.shape[0] * crop.shape[1] / 15**2
    assert 0.5 * expected < n < 2.0 * expected


@pytest.mark.parametrize("backend,iterations", BACKENDS)
def test_reduced_resolution_returns_full_size_labels(crop, backend, iterations):
    labels = segment(crop, size=16, iterations=iterations, backend=backend, scale=0.5)
    n = assert_valid_labels(labels, crop.shape[:2])
    # size stays in full-resolution pixels: about as many superpixels as at full resolution
    expected = crop.shape[0] * crop.shape[1] / 16**2
    assert 0.5 * expected < n < 2.0 * expected


@pytest.mark.parametrize("backend,iterations", BACKENDS)
def test_superpixels_follow_a_strong_colour_edge(backend, iterations):
    img = two_halves()
    labels = segment(img, size=12, iterations=iterations, backend=backend)
    assert_valid_labels(labels, img.shape[:2])
    side = np.zeros(img.shape[:2], np.int64)
    side[:, 37:] = 1
    # fraction of pixels on the same side as their superpixel's majority (achievable accuracy)
    counts = np.bincount(labels.ravel() * 2 + side.ravel(), minlength=(labels.max() + 1) * 2).reshape(-1, 2)
    assert counts.max(axis=1).sum() / side.size > 0.98


def test_seeds_engine_reuse_does_not_leak_between_frames(crop):
    other = np.ascontiguousarray(crop[::-1, ::-1])
    first = segment(crop, size=15, iterations=4, backend="seeds")
    segment(other, size=15, iterations=4, backend="seeds")  # same size: the cached engine is reused
    np.testing.assert_array_equal(segment(crop, size=15, iterations=4, backend="seeds"), first)


def test_realtime_settings_give_valid_superpixels(crop):
    from perception.superpixels import realtime_kwargs

    kwargs = realtime_kwargs()
    assert kwargs["scale"] < 1.0
    assert_valid_labels(segment(crop, size=16, **kwargs), crop.shape[:2])


def test_smaller_size_gives_more_superpixels(crop):
    coarse = segment(crop, size=30, iterations=5).max() + 1
    fine = segment(crop, size=10, iterations=5).max() + 1
    assert fine > 3 * coarse


def test_ruler_makes_superpixels_more_compact(crop):
    def mean_perimeter_ratio(labels: np.ndarray) -> float:
        boundary = (np.diff(labels, axis=0) != 0).sum() + (np.diff(labels, axis=1) != 0).sum()
        return boundary / (labels.max() + 1)

    loose = segment(crop, size=15, ruler=2.0, iterations=10)
    compact = segment(crop, size=15, ruler=60.0, iterations=10)
    assert mean_perimeter_ratio(compact) < mean_perimeter_ratio(loose)


def test_relabel_splits_disconnected_label():
    labels = np.array(
        [
            [5, 5, 0, 5],
            [5, 5, 0, 5],
            [0, 0, 0, 7],
        ]
    )
    out = relabel_connected(labels)
    assert out.dtype == np.int32
    assert np.array_equal(
        out,
        np.array(
            [
                [0, 0, 1, 2],
                [0, 0, 1, 2],
                [1, 1, 1, 3],
            ]
        ),
    )


@pytest.mark.parametrize(
    "image,match",
    [
        (np.zeros((20, 20, 3), np.float32), "dtype uint8"),
        (np.zeros((20, 20), np.uint8), r"shape \(H, W, 3\)"),
        (np.zeros((20, 20, 4), np.uint8), r"shape \(H, W, 3\)"),
        (np.zeros((0, 20, 3), np.uint8), "empty"),
        (np.zeros((20, 0, 3), np.uint8), "empty"),
        ([[[0, 0, 0]]], "numpy array"),
    ],
)
def test_bad_images_get_clear_errors(image, match):
    with pytest.raises(ValueError, match=match):
        segment(image)


@pytest.mark.parametrize("backend", ["slic", "seeds", "fast-slic"])
def test_images_too_small_to_segment_are_refused_not_crashed(backend):
    """OpenCV's SLIC crashed the process on 12x12 images and SEEDS never returned on 4x4: such
    images get a clear error instead."""
    rng = np.random.default_rng(0)
    for side, scale in [(4, 1.0), (12, 1.0), (24, 0.5)]:  # 24 px halved is 12
        with pytest.raises(ValueError, match="too small"):
            segment(rng.integers(0, 255, (side, side, 3), dtype=np.uint8), backend=backend, scale=scale)
    labels = segment(rng.integers(0, 255, (16, 16, 3), dtype=np.uint8), backend=backend)
    assert labels.shape == (16, 16) and labels.min() == 0


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"size": 1}, "size"),
        ({"size": 0}, "size"),
        ({"size": 10.5}, "size"),
        ({"scale": 0.0}, "scale"),
        ({"scale": 1.5}, "scale"),
        ({"iterations": 0}, "iterations"),
        ({"ruler": -1.0}, "ruler"),
        ({"backend": "watershed"}, "backend"),
    ],
)
def test_bad_parameters_get_clear_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        segment(np.zeros((20, 20, 3), np.uint8), **kwargs)
