"""One wiring: the drivers come from the configuration, and the vehicle path never imports the
simulator (checked in a fresh interpreter that runs ``python -m onboard run``'s code)."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import cv2
import numpy as np

from datasets.paths import PROJECT_ROOT
from drivers.base import MessageSink
from onboard.config.vehicle import Config
from onboard.core.wiring import build_drivers, camera_model, device_targets, required_devices


def test_drivers_follow_the_configuration(tmp_path):
    cfg = Config().replace(imu={"port": "/dev/inbc-imu", "baudrate": 230400}, bumper={"port": "/dev/inbc-bumper"},
                           gnss={"enabled": False}, wheels={"interface": "virtual", "channel": "wiring-test"},
                           camera={"source": str(tmp_path)})
    cv2.imwrite(str(tmp_path / "0.png"), np.zeros((480, 640, 3), np.uint8))
    sink = MessageSink()
    drivers = build_drivers(cfg, sink, camera=camera_model(cfg))
    assert list(drivers) == ["imu", "bumper", "wheels", "camera"]  # gnss disabled
    assert drivers["imu"].config.port == "/dev/inbc-imu" and drivers["imu"].config.baudrate == 230400
    assert drivers["bumper"].config.port == "/dev/inbc-bumper"
    assert drivers["wheels"].config.channel == "wiring-test" and drivers["wheels"].config.interface == "virtual"
    assert all(d.sink is sink for d in drivers.values())
    assert list(build_drivers(cfg.replace(gnss={"enabled": True}), sink)) == ["imu", "bumper", "wheels", "gnss"]
    assert set(device_targets(cfg)) == set(drivers)
    assert required_devices(cfg) == ("imu", "wheels", "bumper", "camera")


CHILD = """
import sys
from onboard.cli import main
code = main(["run", "--config", sys.argv[1], "--duration", "1", "--startup-timeout", "0.5", "--allow-missing"])
bad = sorted(m for m in sys.modules
             if m == "onboard.simulation.drive" or m == "hil_mocks" or m.startswith("hil_mocks."))
print("EXIT", code, "SIM_MODULES", bad)
"""


def test_the_vehicle_path_imports_nothing_from_the_simulator(tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(3):
        cv2.imwrite(str(frames / f"{i}.png"), np.zeros((480, 640, 3), np.uint8))
    config = tmp_path / "vehicle.toml"
    config.write_text(f"""
[camera]
source = "{frames}"
[imu]
port = "{tmp_path / 'no-imu'}"
[bumper]
port = "{tmp_path / 'no-bumper'}"
[gnss]
enabled = false
[wheels]
interface = "virtual"
channel = "wiring-{os.getpid()}"
[output]
directory = "{tmp_path / 'out'}"
video = false
""")
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    proc = subprocess.run([sys.executable, "-c", CHILD, str(config)], cwd=PROJECT_ROOT, env=env,
                          capture_output=True, text=True, timeout=240)
    last = proc.stdout.strip().splitlines()[-1]
    assert last == "EXIT 0 SIM_MODULES []", proc.stdout[-2000:] + proc.stderr[-2000:]
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["mode"] == "run"
