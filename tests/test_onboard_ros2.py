"""ROS 2 without ROS: a recording exported to rosbag2 is read back by ``rosbags`` with every
message type deserialising, and replaying the bag gives the maps of replaying the recording."""
from __future__ import annotations

import json

import numpy as np
import pytest

from onboard.cli import main
from onboard.config.vehicle import Config, to_dict
from onboard.report.outputs import RunOutputs
from onboard.core.frames import FrameResult
from onboard.core.pipeline import Pipeline
from onboard.recording.recorder import Recorder
from onboard.run.replay import replay
from onboard.recording.ros2 import typestore
from onboard.run.runtime import process
from onboard.simulation.drive import build_scene, direct_drive

rosbags = pytest.importorskip("rosbags")  # the ros2 extra (in the test extra too)

EXPECTED = {
    "/camera/image/compressed": "sensor_msgs/msg/CompressedImage", "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
    "/imu": "sensor_msgs/msg/Imu", "/gnss/fix": "sensor_msgs/msg/NavSatFix", "/joint_states": "sensor_msgs/msg/JointState",
    "/bumper": "std_msgs/msg/Bool", "/tf": "tf2_msgs/msg/TFMessage", "/odom": "nav_msgs/msg/Odometry",
    "/traversability/occupancy": "nav_msgs/msg/OccupancyGrid", "/traversability/grid_map": "grid_map_msgs/msg/GridMap",
    "/overlay/compressed": "sensor_msgs/msg/CompressedImage", "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


@pytest.fixture(scope="module")
def exported(tmp_path_factory, shared_data):
    """A 5-second drive with outputs recorded, a GNSS fix and a link change added, exported."""
    from drivers.messages import DeviceStatus, GnssFix, LinkState

    config = Config().replace(sim={"env_length_m": 12.0, "camera_fps": 2.0}, camera={"fps": 2.0})
    scene = build_scene(config, ycor_root=shared_data / "ycor" / "train")
    root = tmp_path_factory.mktemp("ros2")
    pipe = Pipeline(config, scene.camera)
    outputs = RunOutputs(root / "live", [lr.name for lr in pipe.learners], video=False)
    messages = list(direct_drive(scene, config, t_start=8.0, t_end=13.0))
    messages.insert(100, GnssFix(t_host=messages[99].t_host, lat=40.44, lon=-79.94, alt=280.0, fix_quality=1,
                                 num_sats=9, hdop=0.9, valid=True))
    messages.insert(200, DeviceStatus(t_host=messages[199].t_host, device="gnss", state=LinkState.STALE))
    path = root / "drive.mcap"
    with Recorder(path, metadata={"config": json.dumps(to_dict(config)), "mode": "sim"}, camera=scene.camera) as rec:
        for msg in messages:
            process(pipe, msg, rec, outputs)
    bag = root / "bag"
    assert main(["export-ros2", str(path), str(bag)]) == 0
    return path, bag


def test_every_message_of_the_bag_deserialises_with_rosbags(exported):
    from rosbags.rosbag2 import Reader

    _, bag = exported
    store = typestore()
    seen: dict[str, int] = {}
    with Reader(bag) as reader:
        assert reader.connections[0].msgtype and all(c.ext.serialization_format == "cdr" for c in reader.connections)
        assert {c.topic: c.msgtype for c in reader.connections} == EXPECTED
        assert "GridMap" in next(c for c in reader.connections if c.topic == "/traversability/grid_map").msgdef.data
        for conn, _t, raw in reader.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)
            seen[conn.topic] = seen.get(conn.topic, 0) + 1
            if conn.topic == "/traversability/occupancy":
                assert set(np.unique(msg.data)) <= set(range(-1, 101)) and -1 in msg.data
                assert msg.info.width * msg.info.height == msg.data.size and msg.header.frame_id == "odom"
            elif conn.topic == "/traversability/grid_map":
                i = msg.info
                assert msg.layers == ["traversability"] and msg.header.frame_id == "base_link"
                assert msg.data[0].data.size == round(i.length_x / i.resolution) * round(i.length_y / i.resolution)
            elif conn.topic == "/tf":
                assert {(t.header.frame_id, t.child_frame_id) for t in msg.transforms} == {
                    ("odom", "base_link"), ("base_link", "camera")}
            elif conn.topic == "/gnss/fix":
                assert (msg.latitude, msg.longitude, msg.status.status) == (40.44, -79.94, 0)
    assert set(seen) == set(EXPECTED) and seen["/camera/image/compressed"] == 11
    assert (bag / "metadata.yaml").is_file() and any(bag.glob("*.mcap"))


def test_replaying_the_bag_gives_the_maps_of_replaying_the_recording(exported, tmp_path):
    path, bag = exported
    from_mcap: list = []
    from_bag: list = []
    replay(path, tmp_path / "mcap", collect=from_mcap, video=False)
    config = Config().replace(sim={"env_length_m": 12.0, "camera_fps": 2.0}, camera={"fps": 2.0})
    replay(bag, tmp_path / "bag", collect=from_bag, video=False, topics=bag / "topics.toml", config=config)
    a = [o for o in from_mcap if isinstance(o, FrameResult)]
    b = [o for o in from_bag if isinstance(o, FrameResult)]
    assert len(a) == len(b) == 11
    for x, y in zip(a, b):
        assert x.t == y.t
        np.testing.assert_array_equal(x.grid, y.grid)
        for name in x.p:
            np.testing.assert_array_equal(x.p[name], y.p[name])


def test_export_refuses_an_existing_folder_and_a_bag_without_the_mapped_topic(exported, tmp_path, capsys):
    path, bag = exported
    assert main(["export-ros2", str(path), str(bag)]) == 2
    assert "already exists" in capsys.readouterr().err
    toml = tmp_path / "t.toml"
    toml.write_text('[image]\ntopic = "/nope"\n')
    assert main(["replay", str(bag), "--topics", str(toml)]) == 2
    err = capsys.readouterr().err
    assert "image.topic '/nope' is not in the bag" in err and "Traceback" not in err
