"""Hardware in the loop across processes: ``python -m hil_mocks`` as separate processes, the real
drivers in this one; every device decodes and the faults injected over there are counted here."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from drivers.base import MessageSink
from drivers.messages import BumperState, DeviceStatus, GnssFix, ImuSample, LinkState, WheelSpeeds
from drivers.registry import make_driver
from hil_mocks.hil import config_fragment, parse_device_fault

ROOT = Path(__file__).resolve().parents[1]
_STARTED: list[subprocess.Popen[str]] = []  # by spawn() during the running test


@pytest.fixture(autouse=True)
def _reap_spawned(reap):
    """Whatever a test's outcome, the processes it spawned are killed and waited for."""
    yield
    while _STARTED:
        reap(_STARTED.pop())


def spawn(*args: str, ready_s: float = 60.0) -> tuple[subprocess.Popen[str], dict]:
    """Start ``python -m hil_mocks *args``; return the process and the endpoints of its ready line
    (killed when not ready within ``ready_s``)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "hil_mocks", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    _STARTED.append(proc)
    assert proc.stdout is not None
    watchdog = threading.Timer(ready_s, proc.kill)  # a process that never gets ready is killed
    watchdog.start()
    try:
        for line in proc.stdout:  # blocking reads: select() cannot see lines already buffered
            if line.startswith("ready "):
                return proc, json.loads(line[len("ready "):])
    finally:
        watchdog.cancel()
    proc.kill()
    raise AssertionError(f"hil_mocks {args} did not become ready: {proc.stderr.read() if proc.stderr else ''}")


def finish(proc: subprocess.Popen[str]) -> dict:
    """SIGTERM, then the ``done`` summary; the process must exit 0."""
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    (done,) = [line for line in out.splitlines() if line.startswith("done ")]
    return json.loads(done[len("done "):])


def test_emulators_in_other_processes_decode_and_their_faults_are_counted():
    serial_proc, serial_ends = spawn(
        "--devices",
        "imu,gnss,bumper",
        "--imu-rate",
        "100",
        "--gnss-rate",
        "5",
        "--fault",
        "imu:bad_checksum:2:1:20",
        "--fault",
        "gnss:truncate:2:1.5:5",
        "--fault",
        "bumper:bad_checksum:2:1:5",
    )
    can_proc, can_ends = spawn(
        "--devices", "wheels", "--can-rate", "50",
        "--fault", "wheels:bad_checksum:2:0:1:5", "--fault", "wheels:reset:3", "--fault", "wheels:counter_jump:4:0:1:3")
    sink = MessageSink(maxsize=100_000)
    can_cfg = dict(can_ends["wheels"], **{k: float(v) for k, v in can_ends["vehicle"].items()})
    drivers = {
        "imu": make_driver("vectornav", {"port": serial_ends["imu"]["port"]}, sink),
        "gnss": make_driver("nmea", {"port": serial_ends["gnss"]["port"]}, sink),
        "bumper": make_driver("bumper", {"port": serial_ends["bumper"]["port"], "emit_every_message": True}, sink),
        "wheels": make_driver("can_wheels", can_cfg, sink),
    }
    try:
        for d in drivers.values():
            d.probe()  # every device opens (the CAN bus crosses processes over loopback multicast)
            d.start()
        time.sleep(6.0)  # the faults fire 2 to 4 s after the emulators started
        serial_done, can_done = finish(serial_proc), finish(can_proc)
        time.sleep(0.3)
    finally:
        for d in drivers.values():
            d.stop()
        for p in (serial_proc, can_proc):
            if p.poll() is None:
                p.kill()
    msgs = sink.drain()
    kinds = {t: [m for m in msgs if isinstance(m, t)] for t in (ImuSample, GnssFix, BumperState, WheelSpeeds)}
    assert len(kinds[ImuSample]) > 300 and len(kinds[GnssFix]) > 15 and len(kinds[BumperState]) > 60
    assert len(kinds[WheelSpeeds]) > 150
    assert all(f.valid for f in kinds[GnssFix])
    s = {name: d.stats.snapshot() for name, d in drivers.items()}
    injected = {name: serial_done[name]["injected"] for name in ("imu", "gnss", "bumper")}
    assert injected["imu"]["bad_checksum"] >= 3 and s["imu"]["checksum_errors"] == injected["imu"]["bad_checksum"]
    assert injected["bumper"]["bad_checksum"] >= 3
    assert s["bumper"]["checksum_errors"] == injected["bumper"]["bad_checksum"]
    # a truncated sentence runs into the next one: the driver discards its start (a resync)
    assert (
        injected["gnss"]["truncate"] >= 3
        and s["gnss"]["resyncs"] + s["gnss"]["parse_errors"] >= injected["gnss"]["truncate"]
    )
    assert can_done["wheels"]["injected"] == {"bad_checksum": 1, "reset": 1, "counter_jump": 1}
    assert s["wheels"]["checksum_errors"] == 5
    assert s["wheels"]["clock_resets"] == 1
    assert s["wheels"]["seq_gaps"] >= 3
    resets = [m for m in msgs if isinstance(m, DeviceStatus) and m.state is LinkState.RESET]
    assert [m.device for m in resets] == ["wheels"]
    times = [m.t_device for m in kinds[WheelSpeeds]]
    assert all(b > a for a, b in zip(times, times[1:]))  # re-based across the reset, never wrapped
    assert times[-1] - times[0] < 10.0


def test_print_config_writes_a_fragment_onboard_can_read(tmp_path):
    import tomllib

    frag = tmp_path / "hil.toml"
    proc, ends = spawn("--devices", "imu,wheels", "--duration", "30", "--print-config", str(frag))
    try:
        cfg = tomllib.loads(frag.read_text())
    finally:
        finish(proc)
    assert cfg["imu"]["port"] == ends["imu"]["port"] and cfg["imu"]["protocol"] == "vectornav"
    assert cfg["wheels"]["interface"] == "udp_multicast"
    assert cfg["wheels"]["bus_kwargs"]["port"] == ends["wheels"]["bus_kwargs"]["port"]
    assert "gnss" not in cfg
    assert json.loads(config_fragment(ends, "json")) == ends
    from onboard.config.vehicle import load_config

    loaded = load_config(frag)  # the fragment is a configuration onboard loads as it is
    assert loaded.imu.port == ends["imu"]["port"] and loaded.wheels.interface == "udp_multicast"
    assert loaded.sim.imu_rate_hz == ends["sim"]["imu_rate_hz"]
    assert loaded.wheels.bus_kwargs == ends["wheels"]["bus_kwargs"]


@pytest.mark.timeout(480)  # two processes' start-up (imports, the world's textures) on a loaded machine
def test_print_config_is_a_configuration_onboard_runs_as_it_is(tmp_path):
    frag, dev = tmp_path / "hil.toml", tmp_path / "dev"
    # every device, the camera included (its frames rendered ahead: the first 2 s of the route)
    proc, ends = spawn("--duration", "600", "--camera-s", "2", "--link-dir", str(dev), "--print-config", str(frag),
                       ready_s=150.0)
    try:
        run = subprocess.Popen([sys.executable, "-m", "onboard", "run", "--config", str(frag), "--duration", "4",
                                "--out", str(tmp_path / "out"), "--no-video"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        try:
            _, err = run.communicate(timeout=150)
        except subprocess.TimeoutExpired:  # a loop that cannot keep up on a loaded machine: SIGTERM finishes it
            run.send_signal(signal.SIGTERM)
            _, err = run.communicate(timeout=120)
    finally:
        finish(proc)
    assert run.returncode in (0, 128 + signal.SIGTERM), err[-3000:]  # it ran (a missing device is exit 4)
    assert ends["camera"] == {"source": str(dev / "camera"), "fps": 4.0, "loop": True}
    assert len(list((dev / "camera").glob("frame_*.jpg"))) == 8
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert set(summary["drivers"]) == {"imu", "gnss", "bumper", "wheels", "camera"}
    assert all(d["messages"] > 0 for d in summary["drivers"].values()), summary["drivers"]
    assert summary["frames"] > 0 and not summary.get("never_delivered")


def test_help_lists_every_fault_kind():
    from hil_mocks.faults import FaultKind

    out = subprocess.run([sys.executable, "-m", "hil_mocks", "--help"], capture_output=True, text=True, cwd=ROOT,
                         timeout=60).stdout
    listed = {ln.split()[0] for ln in out.split("fault kinds", 1)[1].splitlines()[2:] if ln.strip()}
    assert listed == {k.value for k in FaultKind}


def test_duration_ends_the_process_cleanly():
    proc, _ = spawn("--devices", "bumper", "--duration", "1")
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0 and "done " in out and "Traceback" not in err


@pytest.mark.parametrize(("args", "message"), [
    (["--devices", "imu,lidar"], "devices must be a non-empty subset"),
    (["--fault", "imu:reset:1"], "reset is a fault of the wheel-encoder ECU"),
    (["--fault", "camera:vanish:1:1"], "device must be one of"),
    (["--fault", "imu:melt:1"], "unknown fault kind 'melt'"),
])
def test_bad_options_give_one_line_and_exit_2(args, message):
    out = subprocess.run([sys.executable, "-m", "hil_mocks", *args], capture_output=True, text=True, cwd=ROOT,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=60)
    assert out.returncode == 2 and message in out.stderr and "Traceback" not in out.stderr


def test_device_fault_specs():
    device, fault = parse_device_fault("wheels:garbage:1.5:2:10:20")
    assert (
        device == "wheels"
        and fault.start_s == 1.5
        and fault.duration_s == 2
        and fault.every == 10
        and fault.count == 20
    )


def test_witmotion_imu_from_another_process():
    proc, ends = spawn("--devices", "imu", "--imu-protocol", "witmotion", "--imu-rate", "50")
    drv = make_driver("witmotion", {"port": ends["imu"]["port"], "baudrate": 115200})
    try:
        with drv:
            deadline = time.monotonic() + 10
            while drv.stats.messages < 40 and time.monotonic() < deadline:
                time.sleep(0.05)
    finally:
        finish(proc)
    samples = [m for m in drv.sink.drain() if isinstance(m, ImuSample)]
    assert len(samples) >= 40 and drv.stats.checksum_errors == 0
    # at rest or driving on flat ground: gravity on +z in the WitMotion's z-up axes
    assert all(abs(s.accel[2] - 9.8) < 0.5 for s in samples)


def test_encoder_ecu_command_line_crosses_processes():
    from hil_mocks.hil import free_udp_port

    port = free_udp_port()
    drv = make_driver("can_wheels", {"interface": "udp_multicast", "channel": "239.74.163.2",
                                     "bus_kwargs": {"port": port}, "stale_timeout_s": 1.0})
    with drv:
        assert drv.connected.wait(5.0)
        out = subprocess.run([sys.executable, "-m", "hil_mocks.encoder_ecu", "--port", str(port), "--speed", "1.0",
                              "--duration", "2", "--fault", "reset:1"], capture_output=True, text=True, cwd=ROOT,
                             env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=60)
        time.sleep(0.2)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == "ready udp_multicast:239.74.163.2"
    done = json.loads(lines[-1][len("done "):])
    assert done["injected"] == {"reset": 1}
    s = drv.stats.snapshot()
    assert s["frames"] >= done["frames"] - 5 and s["clock_resets"] == 1
    speeds = [m for m in drv.sink.drain() if isinstance(m, WheelSpeeds)]
    assert speeds and all(v == pytest.approx(1.0, abs=0.05) for m in speeds[5:] for v in m.wheel_mps)


@pytest.mark.parametrize("reader", ["reading", "closed", "never opened"])
def test_the_emulators_exit_on_sigterm_whatever_their_port_reader_does(reader):
    proc, ends = spawn("--devices", "imu", "--imu-protocol", "witmotion", "--imu-rate", "200")
    if reader != "never opened":
        drv = make_driver("witmotion", {"port": ends["imu"]["port"], "baudrate": 115200})
        drv.start()
        deadline = time.monotonic() + 10
        while drv.stats.messages < 20 and time.monotonic() < deadline:
            time.sleep(0.05)
        if reader == "closed":
            drv.stop()
    else:
        time.sleep(0.5)  # it writes to a pty nobody opened
    try:
        assert finish(proc)["imu"]["lines"] > 0  # exit 0 with its summary, within the 30 s finish() allows
    finally:
        if reader == "reading":
            drv.stop()


SIGNAL_STORM = """
import signal, time
from hil_mocks.stop_flag import StopFlag
flag, fired = StopFlag(), [0]
def handler(*_):
    fired[0] += 1
    flag.set()
    flag.clear()
signal.signal(signal.SIGALRM, handler)
signal.setitimer(signal.ITIMER_REAL, 0.0002, 0.0002)
t0 = time.monotonic()
while time.monotonic() - t0 < 1.0:
    flag.wait(0.0003)
signal.setitimer(signal.ITIMER_REAL, 0)
print("fired", fired[0])
"""


def test_a_stop_flag_set_by_a_signal_storm_never_blocks_the_thread_it_interrupts():
    """Thousands of handlers set the flag while the main thread waits on it (a ``threading.Event``
    here breaks: its handler waits for the lock the interrupted ``wait`` holds)."""
    out = subprocess.run([sys.executable, "-c", SIGNAL_STORM], capture_output=True, text=True, cwd=ROOT,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=30)
    assert out.returncode == 0, out.stderr[-2000:]
    assert int(out.stdout.split()[-1]) > 100


STUCK_AFTER_SIGTERM = """
import os, signal, time
from hil_mocks.stop_flag import StopFlag, stop_on_signals
stop_on_signals(StopFlag(), grace_s=0.5)
print("ready", flush=True)
while True:  # a process that never looks at its flag (a cleanup that blocks)
    time.sleep(1)
"""


@pytest.mark.parametrize("signals", [1, 2])
def test_an_emulator_that_cannot_finish_exits_after_its_grace_or_at_a_second_signal(signals):
    proc = subprocess.Popen([sys.executable, "-c", STUCK_AFTER_SIGTERM], stdout=subprocess.PIPE, text=True,
                            cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    _STARTED.append(proc)
    assert proc.stdout.readline().startswith("ready")
    t0 = time.monotonic()
    for _ in range(signals):
        proc.send_signal(signal.SIGTERM)
        time.sleep(0.05)
    assert proc.wait(10) == 128 + signal.SIGTERM
    assert time.monotonic() - t0 < (0.45 if signals == 2 else 5.0)
