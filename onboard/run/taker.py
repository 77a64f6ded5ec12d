"""Taking what arrives off the live queue while the pipeline works on a message.

The loop (:mod:`onboard.run.runtime`) takes messages off the queue when it has fed what it took
before and as it reaches a frame (where it decides which queued frame is fed next: the newest),
and records what it takes. While the pipeline works on one frame (a tenth of a second to a
second on a loaded machine) what arrives waits in the queue, and a kill would lose it.
:class:`EarlyTaker` takes, from its own thread while the loop feeds a message, what is queued
ahead of the queued frame (:meth:`drivers.base.MessageSink.drain_ahead_of_latest`): messages
whose place in the order no decision on frames can change, since a newer frame supersedes the
queued one and is queued behind them. They go through the loop's own take (recorded, behind
what it took before), so the order fed and recorded is the one the loop alone would give, only
sooner: what waits in the queue is at most what arrived since the newest frame.

With the runtime's worker (superpixels and features ahead) the take also hands over a frame:
while no frame is taken ahead of the one being fed, everything queued is taken, the newest frame
with it, and the worker starts on that frame at once (:meth:`onboard.run.runtime.Runtime._early_drain`).
The taker wakes as each frame is put (``MessageSink.wait_for_latest``), so the worker starts on a
frame as it arrives, not at the taker's next turn.
"""
from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["FRAMES_ONLY_EVERY_S", "TAKE_EVERY_S", "EarlyTaker"]

#: seconds between two takes while the loop feeds a message (with a recorder)
TAKE_EVERY_S = 0.02
#: without a recorder only frames are worth taking early: the taker wakes as one arrives, and
#: this often otherwise (it bounds how long the taker takes to see that it must stop)
FRAMES_ONLY_EVERY_S = 0.1


class EarlyTaker:
    """Calls ``take(drain())`` from a thread while the caller is inside :meth:`busy` (never
    outside it, so the caller's own takes need no lock): as :meth:`busy` starts, then every
    ``every_s``, and with ``wake`` also as soon as ``wake(timeout)`` returns (it waits up to
    ``timeout`` for something worth taking: a new frame, ``MessageSink.wait_for_latest``). An
    error there is raised as :meth:`busy` ends. A context manager (the thread starts and stops
    with it)."""

    def __init__(self, drain: Callable[[], list[Any]], take: Callable[[list[Any]], None],
                 every_s: float = TAKE_EVERY_S, wake: Callable[[float], None] | None = None) -> None:
        self.drain, self.take, self.every_s, self.wake = drain, take, every_s, wake
        self.takes = 0  # takes that found something
        self._cond = threading.Condition()
        self._active = self._closing = False
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="early-take", daemon=True)

    def __enter__(self) -> EarlyTaker:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        self._thread.join(timeout=5.0)

    @contextmanager
    def busy(self) -> Iterator[None]:
        """Take while the body runs; when it ends no take is in progress."""
        with self._cond:
            self._active = True
            self._cond.notify_all()
        try:
            yield
        finally:
            with self._cond:  # held by the thread for the whole of a take: none is in progress now
                self._active = False
            error, self._error = self._error, None
            if error is not None:
                raise error

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._active or self._closing)
                if self._closing:
                    return
                try:
                    msgs = self.drain()
                    if msgs:
                        self.take(msgs)
                        self.takes += 1
                except BaseException as exc:  # handed to the loop at the end of busy()
                    self._error = exc
                    self._active = False
                    continue
                if self.wake is None:
                    self._cond.wait(self.every_s)
                    continue
            self.wake(self.every_s)  # not holding the lock: busy() starts and ends meanwhile
