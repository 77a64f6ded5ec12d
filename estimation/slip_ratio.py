"""The wheel slip ratio of the INBC paper's eq. 21, with the guards that say when it means nothing."""
from __future__ import annotations

import math

__all__ = ["slip_ratio"]


def slip_ratio(vehicle_speed: float, wheel_mps: float, *, min_wheel_speed: float = 0.3) -> float | None:
    """Eq. 21, ``1 - v / wheel_mps``, or ``None`` when a guard says the ratio means nothing."""
    if not (math.isfinite(vehicle_speed) and math.isfinite(wheel_mps)):
        return None
    if wheel_mps < 0.0 or vehicle_speed < 0.0:  # reversing: no ratio
        return None
    if abs(wheel_mps) < min_wheel_speed:  # wheel nearly still
        return None
    return 1.0 - vehicle_speed / wheel_mps
