"""The process falling behind, said as its own condition: never a device's, never a pause.

On a busy vehicle computer the loop may get less CPU than it needs (a planner, a logger, other
drivers). Then camera frames are dropped at the source (newest kept) and the map lags; the devices
are fine. :class:`LagMonitor` looks at the frames offered and dropped over a window and says, once
when it starts and once when it ends, that the process is behind, with its CPU share (the cores
it used) and the machine's load, so a person sees the cause beside the symptom.
"""
from __future__ import annotations

import os
import time
from collections.abc import Callable

__all__ = ["LagMonitor"]


class LagMonitor:
    """``update(offered, dropped)`` with the running totals of camera frames; every ``window_s``
    the window's share of dropped frames is compared with ``behind_share``: above it the process
    is behind (``say`` once, counted in :attr:`events`), at or below it again it has caught up.

    ``cpu``/``clock``: the process's CPU seconds and the host clock (for tests).
    """

    def __init__(self, window_s: float = 5.0, behind_share: float = 0.5, *, say: Callable[[str], None] = print,
                 clock: Callable[[], float] = time.monotonic, cpu: Callable[[], float] = time.process_time,
                 load: Callable[[], float] = lambda: os.getloadavg()[0]) -> None:
        if not window_s > 0:
            raise ValueError(f"window_s must be > 0, got {window_s!r}")
        if not 0 < behind_share < 1:
            raise ValueError(f"behind_share must be in (0, 1), got {behind_share!r}")
        self.window_s, self.behind_share = float(window_s), float(behind_share)
        self.say, self.clock, self.cpu, self.load = say, clock, cpu, load
        self.behind = False
        self.events = 0  # times the process fell behind
        self.last: dict[str, float] = {}  # the latest window: offered, dropped, cpu_cores, load
        self._t, self._cpu = clock(), cpu()
        self._offered = self._dropped = 0

    def update(self, offered: int, dropped: int) -> None:
        now = self.clock()
        if now - self._t < self.window_s:
            return
        cpu = self.cpu()
        n_offered, n_dropped = offered - self._offered, dropped - self._dropped
        cores = (cpu - self._cpu) / (now - self._t)
        self.last = {"offered": n_offered, "dropped": n_dropped, "cpu_cores": round(cores, 2),
                     "load": round(self.load(), 2)}
        self._t, self._cpu, self._offered, self._dropped = now, cpu, offered, dropped
        if n_offered <= 0:
            return
        behind = n_dropped / n_offered > self.behind_share
        if behind and not self.behind:
            self.events += 1
            self.say(f"the process is falling behind: {n_dropped} of {n_offered} camera frames dropped in "
                     f"{self.window_s:g} s (it had {cores:.2f} CPU cores, load average {self.last['load']:.1f}; "
                     "the devices are not at fault, labelling goes on)")
        elif self.behind and not behind:
            self.say(f"the process caught up: {n_dropped} of {n_offered} camera frames dropped in {self.window_s:g} s")
        self.behind = behind
