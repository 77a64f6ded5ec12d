"""Velocity tracking: a sustained shortfall of the estimated speed against the command is an event."""
from __future__ import annotations

import numpy as np
import pytest

from drivers.messages import ImuSample, VelocityCommand, WheelSpeeds
from estimation.estimator import EstimatorConfig, SpeedPoseEstimator
from estimation.events import EventDetector
from estimation.state import EventKind, VehicleState
from estimation.velocity_tracking import TrackingConfig, VelocityTracker

COV = np.diag([0.01, 0.01, 1e-4, 0.02**2, 0.01, 1e-4])
DT = 0.02


def drive(tracker: VelocityTracker, duration: float, command, speed, t0: float = 0.0) -> list:
    """Commands and states every DT; ``command(t)`` / ``speed(t)`` in m/s (command None: none sent)."""
    events = []
    for k in range(int(round(duration / DT))):
        t = t0 + k * DT
        if (c := command(t)) is not None:
            tracker.command(VelocityCommand(t_host=t, linear_mps=c))
        ev = tracker.update(VehicleState(t=t, x=0.0, y=0.0, yaw=0.0, speed=speed(t), cov=COV))
        if ev is not None:
            events.append(ev)
    return events


def test_a_robot_that_keeps_up_fires_nothing():
    assert drive(VelocityTracker(), 10.0, lambda t: 1.0, lambda t: 0.9) == []


def test_a_blocked_robot_fires_once_at_the_spells_start():
    cfg = TrackingConfig(shortfall=0.5, min_duration_s=1.0)
    # on command until 3 s, then blocked (0.1 of the command) for 4 s
    events = drive(VelocityTracker(cfg), 7.0, lambda t: 1.0, lambda t: 1.0 if t < 3.0 else 0.1)
    assert len(events) == 1
    ev = events[0]
    assert ev.kind is EventKind.TRACKING
    assert ev.t == pytest.approx(3.0, abs=DT)
    assert ev.t_detected - ev.t == pytest.approx(1.0, abs=DT)
    assert "0.10 of 1.00 m/s" in ev.detail


def test_a_shorter_shortfall_than_the_duration_fires_nothing():
    cfg = TrackingConfig(min_duration_s=1.0)
    events = drive(VelocityTracker(cfg), 6.0, lambda t: 1.0, lambda t: 0.1 if 2.0 <= t < 2.8 else 1.0)
    assert events == []


@pytest.mark.parametrize("threshold, fires", [(0.5, False), (0.3, True)])
def test_the_threshold_is_the_configured_shortfall(threshold, fires):
    # the robot makes 0.6 of the command: a shortfall of 0.4
    events = drive(VelocityTracker(TrackingConfig(shortfall=threshold, min_duration_s=0.5)), 3.0,
                   lambda t: 1.0, lambda t: 0.6)
    assert bool(events) is fires


def test_no_event_without_a_fresh_forward_command():
    cfg = TrackingConfig(min_duration_s=0.5, max_command_age_s=0.3)
    standing = lambda t: 0.0
    assert drive(VelocityTracker(cfg), 3.0, lambda t: None, standing) == []  # no command at all
    assert drive(VelocityTracker(cfg), 3.0, lambda t: 0.05, standing) == []  # below min_command_mps
    assert drive(VelocityTracker(cfg), 3.0, lambda t: -1.0, standing) == []  # reversing
    # a command sent once, then the sender stopped: no longer a command after 0.3 s
    assert drive(VelocityTracker(cfg), 3.0, lambda t: 1.0 if t < 0.01 else None, standing) == []


def test_each_spell_fires_once_and_a_new_spell_again():
    cfg = TrackingConfig(min_duration_s=1.0)
    stuck = lambda t: 0.0 if (1.0 <= t < 3.0 or 5.0 <= t < 7.0) else 1.0
    assert len(drive(VelocityTracker(cfg), 8.0, lambda t: 1.0, stuck)) == 2


@pytest.mark.parametrize("field, value", [("shortfall", 0.0), ("shortfall", 1.5), ("min_duration_s", -1.0),
                                          ("min_command_mps", float("nan"))])
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(ValueError, match=f"^{field}: "):
        TrackingConfig(**{field: value})


def test_the_event_detector_fires_tracking_from_an_odometry_only_robot():
    """No wheel speeds, no bumper: odometry (as speeds) and a command; the robot stalls at 4 s
    (decelerating over 0.4 s, as the IMU feels it) and stays stuck."""
    est = SpeedPoseEstimator(EstimatorConfig.small_robot(track_width=0.0))
    det = EventDetector(tracking=TrackingConfig(min_duration_s=1.0))
    events = []
    for k in range(int(8.0 / DT)):
        t = k * DT
        v = float(np.clip(0.8 - 2.0 * (t - 4.0), 0.0, 0.8))
        a = -2.0 if 4.0 <= t < 4.4 else 0.0
        msgs = [ImuSample(t_host=t, accel=(a, 0.0, 9.81), gyro=(0.0, 0.0, 0.0)),
                WheelSpeeds(t_host=t + DT / 2, wheel_mps=(v, v, v, v), source="wheels"),
                VelocityCommand(t_host=t + DT / 2, linear_mps=0.8)]
        for m in msgs:
            events += det.feed(m, est.feed(m))
    kinds = [e.kind for e in events]
    assert kinds == [EventKind.TRACKING]
    assert events[0].t == pytest.approx(4.0, abs=0.3)
