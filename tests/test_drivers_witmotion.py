"""WitMotion binary 0x55 frames: scanner, sample assembly, fuzzing, and the driver over a pty."""
from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.messages import DeviceStatus, ImuSample, LinkState
from drivers.witmotion import (
    ACCEL,
    GYRO,
    WitFrameScanner,
    WitMotionConfig,
    WitMotionDriver,
    encode_wit_frame,
    encode_wit_sample,
)
from hil_mocks import signals
from hil_mocks.faults import Fault, FaultKind, FaultSchedule
from hil_mocks.pty_device import PtyDevice
from hil_mocks.serial_emulators import WitMotionEmulator, run_session

G = 9.80665
FAST = dict(read_timeout_s=0.01, stale_timeout_s=0.15, reconnect_initial_s=0.02, reconnect_max_s=0.2)


def _driver(**kw) -> WitMotionDriver:
    return WitMotionDriver(WitMotionConfig(port="/dev/null", **kw))


def _samples(driver) -> list[ImuSample]:
    return [m for m in driver.sink.drain() if isinstance(m, ImuSample)]


def test_frame_layout_is_header_type_four_int16_le_and_sum_checksum():
    f = encode_wit_frame(ACCEL, (1, -2, 2048, 2500))
    assert f[:2] == b"\x55\x51" and f[2:4] == b"\x01\x00" and f[4:6] == b"\xfe\xff" and len(f) == 11
    assert f[10] == sum(f[:10]) % 256


def test_sample_scaling_roundtrip():
    d = _driver()
    d.feed(encode_wit_sample((1.0, -2.0, G), (0.5, 0.0, -1.0), (10.0, -5.0, 170.0), temp_c=31.25), t_host=2.0)
    (s,) = _samples(d)
    assert s.accel == pytest.approx((1.0, -2.0, G), abs=16 * G / 32768)
    assert s.gyro == pytest.approx((0.5, 0.0, -1.0), abs=math.radians(2000 / 32768))
    assert s.ypr == pytest.approx((170.0, -5.0, 10.0), abs=180 / 32768)  # (yaw, pitch, roll)
    assert s.temp_c == 31.25 and s.t_host == 2.0


def test_a_sample_missing_a_frame_is_dropped_not_completed_from_the_next():
    good = encode_wit_sample((0, 0, G), (0, 0, 0.1), (0, 0, 0))
    broken = bytearray(encode_wit_sample((0, 0, G), (0, 0, 0.2), (0, 0, 0)))
    broken[21] ^= 0xFF  # the gyro frame's checksum
    d = _driver()
    d.feed(bytes(broken) + good, t_host=1.0)
    (s,) = _samples(d)
    assert s.gyro[2] == pytest.approx(0.1, abs=1e-3)
    assert d.stats.checksum_errors >= 1


def test_scanner_skips_junk_counts_it_and_holds_at_most_ten_bytes():
    sc = WitFrameScanner()
    frame = encode_wit_frame(GYRO, (1, 2, 3, 4))
    assert sc.feed(b"\x01\x02\x03" + frame[:7]) == [] and sc.buffered == 7
    assert sc.feed(frame[7:]) == [(GYRO, (1, 2, 3, 4))]
    assert sc.resyncs == 1 and sc.buffered == 0
    sc.feed(b"\x55" * 50)  # a run of headers with an unknown type (0x55)
    assert sc.buffered <= 10


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="complete_on"):
        WitMotionConfig(port="/dev/ttyUSB0", complete_on=ACCEL)
    with pytest.raises(ValueError, match="accel_range_g"):
        WitMotionConfig(port="/dev/ttyUSB0", accel_range_g=0)


# ---- fuzz ----------------------------------------------------------------------------------
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(st.lists(st.binary(max_size=64), max_size=30))
def test_arbitrary_bytes_never_raise_and_every_frame_has_a_good_checksum(parts):
    sc = WitFrameScanner()
    data = b"".join(parts)
    frames = []
    for p in parts:
        frames += sc.feed(p)
        assert sc.buffered <= 10
    for kind, values in frames:  # each returned frame occurs in the data with a right checksum
        f = encode_wit_frame(kind, values)
        assert f in data
    d = _driver()
    for p in parts:
        d.feed(p, t_host=1.0)
    assert len(_samples(d)) <= len(frames) // 2


@FUZZ
@given(
    st.lists(
        st.tuples(
            st.binary(max_size=40).map(lambda b: b.replace(b"\x55", b"")), st.integers(-2000, 2000), st.booleans()
        ),
        min_size=1,
        max_size=10,
    ),
    st.integers(1, 40),
)
def test_resynchronises_after_junk_and_drops_corrupted_samples(items, chunk):
    data, expected = b"", []
    for junk, gz, corrupt in items:
        sample = bytearray(encode_wit_sample((0.0, 0.0, G), (0.0, 0.0, gz / 1000), (0.0, 0.0, 0.0)))
        if corrupt:
            sample[10] ^= 0x01  # the acceleration frame's checksum
        data += junk + bytes(sample)
        if not corrupt:
            expected.append(round(math.radians(round(math.degrees(gz / 1000) / 2000 * 32768) * 2000 / 32768), 9))
    d = _driver()
    for i in range(0, len(data), chunk):
        d.feed(data[i : i + chunk], t_host=1.0)
    assert [round(s.gyro[2], 9) for s in _samples(d)] == expected


# ---- over a real pty ------------------------------------------------------------------------
def _run(faults: list[Fault], seconds: float = 0.5):
    schedule = FaultSchedule(faults, seed=3)
    with PtyDevice() as dev:
        driver = WitMotionDriver(WitMotionConfig(port=dev.path, baudrate=115200, **FAST))
        emu = WitMotionEmulator(dev, rate_hz=100, gyro=signals.vector(0.0, 0.0, 0.25), faults=schedule)
        msgs = run_session(driver, emu, seconds)
    samples = [m for m in msgs if isinstance(m, ImuSample)]
    status = [m.state for m in msgs if isinstance(m, DeviceStatus) and m.t_host <= emu.stopped_at]
    assert driver.last_error is None and driver.scanner.buffered <= 10
    return driver, emu, schedule, samples, status


def test_clean_stream_over_a_pty():
    driver, emu, _, samples, status = _run([])
    assert len(samples) == len(emu.sent_good) > 20
    assert all(
        s.accel == pytest.approx((0.0, 0.0, G), abs=1e-2) and s.gyro[2] == pytest.approx(0.25, abs=2e-3)
        for s in samples
    )
    assert status[0] is LinkState.OK and driver.stats.checksum_errors == 0


@pytest.mark.parametrize("kind", [FaultKind.GARBAGE, FaultKind.BAD_CHECKSUM, FaultKind.TRUNCATE, FaultKind.LONG_LINE])
def test_line_faults_lose_only_the_damaged_samples(kind):
    driver, emu, schedule, samples, status = _run(
        [Fault(kind, 0.1, 0.25, every=3, count=300 if kind is FaultKind.LONG_LINE else 20)]
    )
    assert schedule.injected[kind.value] >= 3
    assert len(samples) == len(emu.sent_good)  # every intact sample arrived, nothing more
    if kind in (FaultKind.BAD_CHECKSUM, FaultKind.TRUNCATE):
        assert driver.stats.checksum_errors >= schedule.injected[kind.value]
    else:
        assert driver.stats.resyncs >= schedule.injected[kind.value]
    assert LinkState.DISCONNECTED not in status


def test_vanish_and_return():
    driver, emu, _, samples, status = _run([Fault(FaultKind.VANISH, 0.15, 0.3)], seconds=0.9)
    assert status.index(LinkState.DISCONNECTED) < status.index(LinkState.RECONNECTED)
    assert driver.stats.reconnects == 1
    returned_at = emu.events[1][1]
    assert sum(s.t_host > returned_at for s in samples) >= 3
