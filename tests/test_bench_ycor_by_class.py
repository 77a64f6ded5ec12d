"""bench.ycor_by_class (the near field with classes left out, the footprint's classes) and
bench.ycor_fleet (a fleet prior from another split's robot labels), on synthetic frames."""
from __future__ import annotations

import numpy as np
import pytest

from bench.ycor_by_class import by_class, footprint_classes
from bench.ycor_clustering import FrameSet
from bench.ycor_fleet import fleet_prior, honest_samples
from bench.ycor_learning import Settings
from inbc import p_traversable

N = 40  # a 40 x 40 grid of superpixels on a 400 x 400 image, as tests/test_bench_ycor_labels.py


def _frames(classes: np.ndarray, n_frames: int = 2) -> FrameSet:
    """``n_frames`` copies of a grid of classes; each class has its own 2-bin colour."""
    yy, xx = np.divmod(np.arange(N * N), N)
    gt = np.tile(classes.ravel(), n_frames)
    S = gt.size
    counts = np.zeros((S, 9), np.int32)
    counts[np.arange(S), gt] = 100
    cen = np.tile(np.c_[xx * 10 + 5.0, yy * 10 + 5.0], (n_frames, 1)).astype(np.float32)
    x, y = cen[:, 0] / 400, cen[:, 1] / 400
    foot = ((y >= 0.72) & (y < 0.90) & (np.abs(x - 0.5) < 0.12)).astype(np.float32)
    colour = np.array([0.5, 0.9, 0.7, 0.9, 0.5, 0.2, 0.3, 0.1, 0.05])[gt]
    hist = np.c_[colour, 1 - colour].astype(np.float32)
    return FrameSet(size=10, resolution=(400, 400), frame=np.repeat(np.arange(n_frames), N * N), hist=hist,
                    block_slices=[(0, 2)], gt=gt, class_counts=counts, pixels=np.full(S, 100), centroid=cen,
                    footprint=foot, band=np.zeros(S, np.float32))


def test_by_class_leaves_out_grass_then_low_vegetation_in_the_near_field():
    cls = np.array([1, 1, 2, 2, 6, 6, 7, 7, 8, 1])
    y = np.array([1, 1, 1, 1, 0, 0, 0, 0, 0, 1])
    row = np.array([0.9, 0.8, 0.9, 0.7, 0.8, 0.6, 0.9, 0.7, 0.9, 0.2])
    p = np.array([0.9, 0.8, 0.1, 0.2, 0.5, 0.6, 0.05, 0.1, 0.99, 0.0])  # grass low, low vegetation in between
    got = by_class({"p": p, "y": y, "cls": cls, "row": row})
    assert got["near field"]["n"] == 8  # sky and the far trail superpixel are out
    assert got["near field"]["auc"] < got["near field, no grass"]["auc"] == 1.0
    assert got["near field, no grass or low vegetation"]["n"] == 4


def test_footprint_classes_counts_what_lies_under_the_footprint_samples():
    classes = np.full((N, N), 7)
    classes[28:, 14:26] = 1  # trail under the footprint
    classes[28:, 14:17] = 2  # and grass on its left edge
    got = footprint_classes(_frames(classes), Settings(horizon=0.0, event_rate=0.0))
    assert set(got) == {"smooth trail", "traversable grass"}
    assert sum(got.values()) == pytest.approx(1.0)
    assert 0.0 < got["traversable grass"] < got["smooth trail"]


def test_a_fleet_prior_from_another_split_ranks_its_driven_ground_first():
    classes = np.full((N, N), 7)  # trees everywhere
    classes[20:, 10:30] = 1  # a trail up to the footprint
    fs = _frames(classes)
    st = Settings(event_rate=0.0, position_bins=0)
    X, y, _ = honest_samples(fs, st)
    assert (y == 1).any() and (y == 0).any() and (y == -1).any()  # footprint, horizon, unlabelled
    prior = fleet_prior(fs, st)
    trail, trees = np.flatnonzero(fs.gt == 1), np.flatnonzero(fs.gt == 7)
    p = p_traversable(prior, fs.hist)
    assert p[trail].min() > p[trees].max()
