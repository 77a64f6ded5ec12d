"""Header stamps for IMU samples: the device's clock where it has one, else strictly increasing.

A serial IMU's samples often arrive several to a read, so their host arrival times repeat (a
burst of n samples, one ``t_host``). ROS consumers (``robot_localization``, ``imu_filter_madgwick``)
integrate over the stamp differences, and a zero difference is a lost sample for them.

- every sample has ``t_device``: the device's time mapped to the host clock by the offset of the
  least-delayed sample, ``min(t_host - t_device)`` (a fixed offset: no drift over a drive);
- otherwise (the project's IMU drivers today: VectorNav's ASCII records and WitMotion's packets
  as decoded carry no time): the n samples of a burst arriving at ``t`` are spread evenly over
  ``(t_prev, t]``, ``t_prev`` being the previous arrival (for the first burst, one median
  arrival gap before ``t``); the last sample of a burst keeps its arrival time.

Either way the stamps are strictly increasing and never later than a sample's arrival plus the
mapping's error.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["imu_stamps"]


def imu_stamps(t_host: Sequence[float], t_device: Sequence[float | None]) -> np.ndarray:
    """``(N,)`` int64 stamps in host nanoseconds for samples ``(t_host[i], t_device[i])`` in file order."""
    t = np.asarray(t_host, np.float64)
    if t.size == 0:
        return np.zeros(0, np.int64)
    if all(d is not None for d in t_device):
        d = np.asarray(t_device, np.float64)
        stamps = d + np.min(t - d)
    else:
        stamps = _spread_bursts(t)
    # strictly increasing, moving a stamp as little as needed (a device clock that stepped back)
    ramp = np.arange(t.size, dtype=np.int64)
    return np.maximum.accumulate(np.rint(stamps * 1e9).astype(np.int64) - ramp) + ramp


def _spread_bursts(t: np.ndarray) -> np.ndarray:
    starts = np.flatnonzero(np.r_[True, t[1:] != t[:-1]])
    arrivals = t[starts]
    gaps = np.diff(arrivals)
    first_gap = float(np.median(gaps)) if gaps.size and np.median(gaps) > 0 else 0.01
    out = np.empty_like(t)
    for k, start in enumerate(starts):
        end = starts[k + 1] if k + 1 < starts.size else t.size
        n = end - start
        prev = arrivals[k - 1] if k else arrivals[0] - first_gap
        out[start:end] = prev + (arrivals[k] - prev) * np.arange(1, n + 1) / n
    return out
