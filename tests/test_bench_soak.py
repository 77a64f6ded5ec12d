"""bench.soak's figures: the slope's bootstrap interval tells a flat series from a growing one,
and the window medians cover the run after the warm-up."""
from __future__ import annotations

import numpy as np

from bench.soak import slope_interval_per_hour, slope_per_hour, window_medians


def series(mb_per_hour: float, noise_mb: float = 5.0, minutes: float = 30.0, seed: int = 1):
    t = np.arange(0.0, 60.0 * minutes, 5.0)
    rng = np.random.default_rng(seed)
    return t, 700.0 + mb_per_hour * t / 3600.0 + rng.normal(0.0, noise_mb, len(t))


def test_the_interval_holds_zero_for_a_flat_series_and_not_for_a_growing_one():
    t, flat = series(0.0)
    low, high = slope_interval_per_hour(t, flat)
    assert low < 0.0 < high
    t, growing = series(40.0)
    low, high = slope_interval_per_hour(t, growing)
    assert 0.0 < low < 40.0 < high
    assert low < slope_per_hour(t, growing) < high


def test_the_interval_needs_samples_and_skips_gaps():
    t, y = series(0.0, minutes=2.0)  # 24 samples: under 3 a block
    assert slope_interval_per_hour(t, y) is None
    t, y = series(40.0)
    y[::7] = np.nan  # samples that could not be read
    low, high = slope_interval_per_hour(t, y)
    assert 0.0 < low < 40.0 < high


def test_window_medians_from_the_warm_up_on():
    t = np.arange(0.0, 1800.0, 5.0)
    y = np.floor(t / 300.0)  # 0 in the first 5 minutes, 1 in the next, ...
    assert window_medians(t, y, start_s=300.0) == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert window_medians(np.array([]), np.array([]), start_s=0.0) == []


def test_abba_laps_alternate_after_the_warm_up():
    from bench.soak import abba_frames, trim_period

    periods = [trim_period(lap, 10.0, abba=True) for lap in range(9)]
    assert periods == [10.0, 10.0, 0.0, 0.0, 10.0, 10.0, 0.0, 0.0, 10.0]
    assert all(trim_period(lap, 10.0, abba=False) == 10.0 for lap in range(9))
    laps = [{"frames": 100 + lap, "heap_trim_s": p} for lap, p in enumerate(periods)]
    assert abba_frames(laps) == {"trimmed": [101, 104, 105, 108], "never": [102, 103, 106, 107]}
    assert abba_frames(laps[:2]) is None  # nothing to compare


def test_a_short_last_window_is_left_out():
    t = np.arange(0.0, 1500.0 + 60.0, 5.0)  # one minute past the last full window
    assert len(window_medians(t, np.ones_like(t), start_s=300.0)) == 4
    t = np.arange(0.0, 1500.0 + 200.0, 5.0)  # 200 s of 300: kept
    assert len(window_medians(t, np.ones_like(t), start_s=300.0)) == 5
