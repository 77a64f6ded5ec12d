"""Slip ratio (eq. 21) with its guards, and the 1-second rule of SlipDetector."""
from __future__ import annotations

import numpy as np
import pytest

from drivers.messages import WheelSpeeds
from estimation.slip import SlipConfig, SlipDetector, slip_ratio
from estimation.state import EventKind, VehicleState

GOOD_COV = np.diag([0.01, 0.01, 1e-4, 0.02**2, 0.01, 1e-4])
DT = 0.02  # 50 Hz wheel readings


def state_at(t: float, v: float, cov: np.ndarray | None = GOOD_COV, yaw_rate: float = 0.0) -> VehicleState:
    return VehicleState(t=t, x=v * t, y=0.0, yaw=0.0, speed=v, yaw_rate=yaw_rate, cov=cov)


def run(det: SlipDetector, duration: float, v: float, wheel_of_t, **state_kw) -> list:
    events = []
    for k in range(int(round(duration / DT))):
        t = k * DT
        ws = WheelSpeeds(t_host=t, wheel_mps=tuple(wheel_of_t(t)))
        ev = det.update(ws, state_at(t, v, **state_kw))
        if ev is not None:
            events.append(ev)
    return events


def spell(start: float, length: float, v: float = 2.0, gain: float = 1.4):
    """Front-left wheel spins ``gain`` times faster inside [start, start + length)."""
    def wheels(t: float) -> list[float]:
        fl = v * gain if start - 1e-9 <= t < start + length - 1e-9 else v
        return [fl, v, v, v]
    return wheels


def test_slip_ratio_matches_eq_21() -> None:
    assert slip_ratio(10.0, 12.5) == pytest.approx(0.2)
    assert slip_ratio(4.0, 4.0) == pytest.approx(0.0)
    assert slip_ratio(1.0, 10.0) == pytest.approx(0.9)
    assert slip_ratio(5.0, 4.0) == pytest.approx(-0.25)  # braking slip is negative


@pytest.mark.parametrize(("v", "w"), [
    (0.05, 0.1),  # wheel nearly still
    (0.0, -0.2),
    (-1.0, -2.0),  # reversing
    (-0.5, 1.0),
    (1.0, -1.0),
    (float("nan"), 1.0),
    (1.0, float("inf")),
])
def test_slip_ratio_guards_give_no_ratio(v: float, w: float) -> None:
    assert slip_ratio(v, w, min_wheel_speed=0.3) is None


def test_a_1_2_s_spell_fires_once_with_the_spell_start() -> None:
    det = SlipDetector(SlipConfig(threshold=0.2, min_duration_s=1.0))
    events = run(det, 6.0, 2.0, spell(3.0, 1.2))
    assert len(events) == 1
    ev = events[0]
    assert ev.kind is EventKind.SLIP
    assert ev.t == pytest.approx(3.0)
    assert ev.t_detected == pytest.approx(4.0, abs=DT + 1e-9)
    assert ev.state.t == pytest.approx(3.0) and ev.state.x == pytest.approx(6.0)  # the pose at the start
    assert "fl" in ev.detail and "fr" not in ev.detail


def test_a_0_8_s_spell_does_not_fire() -> None:
    det = SlipDetector(SlipConfig(threshold=0.2, min_duration_s=1.0))
    assert run(det, 6.0, 2.0, spell(3.0, 0.8)) == []
    assert not det.in_spell


def test_a_long_spell_fires_only_once_and_two_spells_fire_twice() -> None:
    det = SlipDetector()
    assert len(run(det, 8.0, 2.0, spell(1.0, 5.0))) == 1

    first, second = spell(1.0, 1.5), spell(4.0, 1.5)
    det = SlipDetector()
    events = run(det, 8.0, 2.0, lambda t: [max(a, b) for a, b in zip(first(t), second(t))])
    assert [round(e.t, 6) for e in events] == [1.0, 4.0]


def test_ratio_just_below_threshold_does_not_fire() -> None:
    det = SlipDetector(SlipConfig(threshold=0.3))
    assert run(det, 5.0, 2.0, spell(1.0, 3.0, gain=1.4)) == []  # s = 0.286 < 0.3
    assert len(run(SlipDetector(SlipConfig(threshold=0.25)), 5.0, 2.0, spell(1.0, 3.0, gain=1.4))) == 1


@pytest.mark.parametrize(("v", "wheels"), [
    (0.05, [0.2, 0.05, 0.05, 0.05]),  # nearly still: ratio would be 0.75
    (-1.0, [-2.0, -1.0, -1.0, -1.0]),  # reversing with a spinning wheel
])
def test_guards_produce_no_ratio_and_no_event(v: float, wheels: list[float]) -> None:
    det = SlipDetector()
    assert run(det, 3.0, v, lambda t: wheels) == []
    assert det.last_ratios == (None, None, None, None)


def test_bad_or_stale_estimate_gives_no_ratio() -> None:
    det = SlipDetector(SlipConfig(max_speed_std=0.5))
    ws = WheelSpeeds(t_host=1.0, wheel_mps=(3.0, 2.0, 2.0, 2.0))
    assert det.ratios(ws, state_at(1.0, 2.0, cov=np.eye(6))) == (None,) * 4  # speed std 1 m/s
    assert det.ratios(ws, state_at(1.0, 2.0, cov=None)) == (None,) * 4  # no covariance: unknown
    assert det.ratios(ws, state_at(0.5, 2.0)) == (None,) * 4  # state 0.5 s older than the reading
    assert det.ratios(ws, None) == (None,) * 4
    r = det.ratios(ws, state_at(1.0, 2.0))
    assert r[0] == pytest.approx(1 / 3) and r[1] == pytest.approx(0.0)


def test_a_gap_in_wheel_readings_ends_the_spell() -> None:
    det = SlipDetector(SlipConfig(max_gap_s=0.25))
    events = []
    for t in list(np.arange(0.0, 0.7, DT)) + list(np.arange(1.2, 1.9, DT)):  # 0.5 s gap in the middle
        ev = det.update(WheelSpeeds(t_host=float(t), wheel_mps=(3.0, 2.0, 2.0, 2.0)), state_at(float(t), 2.0))
        events += [ev] if ev else []
    assert events == []


def test_per_side_and_yaw_rate_correction() -> None:
    # a tight left turn: the outer (right) wheels run faster than the body; that is not slip
    v, w, track = 1.0, 1.5, 0.5
    wheels = [v - w * track / 2, v + w * track / 2] * 2
    plain = SlipDetector(SlipConfig(per="wheel"))
    assert len(run(plain, 3.0, v, lambda t: wheels, yaw_rate=w)) == 1  # uncorrected: s = 0.27 on the right
    corrected = SlipDetector(SlipConfig(per="side", track_width=track))
    assert run(corrected, 3.0, v, lambda t: wheels, yaw_rate=w) == []
    assert corrected.last_ratios == pytest.approx((0.0, 0.0), abs=1e-9)
    side = SlipDetector(SlipConfig(per="side"))
    events = run(side, 3.0, 2.0, lambda t: [3.0, 2.0, 3.0, 2.0])
    assert len(events) == 1 and "left" in events[0].detail


def test_out_of_order_readings_are_ignored() -> None:
    det = SlipDetector()
    assert det.update(WheelSpeeds(t_host=1.0, wheel_mps=(3.0, 2.0, 2.0, 2.0)), state_at(1.0, 2.0)) is None
    assert det.in_spell
    assert det.update(WheelSpeeds(t_host=0.5, wheel_mps=(2.0, 2.0, 2.0, 2.0)), state_at(0.5, 2.0)) is None
    assert det.in_spell  # the older reading did not end the spell


@pytest.mark.parametrize(("field", "value"), [
    ("threshold", 1.5), ("threshold", 0.0), ("min_duration_s", 0.0), ("min_wheel_speed", -1.0),
    ("max_gap_s", float("nan")), ("track_width", -0.1), ("per", "axle"),
])
def test_bad_config_raises_value_error_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        SlipConfig(**{field: value})
