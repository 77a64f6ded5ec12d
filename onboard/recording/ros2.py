"""ROS 2 without ROS: recordings to rosbag2 and rosbag2 drives into the pipeline (``rosbags``).

``python -m onboard export-ros2 RECORDING OUT`` writes a rosbag2 (MCAP storage, CDR, ROS 2 Humble
message definitions) from a format-2 recording:

==================================  ===============================  ================================
topic                               type                             from
==================================  ===============================  ================================
``/camera/image/compressed``        ``sensor_msgs/CompressedImage``  ``/camera`` (the same JPEG bytes)
``/camera/camera_info``             ``sensor_msgs/CameraInfo``       ``/camera/calibration``
``/imu``                            ``sensor_msgs/Imu``              ``/imu`` (no orientation)
``/gnss/fix``                       ``sensor_msgs/NavSatFix``        ``/gnss``
``/joint_states``                   ``sensor_msgs/JointState``       ``/wheels``: velocity in rad/s
``/bumper``                         ``std_msgs/Bool``                ``/bumper``: any switch pressed
``/diagnostics``                    ``diagnostic_msgs/DiagnosticArray``  ``/status`` (link changes)
``/tf``                             ``tf2_msgs/TFMessage``           ``/tf`` (odom, base_link, camera)
``/odom``                           ``nav_msgs/Odometry``            ``/pose`` (pose only)
``/traversability/occupancy``       ``nav_msgs/OccupancyGrid``       the grid: cost 0-100, -1 unknown
``/traversability/grid_map``        ``grid_map_msgs/GridMap``        the grid: layer ``traversability``
``/overlay/compressed``             ``sensor_msgs/CompressedImage``  ``/overlay``
==================================  ===============================  ================================

``grid_map_msgs/GridMap`` is not in the ROS 2 standard store; its definition (grid_map's ROS 2
messages) is registered here and stored in the bag. Header stamps are the recording's wall-clock
log times; the bag's receive times keep the recording's order (strictly increasing).
``OUT/topics.toml`` is written beside: ``replay OUT --topics OUT/topics.toml`` reads the bag back.

``replay BAG --topics FILE.toml`` reads any rosbag2 whose topics the TOML maps
(:mod:`onboard.recording.bag_import`); see ``docs/recording.md`` for the keys.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from drivers.messages import LinkState

__all__ = ["export_ros2", "typestore", "GRID_MAP_MSGS"]

GRID_MAP_MSGS = {
    "grid_map_msgs/msg/GridMapInfo": """
float64 resolution
float64 length_x
float64 length_y
geometry_msgs/Pose pose
""",
    "grid_map_msgs/msg/GridMap": """
std_msgs/Header header
grid_map_msgs/GridMapInfo info
string[] layers
string[] basic_layers
std_msgs/Float32MultiArray[] data
uint16 outer_start_index
uint16 inner_start_index
""",
}
WHEEL_NAMES = ["wheel_front_left", "wheel_front_right", "wheel_rear_left", "wheel_rear_right"]
# diagnostic_msgs levels: OK 0, WARN 1, ERROR 2, STALE 3 (a state not listed: WARN)
_STATUS_LEVEL = {LinkState.OK: 0, LinkState.RECONNECTED: 0, LinkState.STALE: 3, LinkState.DISCONNECTED: 2}


def typestore() -> Any:
    """The ROS 2 Humble type store with ``grid_map_msgs`` registered."""
    try:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    except ImportError:
        raise ValueError("ROS 2 bags need the rosbags package: pip install 'inbc-traversability[ros2]'") from None
    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in GRID_MAP_MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


class _Msgs:
    """Builds ROS messages from the store's dataclasses (``m.Header(...)``)."""

    def __init__(self, store: Any) -> None:
        self.store = store
        t = store.types
        self.Time, self.Header = t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"]
        self.Vector3, self.Quaternion = t["geometry_msgs/msg/Vector3"], t["geometry_msgs/msg/Quaternion"]
        self.Point, self.Pose = t["geometry_msgs/msg/Point"], t["geometry_msgs/msg/Pose"]

    def header(self, ns: int, frame: str) -> Any:
        return self.Header(stamp=self.Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id=frame)

    def pose(self, x: float, y: float, z: float, q: tuple[float, float, float, float]) -> Any:
        return self.Pose(position=self.Point(x=x, y=y, z=z), orientation=self.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))


def _xyzw(q: Any) -> tuple[float, float, float, float]:
    return (q.x, q.y, q.z, q.w)


def _yaw(q: tuple[float, float, float, float]) -> float:
    x, y, z, w = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


class _Exporter:
    """Converts one recording message at a time; ``convert`` returns ``[(topic, type, msg)]``."""

    def __init__(self, store: Any, config: dict[str, Any]) -> None:
        self.m = _Msgs(store)
        self.t = store.types
        grid = config.get("grid", {})
        self.x_min, self.y_half = float(grid.get("x_min_m", 0.0)), float(grid.get("y_half_m", 0.0))
        self.radius = float(config.get("vehicle", {}).get("wheel_radius_m", 0.15))
        self.pose: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def convert(self, topic: str, decoded: Any, ns: int) -> list[tuple[str, str, Any]]:
        fn = getattr(self, "_" + topic.strip("/").replace("/", "_"), None)
        return fn(decoded, ns) if fn is not None else []

    def _camera(self, img: Any, ns: int) -> list:
        return [("/camera/image/compressed", "sensor_msgs/msg/CompressedImage", self.t["sensor_msgs/msg/CompressedImage"](
            header=self.m.header(ns, img.frame_id), format=img.format, data=np.frombuffer(img.data, np.uint8)))]

    def _overlay(self, img: Any, ns: int) -> list:
        return [("/overlay/compressed", "sensor_msgs/msg/CompressedImage", self.t["sensor_msgs/msg/CompressedImage"](
            header=self.m.header(ns, img.frame_id), format=img.format, data=np.frombuffer(img.data, np.uint8)))]

    def _camera_calibration(self, c: Any, ns: int) -> list:
        RoI = self.t["sensor_msgs/msg/RegionOfInterest"]
        return [("/camera/camera_info", "sensor_msgs/msg/CameraInfo", self.t["sensor_msgs/msg/CameraInfo"](
            header=self.m.header(ns, c.frame_id), height=c.height, width=c.width, distortion_model=c.distortion_model,
            d=np.array(c.D, float), k=np.array(c.K, float), r=np.array(c.R, float), p=np.array(c.P, float),
            binning_x=0, binning_y=0, roi=RoI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)))]

    def _imu(self, d: dict, ns: int) -> list:
        cov = np.zeros(9)
        return [("/imu", "sensor_msgs/msg/Imu", self.t["sensor_msgs/msg/Imu"](
            header=self.m.header(ns, "imu"), orientation=self.m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=np.array([-1.0, *[0.0] * 8]),  # REP-145: no orientation estimate
            angular_velocity=self.m.Vector3(x=d["gyro"][0], y=d["gyro"][1], z=d["gyro"][2]),
            angular_velocity_covariance=cov,
            linear_acceleration=self.m.Vector3(x=d["accel"][0], y=d["accel"][1], z=d["accel"][2]),
            linear_acceleration_covariance=cov))]

    def _wheels(self, d: dict, ns: int) -> list:
        omega = d.get("omega") or [v / self.radius for v in d["wheel_mps"]]
        return [("/joint_states", "sensor_msgs/msg/JointState", self.t["sensor_msgs/msg/JointState"](
            header=self.m.header(ns, "base_link"), name=list(WHEEL_NAMES), position=np.zeros(0),
            velocity=np.array(omega, float), effort=np.zeros(0)))]

    def _bumper(self, d: dict, ns: int) -> list:
        return [("/bumper", "std_msgs/msg/Bool", self.t["std_msgs/msg/Bool"](data=bool(d["mask"])))]

    def _status(self, d: dict, ns: int) -> list:
        KV, St = self.t["diagnostic_msgs/msg/KeyValue"], self.t["diagnostic_msgs/msg/DiagnosticStatus"]
        status = St(level=_STATUS_LEVEL.get(LinkState(d["state"]), 1), name=d["device"], message=d["state"], hardware_id="",
                    values=[KV(key="state", value=d["state"]), KV(key="detail", value=d.get("detail", ""))])
        return [("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", self.t["diagnostic_msgs/msg/DiagnosticArray"](
            header=self.m.header(ns, ""), status=[status]))]

    def _gnss(self, fix: Any, ns: int) -> list:
        d = json.loads({kv.key: kv.value for kv in fix.metadata}["fix"])
        quality = {0: -1, 1: 0, 2: 1, 4: 2, 5: 2}.get(int(d.get("fix_quality", 0)), 0) if d.get("valid") else -1
        hdop = d.get("hdop")
        cov = np.diag([(hdop * 5.0) ** 2] * 2 + [(hdop * 10.0) ** 2]).ravel() if hdop else np.zeros(9)
        nan = float("nan")
        return [("/gnss/fix", "sensor_msgs/msg/NavSatFix", self.t["sensor_msgs/msg/NavSatFix"](
            header=self.m.header(ns, "gnss"),
            status=self.t["sensor_msgs/msg/NavSatStatus"](status=quality, service=1),
            latitude=nan if d.get("lat") is None else d["lat"], longitude=nan if d.get("lon") is None else d["lon"],
            altitude=nan if d.get("alt") is None else d["alt"], position_covariance=cov,
            position_covariance_type=1 if hdop else 0))]

    def _tf(self, tfs: Any, ns: int) -> list:
        TS, Tr = self.t["geometry_msgs/msg/TransformStamped"], self.t["geometry_msgs/msg/Transform"]
        out = []
        for tf in tfs.transforms:
            tns = tf.timestamp.seconds * 1_000_000_000 + tf.timestamp.nanos
            out.append(TS(header=self.m.header(tns, tf.parent_frame_id), child_frame_id=tf.child_frame_id,
                          transform=Tr(translation=self.m.Vector3(x=tf.translation.x, y=tf.translation.y,
                                                                  z=tf.translation.z),
                                       rotation=self.m.Quaternion(x=tf.rotation.x, y=tf.rotation.y,
                                                                  z=tf.rotation.z, w=tf.rotation.w))))
        return [("/tf", "tf2_msgs/msg/TFMessage", self.t["tf2_msgs/msg/TFMessage"](transforms=out))]

    def _pose(self, p: Any, ns: int) -> list:
        q = _xyzw(p.pose.orientation)
        self.pose = (p.pose.position.x, p.pose.position.y, _yaw(q))
        T = self.t
        return [("/odom", "nav_msgs/msg/Odometry", T["nav_msgs/msg/Odometry"](
            header=self.m.header(ns, "odom"), child_frame_id="base_link",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](
                pose=self.m.pose(p.pose.position.x, p.pose.position.y, 0.0, q), covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=self.m.Vector3(x=0.0, y=0.0, z=0.0),
                                                   angular=self.m.Vector3(x=0.0, y=0.0, z=0.0)),
                covariance=np.array([-1.0, *[0.0] * 35]))))]  # twist unknown

    def _traversability_grid(self, g: Any, ns: int) -> list:
        cols = g.column_count
        cells = np.frombuffer(g.data, dtype=[("p", "<f4"), ("rgba", "u1", 4)]).reshape(-1, cols)
        p = cells["p"]  # (Y, X): rows along base y, columns along base x
        res = g.cell_size.x
        q = _xyzw(g.pose.orientation)
        T = self.t
        cost = np.where(np.isfinite(p), np.rint((1.0 - np.nan_to_num(p)) * 100), -1).astype(np.int8)
        occupancy = T["nav_msgs/msg/OccupancyGrid"](
            header=self.m.header(ns, g.frame_id), info=T["nav_msgs/msg/MapMetaData"](
                map_load_time=self.m.header(ns, "").stamp, resolution=float(res), width=cols, height=p.shape[0],
                origin=self.m.pose(g.pose.position.x, g.pose.position.y, 0.0, q)), data=cost.ravel())
        # grid_map: in base_link, centred, index (0, 0) at the +x +y corner, column-major storage
        length_x, length_y = cols * res, p.shape[0] * res
        matrix = p.T[::-1, ::-1]  # (X, Y) -> rows towards -x, columns towards -y
        MAD, Layout = T["std_msgs/msg/MultiArrayDimension"], T["std_msgs/msg/MultiArrayLayout"]
        layer = T["std_msgs/msg/Float32MultiArray"](layout=Layout(dim=[
            MAD(label="column_index", size=matrix.shape[1], stride=matrix.size),
            MAD(label="row_index", size=matrix.shape[0], stride=matrix.shape[0])], data_offset=0),
            data=np.ascontiguousarray(matrix.ravel(order="F"), np.float32))
        grid_map = T["grid_map_msgs/msg/GridMap"](
            header=self.m.header(ns, "base_link"), info=T["grid_map_msgs/msg/GridMapInfo"](
                resolution=float(res), length_x=length_x, length_y=length_y,
                pose=self.m.pose(self.x_min + length_x / 2, -self.y_half + length_y / 2, 0.0, (0.0, 0.0, 0.0, 1.0))),
            layers=["traversability"], basic_layers=[], data=[layer], outer_start_index=0, inner_start_index=0)
        return [("/traversability/occupancy", "nav_msgs/msg/OccupancyGrid", occupancy),
                ("/traversability/grid_map", "grid_map_msgs/msg/GridMap", grid_map)]


def export_ros2(recording: str | Path, out: str | Path) -> Path:
    """Write ``recording`` (format 2) as a rosbag2 folder ``out`` (MCAP storage); returns ``out``."""
    from onboard.recording.source import _Protobuf, check_recording, iter_messages

    store = typestore()
    from rosbags.rosbag2 import StoragePlugin, Writer

    info = check_recording(recording)
    if info.format != "2":
        raise ValueError(f"{recording}: export-ros2 reads format-2 recordings (this one is format {info.format}, "
                         "written before the Foxglove schemas)")
    out = Path(out)
    if out.exists():
        raise ValueError(f"{out}: already exists (rosbag2 writes a new folder)")
    config = json.loads(info.metadata.get("config", "{}"))
    exporter, protobuf = _Exporter(store, config), _Protobuf()
    offset = int(info.metadata["clock_offset_ns"])
    connections: dict[str, Any] = {}
    last = 0
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        writer.set_custom_data("inbc.clock_offset_ns", str(offset))
        writer.set_custom_data("inbc.source", str(Path(recording).name))
        for topic, schema, msg in iter_messages(recording):
            if schema is not None and schema.encoding == "protobuf":
                decoded = protobuf(schema, msg.data)
            elif topic in ("/imu", "/wheels", "/bumper", "/status"):
                decoded = json.loads(msg.data)
            else:
                continue
            for name, msgtype, ros in exporter.convert(topic, decoded, msg.log_time):
                if name not in connections:
                    connections[name] = writer.add_connection(name, msgtype, typestore=store)
                last = max(msg.log_time, last + 1)  # receive times in the recording's order
                writer.write(connections[name], last, store.serialize_cdr(ros, msgtype))
    (out / "topics.toml").write_text(_topics_toml(connections, exporter.radius))
    return out


_DEFAULT_ROLES = {"image": "/camera/image/compressed", "imu": "/imu", "wheels": "/joint_states",
                  "bumper": "/bumper", "gnss": "/gnss/fix", "status": "/diagnostics"}


def _topics_toml(written: dict[str, Any], radius: float) -> str:
    """The ``--topics`` mapping of a bag the export wrote (the roles it has topics for)."""
    lines = ["# Topics of a rosbag2 written by `python -m onboard export-ros2` (see docs/recording.md)"]
    for role, topic in _DEFAULT_ROLES.items():
        if topic in written:
            lines += [f"[{role}]", f'topic = "{topic}"']
            if role == "wheels":
                lines += [f"names = {json.dumps(WHEEL_NAMES)}", f"radius_m = {radius!r}"]
    return "\n".join(lines) + "\n"
