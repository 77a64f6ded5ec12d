"""Hypothesis fuzzing of the serial framing and the three line parsers.

Properties: arbitrary bytes never raise out of a driver; no message comes from a line whose
checksum failed; after any junk, the next good sentence is recovered (resynchronisation); the
line buffer never exceeds its cap however the stream is chunked.
"""
from __future__ import annotations

import datetime as dt

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.bumper import BumperConfig, BumperDriver, encode_bumper
from drivers.gnss import GnssConfig, GnssDriver
from drivers.messages import BumperState, GnssFix, ImuSample
from drivers.serial_port import ChecksumError, FrameError, LineFramer, nmea_payload, nmea_sentence, xor_checksum
from drivers.vectornav import VectorNavConfig, VectorNavDriver, encode_vnymr, frd_to_flu

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
MAX_LINE = 256

chunks = st.lists(st.binary(max_size=64), max_size=40)
junk = st.binary(max_size=80).filter(lambda b: b"$" not in b and b"\n" not in b)


def _imu() -> VectorNavDriver:
    return VectorNavDriver(VectorNavConfig(port="/dev/null", max_line_bytes=MAX_LINE))


def _bumper() -> BumperDriver:
    cfg = BumperConfig(
        port="/dev/null", max_line_bytes=MAX_LINE, debounce_count=1, debounce_ms=0, emit_every_message=True
    )
    return BumperDriver(cfg)


def _gnss() -> GnssDriver:
    return GnssDriver(GnssConfig(port="/dev/null", max_line_bytes=MAX_LINE, epoch_sentences=("RMC",)))


DRIVERS = {"imu": (_imu, ImuSample), "bumper": (_bumper, BumperState), "gnss": (_gnss, GnssFix)}


def _valid_lines(data: bytes) -> int:
    """How many lines of ``data`` hold a sentence whose checksum is right (an upper bound on messages)."""
    n = 0
    for line in data.split(b"\n"):
        line = line.rstrip(b"\r")
        start = line.rfind(b"$")
        if start < 0:
            continue
        try:
            nmea_payload(line[start:])
        except FrameError:
            continue
        n += 1
    return n


# ---- framing -------------------------------------------------------------------------------
@FUZZ
@given(chunks)
def test_framer_is_chunking_invariant_and_bounded(parts):
    whole = LineFramer(32)
    expected = whole.feed(b"".join(parts))
    split = LineFramer(32)
    got = []
    for p in parts:
        got += split.feed(p)
        assert split.buffered <= 32
    assert got == expected
    assert all(0 < len(line) <= 32 and b"\n" not in line for line in got)
    assert split.resyncs == whole.resyncs


@FUZZ
@given(st.binary(max_size=120))
def test_nmea_payload_never_accepts_a_wrong_checksum(line):
    try:
        payload = nmea_payload(line)
    except ChecksumError:
        return
    except FrameError:
        return
    assert line == b"$" + payload + b"*" + line[-2:]
    assert int(line[-2:], 16) == xor_checksum(payload)


@FUZZ
@given(
    st.text(
        alphabet=st.characters(min_codepoint=32, max_codepoint=126, exclude_characters="$*"), min_size=1, max_size=60
    ),
    st.data(),
)
def test_any_single_bit_flip_in_the_payload_is_caught(payload, data):
    body = bytearray(nmea_sentence(payload).rstrip())
    star = len(body) - 3
    i = data.draw(st.integers(1, star), label="position")  # a payload byte or the '*'
    body[i] ^= 1 << data.draw(st.integers(0, 7), label="bit")
    try:
        nmea_payload(bytes(body))
    except FrameError:
        return
    raise AssertionError(f"flipped {bytes(body)!r} passed")


# ---- drivers: arbitrary bytes ----------------------------------------------------------------
@FUZZ
@given(st.sampled_from(sorted(DRIVERS)), chunks)
def test_arbitrary_bytes_never_raise_and_never_invent(name, parts):
    make, msg_type = DRIVERS[name]
    driver = make()
    for p in parts:
        driver.feed(p, t_host=1.0)  # must not raise
    data = [m for m in driver.sink.drain() if isinstance(m, msg_type)]
    assert len(data) <= _valid_lines(b"".join(parts))
    assert driver.framer.buffered <= MAX_LINE
    assert driver.last_error is None


# ---- drivers: junk, corrupted and good sentences interleaved --------------------------------
@st.composite
def imu_stream(draw):
    """(bytes, expected accel values in order) for a stream of good, corrupted and junk items."""
    out, expected = b"", []
    for _ in range(draw(st.integers(1, 12))):
        pre = draw(junk)
        ax = round(draw(st.floats(-150, 150)), 3)
        line = encode_vnymr((10.0, 1.0, 2.0), (0.1, 0.2, 0.3), (ax, 1.0, -9.8), (0.01, 0.02, 0.03))
        corrupt = draw(st.booleans())
        if corrupt:
            star = line.rfind(b"*")
            line = (
                line[: star + 1] + b"%02X" % (int(line[star + 1 : star + 3], 16) ^ draw(st.integers(1, 255))) + b"\r\n"
            )
        out += pre + line
        if not corrupt and len(pre) + len(line) - 1 <= MAX_LINE:  # the framer's cap
            expected.append(frd_to_flu((ax, 1.0, -9.8)))
    return out, expected


@FUZZ
@given(imu_stream(), st.integers(1, 50))
def test_imu_resynchronises_after_junk_and_drops_every_bad_checksum(stream, chunk):
    data, expected = stream
    driver = _imu()
    for i in range(0, len(data), chunk):
        driver.feed(data[i : i + chunk], t_host=1.0)
    got = [m.accel for m in driver.sink.drain() if isinstance(m, ImuSample)]
    assert got == expected


@st.composite
def bumper_stream(draw):
    out, expected = b"", []
    for seq in range(draw(st.integers(1, 12))):
        pre = draw(junk)
        mask = draw(st.integers(0, 0xFF))
        line = encode_bumper(seq, mask, 1000 + seq)
        corrupt = draw(st.booleans())
        if corrupt:
            line = line.replace(b"BMP,", b"BMP,9", 1)  # the digit changes, the checksum does not
        out += pre + line
        if not corrupt:
            expected.append((seq, mask))
    return out, expected


@FUZZ
@given(bumper_stream(), st.integers(1, 50))
def test_bumper_resynchronises_after_junk_and_drops_every_bad_checksum(stream, chunk):
    data, expected = stream
    driver = _bumper()
    for i in range(0, len(data), chunk):
        driver.feed(data[i : i + chunk], t_host=1.0)
    got = [(m.seq, m.mask) for m in driver.sink.drain() if isinstance(m, BumperState)]
    assert got == expected


@st.composite
def gnss_stream(draw):
    out, expected = b"", []
    t0 = dt.datetime(2026, 12, 13, 12, 0, 0, tzinfo=dt.UTC)
    for i in range(draw(st.integers(1, 10))):
        pre = draw(junk)
        when = t0 + dt.timedelta(seconds=i)
        knots = round(draw(st.floats(0, 100)), 2)
        line = nmea_sentence(f"GPRMC,{when:%H%M%S}.00,A,4723.86200,N,00832.73600,E,{knots:.2f},45.00,{when:%d%m%y},,,A")
        corrupt = draw(st.booleans())
        if corrupt:
            line = line.replace(b",A,", b",V,", 1)
        out += pre + line
        if not corrupt:
            expected.append(when.timestamp())
    return out, expected


@FUZZ
@given(gnss_stream(), st.integers(1, 50))
def test_gnss_resynchronises_after_junk_and_drops_every_bad_checksum(stream, chunk):
    data, expected = stream
    driver = _gnss()
    for i in range(0, len(data), chunk):
        driver.feed(data[i : i + chunk], t_host=1.0)
    got = [m.t_device for m in driver.sink.drain() if isinstance(m, GnssFix)]
    assert got == expected


@FUZZ
@given(
    st.sampled_from(["GPRMC", "GNGGA", "GPVTG", "VNYMR", "VNIMU", "BMP"]),
    st.text(alphabet="0123456789.,-+NSEWAVTMKe", max_size=90),
)
def test_well_framed_sentences_with_random_fields_never_raise_or_yield_implausible_values(head, fields):
    line = nmea_sentence(f"{head},{fields}")  # the checksum is right: only the fields are random
    for make, _ in DRIVERS.values():
        driver = make()
        driver.feed(line + line, t_host=1.0)
        for m in driver.sink.drain():
            if isinstance(m, GnssFix):
                assert m.lat is None or abs(m.lat) <= 90 and abs(m.lon) <= 180
                assert m.speed_mps is None or 0 <= m.speed_mps <= 600
            elif isinstance(m, ImuSample):
                assert all(abs(a) <= 16 * 9.80665 for a in m.accel) and all(abs(w) <= 35 for w in m.gyro)
            elif isinstance(m, BumperState):
                assert 0 <= m.mask < 256
        assert driver.stats.checksum_errors == 0
