"""What a power cut can lose of a recording: at most one period, whatever the drive's data rate.

The SDK's MCAP writer keeps the chunk it is filling in memory (on disk only its header, with a
placeholder length) until the chunk reaches its size, so a slow channel or a short drive can
hold many seconds that a SIGKILL or a power cut loses. :class:`ChunkFlusher` closes the open
chunk (``MCAPWriter.flush``: chunk and message indexes written, buffers emptied) and fsyncs
the file every ``period_s`` from a daemon thread, so what is older than one period is on the
disk, in whole chunks the reader (:mod:`onboard.recording.mcap_salvage`) recovers. A failing flush (the
disk full) is kept in :attr:`ChunkFlusher.error` for the writer's owner to act on.
"""
from __future__ import annotations

import os
import threading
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
    """Flushes the writer given to :meth:`watch` every ``period_s`` (``0``: never) under ``lock``.

    The owner holds ``lock`` while it opens or closes writers, and calls :meth:`watch` with each
    new one (``None`` when there is none) and :meth:`stop` at the end.
    """

    def __init__(self, period_s: float, lock: threading.Lock) -> None:
        self.period_s = float(period_s)
        self.lock = lock
        self.flushes = 0
        self.error: str | None = None
        self._writer: Any = None
        self._fd: int | None = None
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        if self.period_s > 0:
            self._thread = threading.Thread(target=self._run, name="mcap-flush", daemon=True)
            self._thread.start()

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

    def _run(self) -> None:
        while not self._stopping.wait(self.period_s):
            with self.lock:
                self.flush()

    def stop(self) -> None:
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        with self.lock:
            self.watch(None, None)
