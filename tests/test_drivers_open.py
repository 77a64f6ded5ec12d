"""Opening devices: exclusive serial ports, and DeviceOpenError naming the device, reason and fix."""
from __future__ import annotations

import subprocess
import sys
import time

import can
import pytest
import serial

from drivers import errors
from drivers.base import MessageSink
from drivers.can_wheels import CanWheelsConfig, CanWheelsDriver
from drivers.errors import DeviceOpenError, can_open_error, serial_open_error
from drivers.messages import DeviceStatus, LinkState
from drivers.vectornav import VectorNavConfig, VectorNavDriver
from hil_mocks.pty_device import PtyDevice


def test_a_serial_port_in_use_is_refused_with_a_clear_error():
    with PtyDevice() as dev:
        first = serial.serial_for_url(dev.path, 115200, exclusive=True)
        try:
            drv = VectorNavDriver(VectorNavConfig(port=dev.path))
            with pytest.raises(DeviceOpenError) as info:
                drv.probe()
        finally:
            first.close()
        e = info.value
        assert e.device == "imu" and "in use" in e.reason and "fuser" in e.fix
        assert str(e).startswith(f"imu: cannot open {dev.path}: ")
        drv.probe()  # free again


def test_the_driver_holds_its_port_exclusively():
    with PtyDevice() as dev:
        drv = VectorNavDriver(VectorNavConfig(port=dev.path, read_timeout_s=0.01)).start()
        try:
            assert drv.connected.wait(5.0)
            with pytest.raises(serial.SerialException, match="exclusively"):
                serial.serial_for_url(dev.path, 115200, exclusive=True)
        finally:
            drv.stop()


def test_a_missing_serial_port_lists_the_by_id_entries(tmp_path, monkeypatch):
    by_id = tmp_path / "by-id"
    by_id.mkdir()
    (by_id / "usb-VectorNav_VN-100_0123-if00-port0").touch()
    monkeypatch.setattr(errors, "SERIAL_BY_ID", by_id)
    drv = VectorNavDriver(VectorNavConfig(port=str(tmp_path / "ttyUSB7")))
    with pytest.raises(DeviceOpenError) as info:
        drv.probe()
    assert info.value.reason == "no such device"
    assert "usb-VectorNav_VN-100_0123-if00-port0" in info.value.fix
    monkeypatch.setattr(errors, "SERIAL_BY_ID", tmp_path / "absent")
    with pytest.raises(DeviceOpenError, match="no USB serial adapter is plugged in"):
        drv.probe()


def test_a_missing_port_mid_run_is_reported_with_the_diagnosis_and_retried(tmp_path):
    sink = MessageSink(maxsize=100)
    port = tmp_path / "tty"
    drv = VectorNavDriver(VectorNavConfig(port=str(port), read_timeout_s=0.01, reconnect_initial_s=0.01,
                                          reconnect_max_s=0.02), sink=sink).start()
    try:
        deadline = time.monotonic() + 5.0
        while "imu" not in sink.status and time.monotonic() < deadline:  # the first attempt failed
            time.sleep(0.01)
        with PtyDevice(port):
            assert drv.connected.wait(5.0)  # it kept retrying and opened once the device appeared
    finally:
        drv.stop()
    states = [m for m in sink.drain() if isinstance(m, DeviceStatus)]
    assert states[0].state is LinkState.DISCONNECTED and "no such device" in states[0].detail
    assert any(s.state is LinkState.RECONNECTED for s in states)


def test_permission_denied_names_the_dialout_group():
    e = serial_open_error(
        "gnss", "/dev/ttyS0", serial.SerialException(13, "could not open port: [Errno 13] Permission denied")
    )
    assert e.reason == "permission denied" and "dialout" in e.fix


def test_socketcan_without_the_kernel_module_says_modprobe_vcan():
    e = can_open_error("wheels", "socketcan", "vcan0", OSError(97, "Address family not supported by protocol"))
    assert "kernel" in e.reason
    assert e.fix == "sudo modprobe vcan; sudo ip link add dev vcan0 type vcan; sudo ip link set up vcan0"
    e = can_open_error("wheels", "socketcan", "can0", OSError(19, "No such device"))
    assert "can0" in e.reason and "ip link set can0 up type can bitrate" in e.fix


def test_socketcan_here_is_diagnosed_through_the_driver():
    drv = CanWheelsDriver(CanWheelsConfig(interface="socketcan", channel="vcan0"))
    try:
        bus = can.Bus(interface="socketcan", channel="vcan0")
    except OSError:
        with pytest.raises(DeviceOpenError) as info:
            drv.probe()
        assert info.value.device == "wheels" and info.value.target == "socketcan:vcan0" and "modprobe" in info.value.fix
    else:  # a host with vcan0 up: the probe opens it
        bus.shutdown()
        drv.probe()


def test_udp_multicast_without_msgpack_names_the_package():
    # msgpack is a dependency: hide it in a child interpreter to see what a host without it gets
    code = (
        "import sys; sys.modules['msgpack'] = None\n"
        "from drivers.can_wheels import CanWheelsConfig, CanWheelsDriver\n"
        "from drivers.errors import DeviceOpenError\n"
        "d = CanWheelsDriver(CanWheelsConfig(interface='udp_multicast', channel='239.74.163.2'))\n"
        "try:\n    d.probe()\nexcept DeviceOpenError as e:\n    print(e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    line = out.stdout.strip()
    assert line.startswith("wheels: cannot open udp_multicast:239.74.163.2: ") and line.endswith(
        "fix: pip install msgpack"
    )
