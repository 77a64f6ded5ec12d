"""A velocity command on the vehicle's CAN bus: ``[can.mapping] command = "MESSAGE.SIGNAL"``."""
from __future__ import annotations

import dataclasses

import can
import cantools
import pytest

from drivers.can_wheels import CanDriverStats, CanWheelsConfig, MappedSpeedDecoder, SignalMapping
from drivers.messages import VelocityCommand, WheelSpeeds
from onboard.config.vehicle import Config
from onboard.core.labelling_inputs import configured_inputs

DBC = """VERSION ""
BU_: ECU
BO_ 170 WHEEL_SPEEDS: 8 ECU
 SG_ FL : 0|16@1+ (0.01,0) [0|655] "km/h" ECU
 SG_ FR : 16|16@1+ (0.01,0) [0|655] "km/h" ECU
 SG_ RL : 32|16@1+ (0.01,0) [0|655] "km/h" ECU
 SG_ RR : 48|16@1+ (0.01,0) [0|655] "km/h" ECU
BO_ 200 DRIVE_CMD: 2 ECU
 SG_ SPEED_CMD : 0|16@1- (0.01,0) [-300|300] "km/h" ECU
"""


@pytest.fixture()
def dbc(tmp_path):
    path = tmp_path / "robot.dbc"
    path.write_text(DBC)
    return path


def config(dbc, command="DRIVE_CMD.SPEED_CMD") -> CanWheelsConfig:
    return CanWheelsConfig(dbc=dbc, mapping=SignalMapping("WHEEL_SPEEDS", ("FL", "FR", "RL", "RR"), command=command))


def frame(db, name, **values) -> can.Message:
    m = db.get_message_by_name(name)
    return can.Message(arbitration_id=m.frame_id, data=m.encode(values), is_extended_id=False, timestamp=2.0)


def test_the_command_signal_becomes_a_velocity_command(dbc):
    db = cantools.database.load_file(dbc)
    dec = MappedSpeedDecoder(config(dbc), CanDriverStats())
    (cmd,) = dec.decode(frame(db, "DRIVE_CMD", SPEED_CMD=3.6), t_host=1.0)
    assert isinstance(cmd, VelocityCommand) and cmd.linear_mps == pytest.approx(1.0) and cmd.source == "cmd_vel"
    (speeds,) = dec.decode(frame(db, "WHEEL_SPEEDS", FL=7.2, FR=7.2, RL=7.2, RR=7.2), t_host=1.1)
    assert isinstance(speeds, WheelSpeeds) and speeds.wheel_mps == pytest.approx((2.0,) * 4)


def test_a_command_signal_not_in_the_dbc_is_named(dbc):
    with pytest.raises(ValueError, match="'THROTTLE' is not a signal of DRIVE_CMD; it has \\['SPEED_CMD'\\]"):
        MappedSpeedDecoder(config(dbc, "DRIVE_CMD.THROTTLE"), CanDriverStats())
    with pytest.raises(ValueError, match="MESSAGE.SIGNAL"):
        SignalMapping("WHEEL_SPEEDS", ("FL", "FR", "RL", "RR"), command="SPEED_CMD")


def test_a_configured_command_is_an_input_labelling_waits_for(dbc):
    cfg = dataclasses.replace(Config(), wheels=config(dbc))
    assert "cmd_vel" in configured_inputs(cfg)
    assert "cmd_vel" not in configured_inputs(Config())
