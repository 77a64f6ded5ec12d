"""Scripted signals: values as functions of time since an emulator started (seconds).

Every signal is a callable ``signal(t) -> value``; combine them with :func:`vector` for a 3-vector
and with :func:`piecewise` for a scripted sequence (e.g. "bumper released, pressed at 0.5 s for
0.2 s, released"). ``recorded`` replays measured samples, e.g. a real IMU log.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Signal", "constant", "piecewise", "ramp", "recorded", "sine", "step", "vector"]

Signal = Callable[[float], float]


@dataclass(frozen=True)
class constant:
    value: float

    def __call__(self, t: float) -> float:
        return self.value


@dataclass(frozen=True)
class ramp:
    """``start + slope * (t - t0)`` from ``t0`` on (``start`` before), clamped to ``[lo, hi]``."""

    start: float
    slope: float
    t0: float = 0.0
    lo: float = -np.inf
    hi: float = np.inf

    def __call__(self, t: float) -> float:
        return float(np.clip(self.start + self.slope * max(0.0, t - self.t0), self.lo, self.hi))


@dataclass(frozen=True)
class step:
    """``before`` until ``t0``, then ``after``."""

    t0: float
    before: float
    after: float

    def __call__(self, t: float) -> float:
        return self.after if t >= self.t0 else self.before


@dataclass(frozen=True)
class sine:
    amplitude: float
    freq_hz: float
    offset: float = 0.0
    phase: float = 0.0

    def __call__(self, t: float) -> float:
        return self.offset + self.amplitude * float(np.sin(2 * np.pi * self.freq_hz * t + self.phase))


class piecewise:
    """``(t_start, value)`` breakpoints, sorted; holds each value until the next breakpoint.

    Before the first breakpoint the first value holds. Values may be numbers or signals.
    """

    def __init__(self, points: Sequence[tuple[float, float | Signal]]) -> None:
        if not points:
            raise ValueError("piecewise needs at least one (t, value) point")
        times = [float(t) for t, _ in points]
        if any(b < a for a, b in zip(times, times[1:])):
            raise ValueError("piecewise breakpoints must be sorted by time")
        self._times = np.asarray(times)
        self._values = [v for _, v in points]

    def __call__(self, t: float) -> float:
        i = max(0, int(np.searchsorted(self._times, t, side="right")) - 1)
        v = self._values[i]
        return v(t) if callable(v) else v


class recorded:
    """Replay samples ``values[i]`` taken at ``times[i]`` (seconds, increasing).

    ``interpolate``: linear between samples (else hold the last one). Outside the record the end
    values hold, or with ``loop`` the record repeats.
    """

    def __init__(
        self, times: Sequence[float], values: Sequence[float], *, interpolate: bool = True, loop: bool = False
    ) -> None:
        self.times = np.asarray(times, dtype=float)
        self.values = np.asarray(values, dtype=float)
        if self.times.ndim != 1 or self.times.shape != self.values.shape[:1] or len(self.times) == 0:
            raise ValueError(f"times {self.times.shape} and values {self.values.shape} must be (N,) and (N, ...)")
        if np.any(np.diff(self.times) <= 0):
            raise ValueError("times must be strictly increasing")
        self.interpolate = interpolate
        self.loop = loop

    def __call__(self, t: float) -> float:
        t0, t1 = self.times[0], self.times[-1]
        if self.loop and t1 > t0:
            t = t0 + (t - t0) % (t1 - t0)
        if self.interpolate and self.values.ndim == 1:
            return float(np.interp(t, self.times, self.values))
        i = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 1))
        return float(self.values[i])


def vector(*components: Signal | float) -> Callable[[float], tuple[float, ...]]:
    """A vector signal from per-component signals (numbers are taken as constants)."""
    sigs = [c if callable(c) else constant(float(c)) for c in components]
    return lambda t: tuple(float(s(t)) for s in sigs)
