"""A stand-in for the live queue in runtime tests: fixed batches handed out one per ``get`` +
``drain`` (the driver threads' timing, made deterministic)."""
from __future__ import annotations

import queue
import time


class BatchSink:
    """``get`` the first message of the next batch, ``drain`` the rest of it. Empty batches are
    left out. ``block``: an empty queue waits the ``get`` timeout before ``queue.Empty``, as the
    live queue does (so a loop polling it does not spin)."""

    def __init__(self, batches: list[list], *, block: bool = False) -> None:
        self._batches = [list(b) for b in batches if b]
        self._rest: list = []
        self.block = block

    def get(self, timeout: float | None = None):
        if not self._batches:
            if self.block:
                time.sleep(timeout or 0)
            raise queue.Empty
        batch = self._batches.pop(0)
        self._rest = batch[1:]
        return batch[0]

    def drain(self) -> list:
        rest, self._rest = self._rest, []
        return rest

    def __len__(self) -> int:
        return sum(map(len, self._batches)) + len(self._rest)
