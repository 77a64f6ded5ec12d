"""The vehicle's body and wheels: one declaration that the estimator, the footprint labeller, the
wheel decoders and the simulated vehicle all take their sizes from (``[vehicle]`` in the TOML).

``base`` is the ground under the rear axle, x forward, y left, z up (DESIGN.md).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from drivers.settings import check_settings

__all__ = ["VehicleGeometry"]


@dataclass(frozen=True)
class VehicleGeometry:
    """Body size and wheels of the vehicle (defaults: the simulated 0.9 m robot)."""

    length_m: float = field(default=0.9, metadata={
        "range": (0.1, 20.0), "unit": "m", "doc": "body length; the footprint rectangle"})
    width_m: float = field(default=0.6, metadata={"range": (0.1, 5.0), "unit": "m"})
    rear_overhang_m: float = field(default=0.15, metadata={
        "range": (0.0, 5.0), "unit": "m", "doc": "body behind the rear axle"})
    wheelbase_m: float = field(default=0.6, metadata={"range": (0.05, 10.0), "unit": "m"})
    track_m: float = field(default=0.5, metadata={
        "range": (0.05, 5.0), "unit": "m", "doc": "between left and right wheel contact points"})
    wheel_radius_m: float = field(default=0.15, metadata={"range": (0.01, 2.0), "unit": "m"})
    ticks_per_rev: int = field(default=1024, metadata={"range": (1, 1 << 24), "doc": "encoder counts per wheel turn"})

    def __post_init__(self) -> None:
        check_settings(self)
        if not 0 <= self.rear_overhang_m < self.length_m:
            raise ValueError(
                f"rear_overhang_m ({self.rear_overhang_m}) must be >= 0 and below length_m ({self.length_m})"
            )

    def wheel_positions(self) -> np.ndarray:
        """``(4, 2)`` wheel contact points in ``base``: fl, fr, rl, rr."""
        half = self.track_m / 2
        return np.array([[self.wheelbase_m, half], [self.wheelbase_m, -half], [0.0, half], [0.0, -half]])
