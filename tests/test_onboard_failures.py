"""``python -m onboard run``: a device that cannot open, never delivers or goes stale mid-run is
named on the console with its reason, counted in the summary, and sets the exit code."""
from __future__ import annotations

import contextlib
import json
import re
import threading
import time

import cv2
import numpy as np
import pytest

import onboard.run.runtime  # noqa: F401 - imported now, so that a run starts within a second of its devices
from hil_mocks.encoder_ecu import EncoderEcu
from hil_mocks.faults import Fault, FaultKind, FaultSchedule
from hil_mocks.pty_device import PtyDevice
from hil_mocks.serial_emulators import BumperEmulator, ImuEmulator
from onboard.cli import main
from onboard.service.systemd import EXIT_DEVICE_MISSING, EXIT_DEVICE_SILENT


@contextlib.contextmanager
def vehicle(tmp_path, *, imu: str = "ok", can: str = "virtual", ecu: bool = True):
    """Emulated devices and a configuration for them. ``imu``: "ok", "silent" (the port exists,
    nothing is sent), "stall" (2 s without a message from 3 s on) or "missing" (no such port).
    ``can``: "virtual" (the encoder ECU on python-can's virtual bus), "socketcan" or "udp_multicast"
    (no ECU on either); ``ecu=False``: a dead bus (it opens, nothing is sent)."""
    frames = tmp_path / "frames"
    frames.mkdir()
    rng = np.random.default_rng(0)
    for i in range(14):  # 640x480, the default calibration's size
        cv2.imwrite(str(frames / f"{i:03d}.png"), rng.integers(0, 255, (480, 640, 3), dtype=np.uint8))
    channel = f"onboard-fail-{id(tmp_path):x}"
    with contextlib.ExitStack() as stack:
        imu_dev = stack.enter_context(PtyDevice())
        bumper = stack.enter_context(PtyDevice())
        ecu_ = stack.enter_context(EncoderEcu(channel, speeds=(1.0,) * 4, rate_hz=50.0, ticks_per_rev=1024.0,
                                             wheel_radius_m=0.15))
        stack.enter_context(BumperEmulator(bumper))
        if imu in ("ok", "stall"):
            faults = FaultSchedule([Fault(FaultKind.STALL, 3.0, 2.0)]) if imu == "stall" else None
            stack.enter_context(ImuEmulator(imu_dev, rate_hz=100.0, faults=faults))
        if ecu:
            ecu_.start()
        config = tmp_path / "vehicle.toml"
        config.write_text(f"""
[camera]
source = "{frames}"
fps = 2.0
[imu]
port = "{imu_dev.path if imu != 'missing' else tmp_path / 'no-such-tty'}"
[bumper]
port = "{bumper.path}"
[gnss]
enabled = false
[wheels]
interface = "{can}"
channel = "{ {'virtual': channel, 'socketcan': 'can0'}.get(can, '239.74.163.2') }"
[output]
directory = "{tmp_path / 'out'}"
video = false
""")
        yield config


def _summary(tmp_path) -> dict:
    return json.loads((tmp_path / "out" / "summary.json").read_text())


def test_a_device_that_cannot_open_is_named_with_the_fix(tmp_path, capsys):
    with vehicle(tmp_path, imu="missing") as config:
        assert main(["run", "--config", str(config), "--duration", "2"]) == EXIT_DEVICE_MISSING
    err = capsys.readouterr().err
    line = next(ln for ln in err.splitlines() if "imu (" in ln)
    assert "no-such-tty" in line and "cannot open: no such device" in line and "Fix:" in line and "imu.port" in line
    assert "exit 4" in err and "Traceback" not in err
    assert not (tmp_path / "out" / "summary.json").exists()  # nothing ran


def test_socketcan_without_the_kernel_module_says_modprobe(tmp_path, capsys):
    import can

    try:  # this check needs a host without SocketCAN (as CI's containers are)
        can.Bus(interface="socketcan", channel="can0").shutdown()
        pytest.skip("this host has a SocketCAN can0")
    except OSError:
        pass
    with vehicle(tmp_path, can="socketcan") as config:
        assert main(["run", "--config", str(config), "--duration", "2"]) == EXIT_DEVICE_MISSING
    err = capsys.readouterr().err
    line = next(ln for ln in err.splitlines() if "wheels (socketcan:can0)" in ln)
    assert "modprobe" in line and "Fix:" in line


MSGPACK_CHILD = """
import sys
sys.modules["msgpack"] = None  # as on a machine without it: python-can's udp_multicast cannot import it
from onboard.cli import main
sys.exit(main(["run", "--config", sys.argv[1], "--duration", "2"]))
"""


def test_udp_multicast_without_msgpack_names_the_package(tmp_path):
    import os
    import subprocess
    import sys

    from datasets.paths import PROJECT_ROOT

    with vehicle(tmp_path, can="udp_multicast") as config:
        proc = subprocess.run([sys.executable, "-c", MSGPACK_CHILD, str(config)], cwd=PROJECT_ROOT, timeout=240,
                              env={**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}, capture_output=True, text=True)
    assert proc.returncode == EXIT_DEVICE_MISSING, proc.stderr
    line = next(ln for ln in proc.stderr.splitlines() if "wheels (udp_multicast:239.74.163.2)" in ln)
    assert "msgpack is missing" in line and "Fix: pip install msgpack" in line
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("dead, hint", [("imu", "baudrate"), ("wheels", "candump")])
def test_a_device_that_never_delivers_ends_the_run(tmp_path, capsys, dead, hint):
    with vehicle(tmp_path, imu="silent" if dead == "imu" else "ok", ecu=dead != "wheels") as config:
        code = main(["run", "--config", str(config), "--duration", "6", "--startup-timeout", "1.5"])
    err = capsys.readouterr().err
    assert code == EXIT_DEVICE_SILENT
    line = next(ln for ln in err.splitlines() if f"{dead} has sent nothing in" in ln)
    assert "exit 5" in line and hint in line
    summary = _summary(tmp_path)  # the session is still finished
    assert summary["never_delivered"] == [dead] and summary["exit_code"] == EXIT_DEVICE_SILENT
    assert summary["drivers"][dead]["messages"] == 0 and summary["drivers"]["bumper"]["messages"] > 0


def test_allow_missing_keeps_going(tmp_path, capsys):
    with vehicle(tmp_path, imu="missing") as config:
        code = main(["run", "--config", str(config), "--duration", "3", "--startup-timeout", "1",
                     "--allow-missing"])
    err = capsys.readouterr().err
    assert code == 0
    assert "imu (" in err and "cannot open" in err and "running without it" in err
    summary = _summary(tmp_path)
    assert summary["never_delivered"] == ["imu"] and "imu" in summary["cannot_open"]
    assert summary["paused_frames"] == summary["frames"] > 0  # labelling waits for the IMU


def test_a_device_that_goes_stale_mid_run_is_printed_and_counted(tmp_path, capsys):
    with vehicle(tmp_path, imu="stall") as config:
        assert main(["run", "--config", str(config), "--duration", "7"]) == 0
    out = capsys.readouterr()
    lines = out.err.splitlines()
    stale = [i for i, ln in enumerate(lines) if re.search(r"\bimu STALE: no valid message for", ln)]
    back = [i for i, ln in enumerate(lines) if re.search(r"\bimu OK after \d+\.\d+ s", ln)]
    assert stale and back and back[0] > stale[0]
    assert any("labelling PAUSED: imu" in ln for ln in lines[stale[0]:])
    summary = _summary(tmp_path)
    assert summary["devices"]["imu"]["stale_events"] >= 1 and summary["drivers"]["imu"]["stale_events"] >= 1
    assert summary["labelling_pauses"] >= 1
    # the replay of the recording counts the pauses the live run counted
    assert main(["replay", *summary["recording"], "--out", str(tmp_path / "replay"), "--no-video"]) == 0
    replayed = json.loads((tmp_path / "replay" / "summary.json").read_text())
    assert replayed["labelling_pauses"] == summary["labelling_pauses"]
    replay_out = capsys.readouterr().out
    assert f"({summary['labelling_pauses']} pauses)" in replay_out
    replay_outputs = next(ln for ln in replay_out.splitlines() if ln.startswith("outputs: "))
    assert summary["recording"][0] not in replay_outputs  # the replay's input is not its output
    outputs = next(ln for ln in out.out.splitlines() if ln.startswith("outputs: ")).split(": ", 1)[1].split(", ")
    assert outputs[0] == summary["recording"][0] and str(tmp_path / "out" / "summary.json") in outputs
    # the summary prints the driver counters as a table, not a dict
    assert re.search(r"^\| driver \| messages \|", out.out, re.M) and "{'messages'" not in out.out
    progress = [ln for ln in lines if ln.startswith("[onboard] t ")]
    assert progress and all(len(ln) < 120 for ln in progress)
    assert all(re.search(r"t \d+/7 s ETA \d+ s", ln) for ln in progress)


def test_under_systemd_it_notifies_ready_pings_the_watchdog_and_says_stopping(tmp_path, monkeypatch,
                                                                              notify_socket):
    server = notify_socket
    server.settimeout(0.2)
    monkeypatch.setenv("WATCHDOG_USEC", "1000000")  # WatchdogSec=1: a ping every 0.5 s
    got: list[str] = []
    done = threading.Event()

    def drain() -> None:  # read while the program runs, as systemd does
        while not done.is_set():
            try:
                got.append(server.recv(1024).decode())
            except TimeoutError:
                continue

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        with vehicle(tmp_path) as config:
            assert main(["run", "--config", str(config), "--duration", "3"]) == 0
        time.sleep(0.3)
    finally:
        done.set()
        reader.join(timeout=5)
    states = [g.split("\n")[0] for g in got]
    assert states[0] == "READY=1" and states[-1] == "STOPPING=1"
    assert states.count("WATCHDOG=1") >= 4  # 3 s at one ping per 0.5 s
    assert any(g.startswith("WATCHDOG=1\nSTATUS=t ") for g in got)  # the progress line as the status
