"""The second simulated robot: a small differential drive, camera at 0.5 m, no bumper, a command."""
from __future__ import annotations

import pytest

from drivers.messages import BumperState, VelocityCommand, WheelSpeeds
from hil_mocks.small_robot import BOGGED, SMALL_DIFF, DiffDriveSimulator
from hil_mocks.terrain import Terrain
from hil_mocks.vehicle import VehicleSimulator
from hil_mocks.world import build_route_world
from onboard.config.vehicle import Config
from onboard.core.wiring import camera_model, required_devices
from onboard.simulation.drive import Scene, direct_drive
from onboard.simulation.robots import robot_config


@pytest.fixture(scope="module")
def small():
    return robot_config(Config(), "small-diff").replace(sim={"env_length_m": 12.0, "route": "T3"})


def test_the_small_robot_is_its_body_camera_and_devices(small):
    assert small.sim.robot == "small-diff" and small.vehicle == SMALL_DIFF
    assert small.bumper is None and small.slip.per == "side" and small.slip.track_width == SMALL_DIFF.track_m
    assert camera_model(small).extrinsics.height_m == pytest.approx(0.5)
    assert required_devices(small) == ("imu", "wheels", "camera")  # no bumper to wait for
    with pytest.raises(ValueError, match="unknown robot 'tank'"):
        robot_config(Config(), "tank")


def test_told_to_go_it_bogs_down_in_mud_and_a_bush_blocks_it():
    world, route = build_route_world(env_length_m=12.0, seed=0, order=("T3",))
    robot, car = DiffDriveSimulator(world, route, SMALL_DIFF), VehicleSimulator(world, route)
    assert robot.speeds(0.45, False) == pytest.approx((1.5, 1.5 * BOGGED))  # commanded, reached
    assert robot.speeds(0.0, True) == (1.5, 0.0)  # blocked: still told to go
    assert car.speeds(0.45, False) == pytest.approx((1.05, 1.05))  # the car slows down itself
    in_mud = []
    while not robot.done and robot.t < 12.0:
        truth = robot.step(0.01)
        if truth.terrain is Terrain.MUD:
            in_mud.append(truth.speed / truth.command_mps)
            assert truth.wheel_mps[0] == truth.wheel_mps[2] and truth.wheel_mps[1] == truth.wheel_mps[3]
    assert min(in_mud) == pytest.approx(BOGGED, abs=0.02)  # settles at 0.4 of the command


def test_its_drive_sends_commands_and_no_bumper(small):
    world, route = build_route_world(env_length_m=12.0, seed=0, order=("T3",))
    scene = Scene(world, route, camera_model(small), renderer=None, geometry=small.vehicle, robot="small-diff")
    msgs = list(direct_drive(scene, small, t_start=1e9, t_end=5.0))
    commands = [m for m in msgs if isinstance(m, VelocityCommand)]
    assert not any(isinstance(m, BumperState) for m in msgs)
    assert len(commands) == pytest.approx(5.0 * 20, abs=2) and commands[-1].linear_mps == pytest.approx(1.5)
    assert any(isinstance(m, WheelSpeeds) for m in msgs)
    car = Scene(world, route, camera_model(Config()), renderer=None)
    car_msgs = list(direct_drive(car, Config(), t_start=1e9, t_end=2.0))
    assert any(isinstance(m, BumperState) for m in car_msgs) and not any(
        isinstance(m, VelocityCommand) for m in car_msgs
    )


def test_a_command_is_recorded_and_replayed(tmp_path):
    from onboard.recording.recorder import Recorder
    from onboard.recording.source import read_inputs

    cmd = VelocityCommand(t_host=1.25, linear_mps=0.8, angular_rps=-0.1)
    with Recorder(tmp_path / "r.mcap", metadata={"mode": "sim"}) as rec:
        rec.write_input(cmd)
    assert list(read_inputs(tmp_path / "r.mcap")) == [cmd]


def test_the_small_robot_learns_in_real_time_over_the_drivers_without_a_bumper(tmp_path):
    """``sim --robot small-diff`` as typed: the emulated IMU, CAN encoders and GNSS in real time, a
    velocity command, no bumper; a few seconds of T3 (mud) teach it both labels from events."""
    import json

    from onboard.cli import main
    from onboard.recording.source import _Protobuf, iter_messages

    out = tmp_path / "out"
    assert main(["sim", "--robot", "small-diff", "--duration", "9", "--route", "T3", "--env-length", "12",
                 "--camera-fps", "2", "--no-faults", "--no-video", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_code"] == 0 and "bumper" not in summary["drivers"] and "bumper" not in summary["devices"]
    assert summary["samples"]["traversable"] > 0 and summary["samples"]["non_traversable"] > 0
    assert summary["events"] >= 1 and summary["frames"] >= 5
    decode = _Protobuf()
    logs = [decode(schema, msg.data).message for topic, schema, msg in iter_messages(out / "drive.mcap")
            if topic == "/log"]
    kinds = {line.split()[0] for line in logs if " event at " in line}
    assert kinds and kinds <= {"slip", "tracking"}, logs  # what it has: two-side slip and velocity tracking
    topics = {topic for topic, _, _ in iter_messages(out / "drive.mcap")}
    assert "/cmd_vel" in topics and "/bumper" not in topics
