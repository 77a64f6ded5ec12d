"""IMU gyro and accelerometer bias and gravity alignment from a stationary log.

While the vehicle stands still the gyro should read zero (the earth's 7.3e-5 rad/s is below any
MEMS bias and ignored) and the accelerometer the specific force of gravity, ``g`` straight up. So:

- ``gyro_bias`` is the mean angular rate;
- ``roll``/``pitch`` of the IMU come from the direction of the mean specific force ``f``:
  ``roll = atan2(f_y, f_z)``, ``pitch = atan2(-f_x, hypot(f_y, f_z))`` (x forward, y left, z up);
- ``accel_bias``: from one stationary pose, a horizontal accelerometer bias cannot be told from a
  tilt, so by default it is only the part along gravity, ``f - g f/|f|`` (the scale error), and
  the tilt absorbs the rest. With ``level=True`` (the IMU is known to sit level, e.g. on a
  levelled table) the tilt is taken as zero and the whole ``f - (0, 0, g)`` is bias.

A log that moves is refused: per-axis standard deviations above ``max_gyro_std``/
``max_accel_std``, window means that drift more than ``max_accel_drift``/``max_gyro_drift``, a
gyro mean beyond ``max_gyro_bias`` (a steady turn looks like a bias), or ``|f|`` more than
``max_gravity_error`` from ``g`` (moving, wrong units, or wrong axes).

Log: CSV ``t,ax,ay,az,gx,gy,gz`` (s, m/s^2, rad/s). ``axes="frd"`` converts a forward-right-down
IMU to forward-left-up first.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibration.files import ImuCalibration
from calibration.logs import read_csv_columns

STANDARD_GRAVITY = 9.80665
_FRD_TO_FLU = np.array([1.0, -1.0, -1.0])


def load_imu_log(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t (N,), accel (N, 3), gyro (N, 3))`` from an IMU CSV."""
    data = read_csv_columns(path, ("t", "ax", "ay", "az", "gx", "gy", "gz"))
    accel = np.column_stack([data["ax"], data["ay"], data["az"]])
    gyro = np.column_stack([data["gx"], data["gy"], data["gz"]])
    return data["t"], accel, gyro


@dataclass(frozen=True)
class StationaryThresholds:
    """Limits for calling a log stationary (SI units). Defaults suit a MEMS IMU on a parked
    vehicle with the engine off; raise ``max_accel_std`` for an idling engine."""

    max_gyro_std: float = 0.02
    max_accel_std: float = 0.15
    max_gyro_drift: float = 0.01
    max_accel_drift: float = 0.1
    max_gyro_bias: float = 0.05
    max_gravity_error: float = 0.5
    window_s: float = 1.0
    min_duration_s: float = 5.0
    min_samples: int = 100


_AXES = "xyz"


def imu_bias(t: np.ndarray, accel: np.ndarray, gyro: np.ndarray, *, gravity: float = STANDARD_GRAVITY,
             level: bool = False, axes: str = "flu",
             thresholds: StationaryThresholds = StationaryThresholds()) -> ImuCalibration:
    """Calibrate from a stationary log: ``t`` ``(N,)`` s, ``accel`` ``(N, 3)`` m/s^2, ``gyro`` ``(N, 3)`` rad/s."""
    t = np.asarray(t, dtype=np.float64)
    accel = np.asarray(accel, dtype=np.float64)
    gyro = np.asarray(gyro, dtype=np.float64)
    if accel.shape != (len(t), 3) or gyro.shape != (len(t), 3):
        raise ValueError(
            f"imu log: expected (N, 3) accel and gyro for N={len(t)} times, got {accel.shape} and {gyro.shape}"
        )
    if not (np.all(np.isfinite(accel)) and np.all(np.isfinite(gyro)) and np.all(np.isfinite(t))):
        raise ValueError("imu log: contains NaN or inf")
    if axes not in ("flu", "frd"):
        raise ValueError(f"axes: expected 'flu' or 'frd', got {axes!r}")
    if axes == "frd":
        accel, gyro = accel * _FRD_TO_FLU, gyro * _FRD_TO_FLU
    th = thresholds
    duration = float(t[-1] - t[0]) if len(t) else 0.0
    if len(t) < th.min_samples or duration < th.min_duration_s:
        raise ValueError(f"imu log too short: {len(t)} samples over {duration:.2f} s "
                         f"(need {th.min_samples} samples and {th.min_duration_s} s)")
    _check_stationary(t, accel, gyro, gravity, th)
    f = accel.mean(axis=0)
    gyro_bias = gyro.mean(axis=0)
    if level:
        roll = pitch = 0.0
        accel_bias = f - np.array([0.0, 0.0, gravity])
    else:
        roll = math.degrees(math.atan2(f[1], f[2]))
        pitch = math.degrees(math.atan2(-f[0], math.hypot(f[1], f[2])))
        accel_bias = f - gravity * f / np.linalg.norm(f)
    return ImuCalibration(gyro_bias, accel_bias, roll, pitch, gravity, duration, len(t))


def _check_stationary(t, accel, gyro, gravity, th: StationaryThresholds) -> None:
    for name, data, limit in (("gyro", gyro, th.max_gyro_std), ("accel", accel, th.max_accel_std)):
        std = data.std(axis=0)
        worst = int(np.argmax(std))
        if std[worst] > limit:
            raise ValueError(f"imu log is not stationary: {name} {_AXES[worst]} std {std[worst]:.4g} exceeds {limit:g}")
    windows = np.floor((t - t[0]) / th.window_s).astype(int)
    counts = np.bincount(windows)
    full = counts >= max(3, int(0.5 * counts.max()))
    for name, data, limit in (("gyro", gyro, th.max_gyro_drift), ("accel", accel, th.max_accel_drift)):
        means = np.stack([np.bincount(windows, data[:, k]) for k in range(3)], axis=1)[full] / counts[full, None]
        drift = means.max(axis=0) - means.min(axis=0)
        worst = int(np.argmax(drift))
        if drift[worst] > limit:
            raise ValueError(f"imu log is not stationary: {name} {_AXES[worst]} drifts by {drift[worst]:.4g} "
                             f"between {th.window_s:g} s windows (limit {limit:g})")
    gyro_mean = np.abs(gyro.mean(axis=0))
    worst = int(np.argmax(gyro_mean))
    if gyro_mean[worst] > th.max_gyro_bias:
        raise ValueError(f"imu log is not stationary: gyro {_AXES[worst]} mean {gyro_mean[worst]:.4g} rad/s exceeds "
                         f"any plausible bias ({th.max_gyro_bias:g}): was the vehicle turning?")
    magnitude = float(np.linalg.norm(accel.mean(axis=0)))
    if abs(magnitude - gravity) > th.max_gravity_error:
        raise ValueError(f"imu log: mean specific force {magnitude:.3f} m/s^2 is not gravity ({gravity:.3f}): "
                         "moving, wrong units (g instead of m/s^2?), or wrong axes")
