"""``inbc-onboard run``: the vehicle mode, its drivers built from the configuration, on emulated
devices (ptys and python-can's virtual bus) and a folder of camera images."""
from __future__ import annotations

import json

import cv2
import numpy as np
from mcap.reader import make_reader

from hil_mocks.encoder_ecu import EncoderEcu
from hil_mocks.pty_device import PtyDevice
from hil_mocks.serial_emulators import BumperEmulator, GnssEmulator, ImuEmulator
from onboard.cli import main
from onboard.recording.source import read_inputs


def test_run_mode_reads_every_configured_device(tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    rng = np.random.default_rng(0)
    for i in range(6):  # 640x480, the default calibration's size
        cv2.imwrite(str(frames / f"{i:03d}.png"), rng.integers(0, 255, (480, 640, 3), dtype=np.uint8))
    channel = f"onboard-run-{id(tmp_path):x}"
    with PtyDevice() as imu, PtyDevice() as bumper, PtyDevice() as gnss, \
            EncoderEcu(channel, speeds=(1.0, 1.0, 1.0, 1.0), rate_hz=50.0, ticks_per_rev=1024.0,
                       wheel_radius_m=0.15) as ecu, \
            ImuEmulator(imu, rate_hz=100.0), BumperEmulator(bumper), GnssEmulator(gnss, rate_hz=5.0):
        ecu.start()
        out = tmp_path / "out"
        config = tmp_path / "vehicle.toml"
        config.write_text(f"""
[camera]
source = "{frames}"
fps = 3.0
[imu]
port = "{imu.path}"
[bumper]
port = "{bumper.path}"
[gnss]
port = "{gnss.path}"
[wheels]
interface = "virtual"
channel = "{channel}"
[output]
directory = "{out}"
""")
        assert main(["run", "--config", str(config), "--duration", "4"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "run"
    assert summary["frames"] >= 3
    for name in ("imu", "bumper", "gnss", "wheels", "camera"):
        assert summary["drivers"][name]["messages"] > 0, name
    kinds = {type(m).__name__ for m in read_inputs(out / "drive.mcap")}
    assert {"ImuSample", "WheelSpeeds", "BumperState", "GnssFix", "CameraFrame"} <= kinds
    # the health channel: about one record a second, every device with its rate and staleness
    with (out / "drive.mcap").open("rb") as f:
        health = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/health"])]
    assert len(health) >= 2 and summary["health_records"] == len(health)
    last = health[-1]
    assert set(last["devices"]) == {"imu", "bumper", "gnss", "wheels", "camera"}
    assert last["devices"]["imu"]["rate_hz"] > 50 and last["devices"]["imu"]["age_s"] < 0.5
    assert last["devices"]["wheels"]["state"] == "ok" and any(h["cpu_ms_per_frame"] for h in health)
