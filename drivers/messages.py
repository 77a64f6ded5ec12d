"""Typed, immutable sensor messages: the only thing that crosses from drivers to the pipeline.

Every message carries ``t_host``, the host's ``time.monotonic()`` at receipt (seconds), and
``t_device``, the device's own clock in seconds when the wire protocol sends one (else ``None``).
The pipeline is a deterministic function of the time-ordered stream of these messages, so a
recording replays to the same outputs.

Axes follow the ``base`` frame of DESIGN.md: x forward, y left, z up (SI units throughout).
Wheel order everywhere is ``(front_left, front_right, rear_left, rear_right)``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

Vec3 = tuple[float, float, float]
Wheels4 = tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class ImuSample:
    """One IMU reading: specific force (m/s^2) and angular rate (rad/s) in the sensor frame.

    Drivers express it in the project's axis convention (x forward, y left, z up: a level IMU at
    rest reads accel z = +g), converting a device's own convention (VectorNav's x forward, y right,
    z down); the mounting rotation from sensor to ``base`` is calibration's.
    """

    t_host: float
    accel: Vec3
    gyro: Vec3
    t_device: float | None = None
    mag: Vec3 | None = None  # gauss, when the protocol sends it ($VNYMR)
    ypr: Vec3 | None = None  # yaw, pitch, roll in degrees, when the device estimates attitude
    source: str = "imu"
    temp_c: float | None = None  # sensor temperature, when the protocol sends it ($VNIMU)
    pressure_kpa: float | None = None  # barometric pressure, when the protocol sends it ($VNIMU)


@dataclass(frozen=True, slots=True)
class WheelTicks:
    """Raw encoder counters as the ECU sent them (they wrap at ``modulus``)."""

    t_host: float
    ticks: tuple[int, int, int, int]
    counter: int  # the frame's rolling counter
    t_device: float | None = None
    modulus: int = 1 << 16
    source: str = "wheels"


@dataclass(frozen=True, slots=True)
class WheelSpeeds:
    """Per-wheel surface speed ``r * omega`` in m/s (what eq. 21's denominator needs).

    ``omega`` (rad/s) is set when it is known from encoder ticks; a vehicle DBC that reports
    linear wheel speed leaves it ``None``.
    """

    t_host: float
    wheel_mps: Wheels4
    t_device: float | None = None
    omega: Wheels4 | None = None
    source: str = "wheels"


@dataclass(frozen=True, slots=True)
class BumperState:
    """Debounced bumper switch state; ``mask`` has one bit per switch."""

    t_host: float
    mask: int
    seq: int
    t_device: float | None = None
    source: str = "bumper"

    @property
    def pressed(self) -> bool:
        return self.mask != 0


@dataclass(frozen=True, slots=True)
class GnssFix:
    """A GNSS solution from NMEA RMC/VTG/GGA. Angles in degrees, speed in m/s."""

    t_host: float
    lat: float | None
    lon: float | None
    t_device: float | None = None
    alt: float | None = None
    speed_mps: float | None = None
    course_deg: float | None = None  # true course over ground, clockwise from north
    fix_quality: int = 0  # GGA quality: 0 invalid, 1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float
    num_sats: int | None = None
    hdop: float | None = None
    valid: bool = False
    source: str = "gnss"


@dataclass(frozen=True, slots=True, eq=False)
class CameraFrame:
    """An RGB image, ``(H, W, 3)`` uint8, with a running frame index."""

    t_host: float
    image: np.ndarray = field(repr=False)
    frame_id: int
    t_device: float | None = None
    source: str = "camera"


@dataclass(frozen=True, slots=True)
class VelocityCommand:
    """The velocity the robot was told to drive: ``linear_mps`` along base x (negative: reverse)
    and ``angular_rps`` about base z, as a ``geometry_msgs/Twist`` carries them."""

    t_host: float
    linear_mps: float
    angular_rps: float = 0.0
    t_device: float | None = None
    source: str = "cmd_vel"


class LinkState(str, Enum):  # noqa: UP042 - StrEnum would change how str() and format() print a state
    OK = "ok"  # first valid message, or valid again after being stale
    STALE = "stale"  # no valid message within the device's timeout
    DISCONNECTED = "disconnected"  # port or bus vanished (SerialException / OSError)
    RECONNECTED = "reconnected"  # port or bus opened again after a disconnect
    RESET = "reset"  # the device restarted (its clock stepped back): the driver re-based it; the link is up


@dataclass(frozen=True, slots=True)
class DeviceStatus:
    """A change in a device's link state."""

    t_host: float
    device: str
    state: LinkState
    detail: str = ""


Message = (ImuSample | WheelTicks | WheelSpeeds | BumperState | GnssFix | CameraFrame | VelocityCommand
           | DeviceStatus)
