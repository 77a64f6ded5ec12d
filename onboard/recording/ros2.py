"""ROS 2 without ROS: recordings to rosbag2 and rosbag2 drives into the pipeline (``rosbags``).

``python -m onboard export-ros2 RECORDING OUT`` writes a rosbag2 (MCAP storage, CDR, ROS 2 Humble
message definitions) from a format-2 recording:

==================================  ===============================  ================================
topic                               type                             from
==================================  ===============================  ================================
``/camera/image/compressed``        ``sensor_msgs/CompressedImage``  ``/camera`` (the same JPEG bytes)
``/camera/camera_info``             ``sensor_msgs/CameraInfo``       ``/camera/calibration``, one per image
``/camera/frame_index``             ``std_msgs/UInt32``              the camera's frame index, before each image
``/imu``                            ``sensor_msgs/Imu``              ``/imu`` (no orientation), stamped below
``/gnss/fix``                       ``sensor_msgs/NavSatFix``        ``/gnss``
``/joint_states``                   ``sensor_msgs/JointState``       ``/wheels``: velocity in rad/s
``/bumper``                         ``std_msgs/Bool``                ``/bumper``: any switch pressed
``/cmd_vel``                        ``geometry_msgs/Twist``          ``/cmd_vel``: linear x, angular z
``/diagnostics``                    ``diagnostic_msgs/DiagnosticArray``  ``/status`` (link changes)
``/tf``                             ``tf2_msgs/TFMessage``           ``/tf``: ``odom -> base_link``
``/tf_static``                      ``tf2_msgs/TFMessage``           ``base_link -> camera, imu, gnss`` (once)
``/robot_description``              ``std_msgs/String``              the URDF (once)
``/odom``                           ``nav_msgs/Odometry``            ``/state``: pose, speed, covariances
``/traversability/occupancy``       ``nav_msgs/OccupancyGrid``       the grid: cost 0-100, -1 unknown
``/traversability/grid_map``        ``grid_map_msgs/GridMap``        the grid: layer ``traversability``
``/overlay/compressed``             ``sensor_msgs/CompressedImage``  ``/overlay``
==================================  ===============================  ================================

``grid_map_msgs/GridMap`` is not in the ROS 2 standard store; its definition (grid_map's ROS 2
messages, restated field for field and checked against upstream in ``tests/test_onboard_ros2_export.py``)
is registered here and stored in the bag. The bag's receive times are the recording's log times
(wall-clock host arrival, in the recording's order: ties keep the file order when read back);
header stamps are when the data was taken (the IMU's: :mod:`onboard.recording.imu_stamps`; the others' the
same as the receive time). ``version`` 9 (Jazzy) or 8 (Humble: ``offered_qos_profiles`` as the
YAML string its reader expects). ``OUT/topics.toml`` and ``OUT/robot.urdf`` are written beside:
``replay OUT --topics OUT/topics.toml`` reads the bag back with the recorded configuration and
host times (``custom_data``), to the recording's maps bit for bit.

``replay BAG --topics FILE.toml`` reads any rosbag2 whose topics the TOML maps
(:mod:`onboard.recording.bag_import`); see ``docs/recording.md`` for the keys.
"""
from __future__ import annotations

import json
import math
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np

from drivers.messages import LinkState
from onboard.recording.robot_model import WHEEL_NAMES, StaticTransform

__all__ = ["export_ros2", "typestore", "GRID_MAP_MSGS", "ROS_VERSIONS"]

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
#: rosbag2 metadata versions by distribution name
ROS_VERSIONS = {"jazzy": 9, "humble": 8}
# diagnostic_msgs levels: OK 0, WARN 1, ERROR 2, STALE 3 (a state not listed: WARN)
_STATUS_LEVEL = {LinkState.OK: 0, LinkState.RECONNECTED: 0, LinkState.STALE: 3, LinkState.DISCONNECTED: 2}
#: the JSON topics the export converts (the protobuf ones: every one it has a converter for)
_JSON_EXPORTED = frozenset({"/imu", "/wheels", "/bumper", "/cmd_vel", "/status", "/state", "/camera/frame"})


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
        return self.Pose(
            position=self.Point(x=x, y=y, z=z), orientation=self.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])
        )


def _xyzw(q: Any) -> tuple[float, float, float, float]:
    return (q.x, q.y, q.z, q.w)


def _yaw(q: tuple[float, float, float, float]) -> float:
    x, y, z, w = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


#: variance of what the estimator does not estimate (z, roll, pitch and their rates; lateral speed)
UNKNOWN_VARIANCE = 1e6


@contextmanager
def _naming(recording: str | Path, index: int, topic: str) -> Iterator[None]:
    """Any failure inside, of a message that is not what its channel says, as one line naming the
    file, the topic and the message (its index in the file), the way the inputs' are
    (:func:`onboard.recording.source.read_inputs`)."""
    from onboard.recording.source import RecordingError

    try:
        yield
    except Exception as exc:
        why = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise RecordingError(f"{recording}: message {index} on {topic} is malformed: {why}") from None


class _Decoder:
    """A recording's messages decoded: protobuf ones parsed, JSON ones validated against their
    channel's project schema (:mod:`onboard.recording.message_checks`); a bad one is one line."""

    def __init__(self, recording: str | Path) -> None:
        from onboard.recording.source import _Protobuf

        self.recording = recording
        self.protobuf = _Protobuf()

    def __call__(self, index: int, topic: str, schema: Any, data: bytes) -> Any:
        from onboard.recording.message_checks import checked_json
        from onboard.recording.schemas import PROJECT_SCHEMAS

        with _naming(self.recording, index, topic):
            if schema is not None and schema.encoding == "protobuf":
                return self.protobuf(schema, data)
            if schema is not None and schema.name in PROJECT_SCHEMAS:
                return checked_json(data, schema.name)
            return json.loads(data)


class _Scan:
    """What the export needs before the first message: the IMU stamps, the camera's calibration
    and transform, whether the recording has ``/state`` (one pass over the file)."""

    def __init__(self, recording: str | Path, offset_ns: int) -> None:
        from onboard.recording.imu_stamps import imu_stamps
        from onboard.recording.source import iter_messages

        decode, t_host, t_device = _Decoder(recording), [], []
        self.calibration: Any = None
        self.camera: StaticTransform | None = None
        self.has_state = False
        for index, (topic, schema, msg) in enumerate(iter_messages(recording)):
            if topic == "/imu":  # an input: checked against its schema before the export (check_recording)
                d = json.loads(msg.data)
                t_host.append(d["t_host"])
                t_device.append(d.get("t_device"))
            elif topic == "/state":
                self.has_state = True
            elif topic == "/camera/calibration" and self.calibration is None:
                self.calibration = decode(index, topic, schema, msg.data)
            elif topic == "/tf" and self.camera is None:
                decoded = decode(index, topic, schema, msg.data)
                with _naming(recording, index, topic):
                    for tf in decoded.transforms:
                        if (tf.parent_frame_id, tf.child_frame_id) == ("base_link", "camera"):
                            r, q = tf.translation, tf.rotation
                            self.camera = StaticTransform("base_link", "camera", (r.x, r.y, r.z),
                                                          (q.x, q.y, q.z, q.w))
        self.imu_ns = imu_stamps(t_host, t_device) + offset_ns


class _Exporter:
    """Converts one recording message at a time; ``convert`` returns ``[(topic, type, msg)]``."""

    def __init__(self, store: Any, config: dict[str, Any], scan: _Scan) -> None:
        self.m = _Msgs(store)
        self.t = store.types
        grid = config.get("grid", {})
        self.x_min, self.y_half = float(grid.get("x_min_m", 0.0)), float(grid.get("y_half_m", 0.0))
        self.radius = float(config.get("vehicle", {}).get("wheel_radius_m", 0.15))
        self.pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.scan = scan
        self.calibration = scan.calibration
        self.frame_index: int | None = None  # of the /camera image that follows
        self.imu = 0  # samples converted: the index into scan.imu_ns

    def convert(self, topic: str, decoded: Any, ns: int) -> list[tuple[str, str, Any]]:
        fn = getattr(self, "_" + topic.strip("/").replace("/", "_"), None)
        return fn(decoded, ns) if fn is not None else []

    def _camera_frame(self, d: dict, ns: int) -> list:
        self.frame_index = int(d["frame_index"])
        return []

    def _camera(self, img: Any, ns: int) -> list:
        out = []
        if self.frame_index is not None:
            out.append(("/camera/frame_index", "std_msgs/msg/UInt32", self.t["std_msgs/msg/UInt32"](
                data=self.frame_index & 0xFFFFFFFF)))
            self.frame_index = None
        image = self.t["sensor_msgs/msg/CompressedImage"](
            header=self.m.header(ns, img.frame_id), format=img.format, data=np.frombuffer(img.data, np.uint8))
        out.append(("/camera/image/compressed", "sensor_msgs/msg/CompressedImage", image))
        if self.calibration is not None:  # one CameraInfo per image, with the image's header
            out.append(self._camera_info(self.calibration, ns))
        return out

    def _overlay(self, img: Any, ns: int) -> list:
        return [("/overlay/compressed", "sensor_msgs/msg/CompressedImage", self.t["sensor_msgs/msg/CompressedImage"](
            header=self.m.header(ns, "overlay"), format=img.format, data=np.frombuffer(img.data, np.uint8)))]

    def _camera_calibration(self, c: Any, ns: int) -> list:
        self.calibration = c  # sent with each image from now on
        return []

    def _camera_info(self, c: Any, ns: int) -> tuple[str, str, Any]:
        RoI = self.t["sensor_msgs/msg/RegionOfInterest"]
        return ("/camera/camera_info", "sensor_msgs/msg/CameraInfo", self.t["sensor_msgs/msg/CameraInfo"](
            header=self.m.header(ns, c.frame_id), height=c.height, width=c.width, distortion_model=c.distortion_model,
            d=np.array(c.D, float), k=np.array(c.K, float), r=np.array(c.R, float), p=np.array(c.P, float),
            binning_x=0, binning_y=0, roi=RoI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)))

    def _imu(self, d: dict, ns: int) -> list:
        cov = np.zeros(9)
        stamp = int(self.scan.imu_ns[self.imu]) if self.imu < self.scan.imu_ns.size else ns
        self.imu += 1
        return [("/imu", "sensor_msgs/msg/Imu", self.t["sensor_msgs/msg/Imu"](
            header=self.m.header(stamp, "imu"), orientation=self.m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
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

    def _cmd_vel(self, d: dict, ns: int) -> list:
        """The velocity command as the Twist a planner publishes (no header: its receive time)."""
        return [("/cmd_vel", "geometry_msgs/msg/Twist", self.t["geometry_msgs/msg/Twist"](
            linear=self.m.Vector3(x=float(d["linear_mps"]), y=0.0, z=0.0),
            angular=self.m.Vector3(x=0.0, y=0.0, z=float(d.get("angular_rps", 0.0)))))]

    def _bumper(self, d: dict, ns: int) -> list:
        return [("/bumper", "std_msgs/msg/Bool", self.t["std_msgs/msg/Bool"](data=bool(d["mask"])))]

    def _status(self, d: dict, ns: int) -> list:
        KV, St = self.t["diagnostic_msgs/msg/KeyValue"], self.t["diagnostic_msgs/msg/DiagnosticStatus"]
        status = St(
            level=_STATUS_LEVEL.get(LinkState(d["state"]), 1),
            name=d["device"],
            message=d["state"],
            hardware_id="",
            values=[KV(key="state", value=d["state"]), KV(key="detail", value=d.get("detail", ""))],
        )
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
            if (tf.parent_frame_id, tf.child_frame_id) == ("base_link", "camera"):
                continue  # fixed: on /tf_static
            tns = tf.timestamp.seconds * 1_000_000_000 + tf.timestamp.nanos
            out.append(TS(header=self.m.header(tns, tf.parent_frame_id), child_frame_id=tf.child_frame_id,
                          transform=Tr(translation=self.m.Vector3(x=tf.translation.x, y=tf.translation.y,
                                                                  z=tf.translation.z),
                                       rotation=self.m.Quaternion(x=tf.rotation.x, y=tf.rotation.y,
                                                                  z=tf.rotation.z, w=tf.rotation.w))))
        return [("/tf", "tf2_msgs/msg/TFMessage", self.t["tf2_msgs/msg/TFMessage"](transforms=out))]

    def _pose(self, p: Any, ns: int) -> list:
        if self.scan.has_state:
            return []  # /odom from /state
        q = _xyzw(p.pose.orientation)  # a recording without /state: the pose, nothing known of the rest
        return [self._odometry(ns, p.pose.position.x, p.pose.position.y, _yaw(q), 0.0, 0.0, None)]

    def _state(self, d: dict, ns: int) -> list:
        cov = None if d.get("cov") is None else np.asarray(d["cov"], float).reshape(len(d["state_order"]), -1)
        order = d.get("state_order")
        return [self._odometry(ns, d["x"], d["y"], d["yaw"], d["speed"], d.get("yaw_rate", 0.0),
                               cov, None if order is None else list(order))]

    def _odometry(self, ns: int, x: float, y: float, yaw: float, speed: float, yaw_rate: float,
                  cov: np.ndarray | None, order: list[str] | None = None) -> tuple[str, str, Any]:
        """``nav_msgs/Odometry``: pose in ``odom``, twist in ``base_link``; covariances (6x6, x y z
        roll pitch yaw) from the estimator's where it estimates the value, else
        :data:`UNKNOWN_VARIANCE` on the diagonal."""
        pose_cov, twist_cov = np.diag([UNKNOWN_VARIANCE] * 6), np.diag([UNKNOWN_VARIANCE] * 6)
        if cov is not None and order is not None:
            i: dict[str, int] = {name: order.index(name) for name in ("x", "y", "yaw", "speed", "gyro_bias")
                                 if name in order}
            for a, ra in ((0, "x"), (1, "y"), (5, "yaw")):
                for b, rb in ((0, "x"), (1, "y"), (5, "yaw")):
                    pose_cov[a, b] = cov[i[ra], i[rb]]
            twist_cov[0, 0] = cov[i["speed"], i["speed"]]
            if "gyro_bias" in i:  # the yaw rate is the gyro less the estimated bias
                twist_cov[5, 5] = cov[i["gyro_bias"], i["gyro_bias"]]
        self.pose = (x, y, yaw)
        T = self.t
        q = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
        return ("/odom", "nav_msgs/msg/Odometry", T["nav_msgs/msg/Odometry"](
            header=self.m.header(ns, "odom"), child_frame_id="base_link",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=self.m.pose(x, y, 0.0, q), covariance=pose_cov.ravel()),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=self.m.Vector3(x=float(speed), y=0.0, z=0.0),
                                                   angular=self.m.Vector3(x=0.0, y=0.0, z=float(yaw_rate))),
                covariance=twist_cov.ravel())))

    def statics(self, vehicle: Any, ns: int) -> list[tuple[str, str, Any]]:
        """``/tf_static`` and ``/robot_description``, written once at the start."""
        from onboard.recording.robot_model import static_transforms, urdf

        TS, Tr = self.t["geometry_msgs/msg/TransformStamped"], self.t["geometry_msgs/msg/Transform"]
        transforms = static_transforms(self.scan.camera)
        tfs = [TS(header=self.m.header(ns, tf.parent), child_frame_id=tf.child, transform=Tr(
            translation=self.m.Vector3(x=tf.translation[0], y=tf.translation[1], z=tf.translation[2]),
            rotation=self.m.Quaternion(x=tf.rotation[0], y=tf.rotation[1], z=tf.rotation[2], w=tf.rotation[3])))
            for tf in transforms]
        self.urdf = urdf(vehicle, transforms)
        return [("/tf_static", "tf2_msgs/msg/TFMessage", self.t["tf2_msgs/msg/TFMessage"](transforms=tfs)),
                ("/robot_description", "std_msgs/msg/String", self.t["std_msgs/msg/String"](data=self.urdf))]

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


def _qos(latched: bool) -> list[Any]:
    """The offered QoS of a topic: reliable, volatile (kept last 10) or transient-local (last 1)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    zero = QosTime(sec=0, nsec=0)
    return [Qos(history=QosHistory.KEEP_LAST, depth=1 if latched else 10, reliability=QosReliability.RELIABLE,
                durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
                deadline=zero, lifespan=zero, liveliness=QosLiveliness.AUTOMATIC,
                liveliness_lease_duration=zero, avoid_ros_namespace_conventions=False)]


def export_ros2(recording: str | Path, out: str | Path, *, version: int = 9) -> Path:
    """Write ``recording`` (format 2) as a rosbag2 folder ``out`` (MCAP storage, metadata
    ``version`` 9 or 8: :data:`ROS_VERSIONS`); returns ``out``."""
    from onboard.config.vehicle import config_from_dict
    from onboard.recording.source import check_recording, iter_messages

    store = typestore()
    from rosbags.rosbag2 import StoragePlugin, Writer

    if version not in ROS_VERSIONS.values():
        raise ValueError(f"rosbag2 metadata version must be one of {sorted(ROS_VERSIONS.values())}, got {version}")
    info = check_recording(recording)
    if info.format != "2":
        raise ValueError(f"{recording}: export-ros2 reads format-2 recordings (this one is format {info.format}, "
                         "written before the Foxglove schemas)")
    out = Path(out)
    if out.exists():
        raise ValueError(f"{out}: already exists (rosbag2 writes a new folder)")
    config = json.loads(info.metadata.get("config", "{}"))
    offset = int(info.metadata["clock_offset_ns"])
    exporter, decode = _Exporter(store, config, _Scan(recording, offset)), _Decoder(recording)
    vehicle = config_from_dict({"vehicle": config.get("vehicle", {})}).vehicle
    connections: dict[str, Any] = {}

    def write(name: str, msgtype: str, ros: Any, ns: int) -> None:
        if name not in connections:
            latched = name in ("/tf_static", "/robot_description")
            connections[name] = writer.add_connection(name, msgtype, typestore=store,
                                                      offered_qos_profiles=_qos(latched))
        writer.write(connections[name], ns, store.serialize_cdr(ros, msgtype))

    rosbag_version = cast(Literal[8, 9], version)  # checked against ROS_VERSIONS above
    try:
        with Writer(out, version=rosbag_version, storage_plugin=StoragePlugin.MCAP) as writer:
            for key, value in (("clock_offset_ns", str(offset)), ("source", Path(recording).name),
                               ("config", info.metadata.get("config", "{}")), ("mode", info.metadata.get("mode", "")),
                               ("host_time", "receive")):
                writer.set_custom_data(f"inbc.{key}", value)
            first = True
            for index, (topic, schema, msg) in enumerate(iter_messages(recording)):
                if not (schema is not None and schema.encoding == "protobuf") and topic not in _JSON_EXPORTED:
                    continue
                decoded = decode(index, topic, schema, msg.data)
                if first:
                    for name, msgtype, ros in exporter.statics(vehicle, msg.log_time):
                        write(name, msgtype, ros, msg.log_time)
                    first = False
                with _naming(recording, index, topic):
                    for name, msgtype, ros in exporter.convert(topic, decoded, msg.log_time):
                        write(name, msgtype, ros, msg.log_time)  # receive time: the recording's log time
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)  # no half-written bag left behind (out was not there)
        raise
    (out / "topics.toml").write_text(_topics_toml(connections, exporter.radius))
    if first is False:
        (out / "robot.urdf").write_text(exporter.urdf)
    return out


_DEFAULT_ROLES = {"image": "/camera/image/compressed", "imu": "/imu", "wheels": "/joint_states",
                  "bumper": "/bumper", "cmd_vel": "/cmd_vel", "gnss": "/gnss/fix", "status": "/diagnostics"}


def _topics_toml(written: dict[str, Any], radius: float) -> str:
    """The ``--topics`` mapping of a bag the export wrote (the roles it has topics for)."""
    lines = ["# Topics of a rosbag2 written by `python -m onboard export-ros2` (see docs/recording.md)"]
    for role, topic in _DEFAULT_ROLES.items():
        if topic in written:
            lines += [f"[{role}]", f'topic = "{topic}"']
            if role == "wheels":
                lines += [f"names = {json.dumps(WHEEL_NAMES)}", f"radius_m = {radius!r}"]
            if role == "image" and "/camera/frame_index" in written:
                lines += ['frame_index = "/camera/frame_index"']
    return "\n".join(lines) + "\n"
