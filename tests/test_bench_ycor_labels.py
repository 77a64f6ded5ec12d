"""Honest labels in the YCOR benchmark: events label the zone in the robot's path whatever is in
it, only what lies in the path triggers them, and the hood is a fixed geometric region."""
from __future__ import annotations

import numpy as np

from bench.ycor_clustering import FrameSet
from bench.ycor_labels import HOOD, ZONE_HEIGHT, ZONE_TOPS, event_samples, in_corridor, in_hood, zone_blocked
from bench.ycor_learning import SOURCES, Settings, labelled_samples

N = 40  # a 40 x 40 grid of superpixels on a 400 x 400 image


def _grid(classes: np.ndarray) -> FrameSet:
    yy, xx = np.divmod(np.arange(N * N), N)
    S = yy.size
    gt = classes.ravel()
    counts = np.zeros((S, 9), np.int32)
    counts[np.arange(S), gt] = 100
    cen = np.c_[xx * 10 + 5.0, yy * 10 + 5.0].astype(np.float32)
    y = cen[:, 1] / 400
    x = cen[:, 0] / 400
    foot = ((y >= 0.72) & (y < 0.90) & (np.abs(x - 0.5) < 0.12)).astype(np.float32)
    return FrameSet(size=10, resolution=(400, 400), frame=np.zeros(S, np.int64), hist=np.ones((S, 2), np.float32),
                    block_slices=[(0, 2)], gt=gt, class_counts=counts, pixels=np.full(S, 100), centroid=cen,
                    footprint=foot, band=np.zeros(S, np.float32))


def _frac(fs):
    return fs.centroid[:, 0] / 400, fs.centroid[:, 1] / 400


def test_a_blocked_path_labels_the_whole_zone_whatever_its_class():
    classes = np.full((N, N), 1)  # smooth trail
    classes[22:29, :] = 6  # low vegetation across the path ahead (0.55-0.72 H)
    classes[22:29, 19:21] = 3  # a rut of rough trail inside it
    fs = _grid(classes)
    x, y = _frac(fs)
    idx, cause = event_samples(x, y, fs.class_counts, fs.gt, fs.band, np.random.default_rng(0), false_rate=0.0)
    assert cause == "blocked" and idx.size > 0
    # every labelled superpixel lies in the corridor ahead, and the trail in the zone is labelled too
    assert in_corridor(x[idx], y[idx], ZONE_TOPS[0], ZONE_TOPS[1] + ZONE_HEIGHT).all()
    assert (fs.gt[idx] == 3).any() and (fs.gt[idx] == 6).any()
    # vegetation outside the corridor is never labelled
    far = np.flatnonzero((fs.gt == 6) & ~in_corridor(x, y, 0.0, 1.0))
    assert far.size and not np.isin(far, idx).any()


def test_vegetation_beside_a_clear_path_fires_nothing_and_a_coin_labels_trail():
    classes = np.full((N, N), 1)
    classes[:, :8] = 7  # trees along the left edge, outside the corridor
    fs = _grid(classes)
    x, y = _frac(fs)
    for seed in range(20):
        idx, cause = event_samples(x, y, fs.class_counts, fs.gt, fs.band, np.random.default_rng(seed), false_rate=0.0)
        assert cause is None and idx.size == 0
    idx, cause = event_samples(x, y, fs.class_counts, fs.gt, fs.band, np.random.default_rng(0), false_rate=1.0)
    assert cause == "spurious" and idx.size > 0 and (fs.gt[idx] == 1).all()  # a spurious event labels the trail


def test_zone_blocked_counts_only_pixels_that_are_neither_void_nor_puddle():
    c = np.zeros((2, 9), np.int64)
    c[0, 6], c[0, 0], c[1, 1] = 40, 500, 39  # vegetation 40 vs trail 39, with a lot of void
    assert zone_blocked(c)
    c[1, 1] = 41
    assert not zone_blocked(c)
    assert not zone_blocked(np.zeros((1, 9)))


def test_the_hood_is_geometric_not_the_ground_truth():
    assert in_hood(np.array([0.5]), np.array([HOOD["y_top"] + 0.01]))[0]
    assert not in_hood(np.array([0.05]), np.array([0.99]))[0]  # bottom corner: outside the fixed region
    classes = np.full((N, N), 1)
    classes[34:36, 18:22] = 0  # void (hood-like) inside the footprint, above the hood region
    fs = _grid(classes)
    rows = np.arange(fs.gt.size)
    st = Settings(event_rate=0.0, horizon=0.0)
    got, lab, src = labelled_samples(fs, rows, np.random.default_rng(0), st)
    foot = got[lab == 1]
    assert np.isin(np.flatnonzero(fs.gt == 0), foot).all()  # void in the footprint is labelled: geometry decides
    assert (src[lab == 1] == SOURCES.index("footprint")).all()
    # a superpixel centred in the hood region is masked, whatever its class
    x, y = _frac(fs)
    fs.footprint[in_hood(x, y)] = 1.0
    got, lab, _ = labelled_samples(fs, rows, np.random.default_rng(0), st)
    assert not np.isin(np.flatnonzero(in_hood(x, y)), got).any()
    # the earlier emulation (hood="gt") drops the void superpixels instead
    got, lab, _ = labelled_samples(fs, rows, np.random.default_rng(0), Settings(event_rate=0.0, horizon=0.0, hood="gt"))
    assert not np.isin(np.flatnonzero(fs.gt == 0), got).any()


def test_labelled_samples_tag_blocked_events_as_such():
    classes = np.full((N, N), 1)
    classes[22:29, 12:28] = 5  # an obstacle across the path
    fs = _grid(classes)
    got, lab, src = labelled_samples(fs, np.arange(fs.gt.size), np.random.default_rng(1), Settings(horizon=0.0))
    ev = src == SOURCES.index("event (blocked)")
    assert ev.any() and (lab[ev] == 0).all() and (fs.gt[got[ev]] == 5).mean() > 0.5


def test_driven_through_labels_the_clear_corridor_ahead_only_when_no_event_fired():
    from bench.ycor_labels import DRIVEN_ROWS, driven_through

    classes = np.full((N, N), 1)
    classes[22:29, 21:23] = 6  # a tuft of low vegetation inside the corridor: driven over, labelled like the trail
    classes[:, :8] = 7  # trees outside the corridor
    fs = _grid(classes)
    x, y = _frac(fs)
    idx = driven_through(x, y, fs.class_counts)
    assert idx.size and in_corridor(x[idx], y[idx], *DRIVEN_ROWS).all()
    assert (fs.gt[idx] == 6).any() and not (fs.gt[idx] == 7).any()
    rows = np.arange(fs.gt.size)
    quiet = Settings(event_rate=0.0, horizon=0.0, driven=True)
    got, lab, src = labelled_samples(fs, rows, np.random.default_rng(0), quiet)
    drove = src == SOURCES.index("driven through")
    assert set(got[drove]) == set(idx) - set(got[src == SOURCES.index("footprint")]) and (lab[drove] == 1).all()
    # off by default; and a frame whose event fired (a spurious coin) gets none
    _, _, src = labelled_samples(fs, rows, np.random.default_rng(0), Settings(event_rate=0.0, horizon=0.0))
    assert not (src == SOURCES.index("driven through")).any()
    _, _, src = labelled_samples(fs, rows, np.random.default_rng(0), Settings(event_rate=1.0, horizon=0.0, driven=True))
    assert (src == SOURCES.index("event (spurious)")).any() and not (src == SOURCES.index("driven through")).any()
    # a blocked stretch is not driven through
    classes[22:29, 12:28] = 5
    fs = _grid(classes)
    assert driven_through(*_frac(fs), fs.class_counts).size == 0
