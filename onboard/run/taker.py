"""Taking proprioception off the live queue while the pipeline works on a frame.

The loop (:mod:`onboard.run.runtime`) takes messages off the queue when it has fed what it took
before and as it reaches a frame (where it decides which queued frame is fed next: the newest),
and records what it takes. While the pipeline works on one frame (a tenth of a second to a
second on a loaded machine) what arrives waits in the queue, and a kill would lose it.
:class:`EarlyTaker` takes, from its own thread while the loop is inside a frame, what is queued
ahead of the queued frame (:meth:`drivers.base.MessageSink.drain_ahead_of_latest`): messages
whose place in the order no decision on frames can change, since a newer frame supersedes the
queued one and is queued behind them. They go through the loop's own take (recorded, behind
what it took before), so the order fed and recorded is the one the loop alone would give, only
sooner: what waits in the queue is at most what arrived since the newest frame.
"""
from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["TAKE_EVERY_S", "EarlyTaker"]

#: seconds between two takes while the loop is inside a frame
TAKE_EVERY_S = 0.02


class EarlyTaker:
    """Calls ``take(drain())`` every ``every_s`` from a thread, while the caller is inside
    :meth:`busy` (never outside it, so the caller's own takes need no lock); an error there is
    raised as :meth:`busy` ends. A context manager (the thread starts and stops with it)."""

    def __init__(self, drain: Callable[[], list[Any]], take: Callable[[list[Any]], None],
                 every_s: float = TAKE_EVERY_S) -> None:
        self.drain, self.take, self.every_s = drain, take, every_s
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
        with self._cond:
            while True:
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
                self._cond.wait(self.every_s)
