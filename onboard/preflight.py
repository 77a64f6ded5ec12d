"""Start-up checks: every device is opened once before the run, and a failure says why and what to do.

:func:`check_devices` opens each driver's port, bus or camera the way its reader thread will
and closes it again. A device that cannot open becomes a :class:`DeviceProblem` naming the
device, where it was looked for, the reason and the fix (the missing package, the missing kernel
module, the wrong path with the serial devices that do exist). :func:`silence_hint` is the fix
for a device that opened but never delivered.

An exception that already carries ``reason`` and ``fix`` (a driver's own open error) is used as
it is; otherwise the reason is read from the exception python-can, pyserial or OpenCV raised.
"""
from __future__ import annotations

import errno
import glob
from dataclasses import dataclass

from onboard.config import Config
from onboard.wiring import DeviceTarget

__all__ = ["DeviceProblem", "check_devices", "explain", "silence_hint"]


@dataclass(frozen=True)
class DeviceProblem:
    device: str
    where: str
    reason: str
    fix: str

    def line(self) -> str:
        return f"{self.device} ({self.where}) cannot open: {self.reason}. Fix: {self.fix}"


def _serial_devices() -> str:
    found = sorted(glob.glob("/dev/serial/by-id/*")) or sorted(glob.glob("/dev/ttyUSB*") + glob.glob("/dev/ttyACM*"))
    return ", ".join(found) if found else "none found"


def _errno(exc: BaseException) -> int | None:
    for e in (exc, exc.__cause__, exc.__context__):
        if isinstance(e, OSError) and isinstance(e.errno, int):
            return e.errno
    text = str(exc)
    for code in (errno.ENOENT, errno.EACCES, errno.EBUSY, errno.ENOTTY, errno.EAFNOSUPPORT, errno.ENODEV,
                 errno.ENETDOWN):
        if f"[Errno {code}]" in text or f"({code}," in text:
            return code
    return None


def _serial(t: DeviceTarget, exc: BaseException) -> tuple[str, str]:
    code = _errno(exc)
    if code == errno.ENOENT:
        return ("no such device", f"plug it in or set {t.key} to its path (serial devices here: {_serial_devices()}; "
                                  "deploy/99-inbc-serial.rules gives stable names)")
    if code == errno.EACCES:
        return ("permission denied", "add the user to the dialout group (sudo usermod -aG dialout USER, "
                                     "then log in again) or install deploy/99-inbc-serial.rules")
    if code == errno.EBUSY or "in use" in str(exc).lower() or "exclusive" in str(exc).lower():
        return ("the port is in use by another program", f"stop the other reader (fuser -v {t.where})")
    if code == errno.ENOTTY:
        return ("not a serial port", f"set {t.key} to a tty device (serial devices here: {_serial_devices()})")
    return (str(exc), f"check {t.key}")


def _can(t: DeviceTarget, exc: BaseException, config: Config) -> tuple[str, str]:
    text = str(exc)
    iface, channel = config.can.interface, config.can.channel
    if "msgpack" in text:
        return (f"python-can's {iface} interface needs the msgpack package", "pip install msgpack")
    if isinstance(exc, ImportError):
        return (f"a package of python-can's {iface} interface is missing ({text})", "pip install the named package")
    code = _errno(exc)
    vcan = f"sudo modprobe vcan; sudo ip link add dev {channel} type vcan; sudo ip link set up {channel}"
    if code == errno.EAFNOSUPPORT:
        return ("the kernel has no SocketCAN loaded (address family not supported)",
                f"sudo modprobe can_raw (a virtual bus: {vcan})")
    if code == errno.ENODEV:
        return (f"no CAN interface named {channel}",
                f"sudo ip link set {channel} up type can bitrate 500000 (a virtual bus: {vcan}); ip link lists them")
    if code == errno.ENETDOWN:
        return (f"CAN interface {channel} is down", f"sudo ip link set {channel} up type can bitrate 500000")
    if "library" in text.lower() and "not found" in text.lower():
        return (f"the vendor library of python-can's {iface} interface is not installed ({text})",
                "install the adapter vendor's driver and library")
    return (text, "check can.interface and can.channel")


def explain(target: DeviceTarget, exc: BaseException, config: Config) -> DeviceProblem:
    """The reason and fix for ``exc``, raised when ``target`` was opened."""
    reason, fix = getattr(exc, "reason", None), getattr(exc, "fix", None)
    if not (reason and fix):
        if target.kind == "serial":
            reason, fix = _serial(target, exc)
        elif target.kind == "can":
            reason, fix = _can(target, exc, config)
        else:
            reason, fix = str(exc), "check camera.source (a device index, ls /dev/video*; a video file; a folder of images)"
    return DeviceProblem(target.device, target.where, str(reason).rstrip("."), str(fix))


def _probe(driver) -> None:
    """Open ``driver``'s device as its reader thread does, and close it (``Driver.probe`` where the
    drivers have it; a camera opens its frame source)."""
    from drivers.camera import CameraDriver
    from drivers.can_wheels import CanWheelsDriver
    from drivers.serial_port import SerialDriver

    if isinstance(driver, CameraDriver):
        driver.source.open()
        driver.source.close()
    elif callable(getattr(driver, "probe", None)):
        driver.probe()
    elif isinstance(driver, SerialDriver):
        driver._open().close()
    elif isinstance(driver, CanWheelsDriver):
        driver._bus_factory().shutdown()


def check_devices(drivers: dict, targets: dict[str, DeviceTarget], config: Config) -> dict[str, DeviceProblem]:
    """Open every driver's device once; the ones that failed, by device name."""
    problems: dict[str, DeviceProblem] = {}
    for name, driver in drivers.items():
        try:
            _probe(driver)
        except Exception as exc:  # noqa: BLE001 - every open failure is reported, none is fatal here
            problems[name] = explain(targets[name], exc, config)
    return problems


def silence_hint(target: DeviceTarget, config: Config) -> str:
    """What to check when ``target`` opened but never delivered a valid message."""
    if target.kind == "can":
        return (f"check the bitrate, the termination and that the ECU is powered; `candump {config.can.channel}` "
                "shows the traffic; can.dbc must describe its frames")
    if target.kind == "camera":
        return "check camera.source delivers frames (v4l2-ctl --list-formats-ext; a folder of images)"
    baud = {"imu": config.imu.baudrate, "bumper": config.bumper.baudrate, "gnss": config.gnss.baudrate}.get(target.device)
    return (f"check {target.device}.baudrate ({baud}), the cable, and that the device sends its sentences "
            "(e.g. cat the port)")
