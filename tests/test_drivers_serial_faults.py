"""Every serial driver against every fault, over real pseudo-terminals.

For each (driver, fault) pair the emulator injects the fault into a live stream and the test
checks that the driver kept running, counted exactly what was injected, delivered only what the
device really sent intact (nothing fabricated), and, where nothing was lost, everything it sent.
"""
from __future__ import annotations

import datetime as dt
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pytest
from pynmeagps import NMEAReader

from drivers.bumper import BumperConfig, BumperDriver, decode_bumper
from drivers.gnss import GnssConfig, GnssDriver
from drivers.messages import BumperState, DeviceStatus, GnssFix, ImuSample, LinkState
from drivers.serial_port import SerialLineDriver, nmea_sentence
from drivers.vectornav import VectorNavConfig, VectorNavDriver, decode_vectornav, frd_to_flu
from hil_mocks import signals
from hil_mocks.faults import Fault, FaultKind, FaultSchedule
from hil_mocks.pty_device import PtyDevice
from hil_mocks.serial_emulators import (
    BumperEmulator,
    GnssEmulator,
    ImuEmulator,
    SerialEmulator,
    run_session,
    spawn_emulator,
)

# Short timeouts so faults resolve quickly; the reconnect backoff is capped at 0.2 s. Lines up to
# 256 bytes, so a truncated sentence glued to the next one still fits (and the next one survives).
FAST = dict(
    read_timeout_s=0.01, stale_timeout_s=0.15, reconnect_initial_s=0.02, reconnect_max_s=0.2, max_line_bytes=256
)


@dataclass
class Profile:
    """How to run one driver against its emulator, and how to match its messages to what was sent."""

    name: str
    make: Callable[..., tuple[SerialLineDriver, SerialEmulator]]
    msg_type: type
    key_of_msg: Callable[[Any], Any]
    keys_sent: Callable[[SerialEmulator], list[Any]]  # one key per message the driver should deliver


def _imu(dev: PtyDevice, faults: FaultSchedule, maxsize: int = 4096):
    d = VectorNavDriver(VectorNavConfig(port=dev.path, **FAST), maxsize=maxsize)
    e = ImuEmulator(dev, rate_hz=200, accel=signals.vector(signals.ramp(0.0, 1.0), 0.0, -9.8), faults=faults)
    return d, e


def _imu_keys(emu: SerialEmulator) -> list[Any]:
    return [(frd_to_flu(r.accel), frd_to_flu(r.gyro)) for r in map(decode_vectornav, emu.sent_good)]


def _bumper(dev: PtyDevice, faults: FaultSchedule, maxsize: int = 4096):
    cfg = BumperConfig(port=dev.path, emit_every_message=True, debounce_count=1, debounce_ms=0, **FAST)
    d = BumperDriver(cfg, maxsize=maxsize)
    e = BumperEmulator(
        dev, mask=signals.piecewise([(0, 0), (0.15, 1), (0.3, 3), (0.45, 0)]), heartbeat_hz=100, faults=faults
    )
    return d, e


def _bumper_keys(emu: SerialEmulator) -> list[Any]:
    return [(r.seq, r.mask) for r in map(decode_bumper, emu.sent_good)]


def _gnss(dev: PtyDevice, faults: FaultSchedule, maxsize: int = 4096):
    d = GnssDriver(GnssConfig(port=dev.path, baudrate=115200, epoch_timeout_s=0.04, **FAST), maxsize=maxsize)
    e = GnssEmulator(dev, rate_hz=20, speed_mps=signals.ramp(0.5, 2.0), faults=faults)
    return d, e


def _gnss_keys(emu: SerialEmulator) -> list[Any]:
    times = []
    for p in emu.sent_good:
        if p[2:5] in (b"RMC", b"GGA"):
            t = NMEAReader.parse(nmea_sentence(p.decode()).rstrip()).time
            ts = dt.datetime.combine(emu.start_utc.date(), t, tzinfo=dt.UTC).timestamp()
            if ts not in times:
                times.append(ts)
    return times


PROFILES = {
    "imu": Profile("imu", _imu, ImuSample, lambda m: (m.accel, m.gyro), _imu_keys),
    "bumper": Profile("bumper", _bumper, BumperState, lambda m: (m.seq, m.mask), _bumper_keys),
    "gnss": Profile("gnss", _gnss, GnssFix, lambda m: m.t_device, _gnss_keys),
}


def _session(profile: Profile, faults: list[Fault], seconds: float = 0.5, maxsize: int = 4096, with_all: bool = False):
    schedule = FaultSchedule(faults, seed=7)
    with PtyDevice() as dev:
        driver, emu = profile.make(dev, schedule, maxsize=maxsize)
        msgs = run_session(driver, emu, seconds)
    data = [m for m in msgs if isinstance(m, profile.msg_type)]
    # link changes while the device was running (after it stops for good the driver goes stale)
    status = [m for m in msgs if isinstance(m, DeviceStatus) and m.t_host <= emu.stopped_at]
    assert driver.last_error is None and not driver.running
    assert driver.framer.buffered <= driver.config.max_line_bytes
    sent = profile.keys_sent(emu)
    got = [profile.key_of_msg(m) for m in data]
    assert set(got) <= set(sent), "delivered a message the device never sent intact"
    if with_all:
        return driver, emu, schedule, data, status, got, sent, msgs
    return driver, emu, schedule, data, status, got, sent


# which counter must equal the number of injections, for the faults that lose nothing else
EXACT = {
    FaultKind.GARBAGE: "resyncs",
    FaultKind.BAD_CHECKSUM: "checksum_errors",
    FaultKind.TRUNCATE: "resyncs",
    FaultKind.LONG_LINE: "resyncs",
    FaultKind.OUT_OF_RANGE: "out_of_range",
}
LINE_FAULTS = [
    Fault(FaultKind.GARBAGE, 0.1, 0.25, every=2, count=25),
    Fault(FaultKind.BAD_CHECKSUM, 0.1, 0.25, every=3),
    Fault(FaultKind.TRUNCATE, 0.1, 0.25, every=4),
    Fault(FaultKind.LONG_LINE, 0.1, 0.25, every=5, count=400),
    Fault(FaultKind.OUT_OF_RANGE, 0.1, 0.25, every=3),
]


@pytest.mark.parametrize("fault", LINE_FAULTS, ids=lambda f: f.kind.value)
@pytest.mark.parametrize("name", PROFILES)
def test_line_faults_are_counted_exactly_and_every_intact_message_arrives(name, fault):
    driver, emu, schedule, data, status, got, sent = _session(PROFILES[name], [fault])
    injected = schedule.injected[fault.kind.value]
    assert injected >= 2
    assert driver.stats.snapshot()[EXACT[fault.kind]] == injected
    assert got == sent  # everything intact arrived, in order
    states = [s.state for s in status]
    assert states[0] is LinkState.OK and LinkState.DISCONNECTED not in states and driver.stats.reconnects == 0


@pytest.mark.parametrize("name", PROFILES)
def test_burst_loses_nothing(name):
    driver, emu, schedule, data, status, got, sent = _session(PROFILES[name], [Fault(FaultKind.BURST, 0.2, count=60)])
    assert schedule.injected["burst"] == 1
    assert got == sent and emu.lines_sent >= 60
    snap = driver.stats.snapshot()
    assert snap["checksum_errors"] == snap["resyncs"] == snap["drops"] == 0


@pytest.mark.parametrize("name", PROFILES)
def test_stall_goes_stale_and_recovers_without_a_reconnect(name):
    driver, emu, schedule, data, status, got, sent, msgs = _session(
        PROFILES[name], [Fault(FaultKind.STALL, 0.15, 0.45)], seconds=0.8, with_all=True
    )
    assert [s.state for s in status] == [LinkState.OK, LinkState.STALE, LinkState.OK]
    # (one more STALE may follow once the emulator has stopped for good)
    all_stale = [m for m in msgs if isinstance(m, DeviceStatus) and m.state is LinkState.STALE]
    assert driver.stats.stale_events == len(all_stale) and driver.stats.reconnects == 0
    assert got == sent
    stale, back = status[1].t_host, status[2].t_host
    assert any(m.t_host >= back for m in data)  # data flows again after the stall
    assert not any(stale < m.t_host < back for m in data)  # and nothing was made up during it


@pytest.mark.parametrize("name", PROFILES)
def test_vanish_and_return_reconnects_to_the_same_path(name):
    driver, emu, schedule, data, status, got, sent = _session(
        PROFILES[name], [Fault(FaultKind.VANISH, 0.15, 0.3)], seconds=0.9
    )
    states = [s.state for s in status]
    assert states.count(LinkState.DISCONNECTED) == 1 and states.count(LinkState.RECONNECTED) == 1
    assert states.index(LinkState.DISCONNECTED) < states.index(LinkState.RECONNECTED)
    assert driver.stats.reconnects == 1
    (_, vanished_at), (_, returned_at) = emu.events
    disc = next(s for s in status if s.state is LinkState.DISCONNECTED)
    reco = next(s for s in status if s.state is LinkState.RECONNECTED)
    assert disc.t_host >= vanished_at
    # reconnects only once the device is back, and within the backoff cap (0.2 s) plus slack
    assert returned_at <= reco.t_host < returned_at + 2.0
    after = [m for m in data if m.t_host > reco.t_host]
    assert len(after) >= 3
    # before the vanish everything arrived; lines written while nobody listened are lost, not invented
    assert got[: len(got) - len(after)] == sent[: len(got) - len(after)]


@pytest.mark.parametrize("name", PROFILES)
def test_flood_keeps_memory_bounded_and_the_newest_messages(name):
    driver, emu, schedule, data, status, got, sent, msgs = _session(
        PROFILES[name], [Fault(FaultKind.FLOOD, 0.1, 0.25, count=20)], seconds=0.45, maxsize=64, with_all=True
    )
    assert len(data) == 64  # the queue held exactly maxsize data messages, the rest was dropped
    assert status and status[-1].state is LinkState.OK  # statuses are never evicted by data
    assert driver.stats.messages > 64
    assert driver.stats.drops >= driver.stats.messages - 64
    assert got[-1] == sent[-1]  # drop-oldest: the newest survive


def test_emulator_as_a_separate_process_with_a_vanish(tmp_path, reap):
    link = tmp_path / "imu"
    proc = reap(spawn_emulator("vn100", link, "--rate", "200", "--duration", "1.2", "--fault", "vanish:0.3:0.3"))
    try:
        driver = VectorNavDriver(VectorNavConfig(port=str(link), **FAST))
        with driver:
            time.sleep(1.0)
        msgs = driver.sink.drain()
    finally:
        proc.terminate()
        proc.wait(5)
    states = [m.state for m in msgs if isinstance(m, DeviceStatus)]
    assert LinkState.DISCONNECTED in states and LinkState.RECONNECTED in states
    assert driver.stats.reconnects == 1 and driver.stats.messages > 50
    assert driver.stats.checksum_errors == 0


def test_missing_port_reports_disconnected_and_connects_when_it_appears():
    with tempfile.TemporaryDirectory() as tmp:
        link = os.path.join(tmp, "later")
        driver = VectorNavDriver(VectorNavConfig(port=link, **FAST))
        with driver:
            time.sleep(0.2)
            assert not driver.connected.is_set() and driver.running
            with PtyDevice(link) as dev, ImuEmulator(dev, rate_hz=200):
                assert driver.connected.wait(2.0)
                time.sleep(0.2)
        msgs = driver.sink.drain()
    states = [m.state for m in msgs if isinstance(m, DeviceStatus)]
    assert states[:2] == [LinkState.DISCONNECTED, LinkState.STALE]
    assert LinkState.RECONNECTED in states and driver.stats.messages > 10


def test_stop_is_prompt_and_clean_even_while_disconnected():
    driver = BumperDriver(BumperConfig(port="/nonexistent/tty", **FAST)).start()
    time.sleep(0.1)
    driver.stop(timeout=2.0)
    assert not driver.running and driver.last_error is None


# ---- the fault schedule and the scripted signals themselves --------------------------------
def test_fault_schedule_fires_every_nth_message_in_its_window_and_one_shots_once():
    from hil_mocks.faults import parse_fault

    sched = FaultSchedule(
        [parse_fault("bad_checksum:1.0:1.0:3"), parse_fault("burst:0.5::1:9"), parse_fault("stall:2:0.5")]
    )
    fired = {t: [f.kind.value for f in sched.fire(t)] for t in (0.0, 0.6, 0.7, 1.0, 1.1, 1.2, 1.3, 2.0)}
    assert fired == {
        0.0: [],
        0.6: ["burst"],
        0.7: [],
        1.0: ["bad_checksum"],
        1.1: [],
        1.2: [],
        1.3: ["bad_checksum"],
        2.0: [],
    }
    assert sched.injected == {"bad_checksum": 2, "burst": 1}
    assert sched.active(FaultKind.STALL, 2.2) is not None and sched.active(FaultKind.STALL, 2.5) is None
    assert sched.fire(2.2) == []  # a state fault never fires as an event


@pytest.mark.parametrize("spec", ["nope:1", "vanish:1", "vanish", "garbage:a", "garbage:1:1:0"])
def test_bad_fault_specs_are_refused(spec):
    from hil_mocks.faults import parse_fault

    with pytest.raises(ValueError):
        parse_fault(spec)


def test_signals():
    assert signals.ramp(1.0, 2.0, t0=1.0, hi=4.0)(0.5) == 1.0
    assert signals.ramp(1.0, 2.0, t0=1.0, hi=4.0)(2.0) == 3.0
    assert signals.ramp(1.0, 2.0, t0=1.0, hi=4.0)(9.0) == 4.0
    pw = signals.piecewise([(0.0, 0), (1.0, signals.ramp(0.0, 1.0, t0=1.0)), (2.0, 5)])
    assert (pw(-1.0), pw(1.5), pw(3.0)) == (0, 0.5, 5)
    rec = signals.recorded([0.0, 1.0, 2.0], [0.0, 10.0, 0.0])
    assert (rec(0.5), rec(5.0)) == (5.0, 0.0)
    assert signals.recorded([0.0, 1.0, 2.0], [0.0, 10.0, 0.0], loop=True)(2.5) == 5.0
    assert signals.recorded([0.0, 1.0], [3.0, 7.0], interpolate=False)(0.9) == 3.0
    assert signals.vector(1, signals.step(1.0, 0.0, 2.0))(1.0) == (1.0, 2.0)
    with pytest.raises(ValueError):
        signals.recorded([0.0, 0.0], [1.0, 2.0])
    with pytest.raises(ValueError):
        signals.piecewise([(1.0, 0), (0.0, 1)])
