"""The service parts: sd_notify over a real datagram socket, stop signals, checkpoints, the device
monitor's console events and health record, the counters table."""
from __future__ import annotations

import os
import signal
import time

import pytest

from drivers.messages import DeviceStatus, ImuSample, LinkState
from onboard.service.health import DeviceMonitor, counters_table, fmt_eta
from onboard.service.systemd import Checkpointer, StopSignals, Watchdog


def test_watchdog_speaks_sd_notify(monkeypatch, notify_socket):
    server = notify_socket
    server.settimeout(2.0)
    monkeypatch.setenv("WATCHDOG_USEC", "4000000")
    now = [0.0]
    dog = Watchdog(clock=lambda: now[0])
    assert dog.active and dog.interval_s == 1.0  # min(1 s, WatchdogSec / 2)
    dog.ready("run: running")
    assert server.recv(256) == b"READY=1\nSTATUS=run: running"
    dog.ping("t 1 s")
    assert server.recv(256) == b"WATCHDOG=1\nSTATUS=t 1 s"
    now[0] = 0.5
    dog.ping()  # within the interval: nothing sent
    now[0] = 1.1
    dog.ping()
    assert server.recv(256) == b"WATCHDOG=1"
    dog.stopping()
    assert server.recv(256) == b"STOPPING=1"


def test_watchdog_drops_notifications_when_the_socket_is_full(monkeypatch, notify_socket):
    """Nobody reads the socket: its queue fills, and every later notification returns at once,
    counted as dropped, instead of blocking the loop in ``sendall``."""
    monkeypatch.setenv("WATCHDOG_USEC", "1000000")
    dog = Watchdog(clock=lambda: 0.0)
    for _ in range(2000):  # far past any max_dgram_qlen
        dog.notify("WATCHDOG=1\nSTATUS=" + "x" * 200)
    assert dog.dropped > 0
    notify_socket.settimeout(1.0)
    assert notify_socket.recv(512).startswith(b"WATCHDOG=1")  # what fitted was delivered


def test_watchdog_with_a_notify_socket_that_is_gone(monkeypatch, tmp_path):
    monkeypatch.setenv("NOTIFY_SOCKET", str(tmp_path / "no-such-socket"))
    dog = Watchdog()
    assert not dog.active
    dog.ready()  # no error, nothing waited for


def test_watchdog_is_silent_off_systemd(monkeypatch):
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    dog = Watchdog()
    assert not dog.active
    dog.ready()
    dog.ping()  # no socket, no error


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_stop_signals_set_the_event_and_the_exit_code(sig):
    before = signal.getsignal(sig)
    said: list[str] = []
    with StopSignals(say=said.append) as stop:
        os.kill(os.getpid(), sig)
        assert stop.stopping.wait(2.0)
        assert stop.exit_code == 128 + sig
        assert said and signal.Signals(sig).name in said[0]
        with pytest.raises(SystemExit) as exc:  # a second signal stops at once
            os.kill(os.getpid(), sig)
            time.sleep(1.0)  # the handler runs in the main thread
        assert exc.value.code == 128 + sig
    assert signal.getsignal(sig) == before


def test_checkpointer_saves_every_period(tmp_path):
    now = [0.0]
    target = tmp_path / "model.safetensors"
    calls: list[float] = []

    def save(path):
        calls.append(now[0])
        if len(calls) == 1:
            raise ValueError("nothing learned yet")
        path.write_bytes(b"model")
        return path

    ck = Checkpointer(save, target, 10.0, clock=lambda: now[0])
    for t in (5.0, 10.0, 15.0, 20.0, 25.0, 31.0):
        now[0] = t
        ck.maybe()
    assert calls == [10.0, 20.0, 31.0] and ck.saved == 2 and target.read_bytes() == b"model"
    assert not Checkpointer(save, target, 0.0, clock=lambda: 1e9).maybe()  # 0: off


def _imu(t: float) -> ImuSample:
    return ImuSample(t_host=t, accel=(0.0, 0.0, -9.8), gyro=(0.0, 0.0, 0.0))


def test_monitor_prints_transitions_and_pause_reasons():
    said: list[str] = []
    now = [100.0]
    mon = DeviceMonitor(["imu", "bumper"], ["imu", "bumper"], require_fresh=["imu"], startup_timeout_s=2.0,
                        say=said.append, clock=lambda: now[0])
    mon.observe(_imu(100.1))
    mon.on_frame(100.2, False)
    mon.observe(DeviceStatus(t_host=101.0, device="imu", state=LinkState.STALE, detail="no valid message for 0.31 s"))
    mon.on_frame(101.1, True)
    mon.on_frame(101.4, True)
    mon.observe(DeviceStatus(t_host=102.5, device="imu", state=LinkState.OK))
    mon.on_frame(102.6, False)
    assert said == ["imu STALE: no valid message for 0.31 s",
                    "labelling PAUSED: imu stale: no valid message for 0.31 s",
                    "imu OK after 1.5 s",
                    "labelling resumed after 1.5 s (2 frames)"]
    now[0] = 101.0
    assert mon.check() == []  # within the start-up timeout
    now[0] = 102.5
    assert mon.check() == ["bumper"] and mon.check() == []  # reported once
    s = mon.summary()
    assert s["never_delivered"] == ["bumper"] and s["labelling_pauses"] == 1
    assert s["devices"]["imu"]["stale_events"] == 1


def test_health_record_has_rates_ages_and_cpu_per_frame():
    now = [0.0]
    mon = DeviceMonitor(["imu"], ["imu"], say=lambda s: None, clock=lambda: now[0])
    for i in range(50):
        mon.observe(_imu(i * 0.02))
    mon.on_frame(0.5, False)
    now[0] = 1.0
    h = mon.health(queue_depth=7)
    assert h["devices"]["imu"]["rate_hz"] == 50.0 and h["devices"]["imu"]["age_s"] == pytest.approx(0.02)
    assert h["frames"] == 1 and h["cpu_ms_per_frame"] is not None and h["queue_depth"] == 7
    now[0] = 2.0
    assert mon.health()["devices"]["imu"]["rate_hz"] == 0.0  # silent since


def test_counters_table_and_eta():
    table = counters_table({"imu": {"messages": 10, "drops": 0, "parse_errors": 2},
                            "wheels": {"messages": 5, "drops": 0, "ignored": 3}})
    lines = table.splitlines()
    assert lines[0] == "| driver | messages | parse_errors | ignored |"  # all-zero columns left out
    assert lines[2] == "| imu | 10 | 2 | 0 |" and lines[3] == "| wheels | 5 | 0 | 3 |"
    assert fmt_eta(12.3, 120) == "12/120 s ETA 108 s" and fmt_eta(12.3, None) == "12 s"
