"""The runtime's supervisor: what happens around the pipeline on every message and loop turn.

:class:`Supervisor` is handed to :class:`~onboard.run.runtime.Runtime`, which calls
:meth:`~Supervisor.on_message` for every message it takes off the queue,
:meth:`~Supervisor.on_output` for every pipeline output and :meth:`~Supervisor.tick` once per
loop turn. It joins the parts of a live session that are not perception:

- the :class:`~onboard.service.health.DeviceMonitor` (console events as they happen; a required device
  that never delivered ends the run with :data:`~onboard.service.systemd.EXIT_DEVICE_SILENT` unless
  ``allow_missing``),
- the health record, every ``health_every_s``, to the recording's ``/health`` channel,
- the periodic model checkpoint, the systemd watchdog, and the stop request of a signal.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from onboard.service.health import DeviceMonitor
from onboard.service.systemd import EXIT_DEVICE_SILENT, Checkpointer, Watchdog

__all__ = ["Supervisor"]


class Supervisor:
    """Hooks of a live run (see the module docstring).

    ``hint(device)``: what to check when ``device`` never delivered (printed with it).
    ``exit_code``: None while all is well; :data:`EXIT_DEVICE_SILENT` once the run was ended
    because a required device never delivered.
    """

    def __init__(self, monitor: DeviceMonitor, *, recorder: Any = None, checkpointer: Checkpointer | None = None,
                 watchdog: Watchdog | None = None, stop: threading.Event | None = None, allow_missing: bool = False,
                 health_every_s: float = 1.0, hint: Callable[[str], str] = lambda device: "",
                 say: Callable[[str], None] = print, clock: Callable[[], float] = time.monotonic) -> None:
        self.monitor, self.recorder, self.checkpointer = monitor, recorder, checkpointer
        self.watchdog = watchdog or Watchdog()
        self.stop = stop or threading.Event()
        self.allow_missing = allow_missing
        self.health_every_s = float(health_every_s)
        self.hint, self.say, self.clock = hint, say, clock
        self.exit_code: int | None = None
        self.last_health: dict[str, Any] | None = None
        self.health_records = 0
        self._next_health = clock() + self.health_every_s

    def on_message(self, msg: Any) -> None:
        self.monitor.observe(msg)

    def on_output(self, out: Any) -> None:
        paused = getattr(out, "labelling_paused", None)
        if paused is not None and hasattr(out, "grid"):  # a FrameResult
            self.monitor.on_frame(float(out.t), bool(paused))

    def tick(self, queue_depth: int = 0, status: Callable[[], str] | str = "") -> bool:
        """One loop turn; True when the run is to end now (a stop signal, a silent device).
        ``status``: the watchdog's status line (a callable is only called when it is sent)."""
        now = self.clock()
        for device in self.monitor.check(now):
            timeout = self.monitor.startup_timeout_s
            hint = self.hint(device)
            if self.allow_missing:
                self.say(f"{device} has sent nothing in {timeout:g} s (running without it: --allow-missing)"
                         + (f"; {hint}" if hint else ""))
            else:
                self.say(f"{device} has sent nothing in {timeout:g} s: stopping (exit {EXIT_DEVICE_SILENT}; "
                         "--allow-missing runs without it)" + (f". Fix: {hint}" if hint else ""))
                self.exit_code = EXIT_DEVICE_SILENT
        if now >= self._next_health:
            self._next_health = now + self.health_every_s
            self.last_health = self.monitor.health(now, queue_depth=queue_depth)
            if self.recorder is not None:
                self.recorder.write_health(self.last_health)
            self.health_records += 1
        if self.checkpointer is not None:
            self.checkpointer.maybe(now)
        self.watchdog.ping(status)
        return self.stop.is_set() or self.exit_code is not None

    def health_text(self) -> str:
        """The health part of a progress line: CPU per frame and the devices that are not OK."""
        h = self.last_health
        if h is None:
            return ""
        bad = [n for n, d in h["devices"].items() if d["state"] not in ("ok", "reconnected", "reset")]
        cpu = f"cpu {h['cpu_ms_per_frame']:.0f} ms" if h.get("cpu_ms_per_frame") is not None else ""  # per frame
        return " | ".join(p for p in (cpu, ("down: " + ",".join(bad)) if bad else "") if p)
