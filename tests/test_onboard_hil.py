"""Hardware in the loop across processes: ``python -m hil_mocks`` serves the simulated vehicle's
devices (IMU, GNSS, bumper on pseudo-terminals, the encoder ECU on python-can's ``udp_multicast``
over loopback) with faults injected, and ``python -m onboard run --config`` (the configuration
fragment the emulators print, plus a camera folder) runs against them for 20 s: every device
decodes, labelling runs, the recording is written, the injected faults are counted by the drivers."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import cv2
import numpy as np

from datasets.paths import PROJECT_ROOT
from onboard.recording.source import read_inputs

RUN_S = 25.0


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}


def test_onboard_run_against_the_emulators_in_their_own_processes(tmp_path, reap):
    frames = tmp_path / "frames"
    frames.mkdir()
    rng = np.random.default_rng(0)
    for i in range(int(RUN_S * 2) + 10):  # 2 Hz for the whole run, at the default calibration's size
        img = np.clip(rng.normal(120, 40, (480, 640, 3)), 0, 255).astype(np.uint8)
        cv2.imwrite(str(frames / f"{i:04d}.jpg"), img)
    fragment = tmp_path / "hil.toml"
    hil = reap(
        subprocess.Popen(
            # fault times are the emulators' (from their start): onboard runs from about 5-10 s to 30-35 s
            # the serial devices and the ECU; the camera is this test's folder of frames
            [
                sys.executable,
                "-m",
                "hil_mocks",
                "--devices",
                "imu,gnss,bumper,wheels",
                "--print-config",
                str(fragment),
                "--duration",
                "120",
                "--env-length-m",
                "12",
                "--fault",
                "imu:bad_checksum:12:15:50",
                "--fault",
                "imu:stall:20:1.5",
                "--fault",
                "bumper:vanish:24:1.5",
                "--fault",
                "wheels:bad_checksum:12:15:25",
                "--fault",
                "wheels:reset:17",
            ],
            cwd=PROJECT_ROOT,
            env=_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(hil.stdout), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 90
        while not any(ln.startswith("ready ") for ln in lines):
            assert hil.poll() is None and time.monotonic() < deadline, (lines, hil.stderr.read() if hil.poll() else "")
            time.sleep(0.1)
        out = tmp_path / "out"
        config = tmp_path / "vehicle.toml"
        config.write_text(fragment.read_text() + f"""
[camera]
source = "{frames}"
fps = 2.0

[output]
directory = "{out}"
video = false
""")
        run = subprocess.run([sys.executable, "-m", "onboard", "run", "--config", str(config),
                              "--duration", str(RUN_S)], cwd=PROJECT_ROOT, env=_env(),
                             capture_output=True, text=True, timeout=240)
        assert run.returncode == 0, run.stderr[-3000:]
    finally:
        hil.send_signal(signal.SIGTERM)
        hil.wait(30)
    reader.join(10)
    assert hil.returncode == 0
    done = json.loads(next(ln for ln in lines if ln.startswith("done "))[5:])
    summary = json.loads((out / "summary.json").read_text())
    drivers = summary["drivers"]
    for name in ("imu", "gnss", "bumper", "wheels", "camera"):  # every device decodes
        assert drivers[name]["messages"] > 0, (name, drivers[name])
    assert drivers["imu"]["messages"] > 0.8 * 100 * (RUN_S - 1.5 - 2)  # ~100 Hz less the stall
    # labelling runs; the frame rate depends on the machine (other tests run beside this one), so
    # this asks only that a good part of the frames offered were processed
    assert summary["samples"]["traversable"] > 0 and summary["frames"] >= RUN_S * 2 * 0.3
    # the faults injected in the emulator processes, counted by the drivers in this one
    injected = {name: done[name]["injected"] for name in ("imu", "bumper", "wheels")}
    assert 0 < drivers["imu"]["checksum_errors"] <= injected["imu"]["bad_checksum"]
    assert 0 < drivers["wheels"]["checksum_errors"] <= injected["wheels"]["bad_checksum"]
    assert injected["wheels"]["reset"] == 1 and drivers["wheels"]["clock_resets"] == 1
    assert drivers["imu"]["stale_events"] >= 1 and drivers["bumper"]["reconnects"] >= 1
    for event in ("imu STALE", "bumper DISCONNECTED", "bumper RECONNECTED", "wheels RESET"):  # on the console
        assert event in run.stderr, event
    assert summary["exit_code"] == 0 and summary["never_delivered"] == []
    kinds = {type(m).__name__ for m in read_inputs(out / "drive.mcap")}  # the recording is written
    assert {"ImuSample", "WheelSpeeds", "BumperState", "GnssFix", "CameraFrame", "DeviceStatus"} <= kinds
