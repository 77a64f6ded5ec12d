"""A stop request that a signal handler can set without a lock, and the handlers that set it.

``threading.Event.set`` takes the event's lock. A handler that calls it runs on the main thread
between two bytecodes, and when the main thread was interrupted inside ``Event.wait`` (which holds
that same lock for a moment) the handler waits for a lock its own thread holds: the process never
exits, and a second signal meets the same lock. :class:`StopFlag` is set by a plain assignment
and waits in short sleeps, so a handler never blocks.

:func:`stop_on_signals` installs the handlers of an emulator process: the first SIGTERM or SIGINT
sets the flag and gives the process ``grace_s`` to finish (its summary printed, its ports closed)
before it exits anyway; a second one exits at once (status ``128 + signal``).
"""
from __future__ import annotations

import os
import signal
import time

__all__ = ["StopFlag", "stop_on_signals"]

#: how long :meth:`StopFlag.wait` sleeps between two looks at the flag
POLL_S = 0.02


class StopFlag:
    """An ``Event``-like flag (``set``, ``clear``, ``is_set``, ``wait``) that takes no lock."""

    def __init__(self) -> None:
        self._set = False

    def set(self) -> None:
        self._set = True

    def clear(self) -> None:
        self._set = False

    def is_set(self) -> bool:
        return self._set

    def wait(self, timeout: float | None = None) -> bool:
        """Sleep until the flag is set or ``timeout`` s have passed; returns the flag."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._set:
            left = POLL_S if deadline is None else deadline - time.monotonic()
            if left <= 0:
                break
            time.sleep(min(left, POLL_S))
        return self._set


def stop_on_signals(flag: StopFlag, grace_s: float = 5.0,
                    signals: tuple[int, ...] = (signal.SIGTERM, signal.SIGINT)) -> None:
    """First signal: ``flag.set()`` and an exit ``grace_s`` later whatever the process is doing
    (``SIGALRM``); second signal: exit at once. Call from the main thread."""

    def _handle(signum: int, _frame: object) -> None:
        if flag.is_set():
            os._exit(128 + signum)
        flag.set()
        signal.signal(signal.SIGALRM, lambda *_: os._exit(128 + signum))  # the grace is over
        signal.setitimer(signal.ITIMER_REAL, grace_s)

    for sig in signals:
        signal.signal(sig, _handle)
