"""Fault injection: a time-based schedule of faults, and byte-level mutations of a wire line.

A :class:`Fault` is active in the window ``[start_s, start_s + duration_s)`` of emulator time
(``duration_s=0``: a one-shot, fired once on the first message at or after ``start_s``). Within
its window it fires on every ``every``-th message. ``count`` is its size: garbage bytes, a burst's
length, a sequence-counter jump, a flood's messages per tick.

:class:`FaultSchedule` answers two questions an emulator asks:

- ``active(kind, t)``: is a *state* fault (``VANISH``, ``STALL``, ``FLOOD``) on now?
- ``fire(t)``: which *event* faults apply to the message about to be sent? Each firing is
  counted in :attr:`FaultSchedule.injected` so a test can compare what was injected with what
  the driver counted.

Nothing here is serial-specific except the line mutations at the bottom; a CAN ECU emulator can
use the same schedule (e.g. ``COUNTER_JUMP`` for the rolling counter, ``FLOOD`` for a flooded bus,
``BAD_CHECKSUM`` for the frame checksum).
"""
from __future__ import annotations

import collections
import threading
from collections.abc import Iterable
from dataclasses import dataclass
from enum import Enum

import numpy as np

__all__ = [
    "Fault",
    "FaultKind",
    "FaultSchedule",
    "corrupt_checksum",
    "garbage_bytes",
    "parse_fault",
    "truncate_line",
]


class FaultKind(str, Enum):  # noqa: UP042 - StrEnum would change how str() and format() print a kind
    GARBAGE = "garbage"  # random bytes before a message (no '$' or newline: the message survives)
    BAD_CHECKSUM = "bad_checksum"  # the message's checksum is wrong
    TRUNCATE = "truncate"  # the message is cut short, without its line ending
    LONG_LINE = "long_line"  # ``count`` bytes with no line ending (a babbling device)
    VANISH = "vanish"  # the device disappears (pty closed) for the window, then comes back
    STALL = "stall"  # the device stays connected but sends nothing for the window
    BURST = "burst"  # ``count`` extra messages back to back (a backlog), then the due one
    FLOOD = "flood"  # for the window, ``count`` messages per tick as fast as the link takes them
    OUT_OF_RANGE = "out_of_range"  # a well-formed message with physically implausible values
    COUNTER_JUMP = "counter_jump"  # the sequence / rolling counter skips ``count`` values
    RESET = "reset"  # the device restarts: its clock and counters start again (the encoder ECU)

    @property
    def is_state(self) -> bool:
        return self in (FaultKind.VANISH, FaultKind.STALL, FaultKind.FLOOD)

    @property
    def description(self) -> str:
        return _DESCRIPTIONS[self]


_DESCRIPTIONS = {
    FaultKind.GARBAGE: "COUNT random bytes before a message (the message survives)",
    FaultKind.BAD_CHECKSUM: "the message's checksum is wrong",
    FaultKind.TRUNCATE: "the message is cut short, without its line ending",
    FaultKind.LONG_LINE: "COUNT bytes with no line ending (a babbling device)",
    FaultKind.VANISH: "the device disappears for DUR s (its pty closed; the ECU falls silent), then comes back",
    FaultKind.STALL: "the device stays connected but sends nothing for DUR s",
    FaultKind.BURST: "COUNT extra messages back to back (a backlog), then the due one",
    FaultKind.FLOOD: "for DUR s, COUNT messages per tick as fast as the link takes them",
    FaultKind.OUT_OF_RANGE: "a well-formed message with physically implausible values",
    FaultKind.COUNTER_JUMP: "the sequence / rolling counter skips COUNT values",
    FaultKind.RESET: "the device restarts: its clock and counters start again (wheels only)",
}


@dataclass(frozen=True)
class Fault:
    kind: FaultKind
    start_s: float
    duration_s: float = 0.0
    every: int = 1
    count: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", FaultKind(self.kind))
        if self.start_s < 0 or self.duration_s < 0:
            raise ValueError(f"start_s and duration_s must be >= 0, got {self.start_s}, {self.duration_s}")
        if self.every < 1 or self.count < 1:
            raise ValueError(f"every and count must be >= 1, got {self.every}, {self.count}")
        if self.kind.is_state and self.duration_s == 0:
            raise ValueError(f"{self.kind.value} is a state fault and needs duration_s > 0")

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def covers(self, t: float) -> bool:
        return self.start_s <= t < self.end_s


def parse_fault(spec: str) -> Fault:
    """``kind:start[:duration[:every[:count]]]``, e.g. ``vanish:1.0:0.5``, ``bad_checksum:0:2:5``
    or ``burst:3::1:50`` (an empty field takes its default)."""
    parts = spec.split(":")
    if not 2 <= len(parts) <= 5:
        raise ValueError(f"fault spec {spec!r} is not kind:start[:duration[:every[:count]]]")
    try:
        kind = FaultKind(parts[0])
    except ValueError:
        raise ValueError(f"unknown fault kind {parts[0]!r}; known: {', '.join(k.value for k in FaultKind)}") from None
    try:
        # an absent field takes Fault's default, as an empty one does
        start, duration = ([float(p) if p else 0.0 for p in parts[1:3]] + [0.0])[:2]
        every, count = ([int(p) if p else 1 for p in parts[3:5]] + [1, 1])[:2]
    except ValueError:
        raise ValueError(f"fault spec {spec!r}: start/duration must be numbers, every/count integers") from None
    return Fault(kind, start, duration, every, count)


class FaultSchedule:
    """The faults of one run, with deterministic randomness (``seed``) and injection counts."""

    def __init__(self, faults: Iterable[Fault] = (), seed: int = 0) -> None:
        self.faults = tuple(faults)
        self.rng = np.random.default_rng(seed)
        self.injected: collections.Counter[str] = collections.Counter()
        self._seen = [0] * len(self.faults)  # messages seen inside each fault's window
        self._oneshot_done = [False] * len(self.faults)
        self._lock = threading.Lock()

    def active(self, kind: FaultKind, t: float) -> Fault | None:
        """The state fault of ``kind`` covering ``t``, if any."""
        for f in self.faults:
            if f.kind is kind and f.covers(t):
                return f
        return None

    def fire(self, t: float) -> list[Fault]:
        """The event faults that apply to the message sent at ``t`` (each firing counted)."""
        out: list[Fault] = []
        with self._lock:
            for i, f in enumerate(self.faults):
                if f.kind.is_state:
                    continue
                if f.duration_s == 0:
                    if not self._oneshot_done[i] and t >= f.start_s:
                        self._oneshot_done[i] = True
                        out.append(f)
                    continue
                if f.covers(t):
                    self._seen[i] += 1
                    if (self._seen[i] - 1) % f.every == 0:
                        out.append(f)
            for f in out:
                self.injected[f.kind.value] += 1
        return out

    def note(self, kind: FaultKind, n: int = 1) -> None:
        """Count an injection the emulator performed itself (e.g. a vanish, a stall)."""
        with self._lock:
            self.injected[kind.value] += n

    @property
    def last_end_s(self) -> float:
        return max((f.end_s for f in self.faults), default=0.0)


# ---- line mutations -----------------------------------------------------------------------

_GARBAGE_ALPHABET = np.array([b for b in range(256) if b not in b"$\n"], dtype=np.uint8)


def garbage_bytes(rng: np.random.Generator, n: int) -> bytes:
    """``n`` random bytes without ``$`` or ``\\n``, so they cannot start or end a sentence."""
    return rng.choice(_GARBAGE_ALPHABET, size=n).tobytes()


def corrupt_checksum(line: bytes) -> bytes:
    """The same sentence with its two checksum digits replaced by a wrong value."""
    star = line.rfind(b"*")
    if star < 0 or len(line) < star + 3:
        raise ValueError("line has no *HH checksum")
    good = int(line[star + 1 : star + 3], 16)
    return line[: star + 1] + b"%02X" % (good ^ 0x5A) + line[star + 3 :]


def truncate_line(line: bytes, rng: np.random.Generator) -> bytes:
    """The line cut at a random point after its start character, without the line ending."""
    body = line.rstrip(b"\r\n")
    cut = int(rng.integers(2, max(3, len(body) - 1)))
    return body[:cut]
