"""Team bags: a rosbag2 written here with rosbags replays with nothing but its topic roles.

The main bag is a two-wheel robot (``JointState`` of two joints), a velocity command, no bumper,
``sensor_msgs/Image`` frames with padded rows at 320x240 (not the default camera's size), its own
``CameraInfo`` and ``/tf_static``, driven through the simulated T3 (mud, a bush it is blocked by).
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibration.files import R_BODY_OPTICAL, scale_camera_info
from drivers.messages import CameraFrame, ImuSample, WheelSpeeds
from estimation.state import EventKind, TerrainEvent
from onboard.cli import main
from onboard.config.vehicle import Config
from onboard.core.frames import FrameResult
from onboard.recording.bag_camera import extrinsics_from_tf, static_transforms
from onboard.recording.bag_import import decode_image
from onboard.recording.bag_roles import BagError
from onboard.recording.ros2 import typestore
from onboard.run.replay import replay
from perception.geometry import CameraModel

rosbags = pytest.importorskip("rosbags")
pytest.importorskip("rosbags.image")

STORE = typestore()
T = STORE.types
PAD = 64  # bytes of padding at the end of each image row
RADIUS = 0.15


def stamp(t: float):
    ns = int(round(t * 1e9))
    return T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def header(t: float, frame: str = ""):
    return T["std_msgs/msg/Header"](stamp=stamp(t), frame_id=frame)


def vec(x=0.0, y=0.0, z=0.0):
    return T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def quat(r: Rotation):
    x, y, z, w = r.as_quat()
    return T["geometry_msgs/msg/Quaternion"](x=float(x), y=float(y), z=float(z), w=float(w))


def image_msg(t: float, image: np.ndarray, encoding: str = "rgb8", pad: int = PAD):
    h, w = image.shape[:2]
    rows = image.reshape(h, -1).view(np.uint8)
    data = np.zeros((h, rows.shape[1] + pad), np.uint8)
    data[:, : rows.shape[1]] = rows
    return T["sensor_msgs/msg/Image"](header=header(t, "camera_optical_frame"), height=h, width=w, encoding=encoding,
                                      is_bigendian=0, step=data.shape[1], data=data.ravel())


def camera_info_msg(t: float, camera: CameraModel):
    info = camera.info
    RoI = T["sensor_msgs/msg/RegionOfInterest"]
    P = info.P if info.P is not None else np.c_[info.K, np.zeros(3)]
    return T["sensor_msgs/msg/CameraInfo"](
        header=header(t, "camera_optical_frame"), height=info.height, width=info.width, distortion_model="plumb_bob",
        d=np.asarray(info.D, float), k=np.asarray(info.K, float).ravel(), r=np.eye(3).ravel(),
        p=np.asarray(P, float).ravel(), binning_x=0, binning_y=0,
        roi=RoI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


def tf_static_msg(t: float, camera: CameraModel):
    """base_footprint -> base_link (0.1 m up) -> camera_link (the camera body) -> camera_optical_frame."""
    ex = camera.extrinsics
    TS, Tr = T["geometry_msgs/msg/TransformStamped"], T["geometry_msgs/msg/Transform"]

    def tf(parent, child, xyz, rot):
        return TS(
            header=header(t, parent), child_frame_id=child, transform=Tr(translation=vec(*xyz), rotation=quat(rot))
        )
    return T["tf2_msgs/msg/TFMessage"](transforms=[
        tf("base_footprint", "base_link", (0.0, 0.0, 0.1), Rotation.identity()),
        tf("base_link", "camera_link", ex.translation - [0.0, 0.0, 0.1], ex.rotation),
        tf("camera_link", "camera_optical_frame", (0.0, 0.0, 0.0), Rotation.from_matrix(R_BODY_OPTICAL))])


def write_bag(path, messages: list[tuple[str, str, float, object]]) -> None:
    """``(topic, type, receive time s, message)`` in time order, to a rosbag2 (sqlite3 storage)."""
    from rosbags.rosbag2 import Writer

    conns = {}
    with Writer(path, version=9) as writer:
        for topic, msgtype, t, msg in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=STORE)
            writer.write(conns[topic], int(round(t * 1e9)), STORE.serialize_cdr(msg, msgtype))


def robot_messages(drive, camera: CameraModel, *, cmd_until: float = 1e9) -> list:
    """The drive as a two-wheel robot's topics: IMU, two joints, a command, padded images."""
    out = [("/camera/camera_info", "sensor_msgs/msg/CameraInfo", 0.0, camera_info_msg(0.0, camera)),
           ("/tf_static", "tf2_msgs/msg/TFMessage", 0.0, tf_static_msg(0.0, camera))]
    next_cmd = 0.0
    for m in drive:
        t = m.t_host
        if isinstance(m, ImuSample):
            out.append(("/imu/data", "sensor_msgs/msg/Imu", t, T["sensor_msgs/msg/Imu"](
                header=header(t, "imu_link"), orientation=quat(Rotation.identity()),
                orientation_covariance=np.array([-1.0, *[0.0] * 8]), angular_velocity=vec(*m.gyro),
                angular_velocity_covariance=np.zeros(9), linear_acceleration=vec(*m.accel),
                linear_acceleration_covariance=np.zeros(9))))
        elif isinstance(m, WheelSpeeds):
            w = m.wheel_mps
            omega = np.array([(w[0] + w[2]) / 2, (w[1] + w[3]) / 2]) / RADIUS
            out.append(("/joint_states", "sensor_msgs/msg/JointState", t, T["sensor_msgs/msg/JointState"](
                header=header(t), name=["left_wheel_joint", "right_wheel_joint"], position=np.zeros(2),
                velocity=omega, effort=np.zeros(0))))
        elif isinstance(m, CameraFrame):
            out.append(("/camera/image_raw", "sensor_msgs/msg/Image", t, image_msg(t, m.image)))
        if t >= next_cmd and t < cmd_until:  # told to drive the route's speed, 20 Hz
            out.append(("/cmd_vel", "geometry_msgs/msg/Twist", t, T["geometry_msgs/msg/Twist"](
                linear=vec(1.5), angular=vec())))
            next_cmd = t + 0.05
    return out


ROLES = """
[image]
topic = "/camera/image_raw"
[camera_info]
topic = "/camera/camera_info"
[tf_static]
topic = "/tf_static"
[imu]
topic = "/imu/data"
[wheels]
topic = "/joint_states"
names = ["left_wheel_joint", "right_wheel_joint"]
[cmd_vel]
topic = "/cmd_vel"
"""


@pytest.fixture(scope="module")
def team_bag(tmp_path_factory, shared_data):
    from onboard.core.wiring import camera_model
    from onboard.simulation.drive import build_scene, direct_drive

    config = Config().replace(sim={"env_length_m": 12.0, "route": "T3", "camera_fps": 2.0})
    half = camera_model(config)
    half = CameraModel(scale_camera_info(half.info, 320, 240), half.extrinsics)
    scene = build_scene(config, ycor_root=shared_data / "ycor" / "train", camera=half)
    root = tmp_path_factory.mktemp("team")
    drive = list(direct_drive(scene, config, t_start=2.0, t_end=12.5))
    write_bag(root / "bag", robot_messages(drive, half))
    (root / "topics.toml").write_text(ROLES)
    return root, half, drive


def test_a_two_wheel_robot_without_a_bumper_learns_from_its_bag_alone(team_bag, tmp_path, capsys):
    root, camera, _ = team_bag
    collect: list = []
    summary = replay(root / "bag", tmp_path / "out", topics=root / "topics.toml", collect=collect, video=False)
    err = capsys.readouterr().err
    assert "camera from the bag: 320x240" in err
    assert "labelling waits for imu, wheels, cmd_vel" in err
    frames = [o for o in collect if isinstance(o, FrameResult)]
    events = [o for o in collect if isinstance(o, TerrainEvent)]
    assert len(frames) >= 20 and frames[0].image.shape == (240, 320, 3)
    s = summary["samples"]
    assert s["traversable"] > 0 and s["non_traversable"] > 0, s
    assert {EventKind.TRACKING, EventKind.SLIP} <= {e.kind for e in events}  # blocked by the bush, mud
    assert np.isfinite(frames[-1].grid).any()  # a map


def test_the_camera_is_the_bags_own(team_bag):
    root, camera, _ = team_bag
    from onboard.recording.bag_import import open_bag

    source = open_bag(root / "bag", root / "topics.toml")
    source.close()
    np.testing.assert_allclose(source.camera_info.K, camera.info.K)
    np.testing.assert_allclose(source.extrinsics.translation, camera.extrinsics.translation, atol=1e-9)
    np.testing.assert_allclose(source.extrinsics.rotation.as_matrix(), camera.extrinsics.rotation.as_matrix(),
                               atol=1e-9)
    assert source.inputs == ("camera", "imu", "wheels", "cmd_vel")


def test_a_command_that_falls_silent_pauses_labelling_by_name(team_bag, tmp_path, capsys):
    root, camera, drive = team_bag
    write_bag(tmp_path / "bag", robot_messages(drive, camera, cmd_until=6.0))
    (tmp_path / "topics.toml").write_text(ROLES)
    replay(tmp_path / "bag", tmp_path / "out", topics=tmp_path / "topics.toml", video=False)
    err = capsys.readouterr().err
    assert "cmd_vel silent" in err and "labelling paused at" in err


# -- the bag's errors: one line, exit 2, naming the topic and what the bag has ------------------------


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory):
    """Two seconds of a tiny robot: a 64x48 image, IMU, three joints, a GNSS fix."""
    root = tmp_path_factory.mktemp("small")
    msgs = []
    for k in range(20):
        t = 0.1 * k
        msgs.append(("/cam", "sensor_msgs/msg/Image", t, image_msg(t, np.full((48, 64, 3), 100, np.uint8))))
        msgs.append(("/imu", "sensor_msgs/msg/Imu", t, T["sensor_msgs/msg/Imu"](
            header=header(t), orientation=quat(Rotation.identity()), orientation_covariance=np.zeros(9),
            angular_velocity=vec(), angular_velocity_covariance=np.zeros(9), linear_acceleration=vec(z=9.81),
            linear_acceleration_covariance=np.zeros(9))))
        msgs.append(("/joints", "sensor_msgs/msg/JointState", t, T["sensor_msgs/msg/JointState"](
            header=header(t), name=["a", "b", "c"], position=np.zeros(3), velocity=np.ones(3), effort=np.zeros(0))))
    status = T["sensor_msgs/msg/NavSatStatus"](status=0, service=1)
    msgs.append(("/fix", "sensor_msgs/msg/NavSatFix", 2.0, T["sensor_msgs/msg/NavSatFix"](
        header=header(2.0), status=status, latitude=1.0, longitude=2.0, altitude=3.0,
        position_covariance=np.zeros(9), position_covariance_type=0)))
    write_bag(root / "bag", msgs)
    return root / "bag"


@pytest.mark.parametrize("roles, says", [
    ('[image]\ntopic = "/nope"\n', "image.topic '/nope' is not in the bag (topics: /cam (sensor_msgs/msg/Image)"),
    ('[image]\ntopic = "/cam"\n[imu]\ntopic = "/fix"\n',
     "imu.topic '/fix' is sensor_msgs/msg/NavSatFix, imu takes sensor_msgs/msg/Imu"),
    ('[image]\ntopic = "/cam"\n[wheels]\ntopic = "/joints"\nnames = ["wheel_fl", "b"]\n',
     "wheels: joint(s) 'wheel_fl' not in '/joints' (its joints: a, b, c)"),
    ('[image]\ntopic = "/cam"\n[wheels]\ntopic = "/joints"\n', "'/joints' has 3 joints (a, b, c)"),
    ('[image]\ntopic = "/cam"\n[lidar]\ntopic = "/cam"\n', "unknown input 'lidar'"),
    ('[image]\ntopic = "/cam"\n[odometry]\ntopic = "/imu"\n',
     "odometry.topic '/imu' is sensor_msgs/msg/Imu, odometry takes nav_msgs/msg/Odometry"),
    ('[image]\ntopic = "/cam"\n[camera_info]\ntopic = "/cam"\n', "camera_info.topic '/cam' is sensor_msgs/msg/Image"),
])
def test_each_bag_error_is_one_line_naming_the_topic(small_bag, tmp_path, capsys, roles, says):
    (tmp_path / "t.toml").write_text(roles)
    assert main(["replay", str(small_bag), "--topics", str(tmp_path / "t.toml"), "--out", str(tmp_path / "o"),
                 "--no-video"]) == 2
    err = capsys.readouterr().err.strip()
    assert says in err and "Traceback" not in err and len(err.splitlines()) == 1, err


def test_a_role_labelling_needs_is_said_before_the_replay_starts(small_bag, tmp_path, capsys):
    (tmp_path / "t.toml").write_text('[image]\ntopic = "/cam"\n[imu]\ntopic = "/imu"\n')
    assert main(["replay", str(small_bag), "--topics", str(tmp_path / "t.toml"), "--out", str(tmp_path / "o"),
                 "--no-video", "--config", str(_config_for_64x48(tmp_path))]) == 0
    err = capsys.readouterr().err
    said = err.index("no wheel speeds or odometry: no pose, so no samples at all")
    assert said < err.index("labelling waits for imu")  # before the pipeline is built


def _config_for_64x48(tmp_path):
    """A configuration whose camera is 64x48 (the small bag has no CameraInfo)."""
    from calibration import default_camera_info

    info = scale_camera_info(_load(default_camera_info()), 64, 48)
    path = tmp_path / "cam.yaml"
    from calibration.files import save_camera_info

    save_camera_info(path, info)
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[calibration]\ncamera_info = "{path}"\n[perception]\nsuperpixel_size = 8\n')
    return cfg


def _load(path):
    from calibration.files import load_camera_info

    return load_camera_info(path)


# -- images and the camera's pose ------------------------------------------------------------------


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "mono8", "mono16", "bayer_rggb8"])
def test_images_of_every_encoding_with_padded_rows_decode_to_rgb(encoding):
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (6, 7, 3), dtype=np.uint8)
    raw = {"rgb8": rgb, "bgr8": rgb[..., ::-1].copy(), "mono8": rgb[..., 0].copy(),
           "mono16": rgb[..., 0].astype(np.uint16) * 257, "bayer_rggb8": rgb[..., 0].copy()}[encoding]
    out = decode_image(image_msg(0.0, raw, encoding, pad=5), "sensor_msgs/msg/Image")
    assert out.shape == (6, 7, 3) and out.dtype == np.uint8
    if encoding in ("rgb8", "bgr8"):
        np.testing.assert_array_equal(out, rgb)
    elif encoding in ("mono8", "mono16"):
        np.testing.assert_array_equal(out, np.repeat(rgb[..., :1], 3, axis=2))


def test_a_short_image_is_one_line():
    msg = image_msg(0.0, np.zeros((4, 4, 3), np.uint8), pad=0)
    import dataclasses

    with pytest.raises(BagError, match="too small for 4x4 rgb8"):
        decode_image(dataclasses.replace(msg, data=msg.data[:20]), "sensor_msgs/msg/Image", "/cam")


def test_the_camera_pose_from_a_chain_of_static_transforms():
    camera = CameraModel.from_params(320, 240, 300.0, translation=(0.2, 0.05, 0.5), rpy_deg=(0.0, 20.0, 5.0))
    tree = static_transforms([tf_static_msg(0.0, camera)])
    ex = extrinsics_from_tf(tree, "camera_optical_frame")
    np.testing.assert_allclose(ex.translation, (0.2, 0.05, 0.5), atol=1e-9)
    np.testing.assert_allclose(ex.rpy_deg, (0.0, 20.0, 5.0), atol=1e-6)
    body = extrinsics_from_tf(tree, "camera_link")  # not an optical frame: the body itself
    np.testing.assert_allclose(body.rpy_deg, (0.0, 20.0, 5.0), atol=1e-6)
    with pytest.raises(BagError, match="no chain of transforms from 'odom'"):
        extrinsics_from_tf(tree, "camera_optical_frame", "odom")
