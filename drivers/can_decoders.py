"""CAN frames -> wheel messages: the reference encoder ECU's frames, or a vehicle DBC's speeds.

A decoder turns one ``can.Message`` into the messages it yields (``WheelTicks``, ``WheelSpeeds``,
and a ``DeviceStatus(RESET)`` when the encoder ECU restarted) and counts what it rejects on the
driver's :class:`~drivers.base.DriverStats`. :class:`EncoderFrameDecoder` is stateful (the last
accepted frame is the baseline for deltas); :class:`MappedSpeedDecoder` is not.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol, cast

import can
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage

from drivers.base import DriverStats
from drivers.can_protocol import (
    COUNTER_MODULUS,
    ECU_TIME_MODULUS,
    FAULT_SIGNALS,
    TICK_MODULUS,
    TICK_SIGNALS,
    encoder_checksum,
    wrap_delta,
)
from drivers.messages import DeviceStatus, LinkState, VelocityCommand, WheelSpeeds, WheelTicks


class DecoderSettings(Protocol):
    """What a decoder reads of its driver's settings (:class:`drivers.can_wheels.CanWheelsConfig`
    is one); a protocol, so that this module does not import the driver that imports it."""

    # properties: a frozen dataclass's fields are read-only
    @property
    def name(self) -> str: ...
    @property
    def dbc(self) -> Any: ...
    @property
    def encoder_message(self) -> str: ...
    @property
    def mapping(self) -> Any: ...
    @property
    def ticks_per_rev(self) -> float: ...
    @property
    def wheel_radius_m(self) -> float: ...
    @property
    def max_gap_s(self) -> float: ...
    @property
    def max_abs_mps(self) -> float: ...
    @property
    def max_abs_omega(self) -> float: ...
    @property
    def emit_ticks(self) -> bool: ...

    def load_dbc(self) -> Database: ...

__all__ = [
    "ANGULAR_UNITS",
    "CAN_COUNTERS",
    "CommandDecoder",
    "EncoderFrameDecoder",
    "MappedSpeedDecoder",
    "UNIT_TO_MPS",
]

#: Counters the CAN driver adds to :attr:`DriverStats.FIELDS`: ``frames`` accepted; ``ignored``
#: (other ids, error and remote frames); ``encoder_faults`` (a fault flag: no speed);
#: ``stale_counters`` (a rolling counter repeated with new content, or behind the last: a replay
#: or a stray frame); ``clock_resets`` (the ECU restarted: its clock stepped back and the next
#: frame confirmed the new clock).
CAN_COUNTERS = ("frames", "ignored", "encoder_faults", "stale_counters", "clock_resets")

#: Linear speed units -> factor to m/s. Angular units need the wheel radius (see ANGULAR_UNITS).
UNIT_TO_MPS: dict[str, float] = {
    "m/s": 1.0,
    "mps": 1.0,
    "km/h": 1.0 / 3.6,
    "kph": 1.0 / 3.6,
    "kmh": 1.0 / 3.6,
    "mph": 0.44704,
    "cm/s": 0.01,
}
#: Angular speed units -> factor to rad/s.
ANGULAR_UNITS: dict[str, float] = {"rad/s": 1.0, "rpm": 2.0 * math.pi / 60.0, "deg/s": math.pi / 180.0}

_HALF_CLOCK = ECU_TIME_MODULUS // 2
_HALF_COUNTER = COUNTER_MODULUS // 2


def norm_unit(unit: str) -> str:
    return unit.strip().lower().replace(" ", "")


def _signals(message: DbcMessage, data: bytes, scaling: bool) -> Mapping[str, float]:
    """The signals of a (non-container) message; cantools' annotation also covers containers."""
    return cast("Mapping[str, float]", message.decode(data, decode_choices=False, scaling=scaling))


@dataclass(frozen=True, slots=True)
class _Frame:
    ticks: tuple[int, int, int, int]
    t_us: int
    counter: int
    faulted: bool
    data: bytes
    t_host: float


class EncoderFrameDecoder:
    """Reference encoder ECU frames -> :class:`WheelTicks` and :class:`WheelSpeeds`.

    Call :meth:`reset` after a bus reconnect. Each frame, in order: wrong length ->
    ``parse_errors``; bad CRC -> ``checksum_errors``; then it must *continue* the last accepted
    frame (the baseline):

    - the same counter and bytes: a duplicate, ``resyncs``, dropped;
    - the counter repeated with other content, or behind (a step of 128 or more):
      ``stale_counters``, dropped (a replay, or a stray frame that passed the CRC-8);
    - the ECU clock not advancing or stepping back, ticks that moved faster than any wheel can
      turn (``max_abs_omega``, or ``max_abs_mps`` at the wheel radius), or a clock gap over
      ``max_gap_s`` that is longer than the host waited (plus ``max_gap_s``): ``out_of_range``,
      dropped, nothing published;
    - a counter step > 1: ``resyncs`` and ``seq_gaps += step - 1`` (ticks and clock are absolute,
      so the speed over the gap is still right); a clock gap over ``max_gap_s`` that the host
      also waited: the speed baseline restarts (``resyncs``: ticks, no speed, for that frame).

    A rejected frame is held: if the next frame continues *it* rather than the baseline, the
    stream has moved on (an ECU reset, whose first frame was held): the baseline becomes the held
    frame, and when its clock was behind the old one that is counted in ``clock_resets`` and
    reported as ``DeviceStatus(RESET)``. ``t_device`` (the unwrapped ECU clock) is re-based
    across a reset by the host time between the two frames, so it never wraps or jumps.
    """

    def __init__(self, config: DecoderSettings, stats: DriverStats, db: Database | None = None) -> None:
        db = db or config.load_dbc()
        try:
            self.message: DbcMessage = db.get_message_by_name(config.encoder_message)
        except KeyError:
            raise ValueError(f"encoder_message {config.encoder_message!r} is not in {config.dbc}") from None
        names = {s.name for s in self.message.signals}
        missing = [s for s in (*TICK_SIGNALS, "ECU_TIME", "COUNTER", "CHECKSUM") if s not in names]
        if missing:
            raise ValueError(f"encoder_message {config.encoder_message!r} lacks signal(s) {missing}")
        self.frame_ids = frozenset({self.message.frame_id})
        self.config = config
        self.stats = stats
        self._rad_per_tick = 2.0 * math.pi / config.ticks_per_rev
        self._max_gap_us = config.max_gap_s * 1e6
        omega_max = min(config.max_abs_omega, config.max_abs_mps / config.wheel_radius_m)
        self._max_ticks_per_us = omega_max / self._rad_per_tick * 1e-6
        self.reset()

    def reset(self) -> None:
        self._last: _Frame | None = None
        self._held: _Frame | None = None  # a rejected frame the next one may show to be a new start
        self._t_device_us = 0  # unwrapped ECU clock (an int: no drift from float sums)

    def _frame(self, msg: can.Message, t_host: float) -> _Frame | None:
        data = bytes(msg.data)
        if len(data) != self.message.length:
            self.stats.incr("parse_errors")
            return None
        if encoder_checksum(msg.arbitration_id, data) != data[-1]:
            self.stats.incr("checksum_errors")
            return None
        sig = _signals(self.message, data, scaling=False)
        t0, t1, t2, t3 = (int(sig[s]) for s in TICK_SIGNALS)
        faulted = any(sig.get(s, 0) for s in FAULT_SIGNALS)
        return _Frame((t0, t1, t2, t3), int(sig["ECU_TIME"]), int(sig["COUNTER"]), faulted, data, t_host)

    def _verdict(self, prev: _Frame, f: _Frame) -> str:
        """``ok``, ``gap`` (continues after a long silence), ``duplicate``, or the counter of why not."""
        step = (f.counter - prev.counter) % COUNTER_MODULUS
        if step == 0:
            return "duplicate" if f.data == prev.data else "stale_counters"
        if step >= _HALF_COUNTER:
            return "stale_counters"
        dt_us = (f.t_us - prev.t_us) % ECU_TIME_MODULUS
        if dt_us == 0 or dt_us >= _HALF_CLOCK:
            return "out_of_range"  # the clock stood still or stepped back while the counter moved on
        if dt_us > self._max_gap_us:
            waited_us = (f.t_host - prev.t_host) * 1e6
            return "gap" if dt_us <= waited_us + self._max_gap_us else "out_of_range"
        limit = self._max_ticks_per_us * dt_us + 1.0  # +1: a counter latched just after a tick
        if any(abs(wrap_delta(t, t0, TICK_MODULUS)) > limit for t, t0 in zip(f.ticks, prev.ticks)):
            return "out_of_range"
        return "ok"

    def decode(self, msg: can.Message, t_host: float) -> list[WheelTicks | WheelSpeeds | DeviceStatus]:
        f = self._frame(msg, t_host)
        if f is None:
            return []
        if self._last is None:
            self._t_device_us = f.t_us
            return self._accept(f, None, speeds=False)
        verdict = self._verdict(self._last, f)
        if verdict == "duplicate":
            self.stats.incr("resyncs")
            return []
        if verdict in ("ok", "gap"):
            self._held = None
            if verdict == "gap":
                self.stats.incr("resyncs")
            return self._accept(f, self._last, speeds=verdict == "ok")
        held = self._held
        if held is not None and self._verdict(held, f) == "ok":
            self._held = None
            return self._rebase(held) + self._accept(f, held, speeds=True)
        self.stats.incr(verdict)
        self._held = f
        return []

    def _rebase(self, held: _Frame) -> list[DeviceStatus]:
        """Make ``held`` the baseline; its device time follows the old one by the host time between."""
        last = self._last
        assert last is not None
        self._t_device_us += max(1, round((held.t_host - last.t_host) * 1e6))
        self._last = held
        # a reset restarts the clock near 0: a step back, or (after more than 2^31 us of uptime)
        # a step forward the host's clock does not show
        ahead_us = (held.t_us - last.t_us) % ECU_TIME_MODULUS
        waited_us = (held.t_host - last.t_host) * 1e6
        if ahead_us >= _HALF_CLOCK or abs(ahead_us - waited_us) > self._max_gap_us:
            self.stats.incr("clock_resets")
            return [DeviceStatus(held.t_host, self.config.name, LinkState.RESET,
                                 f"ECU clock stepped {last.t_us} -> {held.t_us} us (counter {last.counter} -> "
                                 f"{held.counter}): ECU reset; device time re-based")]
        self.stats.incr("resyncs")
        return []

    def _accept(self, f: _Frame, prev: _Frame | None, speeds: bool) -> list[WheelTicks | WheelSpeeds | DeviceStatus]:
        out: list[WheelTicks | WheelSpeeds | DeviceStatus] = []
        dt_us = 0
        if prev is not None:
            step = (f.counter - prev.counter) % COUNTER_MODULUS
            if step > 1:
                self.stats.incr("resyncs")
                self.stats.incr("seq_gaps", step - 1)
            dt_us = (f.t_us - prev.t_us) % ECU_TIME_MODULUS
            self._t_device_us += dt_us
        self._last = f
        self.stats.incr("frames")
        src = self.config.name
        t_device = self._t_device_us * 1e-6
        if self.config.emit_ticks:
            out.append(WheelTicks(f.t_host, f.ticks, f.counter, t_device, TICK_MODULUS, src))
        if f.faulted:
            self.stats.incr("encoder_faults")
            speeds = False
        if speeds and prev is not None:
            dt = dt_us * 1e-6
            fl, fr, rl, rr = (wrap_delta(t, t0, TICK_MODULUS) * self._rad_per_tick / dt
                              for t, t0 in zip(f.ticks, prev.ticks))
            r = self.config.wheel_radius_m
            out.append(WheelSpeeds(f.t_host, (fl * r, fr * r, rl * r, rr * r), t_device, (fl, fr, rl, rr), src))
        return out


class MappedSpeedDecoder:
    """A vehicle DBC's wheel-speed message -> :class:`WheelSpeeds` through a :class:`SignalMapping`."""

    def __init__(self, config: DecoderSettings, stats: DriverStats, db: Database | None = None) -> None:
        assert config.mapping is not None
        m = config.mapping
        db = db or config.load_dbc()
        try:
            self.message: DbcMessage = (
                db.get_message_by_frame_id(m.message) if isinstance(m.message, int)
                else db.get_message_by_name(m.message)
            )
        except KeyError:
            raise ValueError(f"mapping.message {m.message!r} is not in {config.dbc}") from None
        by_name = {s.name: s for s in self.message.signals}
        missing = [s for s in m.signals if s not in by_name]
        if missing:
            raise ValueError(
                f"mapping.signals {missing} are not signals of {self.message.name}; "
                f"it has {sorted(by_name)}"
            )
        unit = m.unit if m.unit is not None else by_name[m.signals[0]].unit
        if unit is None or norm_unit(unit) not in UNIT_TO_MPS | ANGULAR_UNITS:
            raise ValueError(
                f"mapping.unit: the DBC gives {unit!r} for {m.signals[0]}; set a unit "
                f"from {sorted(UNIT_TO_MPS | ANGULAR_UNITS)}"
            )
        u = norm_unit(unit)
        self.angular = u in ANGULAR_UNITS
        # factor from the decoded physical value to rad/s (angular) or m/s (linear)
        self.factor = (ANGULAR_UNITS[u] if self.angular else UNIT_TO_MPS[u]) * m.scale
        self.signals = m.signals
        self.command = None
        if m.command:  # a velocity command on the same bus
            self.command = CommandDecoder(db, m.command, config.dbc, m.command_scale)
        self.frame_ids = frozenset({self.message.frame_id, *([self.command.frame_id] if self.command else [])})
        self.config = config
        self.stats = stats

    def reset(self) -> None:  # stateless
        pass

    def decode(self, msg: can.Message, t_host: float) -> list[WheelSpeeds | VelocityCommand]:
        out: list[WheelSpeeds | VelocityCommand] = []
        if self.command is not None and msg.arbitration_id == self.command.frame_id:
            out.extend(self.command.decode(msg, t_host))
            if msg.arbitration_id != self.message.frame_id:
                return out
        return out + self._speeds(msg, t_host)

    def _speeds(self, msg: can.Message, t_host: float) -> list[WheelSpeeds]:
        data = bytes(msg.data)
        if len(data) != self.message.length:
            self.stats.incr("parse_errors")
            return []
        values = _signals(self.message, data, scaling=True)
        phys = tuple(float(values[s]) * self.factor for s in self.signals)
        r = self.config.wheel_radius_m
        omega, mps = (phys, tuple(w * r for w in phys)) if self.angular else (None, phys)
        if max(abs(v) for v in mps) > self.config.max_abs_mps:
            self.stats.incr("out_of_range")
            return []
        self.stats.incr("frames")
        return [WheelSpeeds(t_host, mps, msg.timestamp, omega, self.config.name)]


# A velocity command carried on the vehicle's CAN bus: ``[wheels.mapping] command = "MESSAGE.SIGNAL"``
# names the signal (a speed in the unit the DBC gives, km/h, mph or m/s; ``command_scale``
# multiplies it) that a drive-by-wire controller or a planner's gateway puts on the bus; each frame
# of that message is one command, read with the wheel speeds by MappedSpeedDecoder.
class CommandDecoder:
    """Decodes the command signal ``MESSAGE.SIGNAL`` of ``db``; ``ValueError`` naming what is missing."""

    def __init__(self, db: Database, where: str, dbc: object, scale: float = 1.0) -> None:
        name, _, signal = where.partition(".")
        try:
            self.message = db.get_message_by_name(name)
        except KeyError:
            raise ValueError(f"mapping.command: message {name!r} is not in {dbc}") from None
        by_name = {s.name: s for s in self.message.signals}
        if signal not in by_name:
            raise ValueError(f"mapping.command: {signal!r} is not a signal of {name}; it has {sorted(by_name)}")
        unit = norm_unit(by_name[signal].unit or "m/s")
        if unit not in UNIT_TO_MPS:
            raise ValueError(f"mapping.command: {where} is in {unit!r}, not a speed ({sorted(UNIT_TO_MPS)})")
        self.signal, self.factor = signal, UNIT_TO_MPS[unit] * scale
        self.frame_id = self.message.frame_id

    def decode(self, msg: can.Message, t_host: float) -> list[VelocityCommand]:
        data = bytes(msg.data)
        if len(data) != self.message.length:
            return []
        value = float(_signals(self.message, data, scaling=True)[self.signal]) * self.factor
        return [VelocityCommand(t_host=t_host, linear_mps=value, t_device=msg.timestamp)]
