"""VN-100 ASCII parsing (checked against the manual's worked examples) and the driver over a pty."""
from __future__ import annotations

import math

import pytest

from drivers.messages import ImuSample
from drivers.serial_port import ChecksumError, FrameError, nmea_payload, xor_checksum
from drivers.vectornav import (
    G,
    ImuLimits,
    VectorNavConfig,
    VectorNavDriver,
    decode_vectornav,
    encode_vnimu,
    encode_vnymr,
    frd_to_flu,
)
from hil_mocks import signals
from hil_mocks.faults import Fault, FaultSchedule
from hil_mocks.pty_device import PtyDevice
from hil_mocks.serial_emulators import ImuEmulator, run_session

# Worked examples printed in the VectorNav VN-100 user manual (UM001, sections 3.8 / 5 / 7.2):
# the register-read response of register 27 (the YMR fields) and the YPR/SerialCount/SerialStatus,
# read-register and error examples. Their checksums are the manual's, not computed here.
MANUAL_EXAMPLES = [
    b"$VNRRG,27,+006.380,+000.023,-001.953,+1.0640,-0.2531,+3.0614,+00.005,+00.344,-09.758,-0.001222,-0.000450,-0.001218*4F",
    b"$VNRRG,8,+006.271,+000.031,-002.000*66",
    b"$VNYPR,+010.071,+000.278,-002.026*60",
    b"$VNYPR,+010.071,+000.278,-002.026,T1162704*2F",
    b"$VNYPR,+010.071,+000.278,-002.026,S0000*1F",
    b"$VNRRG,11*73",
    b"$VNERR,03*72",
]


@pytest.mark.parametrize("line", MANUAL_EXAMPLES)
def test_checksum_matches_the_manuals_worked_examples(line):
    assert nmea_payload(line) == line[1:-3]


def test_manual_register_27_example_decodes_to_its_fields():
    r = decode_vectornav(nmea_payload(MANUAL_EXAMPLES[0]))
    assert r.kind == "YMR"
    assert r.ypr == (6.380, 0.023, -1.953)
    assert r.mag == (1.0640, -0.2531, 3.0614)
    assert r.accel == (0.005, 0.344, -9.758)
    assert r.gyro == (-0.001222, -0.000450, -0.001218)


def test_async_vnymr_of_the_manual_values():
    # The manual prints these values as a register read ($VNRRG,27 above); the async $VNYMR form
    # of the same values has no printed example, so its checksum is computed from the definition
    # (XOR of the bytes between '$' and '*') and must differ from the register read's 4F.
    payload = (b"VNYMR,+006.380,+000.023,-001.953,+1.0640,-0.2531,+3.0614,+00.005,+00.344,-09.758,"
               b"-0.001222,-0.000450,-0.001218")
    cs = 0
    for b in payload:
        cs ^= b
    line = b"$" + payload + b"*%02X" % cs
    assert line.endswith(b"*67")
    assert decode_vectornav(nmea_payload(line)) == decode_vectornav(nmea_payload(MANUAL_EXAMPLES[0]))


def test_serial_count_and_status_fields_are_tolerated():
    line = encode_vnymr((1, 2, 3), (0.1, 0.2, 0.3), (0, 0, -G), (0, 0, 0)).rstrip()
    payload = nmea_payload(line) + b",S0000,T1162704"
    assert decode_vectornav(payload).ypr == (1.0, 2.0, 3.0)


def test_lowercase_hex_is_accepted_and_checksum_bypass_is_refused():
    assert nmea_payload(MANUAL_EXAMPLES[0][:-2] + b"4f") == MANUAL_EXAMPLES[0][1:-3]
    for bad in (b"$VNRRG,11*XX", b"$VNRRG,11*7", b"$VNRRG,11*74", b"$VNRRG,11*730"):
        with pytest.raises(ChecksumError):
            nmea_payload(bad)
    with pytest.raises(FrameError):
        nmea_payload(b"$VNRRG,11")
    with pytest.raises(FrameError):
        nmea_payload(b"VNRRG,11*73")


@pytest.mark.parametrize(
    "payload, why",
    [
        (b"VNYMR,1,2,3", "12 values"),
        (b"VNIMU," + b",".join([b"1"] * 12), "11 values"),
        (b"VNYMR," + b",".join([b"1"] * 11) + b",nan", "not a number"),
        (b"VNYMR," + b",".join([b"1"] * 11) + b",1_0", "not a number"),
        (b"VNYMR," + b",".join([b"1"] * 11) + b", 1", "not a number"),
        (b"VNQMR,1,2", "unsupported"),
        (b"VNRRG,99,1", "register"),
    ],
)
def test_decode_rejects_malformed_sentences(payload, why):
    with pytest.raises(FrameError, match=why):
        decode_vectornav(payload)


def test_encoders_roundtrip():
    r = decode_vectornav(
        nmea_payload(encode_vnimu((0.1, -0.2, 0.3), (1.5, -2.5, -9.8), (0.01, -0.02, 0.03), 31.5, 99.123).rstrip())
    )
    assert (r.kind, r.mag, r.accel, r.gyro, r.temp_c, r.pressure_kpa) == (
        "IMU", (0.1, -0.2, 0.3), (1.5, -2.5, -9.8), (0.01, -0.02, 0.03), 31.5, 99.123
    )


def test_frd_to_flu_turns_gravity_up_and_right_into_left():
    assert frd_to_flu((1.0, 2.0, -G)) == (1.0, -2.0, G)


def test_limits_flag_implausible_values():
    lim = ImuLimits()
    ok = decode_vectornav(nmea_payload(MANUAL_EXAMPLES[0]))
    assert lim.violation(ok) is None
    for bad in (
        encode_vnymr((0, 0, 0), (0, 0, 0), (17 * G, 0, 0), (0, 0, 0)),
        encode_vnymr((0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 36.0, 0)),
        encode_vnymr((0, 95.0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0)),
        encode_vnymr((0, 0, 0), (9.0, 0, 0), (0, 0, 0), (0, 0, 0)),
        encode_vnimu((0, 0, 0), (0, 0, 0), (0, 0, 0), 300.0, 100.0),
    ):
        assert lim.violation(decode_vectornav(nmea_payload(bad.rstrip()))) is not None


@pytest.mark.parametrize(
    "kwargs, field", [(dict(frame="ned"), "frame"), (dict(limits=3), "limits"), (dict(baudrate=-1), "baudrate")]
)
def test_config_errors_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        VectorNavConfig(port="/dev/ttyUSB0", **kwargs)


def test_limit_errors_name_the_field():
    with pytest.raises(ValueError, match="max_gyro_rps"):
        ImuLimits(max_gyro_rps=0)


# ---- over a real pty ------------------------------------------------------------------------
def _expected(payloads, frame="base"):
    out = []
    for p in payloads:
        r = decode_vectornav(p)
        conv = frd_to_flu if frame == "base" else tuple
        out.append((conv(r.accel), conv(r.gyro), conv(r.mag), r.ypr))
    return out


def test_vnymr_stream_is_delivered_in_base_axes_exactly_as_sent():
    with PtyDevice() as dev:
        driver = VectorNavDriver(VectorNavConfig(port=dev.path))
        emu = ImuEmulator(
            dev,
            rate_hz=200,
            accel=signals.vector(signals.ramp(0.0, 2.0), 0.5, -G),
            gyro=signals.vector(0.0, signals.sine(0.3, 2.0), -0.25),
            ypr=signals.vector(signals.ramp(-170.0, 100.0, hi=170.0), 1.0, -2.0),
        )
        msgs = run_session(driver, emu, 0.5)
    samples = [m for m in msgs if isinstance(m, ImuSample)]
    assert len(samples) == len(emu.sent_good) > 50
    got = [(s.accel, s.gyro, s.mag, s.ypr) for s in samples]
    assert got == _expected(emu.sent_good)  # same values, same order, nothing invented
    assert samples[-1].accel[2] == pytest.approx(G, abs=1e-3) and samples[-1].accel[1] == -0.5
    assert all(s.gyro[2] == 0.25 for s in samples)  # z down -> z up flips the sign
    assert all(a.t_host <= b.t_host for a, b in zip(samples, samples[1:]))
    assert driver.stats.snapshot()["checksum_errors"] == 0


def test_vnimu_in_sensor_frame_carries_temperature_and_pressure():
    with PtyDevice() as dev:
        driver = VectorNavDriver(VectorNavConfig(port=dev.path, frame="sensor"))
        emu = ImuEmulator(
            dev, rate_hz=100, output="VNIMU", temp_c=signals.ramp(20.0, 10.0), pressure_kpa=signals.constant(95.5)
        )
        msgs = run_session(driver, emu, 0.3)
    samples = [m for m in msgs if isinstance(m, ImuSample)]
    assert len(samples) == len(emu.sent_good) > 10
    assert all(s.accel == (0.0, 0.0, -9.807) and s.ypr is None and s.pressure_kpa == 95.5 for s in samples)
    temps = [s.temp_c for s in samples]
    assert temps == sorted(temps) and temps[-1] > temps[0]


def test_out_of_range_readings_are_counted_and_never_delivered():
    faults = FaultSchedule([Fault("out_of_range", 0.05, 0.3, every=3)])
    with PtyDevice() as dev:
        driver = VectorNavDriver(VectorNavConfig(port=dev.path))
        emu = ImuEmulator(dev, rate_hz=200, faults=faults)
        msgs = run_session(driver, emu, 0.4)
    samples = [m for m in msgs if isinstance(m, ImuSample)]
    assert faults.injected["out_of_range"] > 10
    assert driver.stats.out_of_range == faults.injected["out_of_range"]
    assert len(samples) == len(emu.sent_good)
    assert all(math.isclose(abs(s.accel[0]), 0.0) for s in samples)


def test_xor_checksum_definition():
    assert xor_checksum(b"") == 0 and xor_checksum(b"AB") == ord("A") ^ ord("B")
