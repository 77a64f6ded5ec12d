"""What every driver shares: counters, bounded delivery, staleness, reconnect backoff, a reader thread.

A driver owns one reader thread (:class:`Driver`). The thread reads its port or bus, parses and
validates, and hands typed messages from :mod:`drivers.messages` to a :class:`MessageSink`
(a callback, or a bounded queue that drops the *oldest* data message when full, so memory stays
bounded and the freshest data survives; device statuses are never dropped for data). A
:class:`StaleWatchdog` turns "no valid message for ``timeout_s``" into ``DeviceStatus(STALE)`` and
the next valid message into ``DeviceStatus(OK)``. :class:`Backoff` spaces reconnect attempts.
:class:`DriverStats` holds thread-safe counters that can be read at any moment.

The reader loop must never let an exception out (a bad byte or a vanished device must not take the
process down); :meth:`Driver.start` wraps ``_run`` so that even a bug there is logged and recorded
in :attr:`Driver.last_error` instead of dying silently.
"""
from __future__ import annotations

import abc
import collections
import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from typing import Any, ClassVar, Self, TypedDict

from drivers.messages import DeviceStatus, LinkState
from drivers.settings import check_number

__all__ = [
    "Backoff",
    "Driver",
    "DriverOptions",
    "DriverStats",
    "MessageSink",
    "StaleWatchdog",
]

log = logging.getLogger(__name__)

Clock = Callable[[], float]


class DriverStats:
    """Thread-safe integer counters, readable at any time.

    Counters: ``messages`` (valid messages delivered), ``checksum_errors``, ``parse_errors``
    (framing or field errors with a good checksum), ``resyncs`` (bytes discarded to find the next
    frame: over-long lines, garbage before a start character), ``drops`` (messages discarded by a
    full sink), ``reconnects``, ``stale_events``, ``out_of_range`` (well-formed messages whose
    values are physically implausible), plus ``seq_gaps`` (messages missing by the device's
    sequence counter), ``callback_errors`` (exceptions raised by a sink's callback) and
    ``reader_stalls`` (the reader could not run for over half its stale timeout: the process was
    starved, see :class:`StaleWatchdog`).
    ``extra``: the counters a driver class adds (its ``counters`` declaration, see :class:`Driver`).
    Each counter can also be read as an attribute: ``stats.drops``.
    """

    FIELDS: tuple[str, ...] = (
        "messages",
        "checksum_errors",
        "parse_errors",
        "resyncs",
        "drops",
        "reconnects",
        "stale_events",
        "out_of_range",
        "seq_gaps",
        "callback_errors",
        "reader_stalls",
    )

    def __init__(self, extra: tuple[str, ...] = ()) -> None:
        self._lock = threading.Lock()
        self.fields: tuple[str, ...] = self.FIELDS + tuple(f for f in extra if f not in self.FIELDS)
        self._counts: dict[str, int] = dict.fromkeys(self.fields, 0)

    def incr(self, name: str, n: int = 1) -> None:
        if name not in self._counts:
            raise ValueError(f"unknown counter {name!r}; known: {', '.join(self.fields)}")
        with self._lock:
            self._counts[name] += n

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)

    def __getattr__(self, name: str) -> int:
        # Only called for names not found normally, i.e. the counters.
        counts = self.__dict__.get("_counts")
        if counts is not None and name in counts:
            return counts[name]
        raise AttributeError(name)

    def __repr__(self) -> str:
        body = ", ".join(f"{k}={v}" for k, v in self.snapshot().items())
        return f"DriverStats({body})"


class MessageSink:
    """Bounded delivery of messages to a callback, or to an internal queue.

    With ``callback`` every :meth:`put` calls it on the producer's (reader) thread; an exception
    from the callback is logged and counted as ``callback_errors`` and never reaches the reader.
    Without one, messages go to a queue of at most ``maxsize`` data messages; when it is full the
    *oldest data* message is dropped (counted in ``stats.drops``) so a slow consumer sees fresh data
    and memory stays bounded.

    ``latest``: message types kept newest-only (camera frames): putting one supersedes the one of
    its type still queued, which is then never delivered (counted in :attr:`superseded`), so a
    slow consumer gets the freshest frame, never a backlog of them, whatever ``maxsize`` is.

    Device status travels apart from data: a :class:`~drivers.messages.DeviceStatus` keeps its
    place in the order but is never evicted by data, so a burst cannot hide a link change. At most
    ``status_backlog`` undelivered statuses are held per device; beyond that the oldest of that
    device is discarded (counted in :attr:`status_coalesced`), so the queue stays bounded while the
    consumer still gets every device's latest state. :attr:`status` holds the latest status put
    per device, for a consumer that only wants the current state.
    """

    def __init__(
        self,
        callback: Callable[[Any], None] | None = None,
        maxsize: int = 1024,
        stats: DriverStats | None = None,
        status_backlog: int = 8,
        latest: tuple[type, ...] = (),
    ) -> None:
        if isinstance(maxsize, bool) or not isinstance(maxsize, int) or maxsize < 1:
            raise ValueError(f"maxsize must be an int >= 1, got {maxsize!r}")
        if isinstance(status_backlog, bool) or not isinstance(status_backlog, int) or status_backlog < 1:
            raise ValueError(f"status_backlog must be an int >= 1, got {status_backlog!r}")
        self.callback = callback
        self.maxsize = maxsize
        self.status_backlog = status_backlog
        self.stats = stats if stats is not None else DriverStats()
        self.status: dict[str, DeviceStatus] = {}
        self.status_coalesced = 0
        self._items: collections.deque[Any] = collections.deque()
        self._data = 0  # data messages (not DeviceStatus) in _items
        self._pending: collections.Counter[str] = collections.Counter()  # queued statuses per device
        self.latest = tuple(latest)
        self.superseded = 0
        self.latest_puts = 0  # ``latest`` messages put so far (:meth:`wait_for_latest`)
        self._queued_latest: dict[type, Any] = {}  # per ``latest`` type, the one queued
        self._dead: set[int] = set()  # ids of superseded messages still in _items (skipped when reached)
        lock = threading.RLock()
        self._cond = threading.Condition(lock)
        self._latest_cond = threading.Condition(lock)  # wakes only :meth:`wait_for_latest`

    def put(self, msg: Any) -> None:
        is_status = isinstance(msg, DeviceStatus)
        if is_status:
            self.status[msg.device] = msg
        if self.callback is not None:
            try:
                self.callback(msg)
            except Exception:  # a consumer bug must not kill the reader thread
                log.exception("sink callback raised on %r", type(msg).__name__)
                self.stats.incr("callback_errors")
            return
        with self._cond:
            if is_status:
                self._put_status(msg)
            else:
                if self.latest and isinstance(msg, self.latest):
                    self._supersede(msg)
                    self.latest_puts += 1
                    self._latest_cond.notify_all()
                if self._data >= self.maxsize:
                    self._evict_oldest_data()
                self._items.append(msg)
                self._data += 1
            self._cond.notify()

    def _supersede(self, msg: Any) -> None:
        old = self._queued_latest.get(type(msg))
        if old is not None:
            self._dead.add(id(old))  # left in place (removing it is a scan), skipped when reached
            self._data -= 1
            self.superseded += 1
        self._queued_latest[type(msg)] = msg

    def _put_status(self, msg: DeviceStatus) -> None:
        if self._pending[msg.device] >= self.status_backlog:
            for i, old in enumerate(self._items):
                if isinstance(old, DeviceStatus) and old.device == msg.device:
                    del self._items[i]
                    self._pending[msg.device] -= 1
                    self.status_coalesced += 1
                    break
        self._items.append(msg)
        self._pending[msg.device] += 1

    def _evict_oldest_data(self) -> None:
        # statuses ahead of it are few (status_backlog per device), so the scan is short
        for i, old in enumerate(self._items):
            if not isinstance(old, DeviceStatus) and id(old) not in self._dead:
                del self._items[i]
                self._took(old)
                self.stats.incr("drops")
                return

    def _took(self, msg: Any) -> None:
        if isinstance(msg, DeviceStatus):
            self._pending[msg.device] -= 1
        else:
            self._data -= 1
            if self._queued_latest.get(type(msg)) is msg:
                del self._queued_latest[type(msg)]

    def _pop_live(self) -> Any:
        """The oldest message that was not superseded; None when only superseded ones were left."""
        while self._items:
            msg = self._items.popleft()
            if id(msg) in self._dead:
                self._dead.discard(id(msg))
                continue
            self._took(msg)
            return msg
        return None

    def get(self, timeout: float | None = None) -> Any:
        """The oldest queued message; waits up to ``timeout`` s (forever if ``None``).

        Raises ``queue.Empty`` when nothing arrives in time.
        """
        with self._cond:
            while True:
                if not self._cond.wait_for(lambda: self._items, timeout=timeout):
                    raise queue.Empty
                msg = self._pop_live()
                if msg is not None:
                    return msg

    def drain(self) -> list[Any]:
        """All queued messages, oldest first, leaving the queue empty."""
        with self._cond:
            items = [m for m in self._items if id(m) not in self._dead] if self._dead else list(self._items)
            self._items.clear()
            self._data = 0
            self._pending.clear()
            self._queued_latest.clear()
            self._dead.clear()
            return items

    def drain_ahead_of_latest(self) -> list[Any]:
        """The queued messages ahead of the first queued ``latest`` one (all of them when none
        is), oldest first, leaving that one and what follows it queued. No later :meth:`put`
        reorders these: a newer ``latest`` message supersedes the queued one and is queued
        behind them."""
        with self._cond:
            out = []
            while self._items:
                msg = self._items[0]
                if id(msg) in self._dead:
                    self._items.popleft()
                    self._dead.discard(id(msg))
                    continue
                if self.latest and isinstance(msg, self.latest):
                    break
                self._items.popleft()
                self._took(msg)
                out.append(msg)
            return out

    def wait_for_latest(self, seen: int, timeout: float) -> int:
        """Wait until more than ``seen`` ``latest`` messages were put (or ``timeout`` s passed);
        returns :attr:`latest_puts` (a consumer that takes the newest frame as it arrives waits
        here instead of polling)."""
        with self._latest_cond:
            self._latest_cond.wait_for(lambda: self.latest_puts > seen, timeout=timeout)
            return self.latest_puts

    def qsize(self) -> int:
        with self._cond:
            return len(self._items) - len(self._dead)

    def __len__(self) -> int:
        return self.qsize()

    def __bool__(self) -> bool:  # an empty sink is still a sink (``sink or default`` must not replace it)
        return True


class StaleWatchdog:
    """Turns silence into ``DeviceStatus`` transitions.

    ``feed`` on each valid message: the first one, and the first after being stale, emit
    ``LinkState.OK``. ``check`` (called periodically by the reader loop) emits ``LinkState.STALE``
    once when no valid message has come for more than ``timeout_s`` — counted from construction
    (or :meth:`reset`) if none ever came, so a device that never speaks is reported too.

    Silence is counted in the reader's own time: when two checks are more than ``timeout_s / 2``
    apart, the reader itself did not run (a starved process: other programs, the interpreter lock),
    and what it could not see is not the device's silence; only ``timeout_s / 2`` of that gap
    counts (each one in ``stats.reader_stalls``). A device that stops is still reported, a little
    later when the process is starved; a busy process never turns a healthy device STALE. A check
    made right after reading everything the port held (``check(now, just_read=True)``, the serial
    readers) counts the whole gap: whatever the device sent meanwhile was just read.
    """

    def __init__(
        self,
        device: str,
        timeout_s: float,
        emit: Callable[[DeviceStatus], None],
        clock: Clock = time.monotonic,
        stats: DriverStats | None = None,
    ) -> None:
        check_number("timeout_s", timeout_s, positive=True)
        self.device = device
        self.timeout_s = float(timeout_s)
        self._emit = emit
        self._clock = clock
        self._stats = stats
        self._lock = threading.Lock()
        self._last = self._last_check = clock()
        self._max_gap_s = self.timeout_s / 2  # of a gap between two checks, what counts as silence
        self._state: LinkState | None = None  # None: nothing heard yet and not stale yet

    @property
    def state(self) -> LinkState | None:
        return self._state

    def reset(self, t: float | None = None) -> None:
        """Restart the silence timer (e.g. after reopening a port), keeping the current state."""
        with self._lock:
            self._last = self._last_check = self._clock() if t is None else t

    def feed(self, t: float | None = None) -> None:
        t = self._clock() if t is None else t
        with self._lock:
            self._last = t
            changed = self._state is not LinkState.OK
            self._state = LinkState.OK
        if changed:
            self._emit(DeviceStatus(t_host=t, device=self.device, state=LinkState.OK))

    def check(self, now: float | None = None, *, just_read: bool = False) -> None:
        now = self._clock() if now is None else now
        with self._lock:
            previous = self._last_check
            gap, self._last_check = now - previous, max(now, previous)
            stalled = gap > self._max_gap_s and not just_read
            if stalled and self._last <= previous:  # the reader did not run: part of the gap is not silence
                self._last = min(self._last + gap - self._max_gap_s, now)
            silent = now - self._last
            fresh = self._state is LinkState.STALE or silent <= self.timeout_s
            if not fresh:
                self._state = LinkState.STALE
        if stalled and self._stats is not None:
            self._stats.incr("reader_stalls")
        if fresh:
            return
        if self._stats is not None:
            self._stats.incr("stale_events")
        self._emit(
            DeviceStatus(
                t_host=now,
                device=self.device,
                state=LinkState.STALE,
                detail=f"no valid message for {silent:.3f} s (timeout {self.timeout_s:g} s)",
            )
        )


class Backoff:
    """Exponential reconnect delays: ``initial``, ``initial*factor``, ... capped at ``maximum`` (s)."""

    def __init__(self, initial: float = 0.05, factor: float = 2.0, maximum: float = 2.0) -> None:
        check_number("initial", initial, positive=True)
        check_number("maximum", maximum, positive=True)
        if not (isinstance(factor, (int, float)) and math.isfinite(factor) and factor >= 1.0):
            raise ValueError(f"factor must be a finite number >= 1, got {factor!r}")
        if maximum < initial:
            raise ValueError(f"maximum ({maximum}) must be >= initial ({initial})")
        self.initial = float(initial)
        self.factor = float(factor)
        self.maximum = float(maximum)
        self._next = self.initial

    def next(self) -> float:
        delay = self._next
        self._next = min(self._next * self.factor, self.maximum)
        return delay

    def reset(self) -> None:
        self._next = self.initial


class DeliveryOptions(TypedDict, total=False):
    """The options of :class:`DriverOptions` that :func:`drivers.registry.make_driver` passes on."""

    callback: Callable[[Any], None] | None
    maxsize: int
    clock: Clock


class DriverOptions(DeliveryOptions, total=False):
    """The keyword options every driver takes: ``SomeDriver(config, **options)``.

    ``name``: the device name in statuses and messages (default ``config.name`` if the config has
    one, else the class's ``default_name``); ``sink``: where messages go (e.g. one sink shared by
    all drivers), else a new :class:`MessageSink` of ``maxsize`` (default ``default_maxsize``)
    around ``callback``; ``clock``: the host clock (``time.monotonic``).
    """

    name: str
    sink: MessageSink | None


class Driver(abc.ABC):
    """A device driver: one reader thread running :meth:`_run` until stopped.

    Subclasses implement ``_run(stop_event)``: loop until ``stop_event`` is set, read, parse,
    and call :meth:`_publish` for each valid message and :meth:`_emit_status` for link changes.
    ``_run`` must return promptly (within about its read timeout) once ``stop_event`` is set.

    A subclass declares what it is built from and what it counts, and inherits the constructor
    ``Driver(config, **options)`` (options: :class:`DriverOptions`):

    - ``config_class``: the configuration dataclass (checked on construction);
    - ``default_name`` / ``default_maxsize``: the name and queue size unless given;
    - ``counters``: counters added to :attr:`DriverStats.FIELDS`, collected along the class
      hierarchy (a subclass lists only its own).

    :meth:`probe` opens the device once and raises :class:`~drivers.errors.DeviceOpenError`
    (naming the device, the reason and the fix) when it cannot; the reader thread itself never
    raises and keeps retrying a device that disappears.
    """

    config_class: ClassVar[type | None] = None
    default_name: ClassVar[str] = "device"
    default_maxsize: ClassVar[int] = 1024
    counters: ClassVar[tuple[str, ...]] = ()

    def __init__(
        self,
        config: Any = None,
        *,
        name: str | None = None,
        callback: Callable[[Any], None] | None = None,
        maxsize: int | None = None,
        sink: MessageSink | None = None,
        clock: Clock = time.monotonic,
        stats: DriverStats | None = None,
    ) -> None:
        cls = type(self)
        if cls.config_class is not None and not isinstance(config, cls.config_class):
            raise ValueError(f"config must be a {cls.config_class.__name__}, got {type(config).__name__}")
        name = name or getattr(config, "name", None) or cls.default_name
        if not isinstance(name, str) or not name:
            raise ValueError(f"name must be a non-empty string, got {name!r}")
        self.config = config
        self.name = name
        self.clock = clock
        self.stats = stats if stats is not None else DriverStats(cls.declared_counters())
        size = maxsize if maxsize is not None else cls.default_maxsize
        self.sink = sink if sink is not None else MessageSink(callback, size, self.stats)
        self.last_error: BaseException | None = None
        self._stop_event = threading.Event()
        self._thread: threading.Thread | None = None

    @classmethod
    def declared_counters(cls) -> tuple[str, ...]:
        """The ``counters`` declared by this class and its bases, base classes first."""
        names: list[str] = []
        for klass in reversed(cls.__mro__):
            names += klass.__dict__.get("counters", ())
        return tuple(dict.fromkeys(names))

    def probe(self) -> None:  # noqa: B027 - a default that does nothing: not every driver has a device to probe
        """Open the device once and close it again; raise ``DeviceOpenError`` if it cannot open.

        The base class has nothing to open; drivers with a port or bus override this.
        """

    # lifecycle -----------------------------------------------------------------------------
    def start(self) -> Self:
        if self.running:
            raise RuntimeError(f"driver {self.name!r} is already running")
        self._stop_event = threading.Event()
        self._thread = threading.Thread(target=self._thread_main, name=f"driver-{self.name}", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        """Ask the reader loop to finish and join it; logs a warning if it outlives ``timeout``."""
        self._stop_event.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)
            if thread.is_alive():
                log.warning("driver %r did not stop within %.1f s", self.name, timeout)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def __enter__(self) -> Driver:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _thread_main(self) -> None:
        try:
            self._run(self._stop_event)
        except Exception as exc:  # last line of defence: record, never propagate
            self.last_error = exc
            log.exception("driver %r reader loop crashed", self.name)

    @abc.abstractmethod
    def _run(self, stop_event: threading.Event) -> None:
        """The reader loop."""

    # helpers for subclasses --------------------------------------------------------------
    def _publish(self, msg: Any) -> None:
        """Count and deliver one valid message."""
        self.stats.incr("messages")
        self.sink.put(msg)

    def _emit_status(self, state: LinkState, detail: str = "") -> None:
        self.sink.put(DeviceStatus(t_host=self.clock(), device=self.name, state=state, detail=detail))

    def _make_watchdog(self, timeout_s: float) -> StaleWatchdog:
        """A watchdog for this driver that emits into its sink and counts ``stale_events``."""
        return StaleWatchdog(self.name, timeout_s, self.sink.put, clock=self.clock, stats=self.stats)
