"""NMEA RMC/VTG/GGA through pynmeagps: epoch assembly, validation, and the driver over a pty."""
from __future__ import annotations

import datetime as dt

import pytest
from pynmeagps import NMEAReader

from drivers.gnss import KNOT_MPS, EpochAssembler, GnssConfig, GnssDriver
from drivers.messages import GnssFix
from drivers.serial_port import nmea_sentence
from hil_mocks import signals
from hil_mocks.faults import Fault, FaultSchedule
from hil_mocks.pty_device import PtyDevice
from hil_mocks.serial_emulators import GnssEmulator, run_session

# u-blox protocol specification examples (checksums as printed there)
UBLOX_RMC = b"$GPRMC,083559.00,A,4717.11437,N,00833.91522,E,0.004,77.52,091202,,,A*57"
UBLOX_VTG = b"$GPVTG,77.52,T,,M,0.004,N,0.008,K,A*06"


def _s(payload: str) -> bytes:
    return nmea_sentence(payload).rstrip()


RMC = _s("GNRMC,120000.00,A,4723.86200,N,00832.73600,E,10.000,45.00,131226,,,A")
VTG = _s("GNVTG,45.00,T,,M,9.000,N,16.668,K,A")
GGA = _s("GNGGA,120000.00,4723.86200,N,00832.73600,E,4,12,0.7,410.5,M,48.0,M,,")


def _feed(asm: EpochAssembler, *lines: bytes, t: float = 1.0) -> list[GnssFix]:
    out = []
    for line in lines:
        out += asm.add(NMEAReader.parse(line), t)
    return out


def test_ublox_examples_parse_with_their_printed_checksums():
    driver = GnssDriver(GnssConfig(port="/dev/null", epoch_sentences=("RMC",)))
    driver.feed(UBLOX_RMC + b"\r\n" + UBLOX_VTG + b"\r\n", t_host=5.0)
    (fix,) = [m for m in driver.sink.drain() if isinstance(m, GnssFix)]
    assert driver.stats.checksum_errors == 0
    assert fix.lat == pytest.approx(47 + 17.11437 / 60) and fix.lon == pytest.approx(8 + 33.91522 / 60)
    assert fix.speed_mps == pytest.approx(0.004 * KNOT_MPS) and fix.course_deg == 77.52
    assert fix.t_device == dt.datetime(2002, 12, 9, 8, 35, 59, tzinfo=dt.UTC).timestamp()


def test_an_rmc_vtg_gga_epoch_gives_one_fix_combining_them():
    asm = EpochAssembler()
    assert _feed(asm, RMC, VTG) == []
    (fix,) = _feed(asm, GGA)
    assert fix.lat == pytest.approx(47 + 23.862 / 60) and fix.lon == pytest.approx(8 + 32.736 / 60)
    assert fix.alt == 410.5 and fix.fix_quality == 4 and fix.num_sats == 12 and fix.hdop == 0.7
    assert fix.speed_mps == pytest.approx(9.0 * KNOT_MPS)  # VTG's speed wins over RMC's 10 kn
    assert fix.course_deg == 45.0 and fix.valid
    assert fix.t_device == dt.datetime(2026, 12, 13, 12, 0, 0, tzinfo=dt.UTC).timestamp()


def test_order_gga_first_also_completes_on_the_epochs_rmc():
    asm = EpochAssembler()
    assert _feed(asm, GGA, VTG) == []
    (fix,) = _feed(asm, RMC)
    assert fix.fix_quality == 4 and fix.speed_mps == pytest.approx(9.0 * KNOT_MPS)


def test_incomplete_epoch_is_flushed_when_the_next_one_starts():
    asm = EpochAssembler()
    assert _feed(asm, RMC) == []
    rmc2 = _s("GNRMC,120001.00,A,4723.86300,N,00832.73600,E,10.000,45.00,131226,,,A")
    (fix,) = _feed(asm, rmc2)  # GGA of 12:00:00 never came
    assert fix.fix_quality == 1 and fix.num_sats is None and fix.alt is None
    assert fix.speed_mps == pytest.approx(10.0 * KNOT_MPS) and fix.valid
    assert fix.t_device == dt.datetime(2026, 12, 13, 12, 0, 0, tzinfo=dt.UTC).timestamp()


def test_no_fix_epoch_is_not_valid():
    rmc = _s("GPRMC,120000.00,V,,,,,,,131226,,,N")
    gga = _s("GPGGA,120000.00,,,,,0,00,99.99,,,,,,")
    (fix,) = _feed(EpochAssembler(), rmc, gga)
    assert not fix.valid and fix.lat is None and fix.fix_quality == 0


def test_gga_only_receiver_uses_the_last_known_date():
    asm = EpochAssembler(("GGA",))
    assert _feed(asm, GGA)[0].t_device is None  # no date seen yet
    _feed(asm, RMC)
    assert _feed(asm, GGA)[0].t_device is not None


@pytest.mark.parametrize(
    "line, counter",
    [
        (_s("GPGGA,120000.00,9500.00000,N,00832.73600,E,1,08,1.0,410.5,M,48.0,M,,"), "out_of_range"),
        (_s("GPRMC,120000.00,A,4723.86200,N,00832.73600,E,5000.0,45.00,131226,,,A"), "out_of_range"),
        (_s("GPVTG,400.00,T,,M,9.000,N,16.668,K,A"), "out_of_range"),
        (_s("GPRMC,120000.00,A,4723.86200"), "parse_errors"),  # truncated but correctly summed
        (RMC[:-2] + b"00", "checksum_errors"),
        (b"junk" + RMC[:30], "resyncs"),
    ],
)
def test_bad_sentences_are_counted_and_dropped(line, counter):
    driver = GnssDriver(GnssConfig(port="/dev/null", epoch_sentences=("RMC",)))
    driver.feed(line + b"\r\n", t_host=1.0)
    assert driver.sink.drain() == []
    assert driver.stats.snapshot()[counter] == 1
    assert driver.stats.messages == 0


def test_other_sentences_are_ignored_without_error():
    driver = GnssDriver(GnssConfig(port="/dev/null"))
    driver.feed(_s("GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1") + b"\r\n", t_host=1.0)
    assert driver.sink.drain() == [] and sum(driver.stats.snapshot().values()) == 0


@pytest.mark.parametrize("bad", [("RMC", "GSV"), (), ["RMC"]])
def test_config_rejects_bad_epoch_sentences(bad):
    with pytest.raises(ValueError, match="epoch_sentences"):
        GnssConfig(port="/dev/ttyACM0", epoch_sentences=bad)


# ---- over a real pty ------------------------------------------------------------------------
def test_emulated_receiver_gives_one_fix_per_epoch_with_its_values():
    with PtyDevice() as dev:
        driver = GnssDriver(GnssConfig(port=dev.path, baudrate=115200))
        emu = GnssEmulator(dev, rate_hz=20, speed_mps=signals.ramp(1.0, 4.0), course_deg=signals.constant(123.45))
        msgs = run_session(driver, emu, 0.5)
    fixes = [m for m in msgs if isinstance(m, GnssFix)]
    epochs = {NMEAReader.parse(_s(p.decode())).time for p in emu.sent_good if p[2:5] == b"RMC"}
    assert len(fixes) == len(epochs) > 5
    sent_times = {dt.datetime.combine(emu.start_utc.date(), t, tzinfo=dt.UTC).timestamp() for t in epochs}
    assert {f.t_device for f in fixes} == sent_times  # one fix per sent epoch, none invented
    assert all(f.valid and f.fix_quality == 1 and f.num_sats == 9 and f.course_deg == 123.45 for f in fixes)
    assert all(f.lat == pytest.approx(47.3977) and f.lon == pytest.approx(8.5456) and f.alt == 408.0 for f in fixes)
    speeds = [f.speed_mps for f in fixes]
    assert speeds == sorted(speeds) and speeds[-1] > speeds[0] + 1.0


def test_emulated_out_of_range_latitude_is_counted():
    faults = FaultSchedule([Fault("out_of_range", 0.0, 0.3, every=4)])
    with PtyDevice() as dev:
        driver = GnssDriver(GnssConfig(port=dev.path))
        emu = GnssEmulator(dev, rate_hz=30, faults=faults)
        msgs = run_session(driver, emu, 0.4)
    fixes = [m for m in msgs if isinstance(m, GnssFix)]
    assert driver.stats.out_of_range == faults.injected["out_of_range"] > 3
    assert all(abs(f.lat) <= 90 for f in fixes if f.lat is not None)
    assert len(fixes) >= 8


def test_incomplete_epoch_is_emitted_after_the_epoch_timeout():
    asm = EpochAssembler()
    assert _feed(asm, RMC, VTG, t=10.0) == []
    assert asm.flush_older_than(10.1, timeout_s=0.2) == []
    (fix,) = asm.flush_older_than(10.3, timeout_s=0.2)
    assert fix.t_host == 10.0 and fix.num_sats is None and fix.speed_mps == pytest.approx(9.0 * KNOT_MPS)
    assert asm.flush_older_than(11.0, timeout_s=0.2) == []  # nothing left open
