"""Messages the estimator and the event detectors emit: the vehicle state and terrain events.

``VehicleState`` is the estimator's output, one per accepted measurement or prediction step.
Its ``cov`` (when set) is the filter's full covariance in the state order given by
``STATE_ORDER``: ``(x, y, yaw, speed, accel_bias, gyro_bias)`` — see ``estimation.estimator``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

STATE_ORDER: tuple[str, ...] = ("x", "y", "yaw", "speed", "accel_bias", "gyro_bias")
"""Order of the rows/columns of ``VehicleState.cov`` (the estimator's state vector)."""


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Planar pose and speed of the ``base`` frame at host time ``t``.

    ``x``, ``y`` in metres in the odometry/world frame (x east when GNSS anchors it, else the
    start's forward direction; y left), ``yaw`` in radians CCW from world x, ``speed`` in m/s
    along base x (negative when reversing), ``yaw_rate`` in rad/s. ``cov`` is the
    ``(n, n)`` state covariance in ``STATE_ORDER`` (or ``None`` when unknown). ``yaw_rate`` is
    the bias-corrected gyro rate used in the last prediction (an input, not a filter state).
    """

    t: float
    x: float
    y: float
    yaw: float
    speed: float
    yaw_rate: float = 0.0
    cov: np.ndarray | None = None

    @property
    def speed_std(self) -> float:
        """1-sigma speed uncertainty (m/s); ``inf`` when no covariance is attached."""
        if self.cov is None:
            return math.inf
        return float(math.sqrt(max(self.cov[3, 3], 0.0)))

    @property
    def pose(self) -> tuple[float, float, float]:
        """``(x, y, yaw)``."""
        return (self.x, self.y, self.yaw)


class EventKind(str, Enum):  # noqa: UP042 - StrEnum would change how str() and format() print a kind
    BUMPER = "bumper"
    SLIP = "slip"
    TRACKING = "tracking"  # told to go and did not (estimation.velocity_tracking)


@dataclass(frozen=True, slots=True)
class TerrainEvent:
    """A non-traversable event: where the robot hit something or its wheels slipped.

    For slip, ``t`` is the start of the slip spell (when the ratio first exceeded the threshold)
    and ``state`` the pose then; ``t_detected`` is the moment the 1-second rule fired. For a
    bumper press, ``t`` is the press time and ``t_detected`` the time the debounce confirmed it.
    """

    t: float
    kind: EventKind
    state: VehicleState
    detail: str = ""
    t_detected: float | None = None
