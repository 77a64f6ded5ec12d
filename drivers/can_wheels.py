"""Wheel speeds from CAN: the reference encoder ECU, or any vehicle DBC through a signal mapping.

:class:`CanWheelsDriver` opens the python-can ``Bus`` named in its :class:`CanWheelsConfig`
(``interface`` and ``channel``, e.g. ``"socketcan"``/``"can0"`` on the robot or
``"virtual"``/``"test-1"`` in tests), attaches a python-can ``Notifier`` with a ``Listener`` and
decodes each frame with ``cantools``. Two decoders:

- :class:`EncoderFrameDecoder` for the reference ECU (``drivers/dbc/encoder_ecu.dbc``): verifies
  the CRC-8 (bad: ``checksum_errors``, dropped), watches the rolling counter (a jump or a repeat:
  ``resyncs``; frames missed: ``seq_gaps``; a repeat is dropped), unwraps the 16-bit tick counters
  and the 32-bit ECU clock, and turns tick deltas over ECU-clock deltas into wheel angular
  velocity ``omega = 2*pi*dticks / (ticks_per_rev*dt)`` and surface speed ``omega * r``. Emits a
  :class:`WheelTicks` per valid frame and a :class:`WheelSpeeds` from the second frame on.
- :class:`MappedSpeedDecoder` for a vehicle's own DBC: a :class:`SignalMapping` names the message
  and its four per-wheel signals (fl, fr, rl, rr) and their unit (km/h, m/s, mph, rad/s, rpm; by
  default the unit written in the DBC), and emits :class:`WheelSpeeds` in m/s.

Robustness: frames with unknown ids are counted (``ignored``) and skipped; undecodable ones (wrong
length, cantools errors) count as ``parse_errors``; nothing raises out of the listener. Silence
longer than ``stale_timeout_s`` emits ``DeviceStatus(STALE)``, the next valid frame ``OK``. When
the bus raises (``can.CanError``/``OSError``, e.g. a USB adapter unplugged) the driver emits
``DISCONNECTED``, reopens with :class:`~drivers.base.Backoff` and emits ``RECONNECTED``
(``reconnects``). Delivery goes through a bounded :class:`~drivers.base.MessageSink` (oldest
dropped when full, ``drops``).

Device time: for the encoder ECU ``t_device`` is the ECU clock (unwrapped, seconds). A vehicle
DBC has no clock, so mapped speeds carry the CAN interface's receive timestamp (``msg.timestamp``:
the kernel/hardware stamp on SocketCAN, the log's time when a log is replayed with preserved
timestamps).
"""
from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage

from drivers.base import Backoff, Driver, DriverStats, MessageSink, require_positive
from drivers.can_protocol import (
    COUNTER_MODULUS,
    ECU_TIME_MODULUS,
    ENCODER_DBC,
    ENCODER_MESSAGE,
    FAULT_SIGNALS,
    TICK_MODULUS,
    TICK_SIGNALS,
    encoder_checksum,
    load_dbc,
    wrap_delta,
)
from drivers.messages import LinkState, WheelSpeeds, WheelTicks

__all__ = [
    "CanDriverStats",
    "CanWheelsConfig",
    "CanWheelsDriver",
    "EncoderFrameDecoder",
    "MappedSpeedDecoder",
    "SignalMapping",
    "UNIT_TO_MPS",
]

log = logging.getLogger(__name__)

BusFactory = Callable[[], can.BusABC]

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


class CanDriverStats(DriverStats):
    """:class:`DriverStats` plus CAN-specific counters.

    ``frames``: frames accepted (valid checksum/decoded); ``ignored``: frames whose id the decoder
    does not know (other ECUs' traffic), plus error and remote frames; ``encoder_faults``: frames
    whose ECU raised an encoder fault flag (no speed is computed from them).
    """

    FIELDS = DriverStats.FIELDS + ("frames", "ignored", "encoder_faults")


# --------------------------------------------------------------------------------------------
# configuration


def _norm_unit(unit: str) -> str:
    return unit.strip().lower().replace(" ", "")


@dataclass(frozen=True)
class SignalMapping:
    """Which DBC message and signals carry the four wheel speeds, and in what unit.

    ``message``: the message name (or frame id); ``signals``: signal names for
    (front_left, front_right, rear_left, rear_right); ``unit``: the unit of the decoded physical
    value (``None``: the unit written in the DBC); ``scale``: an extra factor applied after the
    unit conversion (e.g. ``-1`` for a sensor mounted backwards, or a tyre-size correction).

    Example, Toyota (opendbc ``_toyota_2017.dbc``)::

        SignalMapping("WHEEL_SPEEDS", ("WHEEL_SPEED_FL", "WHEEL_SPEED_FR",
                                       "WHEEL_SPEED_RL", "WHEEL_SPEED_RR"))   # unit km/h from the DBC
    """

    message: str | int = field(metadata={"range": (0, 0x1FFFFFFF)})  # a name, or a frame id
    signals: tuple[str, str, str, str] = field(metadata={"keys": ("fl", "fr", "rl", "rr")})
    unit: str | None = None
    scale: float = field(default=1.0, metadata={"range": (-100.0, 100.0)})

    def __post_init__(self) -> None:
        if not isinstance(self.message, (str, int)) or self.message in ("", None):
            raise ValueError(f"mapping.message must be a message name or frame id, got {self.message!r}")
        sig = tuple(self.signals) if isinstance(self.signals, (list, tuple)) else None
        if sig is None or len(sig) != 4 or not all(isinstance(s, str) and s for s in sig):
            raise ValueError(
                f"mapping.signals must be 4 signal names (fl, fr, rl, rr), got {self.signals!r}"
            )
        object.__setattr__(self, "signals", sig)
        if self.unit is not None and _norm_unit(self.unit) not in UNIT_TO_MPS | ANGULAR_UNITS:
            raise ValueError(
                f"mapping.unit {self.unit!r} is not a known speed unit; "
                f"use one of {sorted(UNIT_TO_MPS | ANGULAR_UNITS)}"
            )
        if not isinstance(self.scale, (int, float)) or not math.isfinite(self.scale) or self.scale == 0:
            raise ValueError(f"mapping.scale must be a finite non-zero number, got {self.scale!r}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SignalMapping:
        """From a config mapping ``{message, signals: {fl, fr, rl, rr} or [..4], unit?, scale?}``."""
        unknown = set(d) - {"message", "signals", "unit", "scale"}
        if unknown:
            raise ValueError(f"mapping: unknown field(s) {sorted(unknown)}")
        if "message" not in d or "signals" not in d:
            raise ValueError("mapping needs 'message' and 'signals'")
        signals = d["signals"]
        if isinstance(signals, Mapping):
            missing = [w for w in ("fl", "fr", "rl", "rr") if w not in signals]
            if missing:
                raise ValueError(f"mapping.signals is missing wheel(s) {missing}")
            signals = tuple(signals[w] for w in ("fl", "fr", "rl", "rr"))
        return cls(d["message"], tuple(signals), d.get("unit"), d.get("scale", 1.0))


@dataclass(frozen=True)
class CanWheelsConfig:
    """Where the wheel data comes from and how to turn it into speeds.

    ``interface``/``channel``/``bus_kwargs`` go to ``can.Bus`` unchanged (``bus_kwargs`` for
    e.g. ``bitrate``, ``fd``, ``rx_queue_size``). ``dbc``: the database (default: the reference
    encoder ECU's); ``mapping``: ``None`` for the reference ECU, or a :class:`SignalMapping` for a
    vehicle DBC. ``ticks_per_rev`` and ``wheel_radius_m``: encoder resolution and rolling radius.
    ``max_gap_s``: an ECU-clock gap longer than this restarts the speed baseline (ticks could
    have wrapped more than half a turn of the counter). ``max_abs_omega``/``max_abs_mps``:
    plausibility limits (beyond: ``out_of_range``, no speed emitted).
    """

    # metadata: the onboard configuration's keys and physical ranges (``strict`` in the file)
    channel: str | int = field(default="can0", metadata={"range": (0, 1024)})  # a name, or an adapter's index
    interface: str = field(default="socketcan", metadata={"choices": tuple(sorted(can.interfaces.VALID_INTERFACES))})
    bus_kwargs: Mapping[str, Any] = field(default_factory=dict)
    dbc: str | Path = field(default=ENCODER_DBC, metadata={"file": True})
    dbc_strict: bool = field(default=True, metadata={"key": "strict"})
    mapping: SignalMapping | None = None
    encoder_message: str = ENCODER_MESSAGE
    ticks_per_rev: float = field(default=2048.0, metadata={"range": (1.0, 1 << 24)})
    wheel_radius_m: float = field(default=0.165, metadata={"range": (0.01, 2.0), "unit": "m"})
    max_gap_s: float = field(default=0.5, metadata={"range": (0.001, 60.0), "unit": "s"})
    max_abs_omega: float = field(default=400.0, metadata={"range": (1.0, 10_000.0), "unit": "rad/s"})
    max_abs_mps: float = field(default=100.0, metadata={"range": (0.1, 1000.0), "unit": "m/s"})
    emit_ticks: bool = True
    # 10 frames of the reference ECU at 50 Hz: 0.1 s paused labelling on a loaded host's scheduling jitter
    stale_timeout_s: float = field(default=0.2, metadata={"range": (0.005, 60.0), "unit": "s"})
    poll_s: float = field(default=0.02, metadata={"range": (0.001, 5.0), "unit": "s"})
    queue_size: int = field(default=1024, metadata={"range": (1, 1_000_000)})
    reconnect_initial_s: float = field(default=0.05, metadata={"range": (0.001, 60.0), "unit": "s"})
    reconnect_max_s: float = field(default=2.0, metadata={"range": (0.001, 600.0), "unit": "s"})
    name: str = field(default="wheels", metadata={"toml": False})

    def __post_init__(self) -> None:
        if not isinstance(self.interface, str) or self.interface not in can.interfaces.VALID_INTERFACES:
            raise ValueError(
                f"interface {self.interface!r} is not a python-can interface; "
                f"known: {sorted(can.interfaces.VALID_INTERFACES)}"
            )
        if self.channel is None or self.channel == "":
            raise ValueError("channel must name the bus (e.g. 'can0', or any name for 'virtual')")
        if not isinstance(self.bus_kwargs, Mapping):
            raise ValueError(f"bus_kwargs must be a mapping, got {type(self.bus_kwargs).__name__}")
        clash = {"interface", "channel"} & set(self.bus_kwargs)
        if clash:
            raise ValueError(f"bus_kwargs must not repeat {sorted(clash)}; set them as fields")
        if self.mapping is not None and not isinstance(self.mapping, SignalMapping):
            raise ValueError(f"mapping must be a SignalMapping or None, got {type(self.mapping).__name__}")
        for name in ("ticks_per_rev", "wheel_radius_m", "max_gap_s", "max_abs_omega", "max_abs_mps",
                     "stale_timeout_s", "poll_s", "reconnect_initial_s", "reconnect_max_s"):
            require_positive(name, getattr(self, name))
        if self.reconnect_max_s < self.reconnect_initial_s:
            raise ValueError("reconnect_max_s must be >= reconnect_initial_s")
        if isinstance(self.queue_size, bool) or not isinstance(self.queue_size, int) or self.queue_size < 1:
            raise ValueError(f"queue_size must be an int >= 1, got {self.queue_size!r}")
        if not self.name:
            raise ValueError("name must be a non-empty string")
        if not Path(self.dbc).is_file():
            raise ValueError(f"dbc: file not found: {self.dbc}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CanWheelsConfig:
        """From a config mapping (e.g. YAML); ``mapping`` may be a nested mapping."""
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"CanWheelsConfig: unknown field(s) {sorted(unknown)}")
        d = dict(d)
        if isinstance(d.get("mapping"), Mapping):
            d["mapping"] = SignalMapping.from_dict(d["mapping"])
        return cls(**d)

    def load_dbc(self) -> Database:
        return load_dbc(Path(self.dbc), strict=self.dbc_strict)


# --------------------------------------------------------------------------------------------
# decoders: can.Message -> list of messages; count what they reject on the driver's stats


class EncoderFrameDecoder:
    """Reference encoder ECU frames -> :class:`WheelTicks` and :class:`WheelSpeeds`.

    Stateful (the previous frame is the baseline for deltas); call :meth:`reset` after a bus
    reconnect. Rules, in order: wrong length -> ``parse_errors``; bad CRC -> ``checksum_errors``;
    counter equal to the last -> ``resyncs``, dropped (a duplicate); counter step > 1 ->
    ``resyncs`` and ``seq_gaps += step - 1`` (the frame is good: ticks and clock are absolute,
    so the speed over the gap is still right); ECU clock not advancing or jumping more than
    ``max_gap_s`` -> baseline restarted (``resyncs``), ticks emitted, no speed for that frame.
    """

    def __init__(self, config: CanWheelsConfig, stats: CanDriverStats, db: Database | None = None) -> None:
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
        self.reset()

    def reset(self) -> None:
        self._last: tuple[tuple[int, ...], int, int] | None = None  # ticks, ecu_time_us, counter
        self._t_device_us = 0  # unwrapped ECU clock (an int: no drift from float sums)

    def decode(self, msg: can.Message, t_host: float) -> list[WheelTicks | WheelSpeeds]:
        data = msg.data
        if len(data) != self.message.length:
            self.stats.incr("parse_errors")
            return []
        if encoder_checksum(msg.arbitration_id, data) != data[-1]:
            self.stats.incr("checksum_errors")
            return []
        sig = self.message.decode(bytes(data), decode_choices=False, scaling=False)
        ticks = tuple(int(sig[s]) for s in TICK_SIGNALS)
        t_us = int(sig["ECU_TIME"])
        counter = int(sig["COUNTER"])
        faulted = any(sig.get(s, 0) for s in FAULT_SIGNALS)

        speeds_ok = self._last is not None
        if self._last is None:
            self._t_device_us = t_us
        else:
            last_ticks, last_us, last_counter = self._last
            step = (counter - last_counter) % COUNTER_MODULUS
            if step == 0:
                self.stats.incr("resyncs")  # a repeated frame: nothing new, drop it
                return []
            if step != 1:
                self.stats.incr("resyncs")
                self.stats.incr("seq_gaps", step - 1)
            dt_us = (t_us - last_us) % ECU_TIME_MODULUS
            if dt_us == 0 or dt_us > self._max_gap_us:
                # ECU reset, clock jump or a long silence: deltas are meaningless, start over
                if step == 1:
                    self.stats.incr("resyncs")
                speeds_ok = False
            self._t_device_us += dt_us

        self.stats.incr("frames")
        out: list[WheelTicks | WheelSpeeds] = []
        src = self.config.name
        t_device = self._t_device_us * 1e-6
        if self.config.emit_ticks:
            out.append(WheelTicks(t_host, ticks, counter, t_device, TICK_MODULUS, src))
        if faulted:
            self.stats.incr("encoder_faults")
            speeds_ok = False
        if speeds_ok:
            assert self._last is not None
            dt = dt_us * 1e-6
            omega = tuple(
                wrap_delta(t, t0, TICK_MODULUS) * self._rad_per_tick / dt for t, t0 in zip(ticks, self._last[0])
            )
            if max(abs(w) for w in omega) > self.config.max_abs_omega:
                self.stats.incr("out_of_range")
            else:
                r = self.config.wheel_radius_m
                out.append(WheelSpeeds(t_host, tuple(w * r for w in omega), t_device, omega, src))
        self._last = (ticks, t_us, counter)
        return out


class MappedSpeedDecoder:
    """A vehicle DBC's wheel-speed message -> :class:`WheelSpeeds` through a :class:`SignalMapping`."""

    def __init__(self, config: CanWheelsConfig, stats: CanDriverStats, db: Database | None = None) -> None:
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
        if unit is None or _norm_unit(unit) not in UNIT_TO_MPS | ANGULAR_UNITS:
            raise ValueError(
                f"mapping.unit: the DBC gives {unit!r} for {m.signals[0]}; set a unit "
                f"from {sorted(UNIT_TO_MPS | ANGULAR_UNITS)}"
            )
        u = _norm_unit(unit)
        self.angular = u in ANGULAR_UNITS
        # factor from the decoded physical value to rad/s (angular) or m/s (linear)
        self.factor = (ANGULAR_UNITS[u] if self.angular else UNIT_TO_MPS[u]) * m.scale
        self.signals = m.signals
        self.frame_ids = frozenset({self.message.frame_id})
        self.config = config
        self.stats = stats

    def reset(self) -> None:  # stateless
        pass

    def decode(self, msg: can.Message, t_host: float) -> list[WheelSpeeds]:
        data = bytes(msg.data)
        if len(data) != self.message.length:
            self.stats.incr("parse_errors")
            return []
        values = self.message.decode(data, decode_choices=False, scaling=True)
        phys = tuple(float(values[s]) * self.factor for s in self.signals)
        r = self.config.wheel_radius_m
        omega, mps = (phys, tuple(w * r for w in phys)) if self.angular else (None, phys)
        if max(abs(v) for v in mps) > self.config.max_abs_mps:
            self.stats.incr("out_of_range")
            return []
        self.stats.incr("frames")
        return [WheelSpeeds(t_host, mps, msg.timestamp, omega, self.config.name)]


# --------------------------------------------------------------------------------------------
# the driver


class _BusListener(can.Listener):
    """One per open bus: hands frames to the driver; turns a bus error into a reconnect request.

    ``on_error`` runs on the Notifier's thread, which would call ``recv`` again at once (and fail
    again); so it parks that thread until the driver has stopped the Notifier.
    """

    def __init__(self, on_frame: Callable[[can.Message], None]) -> None:
        self._on_frame = on_frame
        self.error: BaseException | None = None
        self.failed = threading.Event()
        self.released = threading.Event()

    def on_message_received(self, msg: can.Message) -> None:
        self._on_frame(msg)

    def on_error(self, exc: Exception) -> None:
        self.error = exc
        self.failed.set()
        self.released.wait(timeout=1.0)

    def stop(self) -> None:
        self.released.set()


class CanWheelsDriver(Driver):
    """Wheel encoders or a vehicle's wheel speeds over CAN (see the module docstring).

    ``bus_factory`` replaces ``can.Bus(interface=..., channel=..., **bus_kwargs)``, e.g. to wrap a
    bus for fault injection. Messages go to ``callback``, or to a bounded queue read with
    ``driver.sink.get()``/``drain()``, or to a shared ``sink``.
    """

    def __init__(
        self,
        config: CanWheelsConfig,
        *,
        callback: Callable[[Any], None] | None = None,
        sink: MessageSink | None = None,
        bus_factory: BusFactory | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not isinstance(config, CanWheelsConfig):
            raise ValueError(f"config must be a CanWheelsConfig, got {type(config).__name__}")
        super().__init__(config.name, callback=callback, maxsize=config.queue_size, sink=sink, clock=clock)
        self.stats = CanDriverStats()
        if sink is None:
            self.sink = MessageSink(callback, config.queue_size, self.stats)
        self.config = config
        db = config.load_dbc()
        decoder_cls = EncoderFrameDecoder if config.mapping is None else MappedSpeedDecoder
        self.decoder: EncoderFrameDecoder | MappedSpeedDecoder = decoder_cls(config, self.stats, db)
        self._bus_factory = bus_factory or self._default_bus
        self._watchdog = self._make_watchdog(config.stale_timeout_s)
        #: set while a bus is open and being read (frames sent before that are not seen)
        self.connected = threading.Event()

    def _default_bus(self) -> can.BusABC:
        c = self.config
        return can.Bus(interface=c.interface, channel=c.channel, **dict(c.bus_kwargs))

    # called on the Notifier's thread for every frame; must never raise
    def _on_frame(self, msg: can.Message) -> None:
        t_host = self.clock()
        if msg.is_error_frame or msg.is_remote_frame or msg.arbitration_id not in self.decoder.frame_ids:
            self.stats.incr("ignored")
            return
        try:
            out = self.decoder.decode(msg, t_host)
        except Exception as exc:  # cantools DecodeError and friends: undecodable, not fatal
            log.debug("undecodable frame %r: %s", msg, exc)
            self.stats.incr("parse_errors")
            return
        if out:
            self._watchdog.feed(t_host)
        for m in out:
            self._publish(m)

    def _run(self, stop_event: threading.Event) -> None:
        cfg = self.config
        backoff = Backoff(cfg.reconnect_initial_s, 2.0, cfg.reconnect_max_s)
        failed = False  # a bus failed (or never opened) since the last successful open
        self._watchdog.reset()  # silence counts from start(), not from construction
        while not stop_event.is_set():
            try:
                bus = self._bus_factory()
            except (can.CanError, OSError) as exc:
                if not failed:
                    self._emit_status(LinkState.DISCONNECTED, f"cannot open {cfg.interface}:{cfg.channel}: {exc}")
                failed = True
                self._watchdog.check()
                stop_event.wait(backoff.next())
                continue
            if failed:
                self.stats.incr("reconnects")
                self._emit_status(LinkState.RECONNECTED, f"{cfg.interface}:{cfg.channel}")
            failed = False
            backoff.reset()
            self.decoder.reset()
            listener = _BusListener(self._on_frame)
            notifier = can.Notifier(bus, [listener], timeout=cfg.poll_s)
            self.connected.set()
            try:
                while not stop_event.wait(cfg.poll_s) and not listener.failed.is_set():
                    self._watchdog.check()
            finally:
                self.connected.clear()
                listener.released.set()
                notifier.stop(timeout=1.0)
                try:
                    bus.shutdown()
                except (can.CanError, OSError) as exc:
                    log.debug("bus shutdown failed: %s", exc)
            if listener.failed.is_set() and not stop_event.is_set():
                failed = True
                self._emit_status(LinkState.DISCONNECTED, f"{cfg.interface}:{cfg.channel}: {listener.error}")
                stop_event.wait(backoff.next())
