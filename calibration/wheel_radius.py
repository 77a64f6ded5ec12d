"""Wheel radius from a straight drive against encoder ticks.

``r = distance / (ticks / ticks_per_rev * 2 pi)`` for each wheel, averaged over the wheels. The
distance is either measured (a tape along a straight line) or the GNSS end-to-end distance between
the fixes at the start and the end of the tick log (``pynmeagps.haversine``). Drive slowly on
firm ground: a wheel that slipped or a drive that curved shows up as wheels that disagree, and
the fit is refused when they spread more than ``max_spread`` (default 3 %).

Tick log: CSV with a header ``t,front_left,front_right,rear_left,rear_right`` (``fl,fr,rl,rr``
also accepted): host seconds and the raw encoder counters as the ECU sends them (``WheelTicks``),
which may wrap at ``modulus``. GNSS log: CSV ``t,lat,lon`` (degrees), same clock.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pynmeagps import haversine

from calibration.files import WHEEL_NAMES, WheelCalibration
from calibration.logs import read_csv_columns

_SHORT = {"fl": "front_left", "fr": "front_right", "rl": "rear_left", "rr": "rear_right"}
EARTH_MEAN_RADIUS_KM = 6371.0088


def load_tick_log(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``(t (N,), ticks (N, 4) int64)`` from a tick CSV."""
    data = read_csv_columns(path, ("t", *WHEEL_NAMES), _SHORT)
    ticks = np.column_stack([data[name] for name in WHEEL_NAMES])
    if np.any(ticks != np.round(ticks)):
        raise ValueError(f"{path}: tick counters must be integers")
    return data["t"], ticks.astype(np.int64)


def load_gnss_log(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, lat, lon)`` from a GNSS CSV."""
    data = read_csv_columns(path, ("t", "lat", "lon"))
    if np.any(np.abs(data["lat"]) > 90) or np.any(np.abs(data["lon"]) > 180):
        raise ValueError(f"{path}: lat/lon out of range (degrees expected)")
    return data["t"], data["lat"], data["lon"]


def unwrap_ticks(ticks: np.ndarray, modulus: int | None) -> np.ndarray:
    """``(N, 4)`` cumulative ticks from raw counters that wrap at ``modulus`` (None: no wrap).

    Steps are taken modulo ``modulus`` into ``[-modulus/2, modulus/2)``, so the log must be
    sampled fast enough that no wheel turns half a counter range between rows.
    """
    ticks = np.asarray(ticks, dtype=np.int64)
    steps = np.diff(ticks, axis=0)
    if modulus:
        steps = (steps + modulus // 2) % modulus - modulus // 2
    return np.vstack([np.zeros((1, ticks.shape[1]), np.int64), np.cumsum(steps, axis=0)])


def gnss_distance(t: np.ndarray, lat: np.ndarray, lon: np.ndarray, t0: float, t1: float) -> float:
    """End-to-end distance (m) between the positions at ``t0`` and ``t1`` (interpolated)."""
    if t0 < t[0] or t1 > t[-1]:
        raise ValueError(f"gnss: the fixes ({t[0]:.2f}..{t[-1]:.2f} s) do not span the tick log "
                         f"({t0:.2f}..{t1:.2f} s)")
    lat0, lon0 = np.interp(t0, t, lat), np.interp(t0, t, lon)
    lat1, lon1 = np.interp(t1, t, lat), np.interp(t1, t, lon)
    return 1000.0 * haversine(lat0, lon0, lat1, lon1, radius=EARTH_MEAN_RADIUS_KM)


def _modulus_hint(ticks: np.ndarray, distance_m: float, ticks_per_rev: float, modulus: int | None,
                  wheels: Sequence[str], max_spread: float) -> str:
    """Where the counters never reach the next power of two above their largest value and that
    smaller wrap makes the wheels agree: the counters wrap there, not at ``modulus``."""
    wrap = 1 << max(1, int(np.max(ticks)).bit_length())
    if modulus is not None and wrap >= modulus:
        return ""
    try:
        spread = wheel_radius(ticks, distance_m, ticks_per_rev, modulus=wrap, wheels=wheels,
                              max_spread=max_spread).spread
    except ValueError:
        return ""
    return (f"; the counters never reach {wrap} (largest {int(np.max(ticks))}): with --modulus {wrap} "
            f"the wheels agree to {100 * spread:.1f} %")


@dataclass(frozen=True)
class WheelRadiusResult:
    calibration: WheelCalibration
    revolutions: tuple[float, float, float, float]
    spread: float  # (max - min) / mean over the measured wheels

    def report(self) -> str:
        c = self.calibration
        lines = [f"wheel radius from {c.distance_m:.3f} m ({c.method}), {c.ticks_per_rev:g} ticks/rev"]
        for name, radius, revs in zip(WHEEL_NAMES, c.wheel_radii_m, self.revolutions):
            lines.append(f"  {name:12s} {'-' if math.isnan(radius) else f'{radius:.5f} m'}  ({revs:.2f} rev)")
        lines.append(f"  mean radius  {c.radius_m:.5f} m  (spread {100 * self.spread:.2f} %)")
        return "\n".join(lines)


def wheel_radius(ticks: np.ndarray, distance_m: float, ticks_per_rev: float, *, modulus: int | None = 1 << 16,
                 wheels: Sequence[str] = WHEEL_NAMES, max_spread: float = 0.03,
                 method: str = "distance") -> WheelRadiusResult:
    """Radius per wheel from raw counters ``ticks`` ``(N, 4)`` over a drive of ``distance_m``."""
    if not (math.isfinite(distance_m) and distance_m > 0):
        raise ValueError(f"distance must be > 0 m, got {distance_m}")
    if not ticks_per_rev > 0:
        raise ValueError(f"ticks_per_rev must be > 0, got {ticks_per_rev}")
    unknown = [w for w in wheels if _SHORT.get(w, w) not in WHEEL_NAMES]
    if unknown or not wheels:
        raise ValueError(f"wheels: unknown {unknown} (choose from {', '.join(WHEEL_NAMES)})")
    wheels = [_SHORT.get(w, w) for w in wheels]
    travelled = unwrap_ticks(ticks, modulus)[-1]
    revolutions = np.abs(travelled) / ticks_per_rev
    radii = np.full(4, np.nan)
    for name in wheels:
        i = WHEEL_NAMES.index(name)
        if revolutions[i] < 1.0:
            raise ValueError(f"wheel {name}: turned {revolutions[i]:.2f} revolutions (< 1): no encoder signal, "
                             "or the drive is too short")
        radii[i] = distance_m / (revolutions[i] * 2 * math.pi)
    measured = radii[~np.isnan(radii)]
    mean = float(measured.mean())
    spread = float((measured.max() - measured.min()) / mean)
    if spread > max_spread:
        detail = ", ".join(f"{n} {r:.4f} m" for n, r in zip(WHEEL_NAMES, radii) if not math.isnan(r))
        raise ValueError(f"wheels disagree by {100 * spread:.1f} % (> {100 * max_spread:.1f} %): the drive was "
                         f"not straight or a wheel slipped ({detail})"
                         + _modulus_hint(ticks, distance_m, ticks_per_rev, modulus, wheels, max_spread))
    fl, fr, rl, rr = (float(r) for r in radii)
    calib = WheelCalibration(mean, float(ticks_per_rev), (fl, fr, rl, rr), method, float(distance_m))
    fl, fr, rl, rr = (float(r) for r in revolutions)
    return WheelRadiusResult(calib, (fl, fr, rl, rr), spread)
