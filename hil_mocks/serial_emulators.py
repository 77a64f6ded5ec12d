"""Bumper, VectorNav VN-100, NMEA GNSS and WitMotion IMU emulators writing to a pseudo-terminal.

Each emulator runs a thread that, at its tick rate, builds the lines the real device would send
(with the drivers' own protocol encoders, or ``pynmeagps`` for NMEA), passes them through a
:class:`~hil_mocks.faults.FaultSchedule` and writes them to a :class:`~hil_mocks.pty_device.PtyDevice`.
It remembers what it sent intact (:attr:`SerialEmulator.sent_good`, the checked payloads) so a
test can verify that a driver delivered nothing it was not sent, and counts injected faults.

In-process::

    with PtyDevice() as dev, ImuEmulator(dev, rate_hz=200) as emu:
        driver = VectorNavDriver(VectorNavConfig(port=dev.path)) ...

As a separate process (it prints ``ready <path>`` once the port exists, then runs until
SIGTERM / SIGINT or ``--duration``)::

    python -m hil_mocks.serial_emulators vn100 --link /tmp/imu --rate 200 --fault vanish:2:0.5
"""
from __future__ import annotations

import argparse
import datetime as dt
import select
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pynmeagps import GET, NMEAMessage

from drivers.bumper import encode_bumper
from drivers.vectornav import G, encode_vnimu, encode_vnymr
from drivers.witmotion import encode_wit_sample
from hil_mocks import signals
from hil_mocks.faults import (
    FaultKind,
    FaultSchedule,
    corrupt_checksum,
    garbage_bytes,
    parse_fault,
    truncate_line,
)
from hil_mocks.pty_device import PtyDevice
from hil_mocks.stop_flag import StopFlag, stop_on_signals

__all__ = [
    "BumperEmulator",
    "GnssEmulator",
    "ImuEmulator",
    "SerialEmulator",
    "WitMotionEmulator",
    "main",
    "run_session",
    "spawn_emulator",
]

Clock = Callable[[], float]
VecSignal = Callable[[float], Sequence[float]]


class SerialEmulator:
    """A device thread: every tick, ``_messages_due`` lines built by ``_make_line``, faults applied.

    Subclasses implement ``_messages_due(t)`` (how many messages to send at emulator time ``t``)
    and ``_make_line(t, out_of_range, counter_jump)`` (one complete line, ``\\r\\n`` included).
    """

    def __init__(
        self, device: PtyDevice, rate_hz: float, faults: FaultSchedule | None = None, clock: Clock = time.monotonic
    ) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
        self.device = device
        self.rate_hz = float(rate_hz)
        self.faults = faults if faults is not None else FaultSchedule()
        self.clock = clock
        self.sent_good: list[bytes] = []  # checked payloads of lines sent intact
        self.write_times: list[float] = []  # host clock right after each intact line was written
        self.lines_sent = 0
        self.events: list[tuple[str, float]] = []  # ("vanished" | "returned", host clock)
        self.stopped_at: float | None = None
        self._stop = StopFlag()  # a signal handler may set it (request_stop): it takes no lock
        self._thread: threading.Thread | None = None
        self._t0 = 0.0

    # lifecycle -----------------------------------------------------------------------------
    def start(self) -> SerialEmulator:
        self._t0 = self.clock()
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name=f"emu-{type(self).__name__}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.stopped_at = self.clock()

    def __enter__(self) -> SerialEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def elapsed(self) -> float:
        return self.clock() - self._t0

    def run_for(self, seconds: float) -> None:
        """Run in the calling thread for ``seconds`` or until :meth:`request_stop`."""
        self._t0 = self.clock()
        self._loop(until=self._t0 + seconds)

    def request_stop(self) -> None:
        """Ask the loop to end (safe from a signal handler or another thread)."""
        self._stop.set()

    @property
    def stop_flag(self) -> StopFlag:
        """What :meth:`request_stop` sets, for :func:`~hil_mocks.stop_flag.stop_on_signals`."""
        return self._stop

    # subclass hooks -------------------------------------------------------------------------
    def _messages_due(self, t: float) -> int:
        return 1

    def _make_line(self, t: float, out_of_range: bool, counter_jump: int) -> bytes:
        raise NotImplementedError

    # how faults change a message on this protocol (NMEA-style lines by default)
    _survives_long_line = False  # glued to the babble, a line is over-long and dropped

    def _corrupt(self, line: bytes) -> bytes:
        return corrupt_checksum(line)

    def _truncate(self, line: bytes) -> bytes:
        return truncate_line(line, self.faults.rng)

    def _garbage(self, n: int) -> bytes:
        return garbage_bytes(self.faults.rng, n)

    def _payload(self, line: bytes) -> bytes:
        """What to remember of an intact message: the checked payload between ``$`` and ``*``."""
        return line[line.rfind(b"$") + 1 : line.rfind(b"*")]

    # the loop ---------------------------------------------------------------------------------
    def _loop(self, until: float | None = None) -> None:
        period = 1.0 / self.rate_hz
        next_tick = self.clock()
        vanished = False
        while not self._stop.is_set() and (until is None or self.clock() < until):
            now = self.clock()
            t = now - self._t0
            gone = self.faults.active(FaultKind.VANISH, t) is not None
            if gone and not vanished:
                self.faults.note(FaultKind.VANISH)
                self.events.append(("vanished", self.clock()))  # stamped before, so a driver never sees it earlier
                self.device.vanish()
            elif vanished and not gone:
                self.events.append(("returned", self.clock()))
                self.device.come_back()
            vanished = gone
            flood = self.faults.active(FaultKind.FLOOD, t)
            if not gone and self.faults.active(FaultKind.STALL, t) is None:
                n = self._messages_due(t)
                if flood is not None:
                    n = max(n, 1) * flood.count
                for _ in range(n):
                    self._send_one(t)
            if flood is not None:
                next_tick = self.clock()
                continue
            next_tick += period
            delay = next_tick - self.clock()
            if delay > 0:
                self._stop.wait(delay)
            elif delay < -10 * period:
                next_tick = self.clock()  # fell far behind (stalled host): do not catch up in a burst

    def _send_one(self, t: float) -> None:
        fired = self.faults.fire(t)
        kinds = {f.kind: f for f in fired}
        burst = kinds.get(FaultKind.BURST)
        for _ in range(1 + (burst.count if burst is not None else 0)):
            jump = kinds[FaultKind.COUNTER_JUMP].count if FaultKind.COUNTER_JUMP in kinds else 0
            oor = FaultKind.OUT_OF_RANGE in kinds
            line = self._make_line(t, oor, jump)
            intact = not oor
            if FaultKind.BAD_CHECKSUM in kinds:
                line, intact = self._corrupt(line), False
            if FaultKind.TRUNCATE in kinds:
                line, intact = self._truncate(line), False
            if FaultKind.GARBAGE in kinds:
                line = self._garbage(kinds[FaultKind.GARBAGE].count) + line
            if FaultKind.LONG_LINE in kinds:
                line = self._garbage(kinds[FaultKind.LONG_LINE].count) + line
                intact = self._survives_long_line
            written = self.device.write(line)
            self.lines_sent += 1
            if intact and written == len(line):
                self.sent_good.append(self._payload(line))
                self.write_times.append(self.clock())
            # burst/jump apply to the first message only
            kinds.pop(FaultKind.COUNTER_JUMP, None)


class BumperEmulator(SerialEmulator):
    """A bumper controller: a line on every change of ``mask(t)`` and a heartbeat at ``heartbeat_hz``.

    ``rate_hz`` is how often the switches are polled (so changes go out within 1/rate_hz).
    ``OUT_OF_RANGE`` sets bit 15 (beyond the driver's default 8 switches); ``COUNTER_JUMP``
    skips sequence numbers.
    """

    def __init__(
        self,
        device: PtyDevice,
        mask: Callable[[float], float] = signals.constant(0),
        heartbeat_hz: float = 20.0,
        rate_hz: float = 200.0,
        faults: FaultSchedule | None = None,
        seq0: int = 0,
        ms0: int = 1000,
        clock: Clock = time.monotonic,
    ) -> None:
        if heartbeat_hz < 10:
            raise ValueError(f"heartbeat_hz must be >= 10 (the protocol's minimum), got {heartbeat_hz!r}")
        super().__init__(device, max(rate_hz, heartbeat_hz), faults, clock)
        self.mask = mask
        self.heartbeat_period = 1.0 / heartbeat_hz
        self.seq = seq0
        self.ms0 = ms0
        self._last_mask: int | None = None
        self._next_heartbeat = 0.0

    def _messages_due(self, t: float) -> int:
        due = int(self.mask(t)) != self._last_mask
        if t >= self._next_heartbeat:
            due = True
            # on a fixed schedule (not "period after the last line"), so polling jitter does not
            # stretch every period; after a long gap (stall) start afresh
            self._next_heartbeat += self.heartbeat_period
            if self._next_heartbeat <= t:
                self._next_heartbeat = t + self.heartbeat_period
        return 1 if due else 0

    def _make_line(self, t: float, out_of_range: bool, counter_jump: int) -> bytes:
        m = int(self.mask(t))
        self._last_mask = m
        self.seq = (self.seq + counter_jump) % 65536
        line = encode_bumper(self.seq, m | (0x8000 if out_of_range else 0), self.ms0 + int(t * 1000))
        self.seq = (self.seq + 1) % 65536
        return line


class ImuEmulator(SerialEmulator):
    """A VN-100 sending ``$VNYMR`` (default) or ``$VNIMU`` at ``rate_hz``.

    Signals are in the device's own axes (x forward, y right, z down): a level device at rest
    reads accel ``(0, 0, -g)``. ``OUT_OF_RANGE`` sends an acceleration of 20 g on x.
    """

    def __init__(
        self,
        device: PtyDevice,
        rate_hz: float = 200.0,
        output: str = "VNYMR",
        accel: VecSignal = signals.vector(0.0, 0.0, -G),
        gyro: VecSignal = signals.vector(0.0, 0.0, 0.0),
        mag: VecSignal = signals.vector(0.2, 0.0, 0.45),
        ypr: VecSignal = signals.vector(0.0, 0.0, 0.0),
        temp_c: Callable[[float], float] = signals.constant(25.0),
        pressure_kpa: Callable[[float], float] = signals.constant(101.3),
        faults: FaultSchedule | None = None,
        clock: Clock = time.monotonic,
    ) -> None:
        if output not in ("VNYMR", "VNIMU"):
            raise ValueError(f"output must be 'VNYMR' or 'VNIMU', got {output!r}")
        super().__init__(device, rate_hz, faults, clock)
        self.output = output
        self.accel, self.gyro, self.mag, self.ypr = accel, gyro, mag, ypr
        self.temp_c, self.pressure_kpa = temp_c, pressure_kpa

    def _make_line(self, t: float, out_of_range: bool, counter_jump: int) -> bytes:
        accel = list(self.accel(t))
        if out_of_range:
            accel[0] = 20 * G
        if self.output == "VNYMR":
            return encode_vnymr(self.ypr(t), self.mag(t), accel, self.gyro(t))
        return encode_vnimu(self.mag(t), accel, self.gyro(t), self.temp_c(t), self.pressure_kpa(t))


class GnssEmulator(SerialEmulator):
    """An NMEA receiver: per epoch (``rate_hz``) an RMC, a VTG and a GGA, built with ``pynmeagps``.

    ``lat``/``lon`` in degrees, ``speed_mps``, ``course_deg``; ``quality`` 0 sends a no-fix epoch
    (RMC status V, GGA quality 0, empty position). ``OUT_OF_RANGE`` sends a latitude of 95 degrees
    (RMC, GGA) or a speed of 2000 knots (VTG).
    """

    def __init__(
        self,
        device: PtyDevice,
        rate_hz: float = 10.0,
        lat: Callable[[float], float] = signals.constant(47.3977),
        lon: Callable[[float], float] = signals.constant(8.5456),
        alt: Callable[[float], float] = signals.constant(408.0),
        speed_mps: Callable[[float], float] = signals.constant(1.5),
        course_deg: Callable[[float], float] = signals.constant(90.0),
        quality: Callable[[float], float] = signals.constant(1),
        num_sats: int = 9,
        hdop: float = 0.9,
        start_utc: dt.datetime = dt.datetime(2026, 12, 13, 12, 0, 0, tzinfo=dt.UTC),
        faults: FaultSchedule | None = None,
        clock: Clock = time.monotonic,
    ) -> None:
        super().__init__(device, rate_hz, faults, clock)
        self.lat, self.lon, self.alt = lat, lon, alt
        self.speed_mps, self.course_deg, self.quality = speed_mps, course_deg, quality
        self.num_sats, self.hdop, self.start_utc = num_sats, hdop, start_utc
        self._n = 0
        self._epoch_t = 0.0

    def _messages_due(self, t: float) -> int:
        return 3

    def _make_line(self, t: float, out_of_range: bool, counter_jump: int) -> bytes:
        kind = ("RMC", "VTG", "GGA")[self._n % 3]
        self._n += 1
        if kind == "RMC":
            # A new epoch: solution time in hundredths of a second, as receivers print it, and
            # always later than the previous epoch (a burst or flood is a backlog of epochs).
            self._epoch_t = max(round(t * 100) / 100, self._epoch_t + 0.01 if self._n > 1 else 0.0)
        when = self.start_utc + dt.timedelta(seconds=self._epoch_t)
        q = int(self.quality(t))
        lat = 95.0 if out_of_range else float(self.lat(t))
        lon = float(self.lon(t))
        pos = (
            dict(lat=lat, NS="N" if lat >= 0 else "S", lon=lon, EW="E" if lon >= 0 else "W")
            if q > 0
            else dict(lat="", NS="", lon="", EW="")
        )
        knots = float(self.speed_mps(t)) / (1852.0 / 3600.0)
        if out_of_range and kind == "VTG":
            knots = 2000.0  # VTG has no position: make its speed implausible instead
        if kind == "RMC":
            msg = NMEAMessage(
                "GP", "RMC", GET, time=when.time(), status="A" if q > 0 else "V", **pos, spd=round(knots, 3),
                cog=round(float(self.course_deg(t)), 2), date=when.date(), posMode="A" if q > 0 else "N",
            )
        elif kind == "VTG":
            msg = NMEAMessage(
                "GP", "VTG", GET, cogt=round(float(self.course_deg(t)), 2), cogtUnit="T", cogmUnit="M",
                sogn=round(knots, 3), sognUnit="N", sogk=round(knots * 1.852, 3), sogkUnit="K",
                posMode="A" if q > 0 else "N",
            )
        else:
            msg = NMEAMessage(
                "GP", "GGA", GET, time=when.time(), **pos, quality=q, numSV=self.num_sats if q > 0 else 0,
                HDOP=self.hdop if q > 0 else 99.99, alt=round(float(self.alt(t)), 1) if q > 0 else "",
                altUnit="M", sep=48.0, sepUnit="M",
            )
        return msg.serialize()


class WitMotionEmulator(SerialEmulator):
    """A WitMotion IMU sending 0x51 / 0x52 / 0x53 frames per sample at ``rate_hz``.

    Signals in the sensor's axes (z up: at rest ``accel = (0, 0, +g)``). Faults act on the
    33-byte sample: ``BAD_CHECKSUM`` breaks the acceleration frame's checksum, ``TRUNCATE`` cuts
    the sample short, ``GARBAGE`` / ``LONG_LINE`` put random bytes (never ``0x55``) before it.
    ``OUT_OF_RANGE`` has no meaning here: the int16 encoding saturates at full scale.
    """

    _survives_long_line = True  # binary framing has no line cap: the frames after the babble survive

    def __init__(
        self,
        device: PtyDevice,
        rate_hz: float = 100.0,
        accel: VecSignal = signals.vector(0.0, 0.0, G),
        gyro: VecSignal = signals.vector(0.0, 0.0, 0.0),
        rpy: VecSignal = signals.vector(0.0, 0.0, 0.0),
        temp_c: Callable[[float], float] = signals.constant(25.0),
        faults: FaultSchedule | None = None,
        clock: Clock = time.monotonic,
    ) -> None:
        super().__init__(device, rate_hz, faults, clock)
        self.accel, self.gyro, self.rpy, self.temp_c = accel, gyro, rpy, temp_c

    def _make_line(self, t: float, out_of_range: bool, counter_jump: int) -> bytes:
        return encode_wit_sample(self.accel(t), self.gyro(t), self.rpy(t), self.temp_c(t))

    def _corrupt(self, line: bytes) -> bytes:
        return line[:10] + bytes(((line[10] + 0x5A) & 0xFF,)) + line[11:]

    def _truncate(self, line: bytes) -> bytes:
        return line[: int(self.faults.rng.integers(1, 11))]  # inside the first frame

    def _garbage(self, n: int) -> bytes:
        return garbage_bytes(self.faults.rng, n).replace(b"\x55", b"\x54")

    def _payload(self, line: bytes) -> bytes:
        return line


# ---- command line ---------------------------------------------------------------------------

EMULATORS = ("bumper", "vn100", "gnss", "witmotion")


def build_emulator(
    kind: str, device: PtyDevice, rate_hz: float | None, faults: FaultSchedule, output: str = "VNYMR"
) -> SerialEmulator:
    if kind == "bumper":
        # a press every second for 0.3 s, so the line carries changes as well as heartbeats
        mask = signals.recorded([0.0, 0.5, 0.8], [0, 1, 0], interpolate=False, loop=True)
        return BumperEmulator(device, mask=lambda t: int(mask(t % 1.0)), heartbeat_hz=rate_hz or 20.0, faults=faults)
    if kind == "vn100":
        return ImuEmulator(device, rate_hz=rate_hz or 200.0, output=output,
                           gyro=signals.vector(0.0, 0.0, signals.sine(0.5, 0.5)), faults=faults)
    if kind == "gnss":
        return GnssEmulator(device, rate_hz=rate_hz or 10.0, faults=faults)
    if kind == "witmotion":
        return WitMotionEmulator(device, rate_hz=rate_hz or 100.0, faults=faults)
    raise ValueError(f"unknown emulator {kind!r}; choose from {EMULATORS}")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil_mocks.serial_emulators", description=__doc__.split("\n")[0])
    ap.add_argument("kind", choices=EMULATORS)
    ap.add_argument("--link", required=True, help="stable path to publish the pty under (a symlink)")
    ap.add_argument("--rate", type=float, default=None, help="messages (bumper: heartbeats, gnss: epochs) per second")
    ap.add_argument("--duration", type=float, default=None, help="seconds to run (default: until SIGTERM/SIGINT)")
    ap.add_argument("--output", default="VNYMR", choices=("VNYMR", "VNIMU"), help="vn100 sentence")
    ap.add_argument("--fault", action="append", default=[], metavar="KIND:START[:DUR[:EVERY[:COUNT]]]")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        faults = FaultSchedule([parse_fault(s) for s in args.fault], seed=args.seed)
    except ValueError as exc:
        ap.error(str(exc))
    with PtyDevice(args.link) as dev:
        emu = build_emulator(args.kind, dev, args.rate, faults, args.output)
        stop_on_signals(emu.stop_flag)
        print(f"ready {dev.path}", flush=True)
        emu.run_for(args.duration if args.duration is not None else float("inf"))
        print(f"sent {emu.lines_sent} lines, injected {dict(faults.injected)}", flush=True)
    return 0


def spawn_emulator(kind: str, link: str | Path, *args: str, timeout_s: float = 10.0) -> subprocess.Popen[str]:
    """Start ``python -m hil_mocks.serial_emulators kind --link link *args`` and wait until ready."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil_mocks.serial_emulators", kind, "--link", str(link), *args],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    line = proc.stdout.readline() if ready else ""
    if not line.startswith("ready"):
        proc.kill()
        raise RuntimeError(f"emulator {kind} did not start: {line!r}")
    return proc


def run_session(
    driver: Any, emulator: SerialEmulator, seconds: float, quiet_s: float = 0.1, settle_s: float = 2.0
) -> list[Any]:
    """Start ``driver``, then ``emulator`` once the driver has the port open; after ``seconds``
    stop the emulator, let the driver finish what is on the wire (its counters unchanged for
    ``quiet_s``, at most ``settle_s``), stop it, and return the messages it queued.

    ``driver`` is a :class:`~drivers.serial_port.SerialLineDriver` without a callback.
    """
    with driver:
        if not driver.connected.wait(5.0):
            raise RuntimeError(f"driver {driver.name} did not open {driver.config.port}")
        with emulator:
            time.sleep(seconds)
        deadline = time.monotonic() + settle_s
        last, last_change = driver.stats.snapshot(), time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - last_change < quiet_s:
            time.sleep(0.02)
            snap = driver.stats.snapshot()
            if snap != last:
                last, last_change = snap, time.monotonic()
    return driver.sink.drain()


if __name__ == "__main__":
    sys.exit(main())
