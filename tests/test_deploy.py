"""The deployment examples: the systemd unit verifies with ``systemd-analyze`` where it exists and
runs the command it documents; the service configuration loads; the CAN bus is set up for the
reference ECU's CAN FD frames on both sides."""
from __future__ import annotations

import configparser
import shutil
import subprocess
import tomllib

import pytest

from datasets.paths import PROJECT_ROOT
from onboard.config.vehicle import config_from_dict

DEPLOY = PROJECT_ROOT / "deploy"


def _unit() -> configparser.ConfigParser:
    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.optionxform = str
    unit.read(DEPLOY / "inbc-onboard.service")
    return unit


def test_the_unit_has_a_watchdog_a_restart_policy_and_the_signal_exit_codes():
    svc = _unit()["Service"]
    assert svc["Type"] == "notify" and int(svc["WatchdogSec"]) > 0
    assert svc["Restart"] == "on-failure" and svc["KillSignal"] == "SIGTERM"
    # a stop signal finishes the session and exits 128 + its number: a clean stop, not a failure to restart
    from onboard.service.systemd import StopSignals

    assert set(svc["SuccessExitStatus"].split()) == {str(128 + s) for s in StopSignals.SIGNALS} == {"129", "130", "143"}
    assert "python -m onboard run --config /etc/inbc/vehicle.toml --resume" in svc["ExecStart"]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="needs systemd-analyze")
def test_systemd_analyze_verifies_the_unit():
    proc = subprocess.run(["systemd-analyze", "verify", str(DEPLOY / "inbc-onboard.service")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "Unknown" not in proc.stderr, proc.stderr


def test_the_service_configuration_loads_with_the_udev_names():
    data = tomllib.loads((DEPLOY / "vehicle.toml").read_text())
    assert data["calibration"].pop("camera_info").startswith("/etc/inbc/")  # files of the vehicle, absent here
    assert data["calibration"].pop("extrinsics").startswith("/etc/inbc/")
    cfg = config_from_dict(data)
    rules = (DEPLOY / "99-inbc-serial.rules").read_text()
    for port in (cfg.imu.port, cfg.gnss.port, cfg.bumper.port):
        assert port.startswith("/dev/") and f'SYMLINK+="{port[5:]}"' in rules
    assert cfg.output.model.startswith("/") and cfg.output.checkpoint_s > 0


def test_the_bus_and_the_driver_are_set_for_can_fd():
    from drivers.can_protocol import encoder_message

    assert encoder_message().length > 8  # the reference ECU's frame: CAN FD only
    net = configparser.ConfigParser(interpolation=None)
    net.optionxform = str
    net.read(DEPLOY / "80-can0.network")
    can = net["CAN"]
    assert can["FDMode"] == "yes" and int(can["DataBitRate"]) >= int(can["BitRate"]) > 0
    data = tomllib.loads((DEPLOY / "vehicle.toml").read_text())
    for key in ("camera_info", "extrinsics"):
        data["calibration"].pop(key)
    cfg = config_from_dict(data)
    assert cfg.wheels.interface == "socketcan" and cfg.wheels.bus_kwargs == {"fd": True}
