"""Running as a service: stop signals that finish the session, the systemd watchdog, checkpoints.

- :class:`StopSignals`: while active, SIGINT, SIGTERM and SIGHUP set :attr:`StopSignals.stopping`
  instead of killing the process, so the loop ends and the session is finished (recording
  footer, video, model, ``summary.json``, the summary printed). A second signal stops at once
  (``SystemExit`` with the same code: ``finally`` blocks still close the recording). The exit
  code after a signal is ``128 + signal number``: 130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP
  (``deploy/inbc-onboard.service`` lists them as ``SuccessExitStatus``).
- :class:`Watchdog`: ``sd_notify`` through the ``sdnotify`` package: ``READY=1`` once the
  devices are checked, ``WATCHDOG=1`` from the loop at half of systemd's ``WatchdogSec``, a
  one-line ``STATUS=``, ``STOPPING=1``. Without ``NOTIFY_SOCKET`` (not under systemd) it does
  nothing.
- :class:`Checkpointer`: saves the model every ``output.checkpoint_s`` seconds through
  ``onboard.core.persistence.save_model`` (``inbc.model_file``: fsync'd temporary file, rename, fsync of the
  folder), so a SIGKILL or a power loss loses at most one period.
"""
from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import Any

__all__ = [
    "EXIT_DEVICE_MISSING",
    "EXIT_DEVICE_SILENT",
    "EXIT_TRUNCATED",
    "EXIT_USAGE",
    "Checkpointer",
    "StopSignals",
    "Watchdog",
]

#: what ``signal.signal`` takes and returns
SignalHandler = Callable[[int, FrameType | None], Any] | int | signal.Handlers | None

#: exit codes of ``python -m onboard`` (besides 0 and 128 + signal number after a stop signal)
EXIT_USAGE = 2  # a bad configuration, argument or input file
EXIT_TRUNCATED = 3  # replay: a truncated recording, replayed as far as it goes (onboard.run.replay)
EXIT_DEVICE_MISSING = 4  # run: a required device cannot be opened at start-up (without --allow-missing)
EXIT_DEVICE_SILENT = 5  # run: a required device opened but never delivered (without --allow-missing)


class StopSignals:
    """SIGINT/SIGTERM -> :attr:`stopping` (see the module docstring). A context manager; outside
    the main thread (where Python cannot install handlers) it only provides the event."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)  # SIGHUP: the terminal or the session went away

    def __init__(self, say: Callable[[str], None] | None = None) -> None:
        self.stopping = threading.Event()
        self.signum: int | None = None
        self.say = say
        self._previous: dict[int, SignalHandler] = {}

    @property
    def exit_code(self) -> int | None:
        """``128 + signum`` once a signal arrived, else None."""
        return None if self.signum is None else 128 + self.signum

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.stopping.is_set():
            raise SystemExit(128 + signum)
        self.signum = signum
        self.stopping.set()
        if self.say is not None:
            self.say(f"{signal.Signals(signum).name}: finishing the session (again to stop at once)")

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, h in self._previous.items():
            signal.signal(s, h)
        self._previous.clear()


class Watchdog:
    """systemd notifications (see the module docstring); every method is a no-op off systemd."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self._notifier = None
        self.interval_s = 1.0
        if os.environ.get("NOTIFY_SOCKET"):
            import sdnotify

            # debug=True: the notifier raises instead of swallowing, so a full socket is counted.
            try:
                self._notifier = sdnotify.SystemdNotifier(debug=True)
            except OSError:  # NOTIFY_SOCKET names no socket: not under systemd after all
                self._notifier = None
            else:
                # Never block the loop on systemd: a datagram that does not fit the socket's
                # queue is dropped (the next ping carries the same news).
                self._notifier.socket.setblocking(False)
            usec = os.environ.get("WATCHDOG_USEC", "")
            if usec.isdigit() and int(usec) > 0:
                self.interval_s = min(1.0, int(usec) / 2e6)
        self._last = -float("inf")
        self.dropped = 0

    @property
    def active(self) -> bool:
        return self._notifier is not None

    def notify(self, state: str) -> None:
        if self._notifier is not None:
            try:
                self._notifier.notify(state)
            except OSError:  # full (BlockingIOError) or gone: dropped, never waited for
                self.dropped += 1

    def ready(self, status: str = "") -> None:
        self.notify("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def ping(self, status: Callable[[], str] | str = "") -> None:
        """``WATCHDOG=1`` (and the status, a callable called only then) at most every
        ``interval_s``; call it from the loop."""
        now = self.clock()
        if self._notifier is not None and now - self._last >= self.interval_s:
            self._last = now
            text = status() if callable(status) else status
            self.notify("WATCHDOG=1" + (f"\nSTATUS={text}" if text else ""))

    def stopping(self) -> None:
        self.notify("STOPPING=1")


class Checkpointer:
    """Saves ``save(path)`` every ``every_s`` seconds (0: never); ``save`` makes it durable.

    ``save`` raising ``ValueError`` means nothing to save yet (the projector is still warming
    up); the next period tries again.
    """

    def __init__(self, save: Callable[[Path], Path], path: Path, every_s: float, *,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.save_fn, self.path, self.every_s, self.clock = save, Path(path), float(every_s), clock
        self._last = clock()
        self.saved = 0

    def maybe(self, now: float | None = None) -> bool:
        now = self.clock() if now is None else now
        if self.every_s <= 0 or now - self._last < self.every_s:
            return False
        self._last = now
        return self.save()

    def save(self) -> bool:
        try:
            self.save_fn(self.path)
        except ValueError:
            return False
        self.saved += 1
        return True
