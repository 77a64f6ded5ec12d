"""Wheel speeds from CAN: the reference encoder ECU, or any vehicle DBC through a signal mapping.

:class:`CanWheelsDriver` opens the python-can ``Bus`` named in its :class:`CanWheelsConfig`
(``interface`` and ``channel``, e.g. ``"socketcan"``/``"can0"`` on the robot or
``"virtual"``/``"test-1"`` in tests), attaches a python-can ``Notifier`` with a ``Listener`` and
decodes each frame with ``cantools``. Two decoders:

- :class:`~drivers.can_decoders.EncoderFrameDecoder` for the reference ECU
  (``drivers/dbc/encoder_ecu.dbc``): verifies the CRC-8, then that each frame continues the last
  (rolling counter, ECU clock, tick rates a wheel can reach; rejects counted as
  ``stale_counters`` / ``out_of_range``), detects an ECU reset (``clock_resets``,
  ``DeviceStatus(RESET)``, the device time re-based), unwraps the 16-bit tick counters and the
  32-bit ECU clock, and turns tick deltas over ECU-clock deltas into wheel angular velocity
  ``omega = 2*pi*dticks / (ticks_per_rev*dt)`` and surface speed ``omega * r``. Emits a
  :class:`WheelTicks` per accepted frame and a :class:`WheelSpeeds` from the second frame on.
- :class:`~drivers.can_decoders.MappedSpeedDecoder` for a vehicle's own DBC: a :class:`SignalMapping` names the message
  and its four per-wheel signals (fl, fr, rl, rr) and their unit (km/h, m/s, mph, rad/s, rpm; by
  default the unit written in the DBC), and emits :class:`WheelSpeeds` in m/s.

Robustness: frames with unknown ids are counted (``ignored``) and skipped; undecodable ones (wrong
length, cantools errors) count as ``parse_errors``; nothing raises out of the listener. Silence
longer than ``stale_timeout_s`` emits ``DeviceStatus(STALE)``, the next valid frame ``OK``. When
the bus raises (``can.CanError``/``OSError``, e.g. a USB adapter unplugged) the driver emits
``DISCONNECTED``, reopens with :class:`~drivers.base.Backoff` and emits ``RECONNECTED``
(``reconnects``); :meth:`CanWheelsDriver.probe` raises :class:`~drivers.errors.DeviceOpenError`
with the reason and the fix when the bus cannot open. Delivery goes through a bounded
:class:`~drivers.base.MessageSink` (oldest data dropped when full, ``drops``).

Device time: for the encoder ECU ``t_device`` is the ECU clock (unwrapped, seconds). A vehicle
DBC has no clock, so mapped speeds carry the CAN interface's receive timestamp (``msg.timestamp``:
the kernel/hardware stamp on SocketCAN, the log's time when a log is replayed with preserved
timestamps).
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Unpack

import can
from cantools.database.can import Database

from drivers.base import Backoff, Driver, DriverOptions, DriverStats
from drivers.can_decoders import (
    ANGULAR_UNITS,
    CAN_COUNTERS,
    UNIT_TO_MPS,
    EncoderFrameDecoder,
    MappedSpeedDecoder,
    norm_unit,
)
from drivers.can_protocol import ENCODER_DBC, ENCODER_MESSAGE, load_dbc
from drivers.errors import DeviceOpenError, can_open_error
from drivers.messages import DeviceStatus, LinkState
from drivers.settings import check_settings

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

class CanDriverStats(DriverStats):
    """:class:`DriverStats` with the CAN driver's counters (:data:`~drivers.can_decoders.CAN_COUNTERS`),
    for a decoder used without a driver."""

    def __init__(self) -> None:
        super().__init__(CAN_COUNTERS)


# --------------------------------------------------------------------------------------------
# configuration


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
    # a velocity command on the bus, "MESSAGE.SIGNAL" (a speed; drivers.can_decoders.CommandDecoder); "" = none
    command: str = ""
    command_scale: float = field(default=1.0, metadata={"range": (-100.0, 100.0)})

    def __post_init__(self) -> None:
        if not isinstance(self.message, (str, int)) or self.message in ("", None):
            raise ValueError(f"mapping.message must be a message name or frame id, got {self.message!r}")
        sig = tuple(self.signals) if isinstance(self.signals, (list, tuple)) else None
        if sig is None or len(sig) != 4 or not all(isinstance(s, str) and s for s in sig):
            raise ValueError(
                f"mapping.signals must be 4 signal names (fl, fr, rl, rr), got {self.signals!r}"
            )
        object.__setattr__(self, "signals", sig)
        check_settings(self)
        if self.unit is not None and norm_unit(self.unit) not in UNIT_TO_MPS | ANGULAR_UNITS:
            raise ValueError(
                f"mapping.unit {self.unit!r} is not a known speed unit; "
                f"use one of {sorted(UNIT_TO_MPS | ANGULAR_UNITS)}"
            )
        if self.scale == 0:
            raise ValueError("mapping.scale must be non-zero")
        if self.command and "." not in self.command:
            raise ValueError(f"mapping.command must be \"MESSAGE.SIGNAL\" (or empty), got {self.command!r}")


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
    channel: str | int = field(default="can0", metadata={
        "range": (0, 1024), "doc": "the bus name (SocketCAN: the interface name), or an adapter's index"})
    interface: str = field(default="socketcan", metadata={
        "choices": tuple(sorted(can.interfaces.VALID_INTERFACES)),
        "doc": "any python-can interface: socketcan | virtual | udp_multicast | pcan | ..."})
    bus_kwargs: Mapping[str, Any] = field(default_factory=dict)
    dbc: str | Path = field(default=ENCODER_DBC, metadata={"file": True, "doc": '"": drivers/dbc/encoder_ecu.dbc'})
    dbc_strict: bool = field(default=True, metadata={"key": "strict"})
    mapping: SignalMapping | None = field(default=None, metadata={
        "doc": '"": the reference encoder ECU; a [wheels.mapping] table for a vehicle DBC'})
    encoder_message: str = field(default=ENCODER_MESSAGE, metadata={"doc": "the reference ECU's message in the DBC"})
    ticks_per_rev: float = field(default=2048.0, metadata={"range": (1.0, 1 << 24)})
    wheel_radius_m: float = field(default=0.165, metadata={"range": (0.01, 2.0), "unit": "m"})
    max_gap_s: float = field(default=0.5, metadata={"range": (0.001, 60.0), "unit": "s"})
    max_abs_omega: float = field(default=400.0, metadata={"range": (1.0, 10_000.0), "unit": "rad/s"})
    max_abs_mps: float = field(default=100.0, metadata={"range": (0.1, 1000.0), "unit": "m/s"})
    emit_ticks: bool = field(default=True, metadata={"doc": "also publish raw WheelTicks (the reference ECU)"})
    # 10 frames of the reference ECU at 50 Hz: 0.1 s paused labelling on a loaded host's scheduling jitter
    stale_timeout_s: float = field(default=0.2, metadata={"range": (0.005, 60.0), "unit": "s"})
    poll_s: float = field(default=0.02, metadata={"range": (0.001, 5.0), "unit": "s"})
    queue_size: int = field(default=1024, metadata={"range": (1, 1_000_000)})
    reconnect_initial_s: float = field(default=0.05, metadata={"range": (0.001, 60.0), "unit": "s"})
    reconnect_max_s: float = field(default=2.0, metadata={"range": (0.001, 600.0), "unit": "s"})
    name: str = field(default="wheels", metadata={"toml": False})

    def __post_init__(self) -> None:
        check_settings(self)
        if self.channel is None or self.channel == "":
            raise ValueError("channel must name the bus (e.g. 'can0', or any name for 'virtual')")
        if not isinstance(self.bus_kwargs, Mapping):
            raise ValueError(f"bus_kwargs must be a mapping, got {type(self.bus_kwargs).__name__}")
        clash = {"interface", "channel"} & set(self.bus_kwargs)
        if clash:
            raise ValueError(f"bus_kwargs must not repeat {sorted(clash)}; set them as fields")
        if self.mapping is not None and not isinstance(self.mapping, SignalMapping):
            raise ValueError(f"mapping must be a SignalMapping or None, got {type(self.mapping).__name__}")
        if self.reconnect_max_s < self.reconnect_initial_s:
            raise ValueError("reconnect_max_s must be >= reconnect_initial_s")
        if not self.name:
            raise ValueError("name must be a non-empty string")
        if not Path(self.dbc).is_file():
            raise ValueError(f"dbc: file not found: {self.dbc}")

    def load_dbc(self) -> Database:
        return load_dbc(Path(self.dbc), strict=self.dbc_strict)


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
    ``driver.sink.get()``/``drain()``, or to a shared ``sink``. The name and queue size default
    to ``config.name`` and ``config.queue_size``.
    """

    config_class = CanWheelsConfig
    default_name = "wheels"
    counters = CAN_COUNTERS

    def __init__(self, config: CanWheelsConfig, *, bus_factory: BusFactory | None = None,
                 **options: Unpack[DriverOptions]) -> None:
        if isinstance(config, CanWheelsConfig):
            options.setdefault("maxsize", config.queue_size)
        super().__init__(config, **options)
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

    def _open(self) -> can.BusABC:
        """Open the bus; raise :class:`~drivers.errors.DeviceOpenError` saying why it cannot."""
        c = self.config
        try:
            return self._bus_factory()
        except (can.CanError, OSError, ImportError, ValueError) as exc:
            raise can_open_error(self.name, c.interface, c.channel, exc) from exc

    def probe(self) -> None:
        bus = self._open()
        try:
            bus.shutdown()
        except (can.CanError, OSError) as exc:
            log.debug("bus shutdown failed: %s", exc)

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
        for m in out:
            if isinstance(m, DeviceStatus):
                self.sink.put(m)  # an event (ECU reset), not a data message
            else:
                self._watchdog.feed(t_host)
                self._publish(m)

    def _run(self, stop_event: threading.Event) -> None:
        cfg = self.config
        backoff = Backoff(cfg.reconnect_initial_s, 2.0, cfg.reconnect_max_s)
        failed = False  # a bus failed (or never opened) since the last successful open
        self._watchdog.reset()  # silence counts from start(), not from construction
        while not stop_event.is_set():
            try:
                bus = self._open()
            except DeviceOpenError as exc:
                if not failed:
                    self._emit_status(LinkState.DISCONNECTED, str(exc))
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
