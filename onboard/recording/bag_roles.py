"""The topic roles of a rosbag2 (``replay BAG --topics FILE.toml``) and their checks.

The TOML has one table per role, each with the ``topic`` that plays it; a role's message type must
be one of :data:`ROLE_TYPES`. Everything is checked against the bag before any input is read, and
every problem is one :class:`BagError` line naming the topic and what the bag has instead: an
unknown role, a topic not in the bag, a topic of another type than its role takes, joint names
not in the bag's ``JointState``.
"""
from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["BagError", "ROLE_INPUT", "ROLE_TYPES", "check_roles", "read_roles", "wheel_names"]

#: role -> the message types it takes (ROS 2 names)
ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "image": ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"),
    "camera_info": ("sensor_msgs/msg/CameraInfo",),
    "tf_static": ("tf2_msgs/msg/TFMessage",),
    "imu": ("sensor_msgs/msg/Imu",),
    "wheels": ("sensor_msgs/msg/JointState", "nav_msgs/msg/Odometry"),
    "odometry": ("nav_msgs/msg/Odometry",),
    "cmd_vel": ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"),
    "bumper": ("std_msgs/msg/Bool",),
    "gnss": ("sensor_msgs/msg/NavSatFix",),
    "status": ("diagnostic_msgs/msg/DiagnosticArray",),
}
#: role -> the pipeline input it delivers (``onboard.core.labelling_inputs``); odometry comes as speeds
ROLE_INPUT = {"image": "camera", "imu": "imu", "wheels": "wheels", "odometry": "wheels", "cmd_vel": "cmd_vel",
              "bumper": "bumper", "gnss": "gnss"}
#: keys a role's table may have besides ``topic``
_KEYS = {"wheels": {"names", "left", "right", "radius_m"}, "tf_static": {"base_frame"}, "image": {"frame_index"}}


class BagError(ValueError):
    """A rosbag2 or its topic mapping that replay cannot take (one line: what, and what the bag has)."""


def read_roles(path: str | Path) -> dict[str, dict[str, Any]]:
    """The role tables of a ``--topics`` file, their keys checked (not yet against a bag)."""
    path = Path(path)
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise BagError(f"{path}: cannot read the topic mapping: {exc}") from None
    for role, section in table.items():
        if role not in ROLE_TYPES:
            raise BagError(f"{path}: unknown input {role!r} (expected some of {', '.join(sorted(ROLE_TYPES))})")
        if not isinstance(section, dict) or not isinstance(section.get("topic"), str):
            raise BagError(f"{path}: {role}.topic must be a topic name")
        extra = set(section) - {"topic"} - _KEYS.get(role, set())
        if extra:
            raise BagError(f"{path}: {role}: unknown key(s) {', '.join(sorted(extra))}")
    if "image" not in table:
        raise BagError(f"{path}: image.topic is required")
    if "wheels" in table and "odometry" in table:
        raise BagError(f"{path}: map either wheels or odometry (both give the robot's speed)")
    radius = table.get("wheels", {}).get("radius_m", 0.15)
    if not (isinstance(radius, (int, float)) and math.isfinite(radius) and 0.0 < radius <= 5.0):
        raise BagError(f"{path}: wheels.radius_m must be a number in (0, 5] m, got {radius!r}")
    return table


def _listing(types: Mapping[str, str]) -> str:
    return ", ".join(f"{t} ({ty})" for t, ty in sorted(types.items()))


def check_roles(bag: Path, roles: Mapping[str, Mapping[str, Any]], types: Mapping[str, str]) -> dict[str, str]:
    """``{topic: role}`` once every role's topic is in the bag (``types``: topic -> type) with a
    type the role takes; else :class:`BagError`."""
    out: dict[str, str] = {}
    for role, section in roles.items():
        topic = section["topic"]
        if topic not in types:
            raise BagError(f"{bag}: {role}.topic {topic!r} is not in the bag (topics: {_listing(types)})")
        if types[topic] not in ROLE_TYPES[role]:
            raise BagError(f"{bag}: {role}.topic {topic!r} is {types[topic]}, {role} takes "
                           f"{' or '.join(ROLE_TYPES[role])} (topics: {_listing(types)})")
        if topic in out:
            raise BagError(f"{bag}: {topic!r} is mapped twice ({out[topic]} and {role})")
        out[topic] = role
    return out


def wheel_names(bag: Path, section: Mapping[str, Any], joints: list[str]) -> tuple[list[int], list[int]]:
    """Indices of the left and right joints in a ``JointState`` whose names are ``joints``.

    ``left`` / ``right``: any number of joints per side (skid-steer, tracks); ``names``: two
    (left, right) or four (front left, front right, rear left, rear right); neither: the message's
    own joints when there are two or four of them, in that order."""
    topic = section["topic"]
    if "left" in section or "right" in section:
        left, right = list(section.get("left", [])), list(section.get("right", []))
        if not left or not right:
            raise BagError(f"{bag}: wheels: give both left and right joint names (topic {topic!r})")
    else:
        names = list(section["names"]) if "names" in section else list(joints)
        if len(names) not in (2, 4):
            what = "wheels.names lists" if "names" in section else f"{topic!r} has"
            raise BagError(f"{bag}: {what} {len(names)} joints ({', '.join(names)}); name 2 (left, right) "
                           "or 4 (fl, fr, rl, rr) with wheels.names, or any per side with wheels.left / wheels.right")
        left, right = (names[0::2], names[1::2])
    missing = [n for n in (*left, *right) if n not in joints]
    if missing:
        raise BagError(f"{bag}: wheels: joint(s) {', '.join(map(repr, missing))} not in {topic!r} "
                       f"(its joints: {', '.join(joints) or 'none'})")
    return [joints.index(n) for n in left], [joints.index(n) for n in right]
