"""Physical plausibility limits of an IMU reading, shared by the VectorNav and WitMotion drivers."""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from drivers.settings import check_settings

__all__ = ["G", "ImuLimits"]

G = 9.80665


def _within(vec: Sequence[float], limit: float) -> bool:
    return all(math.isfinite(x) and abs(x) <= limit for x in vec)


@dataclass(frozen=True)
class ImuLimits:
    """Physical plausibility limits; a reading outside them is dropped as ``out_of_range``.

    Defaults are the VN-100's measurement ranges: accel +-16 g, gyro +-2000 deg/s (34.9 rad/s,
    rounded up to 35), mag +-2.5 gauss (with margin: 4), plus attitude angle ranges (yaw and roll
    +-180 deg, pitch +-90 deg) and the sensor's operating temperature and barometer ranges (with
    margin). Every value must be finite.
    """

    max_accel_mps2: float = field(default=16 * G, metadata={"range": (1.0, 2000.0), "unit": "m/s^2"})
    max_gyro_rps: float = field(default=35.0, metadata={"range": (0.1, 200.0), "unit": "rad/s"})
    max_mag_gauss: float = field(default=4.0, metadata={"range": (0.1, 100.0), "unit": "gauss"})
    temp_c: tuple[float, float] = field(default=(-60.0, 125.0), metadata={"range": (-273.0, 500.0), "unit": "C"})
    pressure_kpa: tuple[float, float] = field(default=(1.0, 200.0), metadata={"range": (0.0, 10_000.0), "unit": "kPa"})

    def __post_init__(self) -> None:
        check_settings(self)

    def check(
        self,
        accel: Sequence[float],
        gyro: Sequence[float],
        mag: Sequence[float] | None = None,
        ypr: Sequence[float] | None = None,
        temp_c: float | None = None,
        pressure_kpa: float | None = None,
    ) -> str | None:
        """Why the reading is implausible, or ``None`` if it is within limits."""
        for name, vec, limit in (("accel", accel, self.max_accel_mps2), ("gyro", gyro, self.max_gyro_rps),
                                 ("mag", mag, self.max_mag_gauss)):
            if vec is not None and not _within(vec, limit):
                return f"{name} {tuple(vec)} beyond +-{limit:g}"
        if ypr is not None:
            yaw, pitch, roll = ypr
            if not (abs(yaw) <= 180.0 and abs(pitch) <= 90.0 and abs(roll) <= 180.0):
                return f"ypr {tuple(ypr)} outside +-180/+-90/+-180 deg"
        if temp_c is not None and not self.temp_c[0] <= temp_c <= self.temp_c[1]:
            return f"temperature {temp_c} C outside {self.temp_c}"
        if pressure_kpa is not None and not self.pressure_kpa[0] <= pressure_kpa <= self.pressure_kpa[1]:
            return f"pressure {pressure_kpa} kPa outside {self.pressure_kpa}"
        return None

    def violation(self, reading: object) -> str | None:
        """:meth:`check` of a reading object with ``accel``, ``gyro`` and optionally ``mag``,
        ``ypr``, ``temp_c``, ``pressure_kpa`` attributes (a ``VnReading``, an ``ImuSample``)."""
        def g(name: str) -> Any:
            return getattr(reading, name, None)

        return self.check(g("accel"), g("gyro"), g("mag"), g("ypr"), g("temp_c"), g("pressure_kpa"))
