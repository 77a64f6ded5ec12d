"""From the simulated vehicle's truth to what its sensors report: noise, bias, rates.

:class:`SensorModel` turns a ``VehicleTruth`` into sensor readings with realistic errors:

- IMU (VN-100 axes: x forward, y right, z down): forward acceleration plus a constant bias and
  white noise, centripetal acceleration ``v * yaw_rate``, gravity, yaw rate plus a gyro bias and
  noise.
- Wheels: ``r * omega`` per wheel from the truth (slip included); the encoder ECU quantises them
  into ticks on the wire.
- GNSS: position in a local tangent plane around ``origin`` (WGS84 radii), speed and course with
  noise.
- Bumper: the switch mask.

:class:`TruthTrack` holds the latest truth for emulator threads (their signals read it), and
:func:`direct_messages` produces the drivers' message types straight from the truth (no ptys,
no bus) for fast, deterministic tests of the pipeline.
"""
from __future__ import annotations

import math
import threading
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from drivers.messages import BumperState, GnssFix, ImuSample, Message, WheelSpeeds
from hil_mocks.vehicle import VehicleTruth

G = 9.80665
_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3


@dataclass(frozen=True)
class NoiseModel:
    """Sensor errors (1-sigma white noise per reading, constant biases)."""

    accel_std: float = 0.05  # m/s^2
    gyro_std: float = 0.003  # rad/s
    accel_bias: float = 0.04  # m/s^2 on the forward axis
    gyro_bias: float = 0.002  # rad/s on the yaw axis
    gnss_speed_std: float = 0.05  # m/s
    gnss_position_std: float = 0.5  # m
    gnss_course_std_deg: float = 2.0


class SensorModel:
    """Readings of one simulated vehicle's sensors (seeded, so a drive is reproducible)."""

    def __init__(self, noise: NoiseModel | None = None, origin: tuple[float, float] = (47.3977, 8.5456),
                 seed: int = 0) -> None:
        self.noise = noise or NoiseModel()
        self.origin = origin
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()  # emulator threads share the generator

    def _normal(self, std: float, n: int | None = None):
        with self._lock:
            return self._rng.normal(0.0, std, n)

    def imu_device_axes(self, truth: VehicleTruth) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """``(accel, gyro)`` in the VN-100's own axes (x forward, y right, z down)."""
        n = self.noise
        a = self._normal(n.accel_std, 3)
        w = self._normal(n.gyro_std, 3)
        lateral = truth.speed * truth.yaw_rate  # centripetal, towards the left (+y in base)
        accel = (truth.accel + n.accel_bias + a[0], -lateral + a[1], -G + a[2])
        gyro = (w[0], w[1], -(truth.yaw_rate + n.gyro_bias) + w[2])
        return accel, gyro

    def imu_base_axes(self, truth: VehicleTruth) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The same reading in the base frame (x forward, y left, z up), as the driver delivers it."""
        (ax, ay, az), (gx, gy, gz) = self.imu_device_axes(truth)
        return (ax, -ay, -az), (gx, -gy, -gz)

    def lat_lon(self, x: float, y: float) -> tuple[float, float]:
        """World metres (x east, y north) -> degrees, the inverse of the estimator's tangent plane."""
        lat0, lon0 = self.origin
        phi0 = math.radians(lat0)
        s2 = math.sin(phi0) ** 2
        n = _WGS84_A / math.sqrt(1.0 - _WGS84_E2 * s2)
        m = _WGS84_A * (1.0 - _WGS84_E2) / (1.0 - _WGS84_E2 * s2) ** 1.5
        return lat0 + math.degrees(y / m), lon0 + math.degrees(x / (n * math.cos(phi0)))

    def gnss(self, truth: VehicleTruth) -> dict[str, float]:
        n = self.noise
        e = self._normal(1.0, 4)
        lat, lon = self.lat_lon(truth.x + n.gnss_position_std * e[0], truth.y + n.gnss_position_std * e[1])
        course = (90.0 - math.degrees(truth.yaw) + n.gnss_course_std_deg * e[3]) % 360.0
        return {"lat": lat, "lon": lon, "speed_mps": max(0.0, truth.speed + n.gnss_speed_std * e[2]),
                "course_deg": course}


class TruthTrack:
    """The latest truth of the simulated vehicle, shared with emulator threads."""

    def __init__(self, first: VehicleTruth) -> None:
        self._latest = first
        self._lock = threading.Lock()

    def update(self, truth: VehicleTruth) -> None:
        with self._lock:
            self._latest = truth

    @property
    def latest(self) -> VehicleTruth:
        with self._lock:
            return self._latest


def direct_messages(truth: VehicleTruth, t_host: float, sensors: SensorModel, *, imu: bool = True,
                    wheels: bool = True, bumper: bool = True, gnss: bool = False, seq: int = 0) -> Iterator[Message]:
    """The messages the drivers would deliver for one truth sample (no wire in between); a GNSS
    fix as the NMEA driver makes it of the emulator's sentences (a GPS fix, HDOP 1)."""
    if imu:
        accel, gyro = sensors.imu_base_axes(truth)
        yield ImuSample(t_host=t_host, accel=accel, gyro=gyro)
    if wheels:
        yield WheelSpeeds(t_host=t_host, wheel_mps=truth.wheel_mps)
    if bumper:
        yield BumperState(t_host=t_host, mask=int(truth.bumper), seq=seq)
    if gnss:
        fix = sensors.gnss(truth)
        yield GnssFix(t_host=t_host, lat=fix["lat"], lon=fix["lon"], speed_mps=fix["speed_mps"],
                      course_deg=fix["course_deg"], fix_quality=1, num_sats=10, hdop=1.0, valid=True)
