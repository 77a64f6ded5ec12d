"""``[runtime] drivers = "process"``: the IMU, wheel and bumper drivers in a child process deliver
into this process's sink, stamped on the one monotonic clock, with their counters; a killed child
leaves its devices disconnected on the sink; a killed parent leaves no child behind; and ``run
--config`` drives the loop with them."""
from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

import onboard.run.runtime  # noqa: F401 - imported now, so that a run starts within a second of its devices
from datasets.paths import PROJECT_ROOT
from drivers.base import MessageSink
from drivers.messages import BumperState, DeviceStatus, ImuSample, LinkState, WheelSpeeds
from hil_mocks.encoder_ecu import EncoderEcu
from hil_mocks.hil import DEFAULT_GROUP, config_fragment, free_udp_port
from hil_mocks.pty_device import PtyDevice
from hil_mocks.serial_emulators import BumperEmulator, ImuEmulator
from onboard.config.vehicle import config_from_dict
from onboard.run.driver_process import DriverProcess, RunDrivers


@contextlib.contextmanager
def devices():
    """An IMU (100 Hz) and a bumper on pseudo-terminals and the encoder ECU (50 Hz) on
    ``udp_multicast``, which other processes reach; yields the ``[imu]``, ``[bumper]``, ``[wheels]``
    tables for them."""
    port = free_udp_port()
    with contextlib.ExitStack() as stack:
        imu, bumper = stack.enter_context(PtyDevice()), stack.enter_context(PtyDevice())
        stack.enter_context(ImuEmulator(imu, rate_hz=100.0))
        stack.enter_context(BumperEmulator(bumper))
        ecu = stack.enter_context(EncoderEcu(DEFAULT_GROUP, speeds=(1.0,) * 4, interface="udp_multicast",
                                             bus_kwargs={"port": port}, rate_hz=50.0, ticks_per_rev=1024.0,
                                             wheel_radius_m=0.15))
        ecu.start()
        yield {"imu": {"port": imu.path}, "bumper": {"port": bumper.path}, "gnss": {"enabled": False},
               "wheels": {"interface": "udp_multicast", "channel": DEFAULT_GROUP, "bus_kwargs": {"port": port}}}


def _stop_quietly(proc: DriverProcess) -> None:
    with contextlib.suppress(Exception):
        proc.stop()
    if proc._process.poll() is None:
        proc._process.kill()
        proc._process.wait(5)


def test_the_drivers_of_a_child_deliver_here_on_one_clock_with_their_counters():
    with devices() as tables:
        cfg = config_from_dict(tables)
        sink = MessageSink(maxsize=100_000)
        proc = DriverProcess(cfg, ["imu", "bumper", "wheels"], sink)
        try:
            proc.wait_ready()
            t0 = time.monotonic()
            proc.start()
            time.sleep(3.0)
            proc.stop()
            t1 = time.monotonic()
        finally:
            _stop_quietly(proc)
    assert proc._process.returncode == 0  # told to stop, it stopped its drivers and exited
    msgs = sink.drain()
    imu = [m for m in msgs if isinstance(m, ImuSample)]
    wheels = [m for m in msgs if isinstance(m, WheelSpeeds)]
    assert len(imu) > 150 and len(wheels) > 60 and any(isinstance(m, BumperState) for m in msgs)
    # stamped in the child, on the clock of this process: inside the window this test saw, in order
    assert t0 - 1.0 < imu[0].t_host and imu[-1].t_host < t1
    assert all(b.t_host >= a.t_host for a, b in zip(imu, imu[1:]))
    counters = proc.counters()
    assert set(counters) == {"imu", "bumper", "wheels"}
    assert counters["imu"]["messages"] == len(imu)  # the final snapshot, after the last batch
    assert counters["wheels"]["messages"] >= len(wheels) > 0


def test_a_killed_child_leaves_its_devices_disconnected_on_the_sink():
    with devices() as tables:
        sink = MessageSink(maxsize=100_000)
        proc = DriverProcess(config_from_dict(tables), ["imu", "wheels"], sink)
        try:
            proc.start()
            time.sleep(1.0)
            os.kill(proc.pid, signal.SIGKILL)
            deadline = time.monotonic() + 10
            while proc.failure is None and time.monotonic() < deadline:
                time.sleep(0.05)
        finally:
            _stop_quietly(proc)
    assert proc.failure == "the drivers' process exited (code -9)"
    lost = [m for m in sink.drain() if isinstance(m, DeviceStatus) and m.state is LinkState.DISCONNECTED]
    assert sorted(m.device for m in lost) == ["imu", "wheels"] and all(m.detail == proc.failure for m in lost)


PARENT = """
import os, signal, sys, time
from drivers.base import MessageSink
from onboard.config.vehicle import config_from_dict
from onboard.run.driver_process import DriverProcess
proc = DriverProcess(config_from_dict({"imu": {"port": sys.argv[1]}, "gnss": {"enabled": False}}), ["imu"],
                     MessageSink())
proc.start()
print(proc.pid, flush=True)
time.sleep(0.5)
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_killed_parent_leaves_no_child_behind(reap):
    with PtyDevice() as imu, ImuEmulator(imu, rate_hz=50.0):
        parent = reap(subprocess.Popen([sys.executable, "-c", PARENT, imu.path], cwd=PROJECT_ROOT,
                                       env={**os.environ, "PYTHONPATH": str(PROJECT_ROOT)},
                                       stdout=subprocess.PIPE, text=True))
        assert parent.stdout is not None
        child = int(parent.stdout.readline())
        parent.wait(60)
        deadline = time.monotonic() + 10
        while _alive(child) and time.monotonic() < deadline:
            time.sleep(0.05)
    assert parent.returncode == -signal.SIGKILL and not _alive(child)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"  # a zombie has exited (its parent, gone, never reaped it)
    except FileNotFoundError:
        return False


def test_threads_keep_every_driver_here_and_a_process_keeps_the_camera_here(tmp_path):
    drivers = {"imu": object(), "camera": object()}
    here = RunDrivers.for_config(config_from_dict({}), drivers, MessageSink())
    assert here.process is None and list(here.here) == ["imu", "camera"] and here.order == ["imu", "camera"]
    cfg = config_from_dict({"imu": {"port": str(tmp_path / "no-tty")}, "gnss": {"enabled": False},
                            "runtime": {"drivers": "process"}})  # the child builds drivers; none is started
    split = RunDrivers.for_config(cfg, drivers, MessageSink())
    try:
        assert split.process is not None and split.process.names == ["imu"]
        assert list(split.here) == ["camera"] and split.order == ["imu", "camera"]
    finally:
        if split.process is not None:
            _stop_quietly(split.process)
    with pytest.raises(ValueError, match="runtime.drivers"):
        config_from_dict({"runtime": {"drivers": "forked"}})


def test_run_drives_the_loop_with_the_drivers_in_their_own_process(tmp_path, capsys):
    from onboard.cli import main

    frames = tmp_path / "frames"
    frames.mkdir()
    rng = np.random.default_rng(0)
    for i in range(16):
        cv2.imwrite(str(frames / f"{i:03d}.png"), rng.integers(0, 255, (480, 640, 3), dtype=np.uint8))
    with devices() as tables:
        config = tmp_path / "vehicle.toml"
        config.write_text(config_fragment(tables) + f"""
[camera]
source = "{frames}"
fps = 2.0
[output]
directory = "{tmp_path / 'out'}"
video = false
[runtime]
drivers = "process"
""")
        assert main(["run", "--config", str(config), "--duration", "5"]) == 0
    err = capsys.readouterr().err
    assert "drivers in their own process (pid " in err and "imu, bumper, wheels" in err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    drivers = summary["drivers"]
    assert list(drivers) == ["imu", "bumper", "wheels", "camera"]
    assert drivers["imu"]["messages"] > 200 and drivers["wheels"]["messages"] > 100
    assert drivers["camera"]["messages"] > 0
    assert summary["exit_code"] == 0 and summary["never_delivered"] == [] and summary["frames"] > 0
