"""The pieces of the ROS 2 export that need no drive: the GridMap definition against grid_map's,
the IMU stamps, the URDF of a configured vehicle."""
from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from estimation.vehicle import VehicleGeometry
from onboard.recording.imu_stamps import imu_stamps
from onboard.recording.robot_model import StaticTransform, static_transforms, urdf

rosbags = pytest.importorskip("rosbags")

#: the field lines of grid_map's ROS 2 messages (ANYbotics/grid_map, grid_map_msgs/msg/GridMap.msg
#: at 075e029d, GridMapInfo.msg at d12ab7f0; their comments left out), in upstream's own spelling
UPSTREAM = {
    "grid_map_msgs/msg/GridMap": """std_msgs/Header header
GridMapInfo info
string[] layers
string[] basic_layers
std_msgs/Float32MultiArray[] data
uint16 outer_start_index
uint16 inner_start_index
""",
    "grid_map_msgs/msg/GridMapInfo": """float64 resolution
float64 length_x
float64 length_y
geometry_msgs/Pose pose
""",
}


def test_the_gridmap_definition_is_grid_maps():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from onboard.recording.ros2 import typestore

    ours = typestore()
    upstream = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for name, text in UPSTREAM.items():
        types.update(get_types_from_msg(text, name))
    upstream.register(types)
    for name in UPSTREAM:
        assert ours.fielddefs[name] == upstream.fielddefs[name]
        assert ours.hash_rihs01(name) == upstream.hash_rihs01(name)  # the type hash Jazzy checks


def test_imu_stamps_spread_a_burst_over_the_read_and_keep_the_last_arrival():
    ns = imu_stamps([1.00, 1.03, 1.03, 1.03, 1.06, 1.06, 1.06], [None] * 7)
    np.testing.assert_array_equal(ns, np.rint(np.array([1.00, 1.01, 1.02, 1.03, 1.04, 1.05, 1.06]) * 1e9))


def test_imu_stamps_use_the_device_clock_at_the_least_delayed_offset():
    host = [10.004, 10.012, 10.030, 10.032]  # arrival delays 4, 2, 10, 2 ms
    device = [0.000, 0.010, 0.020, 0.030]
    np.testing.assert_array_equal(imu_stamps(host, device), np.rint((np.array(device) + 10.002) * 1e9))


def test_imu_stamps_increase_strictly_when_the_device_clock_steps_back():
    ns = imu_stamps([1.0, 1.01, 1.02, 1.03], [5.0, 5.01, 4.0, 4.01])
    assert np.all(np.diff(ns) > 0)


def test_the_urdf_has_the_vehicles_dimensions_and_the_sensor_frames():
    v = VehicleGeometry(length_m=4.6, width_m=1.85, rear_overhang_m=1.0, wheelbase_m=2.69, track_m=1.6,
                        wheel_radius_m=0.36)
    camera = StaticTransform("base_link", "camera", (1.8, 0.0, 1.4), (-0.5, 0.5, -0.5, 0.5))
    robot = ET.fromstring(urdf(v, static_transforms(camera)))
    joints = {j.get("name"): j for j in robot.iter("joint")}

    def origin(joint: str, key: str = "xyz") -> list[float]:
        return [float(x) for x in joints[joint].find("origin").get(key).split()]

    assert origin("wheel_rear_right") == pytest.approx([0.0, -0.8, 0.36])
    assert origin("wheel_front_left") == pytest.approx([2.69, 0.8, 0.36])
    assert origin("body_joint")[0] == pytest.approx(4.6 / 2 - 1.0)
    assert origin("camera_joint") == pytest.approx([1.8, 0.0, 1.4])
    assert origin("camera_joint", "rpy") == pytest.approx([-np.pi / 2, 0.0, -np.pi / 2], abs=1e-5)  # optical frame
    assert origin("imu_joint", "rpy") == origin("gnss_joint", "xyz") == [0.0, 0.0, 0.0]
    assert joints["wheel_front_left"].get("type") == "continuous"
    links = {link.get("name") for link in robot.iter("link")}
    assert {"base_link", "body", "camera", "imu", "gnss"} <= links
