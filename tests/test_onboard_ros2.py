"""ROS 2 without ROS: a recording of a drive with faults exported to rosbag2 (Jazzy's metadata
version 9 and Humble's 8) is read back by ``rosbags`` with every message deserialising, carries
its fixed transforms, URDF, filled odometry, increasing IMU stamps and a CameraInfo per image, and
replaying the bag gives the maps of replaying the recording, bit for bit."""
from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import yaml

from bench.ros2_bag_exactness import CONFIG_OVERRIDES, with_faults
from onboard.cli import main
from onboard.config.vehicle import Config, to_dict
from onboard.core.camera_setup import camera_model
from onboard.core.frames import FrameResult
from onboard.core.pipeline import Pipeline
from onboard.recording.recorder import Recorder
from onboard.recording.ros2 import typestore
from onboard.recording.source import iter_messages
from onboard.report.outputs import RunOutputs
from onboard.run.replay import replay
from onboard.run.runtime import process
from onboard.simulation.drive import build_scene, direct_drive

rosbags = pytest.importorskip("rosbags")  # the ros2 extra (in the test extra too)

EXPECTED = {
    "/camera/image/compressed": "sensor_msgs/msg/CompressedImage", "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
    "/camera/frame_index": "std_msgs/msg/UInt32",
    "/imu": "sensor_msgs/msg/Imu", "/gnss/fix": "sensor_msgs/msg/NavSatFix",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/bumper": "std_msgs/msg/Bool", "/tf": "tf2_msgs/msg/TFMessage", "/tf_static": "tf2_msgs/msg/TFMessage",
    "/robot_description": "std_msgs/msg/String", "/odom": "nav_msgs/msg/Odometry",
    "/traversability/occupancy": "nav_msgs/msg/OccupancyGrid", "/traversability/grid_map": "grid_map_msgs/msg/GridMap",
    "/overlay/compressed": "sensor_msgs/msg/CompressedImage", "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
CONFIG = Config().replace(**CONFIG_OVERRIDES)


@pytest.fixture(scope="module")
def exported(tmp_path_factory, shared_data):
    """The faulty drive recorded with its outputs and exported twice: Jazzy (9) and Humble (8)."""
    scene = build_scene(CONFIG, ycor_root=shared_data / "ycor" / "train")
    root = tmp_path_factory.mktemp("ros2")
    pipe = Pipeline(CONFIG, scene.camera)
    outputs = RunOutputs(root / "live", [lr.name for lr in pipe.learners], video=False)
    messages = with_faults(list(direct_drive(scene, CONFIG, t_start=8.0, t_end=13.0)))
    path = root / "drive.mcap"
    with Recorder(path, metadata={"config": json.dumps(to_dict(CONFIG)), "mode": "sim"}, camera=scene.camera) as rec:
        for msg in messages:
            process(pipe, msg, rec, outputs)
    assert pipe.stats.events and outputs.paused_frames  # the faults did something
    bags = {}
    for distro in ("jazzy", "humble"):
        bags[distro] = root / distro
        assert main(["export-ros2", str(path), str(bags[distro]), "--ros-version", distro]) == 0
    return path, bags


def _read(bag):
    from rosbags.rosbag2 import Reader

    store = typestore()
    with Reader(bag) as reader:
        conns = {c.topic: c for c in reader.connections}
        msgs = [(c.topic, t, store.deserialize_cdr(raw, c.msgtype)) for c, t, raw in reader.messages()]
    return conns, msgs


@pytest.mark.parametrize("distro,version", [("jazzy", 9), ("humble", 8)])
def test_every_message_of_the_bag_deserialises_with_rosbags(exported, distro, version):
    _, bags = exported
    bag = bags[distro]
    conns, msgs = _read(bag)
    assert {t: c.msgtype for t, c in conns.items()} == EXPECTED
    assert all(c.ext.serialization_format == "cdr" for c in conns.values())
    assert "GridMap" in conns["/traversability/grid_map"].msgdef.data
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == version and meta["custom_data"]["inbc.host_time"] == "receive"
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
           for t in meta["topics_with_message_count"]}
    # Humble's reader takes the profiles as one YAML string; version 9 writes a list
    assert all(isinstance(q, str if version == 8 else list) and q for q in qos.values())
    latched = yaml.safe_load(qos["/tf_static"]) if version == 8 else qos["/tf_static"]
    assert latched[0]["durability"] in (1, "transient_local")
    seen: dict[str, int] = {}
    for topic, _t, msg in msgs:
        seen[topic] = seen.get(topic, 0) + 1
        if topic == "/traversability/occupancy":
            assert set(np.unique(msg.data)) <= set(range(-1, 101)) and -1 in msg.data
            assert msg.info.width * msg.info.height == msg.data.size and msg.header.frame_id == "odom"
        elif topic == "/traversability/grid_map":
            i = msg.info
            assert msg.layers == ["traversability"] and msg.header.frame_id == "base_link"
            assert msg.data[0].data.size == round(i.length_x / i.resolution) * round(i.length_y / i.resolution)
        elif topic == "/tf":  # the moving transform only
            assert [(t.header.frame_id, t.child_frame_id) for t in msg.transforms] == [("odom", "base_link")]
        elif topic == "/gnss/fix":
            assert (msg.latitude, msg.longitude, msg.status.status) == (40.44, -79.94, 0)
        elif topic == "/overlay/compressed":
            assert msg.header.frame_id == "overlay"
    assert set(seen) == set(EXPECTED) and seen["/camera/image/compressed"] == 9
    assert seen["/tf_static"] == seen["/robot_description"] == 1
    assert (bag / "robot.urdf").read_text() == next(m.data for t, _, m in msgs if t == "/robot_description")


def test_the_fixed_transforms_are_on_tf_static_and_the_urdf_has_the_configured_vehicle(exported):
    conns, msgs = _read(exported[1]["jazzy"])
    [static] = [m for t, _, m in msgs if t == "/tf_static"]
    frames = {(tf.header.frame_id, tf.child_frame_id): tf.transform for tf in static.transforms}
    assert set(frames) == {("base_link", "camera"), ("base_link", "imu"), ("base_link", "gnss")}
    cam = frames[("base_link", "camera")]
    e = camera_model(CONFIG).extrinsics
    np.testing.assert_allclose([cam.translation.x, cam.translation.y, cam.translation.z], e.translation)
    robot = ET.fromstring(next(m.data for t, _, m in msgs if t == "/robot_description"))
    joints = {j.get("name"): j for j in robot.iter("joint")}
    assert {"wheel_front_left", "wheel_front_right", "wheel_rear_left", "wheel_rear_right"} <= set(joints)
    assert {"camera_joint", "imu_joint", "gnss_joint"} <= set(joints)
    box = robot.find("link[@name='body']/visual/geometry/box").get("size").split()
    assert [float(v) for v in box[:2]] == [1.2, 0.7]
    wheel = joints["wheel_front_left"].find("origin").get("xyz").split()
    v = CONFIG.vehicle
    assert [float(x) for x in wheel] == pytest.approx([v.wheelbase_m, v.track_m / 2, v.wheel_radius_m])
    cam_origin = joints["camera_joint"].find("origin").get("xyz").split()
    assert [float(x) for x in cam_origin] == pytest.approx([cam.translation.x, cam.translation.y, cam.translation.z],
                                                           abs=1e-5)


def test_odometry_has_the_estimators_speed_and_valid_covariances(exported):
    path, bags = exported
    states = [json.loads(m.data) for topic, _s, m in iter_messages(path) if topic == "/state"]
    _, msgs = _read(bags["jazzy"])
    odom = [m for t, _, m in msgs if t == "/odom"]
    assert len(odom) == len(states) == 9
    for o, s in zip(odom, states):
        assert o.twist.twist.linear.x == s["speed"] and o.twist.twist.angular.z == s["yaw_rate"]
        for cov in (o.pose.covariance.reshape(6, 6), o.twist.covariance.reshape(6, 6)):
            assert np.all(np.isfinite(cov)) and np.allclose(cov, cov.T) and np.linalg.eigvalsh(cov).min() >= 0
        order = s["state_order"]
        c = np.asarray(s["cov"]).reshape(len(order), -1)
        assert o.pose.covariance[0] == c[order.index("x"), order.index("x")] > 0
        assert o.pose.covariance[35] == c[order.index("yaw"), order.index("yaw")]
        assert o.twist.covariance[0] == c[order.index("speed"), order.index("speed")] > 0
    assert max(o.twist.twist.linear.x for o in odom) > 0.3  # the vehicle drives


def test_imu_stamps_increase_where_the_host_times_repeat_and_every_image_has_its_camera_info(exported):
    path, bags = exported
    host = [json.loads(m.data)["t_host"] for topic, _s, m in iter_messages(path) if topic == "/imu"]
    assert len(set(host)) < len(host)  # the recording's arrival times repeat
    _, msgs = _read(bags["humble"])
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for t, _, m in msgs if t == "/imu"])
    receive = np.array([r for t, r, _ in msgs if t == "/imu"])
    assert stamps.size == len(host) and np.all(np.diff(stamps) > 0)
    assert np.all(stamps <= receive)
    # three samples a read every 30 ms: spread back over the read's interval, the 100 Hz spacing again
    np.testing.assert_allclose(np.diff(stamps), 10_000_000, atol=1_000)
    images = [m.header for t, _, m in msgs if t == "/camera/image/compressed"]
    infos = [m.header for t, _, m in msgs if t == "/camera/camera_info"]
    assert [(h.stamp.sec, h.stamp.nanosec, h.frame_id) for h in infos] == \
        [(h.stamp.sec, h.stamp.nanosec, h.frame_id) for h in images]


def test_replaying_the_bag_gives_the_maps_of_replaying_the_recording(exported, tmp_path):
    path, bags = exported
    from_mcap: list = []
    from_bag: list = []
    a_summary = replay(path, tmp_path / "mcap", collect=from_mcap, video=False)
    # no config given: the bag's own (recorded) configuration, its host times and frame indices
    b_summary = replay(bags["jazzy"], tmp_path / "bag", collect=from_bag, video=False,
                       topics=bags["jazzy"] / "topics.toml")
    a = [o for o in from_mcap if isinstance(o, FrameResult)]
    b = [o for o in from_bag if isinstance(o, FrameResult)]
    assert len(a) == len(b) == 9 and a_summary["paused_frames"] == b_summary["paused_frames"] > 0
    assert a_summary["samples"] == b_summary["samples"] and a_summary["events"] == b_summary["events"]
    for x, y in zip(a, b):
        assert (x.t, x.frame_id) == (y.t, y.frame_id)
        np.testing.assert_array_equal(x.grid, y.grid)
        for name in x.p:
            np.testing.assert_array_equal(x.p[name], y.p[name])


def test_export_refuses_an_existing_folder_and_a_bag_without_the_mapped_topic(exported, tmp_path, capsys):
    path, bags = exported
    assert main(["export-ros2", str(path), str(bags["jazzy"])]) == 2
    assert "already exists" in capsys.readouterr().err
    toml = tmp_path / "t.toml"
    toml.write_text('[image]\ntopic = "/nope"\n')
    assert main(["replay", str(bags["jazzy"]), "--topics", str(toml)]) == 2
    err = capsys.readouterr().err
    assert "image.topic '/nope' is not in the bag" in err and "Traceback" not in err


def test_velocity_commands_are_exported_as_cmd_vel_twists(tmp_path):
    import tomllib

    from drivers.messages import ImuSample, VelocityCommand

    commands = [VelocityCommand(t_host=1.0 + 0.05 * i, linear_mps=0.1 * i, angular_rps=-0.02 * i) for i in range(6)]
    path = tmp_path / "commands.mcap"
    with Recorder(path, metadata={"config": json.dumps(to_dict(CONFIG)), "mode": "sim"}) as rec:
        rec.write_input(ImuSample(t_host=0.99, accel=(0.0, 0.0, 9.81), gyro=(0.0, 0.0, 0.0)))
        for cmd in commands:
            rec.write_input(cmd)
    bag = tmp_path / "bag"
    assert main(["export-ros2", str(path), str(bag)]) == 0
    conns, msgs = _read(bag)
    assert conns["/cmd_vel"].msgtype == "geometry_msgs/msg/Twist"
    twists = [(t, m) for topic, t, m in msgs if topic == "/cmd_vel"]
    assert len(twists) == len(commands)
    log_ns = [m.log_time for topic, _, m in iter_messages(path) if topic == "/cmd_vel"]
    for (t, twist), cmd, ns in zip(twists, commands, log_ns):
        assert t == ns  # the receive time is the recording's log time
        assert (twist.linear.x, twist.angular.z) == pytest.approx((cmd.linear_mps, cmd.angular_rps))
        assert (twist.linear.y, twist.linear.z, twist.angular.x, twist.angular.y) == (0.0, 0.0, 0.0, 0.0)
    # the topics file maps it to the cmd_vel role, so a replay of the bag gets the commands back
    assert tomllib.loads((bag / "topics.toml").read_text())["cmd_vel"] == {"topic": "/cmd_vel"}
