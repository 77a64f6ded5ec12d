"""A team's rosbag2 as pipeline inputs (``replay BAG --topics FILE.toml [--config C]``).

:func:`open_bag` reads the bag's index (``rosbags``), checks the roles of the ``--topics`` file
against it (:mod:`onboard.recording.bag_roles`: one line naming the topic and what the bag has, exit 2),
reads the camera model the bag carries (:mod:`onboard.recording.bag_camera`) and returns a
:class:`BagSource`. Its :meth:`~BagSource.messages` are the pipeline's inputs, in the bag's order:

==============  ===============================  ============================================
role            type                             input
==============  ===============================  ============================================
``image``       ``Image`` / ``CompressedImage``  ``CameraFrame`` (RGB, decoded by ``rosbags-image``)
``imu``         ``Imu``                          ``ImuSample``
``wheels``      ``JointState`` (velocity, rad/s)  ``WheelSpeeds`` (two sides, or four wheels)
``wheels``,     ``Odometry``                     ``WheelSpeeds``: ``twist.linear.x`` on every wheel
``odometry``
``cmd_vel``     ``Twist`` / ``TwistStamped``     ``VelocityCommand``
``bumper``      ``Bool``                         ``BumperState``
``gnss``        ``NavSatFix``                    ``GnssFix``
``status``      ``DiagnosticArray``              ``DeviceStatus`` per status
==============  ===============================  ============================================

``camera_info`` and ``tf_static`` are read before the replay starts (the camera model), not fed.
Times: ``t_host`` is the header stamp (the receive time for a message without a header) minus
the bag's clock offset (``inbc.clock_offset_ns`` of a bag this program exported, else its start).
A bag ``export-ros2`` wrote keeps the host's arrival times as its receive times
(``inbc.host_time = receive``), its frame indices on ``image.frame_index`` (``std_msgs/UInt32``,
one before each image: a run that dropped frames leaves gaps) and its configuration
(:func:`bag_config`): its replay gives the recording's maps bit for bit.

Images: ``rosbags-image`` converts every encoding it knows (``rgb8``, ``bgr8``, ``mono8``, the
``bayer_*`` patterns, 16-bit ones scaled to 8 bits) to RGB; it does not honour ``step`` (row
padding), so padded rows are cut to the image's width here first.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from calibration.files import CameraInfo, Extrinsics
from drivers.messages import (
    BumperState,
    CameraFrame,
    DeviceStatus,
    GnssFix,
    ImuSample,
    LinkState,
    VelocityCommand,
    WheelSpeeds,
)
from onboard.recording.bag_camera import base_frame, camera_info_from_msg, extrinsics_from_tf, static_transforms
from onboard.recording.bag_roles import ROLE_INPUT, BagError, check_roles, read_roles, wheel_names

__all__ = ["BagSource", "bag_config", "bag_inputs", "decode_image", "open_bag"]

_FED = ("image", "imu", "wheels", "odometry", "cmd_vel", "bumper", "gnss", "status")


def decode_image(msg: Any, msgtype: str, topic: str = "image") -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB of a ``sensor_msgs/Image`` or ``CompressedImage`` (module docstring)."""
    from rosbags.image import ImageError, message_to_cvimage
    from rosbags.image.image import to_cvtype

    try:
        if not msgtype.endswith("CompressedImage"):
            depth, _, _, channels = to_cvtype(msg.encoding)
            row = int(msg.width) * channels * depth // 8
            if int(msg.step) < row or len(msg.data) < int(msg.step) * int(msg.height):
                raise BagError(f"{topic}: an image of {len(msg.data)} bytes, step {msg.step}, is too small for "
                               f"{msg.width}x{msg.height} {msg.encoding}")
            if int(msg.step) != row:  # padded rows: keep the pixels of each
                rows = np.asarray(msg.data, np.uint8)[: int(msg.step) * int(msg.height)].reshape(int(msg.height), -1)
                msg = dataclasses.replace(msg, step=row, data=np.ascontiguousarray(rows[:, :row]).ravel())
        image = message_to_cvimage(msg, "rgb8")
    except ImageError as exc:
        raise BagError(f"{topic}: cannot convert the image ({exc})") from None
    if image is None or image.ndim != 3:
        raise BagError(f"{topic}: not a decodable image")
    return np.ascontiguousarray(image)


class _Importer:
    """ROS messages -> pipeline inputs (``convert`` returns a list)."""

    def __init__(self, roles: dict[str, str], mapping: dict[str, dict[str, Any]], offset_ns: int,
                 sides: tuple[list[int], list[int]] | None, receive_time: bool = False) -> None:
        self.roles, self.offset, self.sides, self.receive_time = roles, offset_ns, sides, receive_time
        self.frames = self.bumps = 0
        self.frame_index: int | None = None  # from image.frame_index, for the next image
        self.radius = float(mapping.get("wheels", {}).get("radius_m", 0.15))

    def t(self, header: Any, receive_ns: int) -> float:
        ns = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec \
            if header is not None and not self.receive_time else receive_ns
        return (ns - self.offset) / 1e9

    def convert(self, topic: str, msgtype: str, m: Any, receive_ns: int) -> list[Any]:
        role = self.roles[topic]
        t = self.t(getattr(m, "header", None), receive_ns)
        if role == "frame_index":
            self.frame_index = int(m.data)
            return []
        if role == "image":
            self.frames += 1
            index, self.frame_index = (self.frames - 1 if self.frame_index is None else self.frame_index), None
            return [CameraFrame(t_host=t, image=decode_image(m, msgtype, topic), frame_id=index)]
        if role == "imu":
            a, g = m.linear_acceleration, m.angular_velocity
            return [ImuSample(t_host=t, accel=(a.x, a.y, a.z), gyro=(g.x, g.y, g.z))]
        if role in ("wheels", "odometry"):
            return [self._wheels(msgtype, m, t)]
        if role == "cmd_vel":
            twist = m.twist if msgtype.endswith("TwistStamped") else m
            return [VelocityCommand(t_host=t, linear_mps=float(twist.linear.x), angular_rps=float(twist.angular.z))]
        if role == "bumper":
            self.bumps += 1
            return [BumperState(t_host=t, mask=int(bool(m.data)), seq=self.bumps)]
        if role == "gnss":
            ok = m.status.status >= 0 and math.isfinite(m.latitude) and math.isfinite(m.longitude)
            return [GnssFix(t_host=t, lat=m.latitude if ok else None, lon=m.longitude if ok else None,
                            alt=m.altitude if math.isfinite(m.altitude) else None,
                            fix_quality={-1: 0, 0: 1, 1: 2, 2: 4}.get(m.status.status, 1), valid=ok)]
        return [_status(s, t) for s in m.status]

    def _wheels(self, msgtype: str, m: Any, t: float) -> WheelSpeeds:
        if msgtype.endswith("Odometry"):
            v = float(m.twist.twist.linear.x)
            return WheelSpeeds(t_host=t, wheel_mps=(v, v, v, v))
        velocity = np.asarray(m.velocity, float)
        assert self.sides is not None  # a JointState role comes with its sides
        left, right = self.sides
        if len(velocity) <= max(*left, *right):
            return WheelSpeeds(t_host=t, wheel_mps=(math.nan,) * 4)  # the estimator counts it invalid
        if len(left) == len(right) == 2:  # four wheels: fl, fr, rl, rr
            fl, fr, rl, rr = (float(velocity[i]) for i in (left[0], right[0], left[1], right[1]))
        else:  # two sides (any number of joints each): each side's mean on its front and rear wheel
            sl, sr = float(velocity[left].mean()), float(velocity[right].mean())
            fl, fr, rl, rr = sl, sr, sl, sr
        r = self.radius
        return WheelSpeeds(t_host=t, wheel_mps=(fl * r, fr * r, rl * r, rr * r), omega=(fl, fr, rl, rr))


def _status(s: Any, t: float) -> DeviceStatus:
    values = {kv.key: kv.value for kv in s.values}
    state = values.get("state") or {0: "ok", 1: "ok", 2: "disconnected", 3: "stale"}.get(int(s.level), "ok")
    return DeviceStatus(t_host=t, device=s.name, state=LinkState(state), detail=values.get("detail", ""))


def _custom_data(bag: Path) -> dict[str, str]:
    """``custom_data`` of the bag's ``metadata.yaml`` (where the export keeps its clock offset)."""
    import yaml

    try:
        info = yaml.safe_load((bag / "metadata.yaml").read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
    except (OSError, KeyError, TypeError, yaml.YAMLError):
        return {}
    return info.get("custom_data") or {}


@dataclasses.dataclass
class BagSource:
    """A checked rosbag2: what it feeds, which pipeline inputs it has, the camera it carries."""

    path: Path
    inputs: tuple[str, ...]  # pipeline input names (onboard.core.labelling_inputs), the camera's included
    camera_info: CameraInfo | None
    extrinsics: Extrinsics | None
    notes: list[str]
    _reader: Any = dataclasses.field(repr=False)
    _store: Any = dataclasses.field(repr=False)
    _importer: _Importer = dataclasses.field(repr=False)
    _fed: list[Any] = dataclasses.field(repr=False)

    def messages(self) -> Iterator[Any]:
        """The pipeline inputs in the bag's order (the reader is closed at the end)."""
        try:
            for conn, receive_ns, raw in self._reader.messages(connections=self._fed):
                yield from self._importer.convert(conn.topic, conn.msgtype,
                                                  self._store.deserialize_cdr(raw, conn.msgtype), receive_ns)
        finally:
            self._reader.close()

    def close(self) -> None:
        self._reader.close()


def _first(reader: Any, store: Any, conn: Any) -> Any | None:
    for _, _, raw in reader.messages(connections=[conn]):
        return store.deserialize_cdr(raw, conn.msgtype)
    return None


def _camera(bag: Path, reader: Any, store: Any, mapping: dict, present: dict) -> tuple:
    """``(CameraInfo | None, Extrinsics | None, notes)`` from the camera_info and tf_static roles."""
    if "camera_info" not in mapping:
        return None, None, []
    topic = mapping["camera_info"]["topic"]
    msg = _first(reader, store, present[topic])
    if msg is None:
        raise BagError(f"{bag}: camera_info.topic {topic!r} has no message")
    info = camera_info_from_msg(msg, topic)
    if "tf_static" not in mapping:
        return info, None, [f"{topic}: intrinsics from the bag; no tf_static role, so the configured "
                            "(or default) camera extrinsics"]
    conn = present[mapping["tf_static"]["topic"]]
    tree = static_transforms(
        store.deserialize_cdr(raw, conn.msgtype) for _, _, raw in reader.messages(connections=[conn])
    )
    base = base_frame(tree, mapping["tf_static"].get("base_frame"))
    extrinsics = extrinsics_from_tf(tree, msg.header.frame_id, base)
    return info, extrinsics, [f"camera from the bag: {info.width}x{info.height}, fx {info.K[0, 0]:.1f}, "
                              f"{msg.header.frame_id} {extrinsics.height_m:.2f} m above {base}"]


def open_bag(bag: str | Path, topics: str | Path) -> BagSource:
    """Open and check ``bag`` with the roles of ``topics`` (:class:`BagError` before any input)."""
    from onboard.recording.ros2 import typestore

    store = typestore()
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError

    mapping = read_roles(topics)
    bag = Path(bag)
    try:
        reader = Reader(bag)
        reader.open()
    except (ReaderError, OSError) as exc:
        raise BagError(f"{bag}: not a readable rosbag2: {exc}") from None
    try:
        present = {c.topic: c for c in reader.connections}
        roles = check_roles(bag, mapping, {t: c.msgtype for t, c in present.items()})
        sides = None
        wheels = mapping.get("wheels")
        if wheels is not None and present[wheels["topic"]].msgtype.endswith("JointState"):
            first = _first(reader, store, present[wheels["topic"]])
            sides = wheel_names(bag, wheels, list(first.name) if first is not None else [])
        info, extrinsics, notes = _camera(bag, reader, store, mapping, present)
    except Exception:
        reader.close()
        raise
    custom = _custom_data(bag)
    offset = int(custom.get("inbc.clock_offset_ns", reader.start_time))
    inputs = tuple(dict.fromkeys(ROLE_INPUT[r] for r in mapping if r in ROLE_INPUT))
    fed = [present[mapping[r]["topic"]] for r in _FED if r in mapping]
    index_topic = mapping["image"].get("frame_index")
    if index_topic:
        if index_topic not in present:
            reader.close()
            raise BagError(f"{bag}: image.frame_index {index_topic!r} is not in the bag "
                           f"(topics: {', '.join(sorted(present))})")
        roles[index_topic] = "frame_index"
        fed.append(present[index_topic])
    importer = _Importer(roles, mapping, offset, sides, receive_time=custom.get("inbc.host_time") == "receive")
    return BagSource(bag, inputs, info, extrinsics, notes, reader, store, importer, fed)


def bag_config(bag: str | Path) -> dict[str, Any] | None:
    """The configuration a bag written by ``export-ros2`` was recorded with (``None``: another bag)."""
    import json

    text = _custom_data(Path(bag)).get("inbc.config")
    return json.loads(text) if text else None


def bag_inputs(bag: str | Path, topics: str | Path) -> Iterator[Any]:
    """The pipeline inputs of a rosbag2 (checked first: :func:`open_bag`)."""
    return open_bag(bag, topics).messages()
