"""Bumper events (debounced press, pose at the press) and the combined EventDetector."""
from __future__ import annotations

import numpy as np
import pytest

from drivers.messages import BumperState, ImuSample, WheelSpeeds
from estimation.estimator import EstimatorConfig, SpeedPoseEstimator
from estimation.events import BumperDetector, BumperEventConfig, EventDetector
from estimation.slip import SlipConfig
from estimation.state import EventKind, VehicleState

COV = np.diag([0.01, 0.01, 1e-4, 0.02**2, 0.01, 1e-4])


def state_at(t: float, v: float = 1.0) -> VehicleState:
    return VehicleState(t=t, x=v * t, y=0.5, yaw=0.1, speed=v, cov=COV)


def press_sequence(det: BumperDetector, pressed_of_t, duration: float, dt: float = 0.01) -> list:
    """Bumper readings every ``dt`` (on change the device sends at once; here at a fixed rate)."""
    events, seq = [], 0
    for k in range(int(round(duration / dt))):
        t = k * dt
        mask = 0b01 if pressed_of_t(t) else 0
        ev = det.update(BumperState(t_host=t, mask=mask, seq=seq), state_at(t))
        seq += 1
        events += [ev] if ev else []
    return events


def test_a_press_gives_one_event_with_the_pose_at_the_press() -> None:
    det = BumperDetector(BumperEventConfig(debounce_s=0.05))
    events = press_sequence(det, lambda t: 2.0 - 1e-9 <= t < 3.0, 4.0)
    assert len(events) == 1
    ev = events[0]
    assert ev.kind is EventKind.BUMPER
    assert ev.t == pytest.approx(2.0)
    assert ev.state.x == pytest.approx(2.0) and ev.state.t == pytest.approx(2.0)  # pose at the press
    assert ev.t_detected == pytest.approx(2.05, abs=0.011)
    assert "0x1" in ev.detail


def test_a_bounce_shorter_than_the_debounce_gives_nothing() -> None:
    det = BumperDetector(BumperEventConfig(debounce_s=0.05))
    assert press_sequence(det, lambda t: 1.0 - 1e-9 <= t < 1.03, 2.0) == []


def test_chatter_after_a_press_is_the_same_contact_and_a_later_press_fires_again() -> None:
    def pressed(t: float) -> bool:
        if 1.0 - 1e-9 <= t < 1.5:
            return True
        if 1.5 - 1e-9 <= t < 1.8:  # contact chatter while backing off: open 0.03 s, closed 0.03 s
            return int(round(t * 100)) % 6 >= 3
        return 3.0 - 1e-9 <= t < 3.2

    det = BumperDetector(BumperEventConfig(debounce_s=0.02, release_s=0.1))
    assert [round(e.t, 6) for e in press_sequence(det, pressed, 4.0)] == [1.0, 3.0]
    # each chatter closure outlasts the debounce: only release_s keeps it one contact
    no_release = BumperDetector(BumperEventConfig(debounce_s=0.02, release_s=0.0))
    assert len(press_sequence(no_release, pressed, 4.0)) > 2


def test_zero_debounce_fires_on_the_first_pressed_reading_and_tick_confirms_later() -> None:
    det = BumperDetector(BumperEventConfig(debounce_s=0.0))
    ev = det.update(BumperState(t_host=5.0, mask=0b10, seq=1), state_at(5.0))
    assert ev is not None and ev.t == 5.0 and ev.t_detected == 5.0

    det = BumperDetector(BumperEventConfig(debounce_s=0.05))
    assert det.update(BumperState(t_host=5.0, mask=1, seq=1), state_at(5.0)) is None
    assert det.tick(5.02) is None
    ev = det.tick(5.06)  # no new bumper message (it sends on change), but time passed
    assert ev is not None and ev.t == 5.0 and ev.state.x == pytest.approx(5.0)
    assert det.tick(5.5) is None  # once per press


def test_a_press_before_any_pose_gives_no_event() -> None:
    det = BumperDetector(BumperEventConfig(debounce_s=0.0))
    assert det.update(BumperState(t_host=1.0, mask=1, seq=1), None) is None


@pytest.mark.parametrize("field", ["debounce_s", "release_s"])
def test_bad_bumper_config_raises_value_error_naming_the_field(field: str) -> None:
    with pytest.raises(ValueError, match=field):
        BumperEventConfig(**{field: -0.1})


def test_event_detector_with_the_estimator_bumper_and_slip_on_a_drive() -> None:
    """5 m/s straight drive: bumper at 4 s, front wheels spin +40 % from 7 s for 1.5 s."""
    v, dt = 5.0, 0.01
    rng = np.random.default_rng(0)
    est = SpeedPoseEstimator(EstimatorConfig(track_width=0.5))
    det = EventDetector(slip=SlipConfig(threshold=0.2), bumper=BumperEventConfig(debounce_s=0.05))
    msgs: list = []
    for k in range(1000):
        t = k * dt
        msgs.append(ImuSample(t_host=t, accel=(float(rng.normal(0, 0.05)), 0.0, 9.81), gyro=(0.0, 0.0, 0.0)))
        if k % 2 == 0:
            gain = 1.4 if 7.0 - 1e-9 <= t < 8.5 else 1.0
            ws = v + rng.normal(0, 0.02, 4)
            ws[:2] *= gain
            msgs.append(WheelSpeeds(t_host=t + 1e-4, wheel_mps=tuple(float(s) for s in ws)))
        if k in (400, 420):  # press at 4.0 s, release at 4.2 s (messages on change)
            msgs.append(BumperState(t_host=t + 2e-4, mask=1 if k == 400 else 0, seq=k))
    events = []
    for m in msgs:
        events += det.feed(m, est.feed(m))
    assert [e.kind for e in events] == [EventKind.BUMPER, EventKind.SLIP]
    bump, slip = events
    assert bump.t == pytest.approx(4.0, abs=0.001)
    assert bump.state.x == pytest.approx(v * 4.0, abs=0.3)
    assert slip.t == pytest.approx(7.0, abs=0.03)
    assert slip.state.x == pytest.approx(v * 7.0, abs=0.4)
    assert slip.t_detected == pytest.approx(8.0, abs=0.03)
    assert det.events == events
