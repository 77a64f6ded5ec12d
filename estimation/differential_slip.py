"""Slip of a differential-drive, skid-steer or tracked robot: two sides, the IMU's yaw rate.

Such a robot reports one speed per side (two wheels, or the mean of a side's wheels or its track);
``WheelSpeeds`` carries them as ``(left, right, left, right)`` (:func:`two_side_wheels`). Each
side's ground speed follows from the body speed ``v`` and the yaw rate ``w`` the IMU measures::

    g_left = v - w * b / 2        g_right = v + w * b / 2        s_side = 1 - g_side / side_mps

with ``b = skid_factor * track`` the *effective* track: a skid-steer or tracked robot turns about
instantaneous centres of rotation outside its tracks, so its sides must differ by more than a
differential drive's to turn as fast (``skid_factor`` 1 for a differential drive, about 1.2 to 2
for skid-steer on firm ground, measured as ``(right - left) / (w * track)`` while turning on
ground that does not slip). The IMU's yaw rate, not the sides' difference, gives the turn, so a
side that spins shows as slip of that side instead of as a turn.
"""
from __future__ import annotations

from drivers.messages import WheelSpeeds
from estimation.slip_ratio import slip_ratio

__all__ = ["side_slip_ratios", "side_speeds", "two_side_wheels"]


def side_speeds(wheels: WheelSpeeds) -> tuple[float, float]:
    """``(left, right)`` surface speeds: the mean of each side's wheels."""
    w = wheels.wheel_mps
    return 0.5 * (w[0] + w[2]), 0.5 * (w[1] + w[3])


def two_side_wheels(t_host: float, left_mps: float, right_mps: float, *, source: str = "wheels",
                    t_device: float | None = None) -> WheelSpeeds:
    """A two-side robot's speeds as ``WheelSpeeds`` (each side's speed on its front and rear wheel)."""
    return WheelSpeeds(t_host=t_host, wheel_mps=(left_mps, right_mps, left_mps, right_mps), t_device=t_device,
                       source=source)


def side_slip_ratios(left_mps: float, right_mps: float, speed: float, yaw_rate: float, track_m: float, *,
                     skid_factor: float = 1.0, min_wheel_speed: float = 0.3) -> tuple[float | None, float | None]:
    """``(s_left, s_right)`` (module docstring); ``None`` where :func:`estimation.slip_ratio.slip_ratio`'s
    guards say a ratio means nothing (a side nearly still, reversing)."""
    half = 0.5 * skid_factor * track_m * yaw_rate
    return (slip_ratio(speed - half, left_mps, min_wheel_speed=min_wheel_speed),
            slip_ratio(speed + half, right_mps, min_wheel_speed=min_wheel_speed))
