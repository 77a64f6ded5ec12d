"""Start-up checks: every device is opened once before the run, and a failure says why and what to do.

:func:`check_devices` opens each driver's port, bus or camera the way its reader thread will
and closes it again. A device that cannot open becomes a :class:`DeviceProblem` naming the
device, where it was looked for, the reason and the fix (the missing package, the missing kernel
module, the wrong path with the serial devices that do exist). :func:`silence_hint` is the fix
for a device that opened but never delivered.

The reason and the fix come from the drivers' :class:`~drivers.errors.DeviceOpenError` (serial
ports and CAN buses); a camera's ``CameraError`` gives the reason, the fix is to check
``camera.source``.
"""
from __future__ import annotations

from dataclasses import dataclass

from onboard.config.vehicle import Config
from onboard.core.wiring import DeviceTarget

__all__ = ["DeviceProblem", "check_devices", "explain", "silence_hint"]


@dataclass(frozen=True)
class DeviceProblem:
    device: str
    where: str
    reason: str
    fix: str

    def line(self) -> str:
        return f"{self.device} ({self.where}) cannot open: {self.reason}. Fix: {self.fix}"


def explain(target: DeviceTarget, exc: BaseException, config: Config) -> DeviceProblem:
    """The reason and fix for ``exc``, raised when ``target`` was opened: a driver's
    ``DeviceOpenError`` says both (the missing package, kernel module or path); the fix then
    also names the configuration key that points at the device."""
    reason, fix = getattr(exc, "reason", None), getattr(exc, "fix", None)
    if not (reason and fix):
        reason = str(exc) or type(exc).__name__
        fix = ("check camera.source (a device index: ls /dev/video*; a video file; a folder of images)"
               if target.kind == "camera" else "check the device and its cable")
    if target.key not in fix:
        fix = f"{fix} ({target.key} in the configuration)"
    return DeviceProblem(target.device, target.where, str(reason).rstrip("."), str(fix))


def _probe(driver) -> None:
    """Open ``driver``'s device as its reader thread does, and close it (``Driver.probe``; a camera
    opens its frame source)."""
    from drivers.camera import CameraDriver

    if isinstance(driver, CameraDriver):
        driver.source.open()
        driver.source.close()
    else:
        driver.probe()


def check_devices(drivers: dict, targets: dict[str, DeviceTarget], config: Config) -> dict[str, DeviceProblem]:
    """Open every driver's device once; the ones that failed, by device name."""
    problems: dict[str, DeviceProblem] = {}
    for name, driver in drivers.items():
        try:
            _probe(driver)
        except Exception as exc:
            problems[name] = explain(targets[name], exc, config)
    return problems


def silence_hint(target: DeviceTarget, config: Config) -> str:
    """What to check when ``target`` opened but never delivered a valid message."""
    if target.kind == "can":
        return (f"check the bitrate, the termination and that the ECU is powered; `candump {config.wheels.channel}` "
                "shows the traffic; wheels.dbc must describe its frames")
    if target.kind == "camera":
        return "check camera.source delivers frames (v4l2-ctl --list-formats-ext; a folder of images)"
    section = getattr(config, target.device, None)
    baud = getattr(section, "baudrate", None)
    return (f"check {target.device}.baudrate ({baud}), the cable, and that the device sends its sentences "
            "(e.g. cat the port)")
