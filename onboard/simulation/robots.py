"""The simulated robots ``sim --robot NAME`` drives, as configurations of the one pipeline.

=============  ==============================================================================
``car``        the default: the 0.9 m four-wheel vehicle, camera 1.0 m high, bumper, no command
``small-diff`` a 0.5 m differential-drive robot (``hil_mocks.small_robot``), camera 0.5 m high
               (``calibration/defaults/small_diff_extrinsics.yaml``), no bumper, a velocity
               command; slip per side from its two wheels and the IMU's yaw rate
=============  ==============================================================================

:func:`robot_config` sets ``sim.robot`` and the sections that make the robot what it is; every
other setting stays the configuration's. The same drivers, estimator, labeller and learners run
for both: only what the robot has differs (labelling waits for its IMU and wheels, and learns its
non-traversable samples from slip and velocity tracking, ``onboard.core.labelling_inputs``).
"""
from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path

from onboard.config.vehicle import Config

__all__ = ["ROBOTS", "robot_config"]

ROBOTS = ("car", "small-diff")


def _small_diff(config: Config) -> Config:
    from hil_mocks.small_robot import SMALL_DIFF

    extrinsics = Path(str(resources.files("calibration") / "defaults" / "small_diff_extrinsics.yaml"))
    return config.replace(vehicle=dataclasses.asdict(SMALL_DIFF), calibration={"extrinsics": str(extrinsics)},
                          bumper={"enabled": False}, slip={"per": "side"}, sim={"robot": "small-diff"})


def robot_config(config: Config, robot: str) -> Config:
    """``config`` for the simulated ``robot`` (one of :data:`ROBOTS`); ``ValueError`` for another."""
    if robot not in ROBOTS:
        raise ValueError(f"--robot: unknown robot {robot!r} (known: {', '.join(ROBOTS)})")
    return config.replace(sim={"robot": "car"}) if robot == "car" else _small_diff(config)
