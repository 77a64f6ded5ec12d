"""What a power cut can lose of a recording: at most one period, whatever the drive's data rate.

The SDK's MCAP writer keeps the chunk it is filling in memory (on disk only its header, with a
placeholder length) until the chunk reaches its size, so a slow channel or a short drive can
hold many seconds that a SIGKILL or a power cut loses. :class:`ChunkFlusher` closes the open
chunk (``MCAPWriter.flush``: chunk and message indexes written, buffers emptied) and fsyncs
the file from a daemon thread, on time for what was written: every message is on the disk
within ``period_s`` of its arrival (an input's receipt on the host, which the recorder passes
as its age; any other message's logging). The flush starts ``period_s`` after the oldest
arrival not yet on the disk, less a reserve for the flush itself (a quarter of the period, or
twice the longest of the latest flushes when that is more, at most half the period), and
never sooner than a quarter of the period after the previous flush ended, so inputs that reach
the recorder late (a pipeline behind the devices) make it flush more often, not without pause.
Nothing written, nothing to flush. In a steady drive the chunk is closed about every
three quarters of the period. A failing flush (the disk full) is kept in
:attr:`ChunkFlusher.error` for the writer's owner to act on; the disk is in whole chunks the
reader (:mod:`onboard.recording.mcap_salvage`) recovers.
"""
from __future__ import annotations

import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["ChunkFlusher", "fsync_folder"]


def fsync_folder(folder: Path) -> None:
    """Make a file's creation in ``folder`` durable (its directory entry on the disk)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class ChunkFlusher:
    """Flushes the writer given to :meth:`watch` under ``lock``, each message on the disk within
    ``period_s`` of its arrival (``0``: never; see the module docstring).

    The owner calls :meth:`written` after each message it logs, holds ``lock`` while it opens or
    closes writers, calls :meth:`watch` with each new one (``None`` when there is none) and
    :meth:`stop` at the end. ``clock``: monotonic seconds (a test may pass its own).
    """

    #: flushes whose duration sets the reserve (the latest)
    DURATIONS_KEPT = 8

    def __init__(self, period_s: float, lock: threading.Lock, clock: Callable[[], float] = time.monotonic) -> None:
        self.period_s = float(period_s)
        self.lock = lock
        self.clock = clock
        self.flushes = 0
        self.error: str | None = None
        self.durations: deque[float] = deque(maxlen=self.DURATIONS_KEPT)  # seconds each flush took
        self._writer: Any = None
        self._fd: int | None = None
        self._due = math.inf  # when the next flush must start (inf: nothing written since the last)
        self._ended = -math.inf  # when the last flush ended
        self._cond = threading.Condition()
        self._stopping = False
        self._thread: threading.Thread | None = None
        if self.period_s > 0:
            self._thread = threading.Thread(target=self._run, name="mcap-flush", daemon=True)
            self._thread.start()

    @property
    def reserve_s(self) -> float:
        """How long before a message's deadline its flush starts (the flush's own time)."""
        longest = max(self.durations, default=0.0)
        return min(self.period_s / 2, max(self.period_s / 4, 2 * longest))

    def written(self, age_s: float = 0.0) -> None:
        """A message was logged, which arrived ``age_s`` seconds ago (``0``: now; a negative or
        non-finite age counts as now): its flush is due ``period_s`` after its arrival, less
        :attr:`reserve_s`."""
        if self._thread is None:
            return
        age = age_s if math.isfinite(age_s) and age_s > 0 else 0.0
        due = self.clock() - age + self.period_s - self.reserve_s
        if due >= self._due:  # a flush is due earlier already (read without the lock: only ever lowered there)
            return
        with self._cond:
            if due < self._due:
                self._due = due
                self._cond.notify()

    def watch(self, writer: Any, path: Path | None) -> None:
        """Flush ``writer`` (writing ``path``) from now on; call it holding ``lock``."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        self._writer = writer
        if writer is not None and path is not None:
            self._fd = os.open(path, os.O_RDONLY)  # fsync on any descriptor syncs the file's data

    def flush(self) -> None:
        """One flush now (holding ``lock``); a failure is kept in :attr:`error`."""
        if self._writer is None or self.error is not None:
            return
        try:
            self._writer.flush()
            if self._fd is not None:
                os.fsync(self._fd)
            self.flushes += 1
        except (OSError, RuntimeError) as exc:  # the SDK raises RuntimeError for a failed write
            self.error = str(exc).splitlines()[0] if str(exc) else type(exc).__name__

    def _start_at(self) -> float:
        return max(self._due, self._ended + self.period_s / 4)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._stopping and self.clock() < self._start_at():
                    wait = self._start_at() - self.clock()
                    self._cond.wait(wait if math.isfinite(wait) else None)
                if self._stopping:
                    return
                self._due = math.inf  # what is logged from now on may miss this flush: due again
            start = self.clock()
            with self.lock:
                self.flush()
            self._ended = self.clock()
            self.durations.append(self._ended - start)

    def stop(self) -> None:
        with self._cond:
            self._stopping = True
            self._cond.notify()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        with self.lock:
            self.watch(None, None)
