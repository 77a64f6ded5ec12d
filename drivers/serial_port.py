"""Serial drivers over pyserial: port handling and reconnects, line framing, NMEA-style checksums.

:class:`SerialLineDriver` opens the port named in its :class:`SerialConfig` with pyserial, reads
whatever is waiting (``in_waiting`` / ``read(n)`` with a timeout) and splits lines itself with a
:class:`LineFramer`: pyserial's ``readline()`` reads one byte per system call (about 1,000 to
4,000 lines/s on these machines), far too slow for a flood. A line longer than ``max_line_bytes`` is dropped and
counted as a resync, so a device spewing bytes without newlines cannot grow memory.

Ports are opened with ``exclusive=True``: a second reader of the same port would get every other
chunk of the stream, so it is refused; :meth:`SerialDriver.probe` raises
:class:`~drivers.errors.DeviceOpenError` naming the reason and the fix (in use, no such device and
the ``/dev/serial/by-id`` entries that exist, permission denied).

When the port vanishes (``SerialException`` / ``OSError``: an unplugged USB adapter, a closed
pseudo-terminal) the driver emits ``DeviceStatus(DISCONNECTED)``, retries the *same configured
path* with :class:`~drivers.base.Backoff`, and emits ``DeviceStatus(RECONNECTED)`` when it opens
again. :class:`SerialDriver` does the port handling for any framing (the WitMotion binary driver
uses it); :class:`SerialLineDriver` adds line framing, and its subclasses only implement
:meth:`SerialLineDriver._handle_line`.

:func:`nmea_payload` checks the ``$...*hh`` framing and 8-bit XOR checksum shared by NMEA 0183,
the VectorNav ASCII protocol and this project's bumper protocol; a payload with a byte outside
printable ASCII is then refused too (``non_ascii``): the XOR cannot see a NUL byte.
"""
from __future__ import annotations

import abc
import re
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Unpack

import serial

from drivers.base import Backoff, Driver, DriverOptions
from drivers.errors import DeviceOpenError, serial_open_error
from drivers.messages import LinkState
from drivers.settings import check_settings

__all__ = [
    "ChecksumError",
    "FrameError",
    "LineFramer",
    "SerialConfig",
    "SerialDriver",
    "SerialLineDriver",
    "nmea_payload",
    "nmea_sentence",
    "xor_checksum",
]


# --------------------------------------------------------------------------------------------
# framing and checksums (pure functions: no I/O, fuzzed in tests/test_drivers_fuzz.py)


class FrameError(ValueError):
    """A line that is not a well-formed ``$...*hh`` sentence (counted as a parse error)."""

    counter = "parse_errors"


class ChecksumError(FrameError):
    """A sentence whose checksum is missing, not hex, or wrong (counted as a checksum error)."""

    counter = "checksum_errors"


def xor_checksum(payload: bytes) -> int:
    """8-bit XOR of every byte of ``payload`` (the text between ``$`` and ``*``)."""
    c = 0
    for b in payload:
        c ^= b
    return c


def nmea_sentence(payload: str) -> bytes:
    """Frame ``payload`` as ``$payload*HH\\r\\n`` (what a device sends)."""
    raw = payload.encode("ascii")
    return b"$" + raw + b"*%02X\r\n" % xor_checksum(raw)


_HEX = frozenset(b"0123456789abcdefABCDEF")
_PRINTABLE = re.compile(rb"[\x20-\x7e]*")  # NMEA 0183 sentences are printable ASCII only


def nmea_payload(line: bytes) -> bytes:
    """The checked payload of one sentence ``$payload*hh`` (no line ending).

    Raises :class:`ChecksumError` when the two hex digits after ``*`` are missing, not hex or do
    not match the XOR of the payload (VectorNav's ``*XX`` "checksum not checked" is refused too),
    and :class:`FrameError` when the line does not start with ``$``, has no ``*``, or has bytes
    after the checksum.
    """
    if not line.startswith(b"$"):
        raise FrameError("sentence does not start with '$'")
    star = line.rfind(b"*")
    if star < 0:
        raise FrameError("sentence has no '*' before its checksum")
    payload = line[1:star]
    digits = line[star + 1 :]
    if len(digits) != 2 or not _HEX.issuperset(digits):
        raise ChecksumError(f"checksum field {digits[:8]!r} is not two hex digits")
    if int(digits, 16) != xor_checksum(payload):
        raise ChecksumError(f"checksum {digits.decode()} != computed {xor_checksum(payload):02X}")
    return payload


class LineFramer:
    """Split a byte stream into lines, with a hard cap on line length.

    ``feed(data)`` returns the complete lines in ``data`` (plus what was buffered), without their
    ``\\n`` / ``\\r\\n`` endings; empty lines are skipped. A line that grows past ``max_line_bytes``
    is discarded up to its newline and counted once in :attr:`resyncs`, so the buffer never holds
    more than ``max_line_bytes`` bytes.
    """

    def __init__(self, max_line_bytes: int = 256) -> None:
        if isinstance(max_line_bytes, bool) or not isinstance(max_line_bytes, int) or max_line_bytes < 8:
            raise ValueError(f"max_line_bytes must be an int >= 8, got {max_line_bytes!r}")
        self.max_line_bytes = max_line_bytes
        self.resyncs = 0
        self._buf = b""
        self._discarding = False  # inside an over-long line: drop until the next newline

    @property
    def buffered(self) -> int:
        return len(self._buf)

    def reset(self) -> None:
        """Forget a partial line (after a reconnect the stream restarts)."""
        self._buf = b""
        self._discarding = False

    def feed(self, data: bytes) -> list[bytes]:
        parts = (self._buf + data).split(b"\n")
        tail = parts.pop()
        lines: list[bytes] = []
        for part in parts:
            if self._discarding:
                self._discarding = False  # this newline ends the over-long line
                continue
            if len(part) > self.max_line_bytes:
                self.resyncs += 1
                continue
            if part.endswith(b"\r"):
                part = part[:-1]
            if part:
                lines.append(part)
        if self._discarding:
            tail = b""
        elif len(tail) > self.max_line_bytes:
            self.resyncs += 1
            self._discarding = True
            tail = b""
        self._buf = tail
        return lines


# --------------------------------------------------------------------------------------------
# configuration


@dataclass(frozen=True)
class SerialConfig:
    """Where and how to open a serial device.

    ``port``: device path (``/dev/ttyUSB0``, a ``/dev/pts/N`` or a symlink to one), or any pyserial
    URL. ``read_timeout_s`` bounds each blocking read, hence how fast ``stop()`` and the stale
    check react. ``stale_timeout_s``: no valid message for this long -> ``DeviceStatus(STALE)``.
    ``reconnect_initial_s`` / ``reconnect_max_s``: the reconnect backoff.
    """

    # "range"/"unit" metadata: the physical limits (drivers.settings checks them)
    port: str = field(metadata={"doc": "device path, a /dev/serial/by-id link, or a pyserial URL"})
    baudrate: int = field(default=115200, metadata={"range": (300, 4_000_000), "unit": "baud"})
    read_timeout_s: float = field(default=0.02, metadata={"range": (0.001, 5.0), "unit": "s"})
    stale_timeout_s: float = field(default=0.5, metadata={"range": (0.005, 60.0), "unit": "s"})
    max_line_bytes: int = field(default=256, metadata={"range": (8, 65536), "unit": "bytes"})
    reconnect_initial_s: float = field(default=0.05, metadata={"range": (0.001, 60.0), "unit": "s"})
    reconnect_max_s: float = field(default=1.0, metadata={"range": (0.001, 600.0), "unit": "s"})

    def __post_init__(self) -> None:
        if not isinstance(self.port, str) or not self.port:
            raise ValueError(f"port must be a non-empty string, got {self.port!r}")
        check_settings(self)
        if self.reconnect_max_s < self.reconnect_initial_s:
            raise ValueError(
                f"reconnect_max_s ({self.reconnect_max_s}) must be >= reconnect_initial_s ({self.reconnect_initial_s})"
            )


# --------------------------------------------------------------------------------------------
# the driver


class SerialDriver(Driver):
    """Reader thread for a serial device: open, read what is waiting, reconnect; subclasses frame.

    Link states it emits (as ``DeviceStatus`` through the sink): ``DISCONNECTED`` once when the
    port cannot be opened or fails while reading, ``RECONNECTED`` when it opens again after that
    (counted in ``stats.reconnects``), and, through the watchdog, ``STALE`` / ``OK``.
    :attr:`connected` is set while the port is open.

    Subclasses implement :meth:`feed` (bytes -> validated messages), which also works on bytes
    from elsewhere (a raw capture, a test), and :meth:`_reset_stream` (forget a partial frame).
    """

    config_class = SerialConfig

    def __init__(self, config: SerialConfig, **options: Unpack[DriverOptions]) -> None:
        super().__init__(config, **options)
        self.config: SerialConfig = config
        self.connected = threading.Event()
        self.watchdog = self._make_watchdog(config.stale_timeout_s)

    @abc.abstractmethod
    def feed(self, data: bytes, t_host: float | None = None) -> None:
        """Frame, parse, validate and deliver ``data`` as if it had been read from the port."""

    @abc.abstractmethod
    def _reset_stream(self) -> None:
        """Forget a partial frame (the byte stream restarts after a reconnect)."""

    def _on_reconnect(self) -> None:
        """Hook: forget per-connection parser state (partial epochs, debounce candidates)."""

    def _poll(self, now: float) -> Sequence[Any]:
        """Hook, called after every read (data or timeout): messages that are due by time alone."""
        return ()

    def _open(self) -> serial.Serial:
        """Open the port exclusively (a second reader would get every other chunk of the stream);
        raise :class:`~drivers.errors.DeviceOpenError` saying why it cannot open."""
        cfg = self.config
        try:
            return serial.serial_for_url(cfg.port, baudrate=cfg.baudrate, timeout=cfg.read_timeout_s, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise serial_open_error(self.name, cfg.port, exc) from exc

    def probe(self) -> None:
        self._open().close()

    def _run(self, stop_event: threading.Event) -> None:
        cfg = self.config
        backoff = Backoff(cfg.reconnect_initial_s, 2.0, cfg.reconnect_max_s)
        self.watchdog.reset()
        disconnected = False  # a DISCONNECTED was emitted and no RECONNECTED yet
        while not stop_event.is_set():
            try:
                port = self._open()
            except DeviceOpenError as exc:
                if not disconnected:
                    self._emit_status(LinkState.DISCONNECTED, str(exc))
                    disconnected = True
                self._wait_checking(stop_event, backoff.next())
                continue
            if disconnected:
                self.stats.incr("reconnects")
                self._emit_status(LinkState.RECONNECTED, f"opened {cfg.port}")
                disconnected = False
            backoff.reset()
            self._reset_stream()
            self._on_reconnect()
            self.connected.set()
            try:
                self._read_until_error(port, stop_event)
            except (serial.SerialException, OSError) as exc:
                self._emit_status(LinkState.DISCONNECTED, f"{cfg.port}: {exc}")
                disconnected = True
            finally:
                self.connected.clear()
                try:
                    port.close()
                except (serial.SerialException, OSError):
                    pass

    def _wait_checking(self, stop_event: threading.Event, delay: float) -> None:
        """Sleep ``delay`` s before the next open attempt, still noticing staleness and stop."""
        deadline = self.clock() + delay
        while not stop_event.is_set():
            self.watchdog.check()
            remaining = deadline - self.clock()
            if remaining <= 0:
                return
            stop_event.wait(min(remaining, self.config.read_timeout_s))

    def _read_until_error(self, port: serial.Serial, stop_event: threading.Event) -> None:
        while not stop_event.is_set():
            # Block (up to read_timeout_s) for one byte when nothing is waiting, else take it all.
            data = port.read(max(1, port.in_waiting))
            now = self.clock()
            if data:
                self.feed(data, now)
            try:
                due = self._poll(now)
            except Exception:  # as in feed(): a parser bug is counted, never fatal
                self.stats.incr("parse_errors")
                due = ()
            for msg in due:
                self._publish(msg)
            self.watchdog.check(now, just_read=True)  # what the port held was just read


class SerialLineDriver(SerialDriver):
    """A :class:`SerialDriver` for devices that send text lines; subclasses parse one line at a time.

    Lines are split by a :class:`LineFramer` capped at ``config.max_line_bytes``.
    """

    # sentences with bytes outside printable ASCII (the XOR misses a NUL)
    counters: ClassVar[tuple[str, ...]] = ("non_ascii",)

    def __init__(self, config: SerialConfig, **options: Unpack[DriverOptions]) -> None:
        super().__init__(config, **options)
        self.framer = LineFramer(config.max_line_bytes)
        self._framer_resyncs = 0

    @abc.abstractmethod
    def _handle_line(self, line: bytes, t_host: float) -> Sequence[Any] | None:
        """Parse one line (no line ending). Return the messages to deliver (possibly none) when the
        line was valid, or ``None`` when it was not (after counting why in ``self.stats``).
        A valid line feeds the stale watchdog even if it yields no message."""

    def _reset_stream(self) -> None:
        self.framer.reset()

    def feed(self, data: bytes, t_host: float | None = None) -> None:
        """Frame, parse, validate and deliver ``data`` as if it had been read from the port."""
        now = self.clock() if t_host is None else t_host
        framer = self.framer
        for line in framer.feed(data):
            try:
                msgs = self._handle_line(line, now)
            except Exception:  # a parser bug must not end the reader: count it and go on
                self.stats.incr("parse_errors")
                continue
            if msgs is None:
                continue
            self.watchdog.feed(now)
            for msg in msgs:
                self._publish(msg)
        if framer.resyncs != self._framer_resyncs:
            self.stats.incr("resyncs", framer.resyncs - self._framer_resyncs)
            self._framer_resyncs = framer.resyncs

    # shared helper for NMEA-style subclasses ---------------------------------------------
    def _checked_payload(self, line: bytes) -> bytes | None:
        """``nmea_payload`` of the sentence in ``line``, counting failures; ``None`` if invalid.

        Bytes before the last ``$`` (garbage, or a truncated sentence the device never finished)
        are discarded and counted as a resync, so the sentence after them is still recovered.
        """
        start = line.rfind(b"$")
        if start < 0:
            self.stats.incr("resyncs")
            return None
        if start > 0:
            self.stats.incr("resyncs")
            line = line[start:]
        try:
            payload = nmea_payload(line)
        except FrameError as exc:
            self.stats.incr(exc.counter)
            return None
        if not _PRINTABLE.fullmatch(payload):
            self.stats.incr("non_ascii")
            return None
        return payload
