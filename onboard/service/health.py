"""What a person (and the recording) is told about the devices while the loop runs.

:class:`DeviceMonitor` watches the message stream the runtime consumes. It prints, as they happen,
a device going stale, disconnecting, reconnecting or coming back, labelling pausing (with the
reason: which required device is stale, and why) and resuming, and a required device that has
not delivered a single message ``startup_timeout_s`` after the start. It counts all of these for
the summary, and :meth:`DeviceMonitor.health` is the health record (per device: state, message
rate, age of the last message; frames, CPU time per frame, queue depth) that the runtime writes
to the recording's ``/health`` channel and summarises on the progress line.

:func:`counters_table` prints the drivers' counters as a table, one row per driver.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from drivers.messages import DeviceStatus, LinkState
from onboard.report.tables import markdown_table

__all__ = ["DeviceMonitor", "DeviceRecord", "counters_table", "fmt_eta"]

_BAD = (LinkState.STALE, LinkState.DISCONNECTED)


@dataclass
class DeviceRecord:
    """One device as seen from the stream."""

    required: bool
    messages: int = 0
    first_t: float | None = None  # host time of the first data message
    last_t: float | None = None
    state: LinkState | None = None
    detail: str = ""
    stale_events: int = 0
    disconnects: int = 0
    resets: int = 0
    bad_since: float | None = None  # host time it went stale/disconnected
    reported_missing: bool = False
    _rate_count: int = field(default=0, repr=False)


class DeviceMonitor:
    """Console events, counts and the health record of the devices (see the module docstring).

    ``devices``: every device the run has; ``required``: those a run cannot do without (one that
    never delivers is reported by :meth:`check`); ``require_fresh``: those labelling waits for
    (the pause reason names them); ``stale_after_s``: a required device whose last message is
    older than this in message time pauses labelling (the pipeline's rule). ``say``: one console
    line per event.
    """

    def __init__(self, devices: Iterable[str], required: Iterable[str], *, require_fresh: Iterable[str] = (),
                 stale_after_s: float = 0.5, startup_timeout_s: float = 5.0,
                 say: Callable[[str], None] = print, clock: Callable[[], float] = time.monotonic) -> None:
        req = set(required)
        self.devices: dict[str, DeviceRecord] = {d: DeviceRecord(required=d in req) for d in devices}
        self.require_fresh = tuple(require_fresh)
        self.stale_after_s = float(stale_after_s)
        self.startup_timeout_s = float(startup_timeout_s)
        self.say, self.clock = say, clock
        self.started = clock()
        self.paused_since: float | None = None
        self.paused_frames_now = 0
        self.pauses = 0
        self.pause_reasons: dict[str, int] = {}
        self._health_t = self.started
        self._health_frames = 0
        self._health_cpu = time.process_time()
        self.frames = 0
        self.ending = False  # set when the session ends: device silence is then expected, not reported

    # -- the stream ---------------------------------------------------------------------------------

    def observe(self, msg: Any) -> None:
        """One message taken off the queue (before the pipeline sees it)."""
        if isinstance(msg, DeviceStatus):
            if not self.ending:
                self._status(msg)
            return
        src = getattr(msg, "source", None)
        rec = self.devices.get(src) if isinstance(src, str) else None
        if rec is None:
            return
        t = float(getattr(msg, "t_host", self.clock()))
        rec.messages += 1
        if rec.first_t is None:
            rec.first_t = t
            if rec.reported_missing:
                self.say(f"{src}: first message {t - self.started:.1f} s after the start")
        rec.last_t = t

    def _status(self, s: DeviceStatus) -> None:
        rec = self.devices.get(s.device)
        if rec is None:
            return
        previous, rec.state, rec.detail = rec.state, s.state, s.detail
        if s.state is LinkState.STALE:
            rec.stale_events += 1
            rec.bad_since = s.t_host
            self.say(f"{s.device} STALE: {s.detail or 'no valid message'}")
        elif s.state is LinkState.DISCONNECTED:
            rec.disconnects += 1
            rec.bad_since = s.t_host if rec.bad_since is None else rec.bad_since
            self.say(f"{s.device} DISCONNECTED: {s.detail}")
        elif s.state is LinkState.RESET:  # the device restarted; the link stays up
            rec.resets += 1
            self.say(f"{s.device} RESET" + (f": {s.detail}" if s.detail else ""))
        elif previous in _BAD or s.state is LinkState.RECONNECTED:
            gone = f" after {_secs(s.t_host - rec.bad_since)}" if rec.bad_since is not None else ""
            self.say(f"{s.device} {s.state.value.upper()}{gone}" + (f": {s.detail}" if s.detail else ""))
            if s.state is LinkState.OK:
                rec.bad_since = None

    def pause_reason(self, t: float) -> str:
        """Why labelling is paused at message time ``t``: the required devices that are not fresh."""
        why = []
        for dev in self.require_fresh:
            rec = self.devices.get(dev)
            if rec is None:
                why.append(f"{dev} not configured")
            elif rec.state in _BAD:
                why.append(f"{dev} {rec.state.value}" + (f": {rec.detail}" if rec.detail else ""))
            elif rec.last_t is None:
                why.append(f"{dev} has sent nothing yet")
            elif rec.state is None and t - rec.last_t > self.stale_after_s:  # no driver speaks for it
                why.append(f"{dev} silent for {t - rec.last_t:.1f} s")
        return "; ".join(why) or "inputs stale"

    def on_frame(self, t: float, paused: bool) -> None:
        """A frame the pipeline processed at message time ``t``; ``paused``: labelling was paused."""
        self.frames += 1
        if paused and self.paused_since is None:
            reason = self.pause_reason(t)
            self.paused_since, self.paused_frames_now = t, 0
            self.pauses += 1
            key = reason.split(" ", 1)[0]
            self.pause_reasons[key] = self.pause_reasons.get(key, 0) + 1
            self.say(f"labelling PAUSED: {reason}")
        if paused:
            self.paused_frames_now += 1
        elif self.paused_since is not None:
            self.say(f"labelling resumed after {t - self.paused_since:.1f} s ({self.paused_frames_now} frames)")
            self.paused_since = None

    # -- checks -------------------------------------------------------------------------------------

    def check(self, now: float | None = None) -> list[str]:
        """Required devices silent since the start for ``startup_timeout_s`` (each reported once)."""
        now = self.clock() if now is None else now
        if now - self.started < self.startup_timeout_s:
            return []
        out = []
        for name, rec in self.devices.items():
            if rec.required and rec.first_t is None and not rec.reported_missing:
                rec.reported_missing = True
                out.append(name)
        return out

    def never_delivered(self) -> list[str]:
        return [n for n, r in self.devices.items() if r.required and r.first_t is None]

    def stale_now(self) -> list[str]:
        return [n for n, r in self.devices.items() if r.state in _BAD]

    # -- health -------------------------------------------------------------------------------------

    def health(self, now: float | None = None, *, queue_depth: int | None = None) -> dict[str, Any]:
        """The health record since the previous call: devices, rates, staleness, CPU per frame."""
        now = self.clock() if now is None else now
        dt = max(now - self._health_t, 1e-9)
        cpu = time.process_time()
        frames = self.frames - self._health_frames
        devices = {}
        for name, rec in self.devices.items():
            state = rec.state.value if rec.state is not None else ("ok" if rec.messages else "silent")
            devices[name] = {"state": state, "messages": rec.messages,
                             "rate_hz": round((rec.messages - rec._rate_count) / dt, 2),
                             "age_s": None if rec.last_t is None else round(now - rec.last_t, 3),
                             "stale_events": rec.stale_events, "disconnects": rec.disconnects, "resets": rec.resets}
            rec._rate_count = rec.messages
        out = {"t": now, "period_s": round(dt, 3), "devices": devices, "frames": self.frames,
               "cpu_ms_per_frame": round(1e3 * (cpu - self._health_cpu) / frames, 1) if frames else None,
               "labelling_paused": self.paused_since is not None}
        if queue_depth is not None:
            out["queue_depth"] = int(queue_depth)
        self._health_t, self._health_frames, self._health_cpu = now, self.frames, cpu
        return out

    def summary(self) -> dict[str, Any]:
        """Counts for ``summary.json``: per device messages, stale events, disconnects; pauses."""
        return {"devices": {n: {"messages": r.messages, "stale_events": r.stale_events, "disconnects": r.disconnects,
                                "resets": r.resets,
                                "first_message_s": None if r.first_t is None else round(r.first_t - self.started, 2)}
                            for n, r in self.devices.items()},
                "never_delivered": self.never_delivered(), "labelling_pauses": self.pauses,
                "pause_reasons": dict(self.pause_reasons)}


def _secs(x: float) -> str:
    return f"{x:.1f} s" if abs(x) >= 1 else f"{x:.2f} s"


def counters_table(counters: dict[str, dict[str, int]]) -> str:
    """The drivers' counters, one row per driver; columns that are zero for every driver left out
    (``messages`` always shown)."""
    if not counters:
        return ""
    names = list(dict.fromkeys(k for c in counters.values() for k in c))
    cols = [k for k in names if k == "messages" or any(c.get(k) for c in counters.values())]
    rows = [[dev, *(c.get(k, 0) for k in cols)] for dev, c in counters.items()]
    return markdown_table(["driver", *cols], rows)


def fmt_eta(elapsed: float, total: float | None) -> str:
    """``12/120 s ETA 108 s`` when the total is known, else ``12 s``."""
    if total is None or not math.isfinite(total):
        return f"{elapsed:.0f} s"
    return f"{elapsed:.0f}/{total:.0f} s ETA {max(total - elapsed, 0):.0f} s"
