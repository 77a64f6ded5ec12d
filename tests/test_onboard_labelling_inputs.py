"""Which inputs labelling waits for follows from the configured signals (onboard.core.labelling_inputs)."""
from __future__ import annotations

import pytest

from drivers.messages import ImuSample, VelocityCommand, WheelSpeeds
from onboard.config.vehicle import Config
from onboard.core.labelling_inputs import configured_inputs, labelling_inputs, unlabelled_reasons
from onboard.core.pipeline import Pipeline
from onboard.core.wiring import camera_model, required_devices

NO_BUMPER = Config().replace(bumper={"enabled": False})


def feed_sensors(pipe: Pipeline, until: float, *, cmd: bool = False) -> None:
    for k in range(int(until / 0.02)):
        t = k * 0.02
        pipe.feed(ImuSample(t_host=t, accel=(0.0, 0.0, 9.81), gyro=(0.0, 0.0, 0.0)))
        pipe.feed(WheelSpeeds(t_host=t + 0.01, wheel_mps=(1.0,) * 4))
        if cmd:
            pipe.feed(VelocityCommand(t_host=t + 0.01, linear_mps=1.0))


def test_the_default_vehicle_waits_for_imu_wheels_and_bumper():
    cfg = Config()
    assert labelling_inputs(cfg, configured_inputs(cfg)) == ("imu", "wheels", "bumper")
    assert required_devices(cfg) == ("imu", "wheels", "bumper", "camera")


def test_a_robot_without_a_bumper_learns():
    assert labelling_inputs(NO_BUMPER, configured_inputs(NO_BUMPER)) == ("imu", "wheels")
    pipe = Pipeline(NO_BUMPER, camera_model(NO_BUMPER))
    feed_sensors(pipe, 1.0)
    assert not pipe.labelling_paused and pipe.pause_reason == ""
    with_bumper = Pipeline(Config(), camera_model(Config()))  # the same stream, a bumper configured
    feed_sensors(with_bumper, 1.0)
    assert with_bumper.pause_reason == "bumper silent"


def test_a_configured_but_silent_command_pauses_labelling_by_name():
    inputs = ("imu", "wheels", "cmd_vel", "camera")
    pipe = Pipeline(NO_BUMPER, camera_model(NO_BUMPER), inputs=inputs)
    assert pipe.required_inputs == ("imu", "wheels", "cmd_vel")
    feed_sensors(pipe, 1.0)
    assert pipe.labelling_paused and pipe.pause_reason == "cmd_vel silent"
    talking = Pipeline(NO_BUMPER, camera_model(NO_BUMPER), inputs=inputs)
    feed_sensors(talking, 1.0, cmd=True)
    assert not talking.labelling_paused


def test_require_fresh_when_listed_replaces_the_derived_set():
    cfg = NO_BUMPER.replace(perception={"require_fresh": ["imu"]})
    assert labelling_inputs(cfg, ("imu", "wheels", "cmd_vel")) == ("imu",)


@pytest.mark.parametrize("inputs, says", [
    (("imu", "wheels", "bumper"), []),
    (("imu", "wheels", "cmd_vel"), []),
    (("imu", "wheels"), ["wheel slip only"]),
    (("imu", "cmd_vel"), ["no pose"]),
])
def test_what_a_robot_cannot_learn_is_said(inputs, says):
    reasons = unlabelled_reasons(inputs)
    assert len(reasons) == len(says) and all(s in r for s, r in zip(says, reasons))
