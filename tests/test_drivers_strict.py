"""Strict wire protocols: what a checksum lets through is still refused, counted by reason.

NMEA (printable ASCII, hemispheres, time, date, physical ranges), the encoder ECU on CAN (ECU
resets re-based and reported, stale or replayed rolling counters, impossible tick jumps, stray
frames that pass the CRC-8), the WitMotion IMU's ranges, and the bumper's clock.
"""
from __future__ import annotations

import random

import can
import pytest

from drivers.bumper import BumperConfig, BumperDriver, encode_bumper
from drivers.can_protocol import encode_encoder_frame, encoder_checksum, encoder_message
from drivers.can_wheels import CanWheelsConfig, CanWheelsDriver
from drivers.gnss import GnssConfig, GnssDriver
from drivers.messages import BumperState, DeviceStatus, GnssFix, ImuSample, LinkState, WheelSpeeds, WheelTicks
from drivers.serial_port import xor_checksum
from drivers.witmotion import ACCEL, ANGLE, GYRO, WitMotionConfig, WitMotionDriver, encode_wit_frame

FID = encoder_message().frame_id


def nmea(payload: bytes) -> bytes:
    return b"$" + payload + b"*%02X\r\n" % xor_checksum(payload)


RMC = b"GNRMC,120000.00,A,4723.86200,N,00832.73600,E,10.000,45.00,131226,,,A"
GGA = b"GNGGA,120000.00,4723.86200,N,00832.73600,E,4,12,0.7,410.5,M,48.0,M,,"


def gnss(epoch_sentences=("RMC", "GGA")) -> GnssDriver:
    return GnssDriver(GnssConfig(port="/dev/null", epoch_sentences=epoch_sentences))


def test_good_epoch_still_gives_a_valid_fix():
    d = gnss()
    d.feed(nmea(RMC) + nmea(GGA), t_host=1.0)
    (fix,) = d.sink.drain()[-1:]
    assert isinstance(fix, GnssFix) and fix.valid and fix.lat == pytest.approx(47.3977)


@pytest.mark.parametrize(
    ("payload", "counter"),
    [
        (RMC.replace(b",A,4723", b",A,47\x0023"), "non_ascii"),  # a NUL does not change the XOR
        (RMC + b"\x00", "non_ascii"),
        (RMC.replace(b",A,4723", b",A,4723\xb0"), "non_ascii"),
        (RMC.replace(b",N,", b",X,"), "bad_hemisphere"),  # read as N today
        (RMC.replace(b",E,", b",Q,"), "bad_hemisphere"),
        (GGA.replace(b",N,", b",s,"), "bad_hemisphere"),
        (b"GNRMC,120000.00,A,,N,,,0.0,0.0,131226,,,A", "bad_hemisphere"),  # a letter without a coordinate
        (RMC.replace(b",,,A", b",1.5,X,A"), "bad_hemisphere"),  # magnetic variation direction
        (RMC.replace(b"120000.00", b"256199.00"), "bad_time"),  # 25:61:99
        (RMC.replace(b"120000.00", b"126000.00"), "bad_time"),
        (GGA.replace(b"120000.00", b"12000.00"), "bad_time"),
        (RMC.replace(b"131226", b"320226"), "bad_date"),  # 32 February
        (RMC.replace(b"131226", b"290226"), "bad_date"),  # 2026 is no leap year
        (RMC.replace(b"131226", b"13122"), "bad_date"),
        (RMC.replace(b"4723.86200", b"4761.00000"), "out_of_range"),  # minutes >= 60
        (GGA.replace(b"00832.73600", b"00860.10000"), "out_of_range"),
        (GGA.replace(b"410.5", b"nan"), "out_of_range"),
        (GGA.replace(b"410.5", b"inf"), "out_of_range"),
        (GGA.replace(b"410.5", b"1e308"), "out_of_range"),
        (GGA.replace(b",12,0.7,", b",-1,0.7,"), "out_of_range"),  # satellites -1
        (GGA.replace(b",12,0.7,", b",12,1e308,"), "out_of_range"),  # HDOP 1e308
        (GGA.replace(b",4,12,", b",9,12,"), "out_of_range"),  # quality 9
        (GGA.replace(b"48.0,M", b"900.0,M"), "out_of_range"),  # geoid separation
        (RMC.replace(b"45.00,131226", b"nan,131226"), "out_of_range"),
    ],
)
def test_fields_the_checksum_lets_through_are_rejected_by_reason(payload, counter):
    kind = payload[2:5].decode()
    d = gnss(epoch_sentences=(kind,))  # one sentence completes an epoch: a good one gives a fix at once
    d.feed(nmea(payload), t_host=1.0)
    s = d.stats.snapshot()
    assert s[counter] == 1 and s["messages"] == 0 and d.sink.drain() == []
    reasons = ("non_ascii", "bad_hemisphere", "bad_time", "bad_date", "out_of_range", "parse_errors", "checksum_errors")
    assert sum(s[r] for r in reasons) == 1  # counted once, under its own reason
    d.feed(nmea(RMC if kind == "RMC" else GGA), t_host=2.0)  # and the next good sentence decodes
    (fix,) = [m for m in d.sink.drain() if isinstance(m, GnssFix)]
    assert fix.valid


def test_a_southern_western_fix_is_never_flipped():
    d = gnss()
    south = RMC.replace(b",N,", b",S,").replace(b",E,", b",W,")
    d.feed(nmea(south) + nmea(GGA.replace(b",N,", b",S,").replace(b",E,", b",W,")), t_host=1.0)
    (fix,) = [m for m in d.sink.drain() if isinstance(m, GnssFix)]
    assert fix.lat == pytest.approx(-47.3977) and fix.lon == pytest.approx(-8.5456)


# ------------------------------------------------------------------------------------------ CAN


def ecu_frame(ticks, t_us, counter) -> can.Message:
    return can.Message(arbitration_id=FID, data=encode_encoder_frame(ticks, t_us, counter), is_fd=True)


def can_driver(**kw) -> tuple[CanWheelsDriver, list]:
    got: list = []
    cfg = CanWheelsConfig(channel="unused", interface="virtual", ticks_per_rev=2048.0, wheel_radius_m=0.165, **kw)
    return CanWheelsDriver(cfg, callback=got.append), got


def feed(drv: CanWheelsDriver, frames) -> None:
    for f in frames:
        drv._on_frame(f)  # the listener's entry point, as the Notifier calls it


def run_ecu(start_k: int, n: int, t0_us: int = 0, counter0: int = 0, tick0: int = 0):
    """Frames of an ECU at 100 Hz with every wheel at 20 ticks per frame."""
    return [
        ecu_frame((tick0 + 20 * k,) * 4, t0_us + 10_000 * k, (counter0 + k) % 256) for k in range(start_k, start_k + n)
    ]


def test_ecu_reset_is_reported_and_the_clock_rebased_not_wrapped():
    drv, got = can_driver()
    clock = iter(i * 0.01 for i in range(10_000))
    drv.clock = lambda: next(clock)  # host time advances 10 ms per frame, like the ECU
    feed(drv, run_ecu(0, 50, t0_us=5_000_000))  # ECU has been up 5 s
    feed(drv, run_ecu(0, 50))  # it resets: clock, counter and ticks restart at 0
    s = drv.stats.snapshot()
    assert s["clock_resets"] == 1
    resets = [m for m in got if isinstance(m, DeviceStatus) and m.state is LinkState.RESET]
    assert len(resets) == 1 and "ECU" in resets[0].detail
    ticks = [m for m in got if isinstance(m, WheelTicks)]
    times = [t.t_device for t in ticks]
    assert all(b > a for a, b in zip(times, times[1:]))  # monotonic across the reset
    assert times[-1] - times[0] == pytest.approx(0.99, abs=0.02)  # the host time, not +2^32 us
    speeds = [m for m in got if isinstance(m, WheelSpeeds)]
    assert all(
        v == pytest.approx(2 * 3.14159265 * 20 / 2048 / 0.01 * 0.165, rel=1e-4) for s_ in speeds for v in s_.wheel_mps
    )


@pytest.mark.parametrize("uptime_us", [40 * 60 * 10**6, 2**32 - 2_000_000, 3_000_000_000])
def test_an_ecu_reset_is_detected_at_any_uptime(uptime_us):
    """Up more than 2^31 us (36 min), the restart to 0 is a step *forward* modulo 2^32: the host's
    clock, which moved 10 ms, tells it from a resync."""
    drv, got = can_driver()
    clock = iter(i * 0.01 for i in range(10_000))
    drv.clock = lambda: next(clock)
    feed(drv, run_ecu(0, 50, t0_us=uptime_us - 500_000))
    feed(drv, run_ecu(0, 50))  # it resets: clock, counter and ticks restart at 0
    assert drv.stats.snapshot()["clock_resets"] == 1
    assert [m.state for m in got if isinstance(m, DeviceStatus) and m.state is not LinkState.OK] == [LinkState.RESET]
    times = [m.t_device for m in got if isinstance(m, WheelTicks)]
    assert all(b > a for a, b in zip(times, times[1:]))
    assert times[-1] - times[0] == pytest.approx(0.99, abs=0.02)


def test_a_gap_the_host_saw_too_is_a_resync_not_a_reset():
    drv, got = can_driver()
    clock = iter([*(i * 0.01 for i in range(50)), *(3.0 + i * 0.01 for i in range(50))])
    drv.clock = lambda: next(clock)
    feed(drv, run_ecu(0, 50, t0_us=3_000_000_000))
    feed(drv, run_ecu(0, 50, t0_us=3_000_000_000 + 3_000_000, counter0=77, tick0=9000))  # 3 s of silence
    assert drv.stats.snapshot()["clock_resets"] == 0
    assert not [m for m in got if isinstance(m, DeviceStatus) and m.state is LinkState.RESET]


def test_one_stray_frame_with_an_old_clock_is_rejected_and_the_stream_goes_on():
    drv, got = can_driver()
    feed(drv, run_ecu(0, 20, t0_us=7_000_000))
    feed(drv, [ecu_frame((5, 5, 5, 5), 123, 21)])  # passes the CRC, counter fits, clock far behind
    feed(drv, run_ecu(21, 20, t0_us=7_000_000))
    s = drv.stats.snapshot()
    assert s["clock_resets"] == 0 and s["out_of_range"] == 1 and s["frames"] == 40
    ticks = [m.t_device for m in got if isinstance(m, WheelTicks)]
    assert max(ticks) == pytest.approx(7.4)  # no 2^32 us added


def test_replayed_old_frames_are_stale_counters_and_not_published():
    drv, got = can_driver()
    live = run_ecu(0, 200)
    feed(drv, live[:100])
    replayed = live[40:60]  # frames of 0.4 to 0.6 s ago, interleaved with the live stream
    for old, new in zip(replayed, live[100:120]):
        feed(drv, [old, new])
    s = drv.stats.snapshot()
    assert s["stale_counters"] == 20 and s["frames"] == 120 and s["clock_resets"] == 0
    counters = [m.counter for m in got if isinstance(m, WheelTicks)]
    assert counters == [k % 256 for k in range(120)]


def test_impossible_tick_jump_is_counted_and_not_published():
    drv, got = can_driver(max_abs_mps=10.0)
    feed(drv, run_ecu(0, 10))
    # 3000 ticks in 10 ms: 92 rad/s, 15 m/s at 0.165 m; beyond max_abs_mps
    feed(drv, [ecu_frame((180 + 3000, 200, 200, 200), 100_000, 10)])
    feed(drv, run_ecu(10, 5)[1:])
    s = drv.stats.snapshot()
    assert s["out_of_range"] == 1 and s["frames"] == 14
    assert all(m.ticks[0] < 3000 for m in got if isinstance(m, WheelTicks))


def test_random_frames_that_pass_the_crc_are_not_published():
    drv, got = can_driver()
    rng = random.Random(3)
    feed(drv, run_ecu(0, 10))
    n_passing = 0
    for _ in range(400):  # random payloads with a valid CRC-8, as 1 in 256 random frames has
        data = bytearray(rng.randbytes(16))
        data[13] &= 0x00  # no fault flags: otherwise only speeds are suppressed
        data[15] = encoder_checksum(FID, data)
        feed(drv, [can.Message(arbitration_id=FID, data=bytes(data), is_fd=True)])
        n_passing += 1
    before = len([m for m in got if isinstance(m, WheelTicks)])
    assert before == 10  # none of the 400 stray frames was published
    s = drv.stats.snapshot()
    assert s["stale_counters"] + s["out_of_range"] + s["resyncs"] >= n_passing - 1


# ----------------------------------------------------------------------------------- IMU, bumper


def wit(**kw) -> WitMotionDriver:
    return WitMotionDriver(WitMotionConfig(port="/dev/null", **kw))


def wit_sample(angle=(0, 0, 0), temp=2500) -> bytes:
    return (encode_wit_frame(ACCEL, (0, 0, 2048, temp)) + encode_wit_frame(GYRO, (0, 0, 0, temp))
            + encode_wit_frame(ANGLE, (*angle, temp)))


@pytest.mark.parametrize(("angle", "temp"), [((0, 0x5000, 0), 2500), ((0, 0, 0), 30000), ((0, 0, 0), -9000)])
def test_witmotion_values_no_sensor_reads_are_out_of_range(angle, temp):
    d = wit()
    d.feed(wit_sample(angle, temp), 1.0)
    assert d.stats.out_of_range == 1 and not [m for m in d.sink.drain() if isinstance(m, ImuSample)]
    d.feed(wit_sample(), 2.0)
    assert [m for m in d.sink.drain() if isinstance(m, ImuSample)]


def test_bumper_clock_stepping_back_while_seq_moves_on_is_rejected():
    d = BumperDriver(BumperConfig(port="/dev/null", debounce_count=1, debounce_ms=0, emit_every_message=True))
    d.feed(encode_bumper(10, 1, 5000) + encode_bumper(11, 1, 100) + encode_bumper(12, 1, 5100), 1.0)
    states = [m for m in d.sink.drain() if isinstance(m, BumperState)]
    assert [s.seq for s in states] == [10, 12] and d.stats.out_of_range == 1


def test_bumper_controller_restart_is_reported():
    d = BumperDriver(BumperConfig(port="/dev/null", debounce_count=1, debounce_ms=0))
    d.feed(encode_bumper(40_000, 0, 90_000) + encode_bumper(0, 0, 10), 1.0)
    resets = [m for m in d.sink.drain() if isinstance(m, DeviceStatus) and m.state is LinkState.RESET]
    assert len(resets) == 1 and d.stats.device_resets == 1
