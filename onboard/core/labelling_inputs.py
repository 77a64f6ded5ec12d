"""Which inputs labelling waits for, from the signals a robot has.

Labelling (new samples for the learners) pauses while an input it depends on is stale or silent:
a pose from stale wheels would put the footprint on the wrong ground, and a silent bumper could
not have said the robot hit something. Which inputs those are follows from what is configured:

- the inputs labelling uses: ``imu``, ``wheels`` (wheel speeds, or odometry as speeds),
  ``bumper`` and ``cmd_vel`` (the velocity command of ``estimation.velocity_tracking``);
- of those, the ones the robot has: a live or simulated run's configuration (the bumper when
  ``[bumper]`` is enabled, the command when ``[wheels.mapping]`` names its signal), a rosbag2's
  topic roles in ``replay``.

So a robot without a bumper still learns (from slip and tracking), and an input that is
configured but silent pauses labelling, with its name (``Pipeline.pause_reason``).
``perception.require_fresh``, when it lists devices, replaces the derived set.
"""
from __future__ import annotations

from collections.abc import Iterable
from typing import Any

__all__ = ["LABELLING_INPUTS", "configured_inputs", "labelling_inputs", "unlabelled_reasons"]

#: the inputs labelling uses, in the order they are named
LABELLING_INPUTS = ("imu", "wheels", "bumper", "cmd_vel")


def configured_inputs(config: Any) -> tuple[str, ...]:
    """The inputs a live or simulated run's configuration provides (the drivers' names)."""
    out = ["imu", "wheels"]
    if config.bumper is not None:
        out.append("bumper")
    if config.gnss is not None:
        out.append("gnss")
    mapping = getattr(config.wheels, "mapping", None)
    if mapping is not None and getattr(mapping, "command", None):
        out.append("cmd_vel")
    return (*out, "camera")


def labelling_inputs(config: Any, configured: Iterable[str]) -> tuple[str, ...]:
    """The inputs labelling waits for: ``perception.require_fresh`` when it lists any, else every
    configured input that labelling uses."""
    if config.perception.require_fresh:
        return tuple(config.perception.require_fresh)
    have = set(configured)
    return tuple(name for name in LABELLING_INPUTS if name in have)


def unlabelled_reasons(configured: Iterable[str]) -> list[str]:
    """What a robot with only ``configured`` inputs cannot learn (empty: it learns both labels)."""
    have = set(configured)
    out = []
    if "wheels" not in have:
        out.append("no wheel speeds or odometry: no pose, so no samples at all")
    elif not have & {"bumper", "cmd_vel"}:
        out.append("no bumper and no velocity command: non-traversable samples from wheel slip only")
    return out

