"""The drivers in a process of their own (``[runtime] drivers = "process"``).

A driver thread reads its port, checks each message and decides when its device is stale. In the
pipeline's process each of those steps waits for the interpreter lock, which the pipeline thread
holds for most of a frame (``bench.gil``: a 100 Hz driver thread late by 100 ms at p99 beside the
pipeline's thread, 25 ms beside its process; docs/onboard.md). Here the IMU, wheel, bumper and GNSS
drivers that :func:`onboard.core.wiring.build_drivers` makes from the same configuration run in a
child interpreter, which shares no lock with the pipeline:

- Every message is stamped in the child (``t_host`` is ``time.monotonic()``, one clock for all
  the processes of a machine) and its device's staleness is judged there, by the reader.
- What arrived within :data:`BATCH_S` crosses a socket in one pickled batch; one thread here puts
  each message on the runtime's sink in order (150-200 small messages a second).
- The drivers' counters come with the batches, every :data:`COUNTERS_S`, and at the stop.
- The camera stays in this process: its frames are large, and the runtime's queue keeps only the
  newest one.

The child is a fresh interpreter (``python -c``: ``fork`` would copy locks the parent's threads
hold; ``multiprocessing``'s ``spawn`` imports the parent's main module again). It ignores SIGINT,
SIGTERM and SIGHUP, since the parent decides when it stops. It stops its drivers and exits when told,
or when the parent is gone and its socket closes. If the child dies, each of its devices is put on
the sink as ``DISCONNECTED``, with the child's exit code in the detail. The supervisor then sees
the devices gone, as it would see unplugged ones.
"""
from __future__ import annotations

import collections
import signal
import socket
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Connection
from typing import Any

from drivers.base import MessageSink
from drivers.messages import DeviceStatus, LinkState

__all__ = ["BATCH_S", "COUNTERS_S", "START_TIMEOUT_S", "DriverProcess", "RunDrivers"]

#: seconds of messages sent together (at most this much latency added to a message)
BATCH_S = 0.005
#: seconds between two snapshots of the drivers' counters
COUNTERS_S = 1.0
#: seconds the child may take to start and build its drivers (a fresh interpreter)
START_TIMEOUT_S = 60.0


def _child(conn_fd: int) -> None:
    """The child: build the drivers, say ready, start them when told, send what they deliver."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    conn = Connection(conn_fd)
    config, names = conn.recv()
    from onboard.core.wiring import build_drivers

    delivered: collections.deque[Any] = collections.deque()
    try:
        built = build_drivers(config, MessageSink(callback=delivered.append))
        drivers = {n: built[n] for n in names if n in built}
    except Exception as exc:  # a configuration the parent accepted cannot fail here; a driver's own check may
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ready", sorted(drivers)))
    try:
        _serve(conn, drivers, delivered)
    finally:
        for d in drivers.values():
            d.stop()
    try:
        conn.send(("done", _take(delivered), _counters(drivers)))
    except OSError:
        pass  # the parent is gone


def _serve(conn: Connection, drivers: dict[str, Any], delivered: collections.deque[Any]) -> None:
    """Until told to stop or the parent is gone: commands in, batches out."""
    next_counters = 0.0
    while True:
        try:
            if conn.poll(BATCH_S):
                command = conn.recv()
                if command == "stop":
                    return
                if command == "start":
                    for d in drivers.values():
                        d.start()
            batch = _take(delivered)
            counters = None
            if time.monotonic() >= next_counters:
                counters, next_counters = _counters(drivers), time.monotonic() + COUNTERS_S
            if batch or counters is not None:
                conn.send(("messages", batch, counters))
        except (EOFError, OSError):
            return  # the parent is gone


def _take(delivered: collections.deque[Any]) -> list[Any]:
    return [delivered.popleft() for _ in range(len(delivered))]


def _counters(drivers: dict[str, Any]) -> dict[str, dict[str, int]]:
    return {n: d.stats.snapshot() for n, d in drivers.items()}


class DriverProcess:
    """The drivers ``names`` of ``config`` in a child process, delivering into ``sink``.

    Built, it starts the child, which builds the drivers (:meth:`wait_ready`); :meth:`start` starts
    them and the thread that puts their messages on ``sink``; :meth:`stop` stops them and waits for
    the child; :meth:`counters` are the drivers' latest counters, by device.
    """

    def __init__(self, config: Any, names: list[str], sink: MessageSink) -> None:
        self.names, self.sink = list(names), sink
        ours, theirs = socket.socketpair()
        self._process = subprocess.Popen(
            [sys.executable, "-c", f"from onboard.run.driver_process import _child; _child({theirs.fileno()})"],
            pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL)
        theirs.close()
        self._conn = Connection(ours.detach())
        self._conn.send((config, self.names))
        self._ready = False
        self._reader = threading.Thread(target=self._read, name="driver-process", daemon=True)
        self._counters: dict[str, dict[str, int]] = {}
        self.failure: str | None = None  # why the child ended before it was told to

    def wait_ready(self, timeout_s: float = START_TIMEOUT_S) -> None:
        """Wait for the child to have built its drivers; ``RuntimeError`` saying why it did not."""
        if self._ready:
            return
        try:
            if not self._conn.poll(timeout_s):
                raise TimeoutError(f"not ready within {timeout_s:g} s")
            reply = self._conn.recv()
        except (EOFError, OSError, TimeoutError) as exc:
            self._kill()
            raise RuntimeError(f"the drivers' process did not start: {exc or 'it exited'}") from None
        if reply[0] != "ready":
            self._kill()
            raise RuntimeError(f"the drivers' process could not build its drivers: {reply[1]}")
        self._ready = True

    def start(self) -> None:
        self.wait_ready()
        self._reader.start()
        self._conn.send("start")

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the drivers; what they delivered before is on the sink when this returns."""
        try:
            self._conn.send("stop")
        except OSError:
            pass
        if self._reader.is_alive():
            self._reader.join(timeout_s)
        try:
            self._process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self._kill()
        self._conn.close()

    def counters(self) -> dict[str, dict[str, int]]:
        return dict(self._counters)

    @property
    def pid(self) -> int:
        return self._process.pid

    def _read(self) -> None:
        while True:
            try:
                kind, batch, counters = self._conn.recv()
            except (EOFError, OSError):
                self._lost()
                return
            for msg in batch:
                self.sink.put(msg)
            if counters is not None:
                self._counters = counters
            if kind == "done":
                return

    def _lost(self) -> None:
        """The child ended unasked: every device of it is gone, and says so on the sink."""
        code = self._process.poll()
        if code is None:
            try:
                code = self._process.wait(1.0)
            except subprocess.TimeoutExpired:
                code = None
        self.failure = f"the drivers' process exited (code {code})"
        now = time.monotonic()
        for name in self.names:
            self.sink.put(DeviceStatus(now, name, LinkState.DISCONNECTED, self.failure))

    def _kill(self) -> None:
        if self._process.poll() is None:
            self._process.kill()
        self._process.wait(5.0)


class RunDrivers:
    """A run's drivers, started and stopped together: ``here`` (threads of this process) and,
    with ``process``, those of the child. :meth:`for_config` splits them as ``runtime.drivers`` says."""

    def __init__(self, here: dict[str, Any], process: DriverProcess | None = None,
                 order: list[str] | None = None) -> None:
        self.here, self.process = here, process
        self.order = order or [*here, *(process.names if process is not None else [])]

    @classmethod
    def for_config(cls, config: Any, drivers: dict[str, Any], sink: MessageSink) -> RunDrivers:
        """``runtime.drivers = "process"``: every driver but the camera in a child (started and
        ready when this returns; ``RuntimeError`` when it cannot start)."""
        if config.runtime.drivers != "process":
            return cls(dict(drivers))
        process = DriverProcess(config, [n for n in drivers if n != "camera"], sink)
        process.wait_ready()
        return cls({n: d for n, d in drivers.items() if n == "camera"}, process, list(drivers))

    def start(self) -> None:
        for d in self.here.values():
            d.start()
        if self.process is not None:
            self.process.start()

    def stop(self) -> None:
        for d in self.here.values():
            d.stop()
        if self.process is not None:
            self.process.stop()

    def counters(self) -> dict[str, dict[str, int]]:
        theirs = self.process.counters() if self.process is not None else {}
        mine = {n: d.stats.snapshot() for n, d in self.here.items()}
        return {n: mine[n] if n in mine else theirs.get(n, {}) for n in self.order}
