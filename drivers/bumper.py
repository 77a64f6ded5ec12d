"""Bumper switches over serial: a small NMEA-style line protocol, and its debounced driver.

No standard exists for a bumper microcontroller, so this project defines one (docs/drivers-serial.md)::

    $BMP,<seq>,<mask>,<ms>*HH\\r\\n

- ``seq``: decimal message counter 0..65535, +1 per message, wrapping to 0;
- ``mask``: switch bit mask in hex (1 to 4 digits, bit i = switch i pressed);
- ``ms``: the device's millisecond clock, decimal 0..2**32-1, wrapping;
- ``HH``: 8-bit XOR of the bytes between ``$`` and ``*``, two hex digits.

The device sends a line on every change of the raw mask and as a heartbeat at 10 Hz or more.

The driver checks the checksum, counts sequence gaps (``stats.seq_gaps``: messages the device sent
that never arrived), debounces, and emits :class:`~drivers.messages.BumperState` only when the
*debounced* mask changes (the first debounced mask included), unless ``emit_every_message`` is set.
Heartbeats that change nothing produce no message; they keep the stale watchdog fed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Unpack

from drivers.base import DriverOptions
from drivers.messages import BumperState, LinkState
from drivers.serial_port import FrameError, SerialConfig, SerialLineDriver, nmea_sentence
from drivers.settings import check_number

__all__ = [
    "BumperConfig",
    "BumperDriver",
    "BumperReport",
    "Debouncer",
    "decode_bumper",
    "encode_bumper",
]

SEQ_MODULUS = 1 << 16
MS_MODULUS = 1 << 32


@dataclass(frozen=True, slots=True)
class BumperReport:
    """One raw (not debounced) line from the bumper controller."""

    seq: int
    mask: int
    device_ms: int


def encode_bumper(seq: int, mask: int, device_ms: int) -> bytes:
    """The line a bumper controller sends (``$BMP,...*HH\\r\\n``); values are wrapped to range."""
    if mask < 0 or mask > 0xFFFF:
        raise ValueError(f"mask must be within 0..0xFFFF, got {mask!r}")
    return nmea_sentence(f"BMP,{seq % SEQ_MODULUS},{mask:X},{device_ms % MS_MODULUS}")


def _decimal(field: bytes, name: str, modulus: int) -> int:
    if not field.isdigit() or len(field) > 10:
        raise FrameError(f"{name} {field[:12]!r} is not a decimal integer")
    value = int(field)
    if value >= modulus:
        raise FrameError(f"{name} {value} is not below {modulus}")
    return value


def decode_bumper(payload: bytes) -> BumperReport:
    """Decode a checked payload (``BMP,seq,mask,ms``); raises ``FrameError`` naming the bad field."""
    fields = payload.split(b",")
    if fields[0] != b"BMP":
        raise FrameError(f"not a bumper sentence: {fields[0][:8]!r}")
    if len(fields) != 4:
        raise FrameError(f"BMP needs 3 fields, got {len(fields) - 1}")
    _, seq, mask, ms = fields
    if not 1 <= len(mask) <= 4 or any(c not in b"0123456789abcdefABCDEF" for c in mask):
        raise FrameError(f"mask {mask[:8]!r} is not 1-4 hex digits")
    return BumperReport(_decimal(seq, "seq", SEQ_MODULUS), int(mask, 16), _decimal(ms, "device_ms", MS_MODULUS))


class Debouncer:
    """Accept a new switch mask only once it has persisted.

    A mask different from the debounced one becomes a *candidate*; it is accepted when it has been
    reported in ``count`` consecutive messages **and** those span at least ``window_ms`` of device
    time (so neither a burst of repeats nor one long gap alone confirms a glitch). Any other mask
    in between restarts the candidate. Presses and releases are debounced alike. The first mask
    ever seen is debounced too. ``count=1, window_ms=0`` disables debouncing.
    """

    def __init__(self, count: int = 2, window_ms: int = 20) -> None:
        check_number("debounce_count", count, (1, math.inf), integer=True)
        check_number("debounce_ms", window_ms, (0, math.inf))
        self.count = count
        self.window_ms = window_ms
        self.state: int | None = None
        self._candidate: int | None = None
        self._seen = 0
        self._since_ms = 0

    def reset_candidate(self) -> None:
        self._candidate = None
        self._seen = 0

    def update(self, mask: int, device_ms: int) -> int | None:
        """Feed one report; return the new debounced mask when it changes, else ``None``."""
        if mask == self.state:
            self._candidate = None
            return None
        if mask != self._candidate:
            self._candidate, self._seen, self._since_ms = mask, 0, device_ms
        self._seen += 1
        if self._seen >= self.count and (device_ms - self._since_ms) % MS_MODULUS >= self.window_ms:
            self.state, self._candidate = mask, None
            return mask
        return None


@dataclass(frozen=True)
class BumperConfig(SerialConfig):
    """Serial settings plus debouncing (see :class:`Debouncer`) and the number of switches.

    ``stale_timeout_s`` defaults to 0.3 s: three missed heartbeats at the protocol's minimum 10 Hz.
    """

    stale_timeout_s: float = field(default=0.3, metadata={"range": (0.005, 60.0), "unit": "s"})
    debounce_count: int = field(default=2, metadata={"range": (1, 1000)})
    debounce_ms: int = field(default=20, metadata={"range": (0, 10_000), "unit": "ms"})
    num_switches: int = field(default=8, metadata={"range": (1, 16)})
    emit_every_message: bool = False



class BumperDriver(SerialLineDriver):
    """Reads ``$BMP`` lines, emits debounced :class:`BumperState` (see module docstring).

    A mask with bits set beyond ``num_switches`` is counted as ``out_of_range`` and dropped.
    A sequence number that jumps *backwards* by more than half the range is taken as a controller
    restart (gap counting starts over; counted in ``device_resets`` and reported as
    ``DeviceStatus(RESET)``) rather than ~65,000 lost messages; a repeated sequence number is
    dropped as a duplicate (``parse_errors``); the next sequence number with a device clock that
    stepped back is impossible and dropped as ``out_of_range``; a jump of the sequence number
    with the clock stepping back is a restart too.
    """

    config: BumperConfig
    config_class = BumperConfig
    default_name = "bumper"
    counters = ("device_resets",)

    def __init__(self, config: BumperConfig, **options: Unpack[DriverOptions]) -> None:
        super().__init__(config, **options)
        self.debouncer = Debouncer(config.debounce_count, config.debounce_ms)
        self._last_seq: int | None = None
        self._last_ms = 0

    @property
    def state(self) -> int | None:
        """The current debounced mask (``None`` before the first one is confirmed)."""
        return self.debouncer.state

    def _on_reconnect(self) -> None:
        self.debouncer.reset_candidate()

    def _handle_line(self, line: bytes, t_host: float) -> list[BumperState] | None:
        payload = self._checked_payload(line)
        if payload is None:
            return None
        try:
            report = decode_bumper(payload)
        except FrameError:
            self.stats.incr("parse_errors")
            return None
        if report.mask >> self.config.num_switches:
            self.stats.incr("out_of_range")
            return None
        if self._last_seq is not None:
            step = (report.seq - self._last_seq) % SEQ_MODULUS
            if step == 0:
                self.stats.incr("parse_errors")  # duplicate
                return None
            clock_back = (report.device_ms - self._last_ms) % MS_MODULUS >= MS_MODULUS // 2
            if step == 1 and clock_back:
                # the next message, but from earlier: no controller does that
                self.stats.incr("out_of_range")
                return None
            if step < SEQ_MODULUS // 2 and not clock_back:
                if step > 1:
                    self.stats.incr("seq_gaps", step - 1)
            else:  # seq jumped back, or seq and clock both jumped: the controller restarted
                self.stats.incr("device_resets")
                self._emit_status(
                    LinkState.RESET, f"bumper controller restarted (seq {self._last_seq} -> {report.seq})"
                )
        self._last_seq, self._last_ms = report.seq, report.device_ms
        changed = self.debouncer.update(report.mask, report.device_ms)
        if changed is None and not (self.config.emit_every_message and self.debouncer.state is not None):
            return []
        state = self.debouncer.state
        assert state is not None
        return [BumperState(t_host=t_host, mask=state, seq=report.seq, t_device=report.device_ms / 1000.0)]
