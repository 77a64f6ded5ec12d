"""Two-side slip of a differential-drive or skid-steer robot: the sides' speeds and the IMU's yaw rate."""
from __future__ import annotations

import numpy as np
import pytest

from estimation.differential_slip import side_slip_ratios, side_speeds, two_side_wheels
from estimation.slip import SlipConfig, SlipDetector
from estimation.state import EventKind, VehicleState

COV = np.diag([0.01, 0.01, 1e-4, 0.02**2, 0.01, 1e-4])
TRACK = 0.4


def test_a_clean_turn_is_no_slip_on_either_side():
    v, w = 0.8, 0.5  # turning left: the right side runs faster
    left, right = v - w * TRACK / 2, v + w * TRACK / 2
    s_l, s_r = side_slip_ratios(left, right, v, w, TRACK)
    assert s_l == pytest.approx(0.0, abs=1e-12) and s_r == pytest.approx(0.0, abs=1e-12)


def test_a_spinning_side_is_slip_of_that_side_not_a_turn():
    v = 0.8  # driving straight (the IMU says no yaw) while the left side spins at 1.6 m/s
    s_l, s_r = side_slip_ratios(1.6, 0.8, v, 0.0, TRACK)
    assert s_l == pytest.approx(0.5) and s_r == pytest.approx(0.0)


def test_skid_steer_turns_need_the_effective_track():
    v, w, factor = 0.8, 0.5, 1.5  # a skid-steer robot's sides differ by 1.5x a differential drive's
    left, right = v - factor * w * TRACK / 2, v + factor * w * TRACK / 2
    plain = side_slip_ratios(left, right, v, w, TRACK)
    skid = side_slip_ratios(left, right, v, w, TRACK, skid_factor=factor)
    assert plain[1] > 0.05  # the geometric track reads the turn as slip of the outer side
    assert skid == pytest.approx((0.0, 0.0), abs=1e-12)


def test_two_side_wheels_round_trip():
    w = two_side_wheels(1.0, 0.3, 0.7)
    assert w.wheel_mps == (0.3, 0.7, 0.3, 0.7)
    assert side_speeds(w) == (0.3, 0.7)


def test_the_slip_detector_per_side_fires_on_one_spinning_side_for_a_second():
    det = SlipDetector(SlipConfig(per="side", track_width=TRACK, threshold=0.2, min_duration_s=1.0))
    events = []
    for k in range(200):  # 4 s at 50 Hz; the left side spins from 1 s to 3 s
        t = k * 0.02
        left = 1.2 if 1.0 <= t < 3.0 else 0.6
        state = VehicleState(t=t, x=0.6 * t, y=0.0, yaw=0.0, speed=0.6, yaw_rate=0.0, cov=COV)
        ev = det.update(two_side_wheels(t, left, 0.6), state)
        events += [ev] if ev is not None else []
    assert len(events) == 1 and events[0].kind is EventKind.SLIP
    assert "left" in events[0].detail and "right" not in events[0].detail
    assert events[0].t == pytest.approx(1.0, abs=0.03)
