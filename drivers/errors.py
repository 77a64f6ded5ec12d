"""Why a device cannot open, and what to do about it: :class:`DeviceOpenError`.

Every driver's :meth:`~drivers.base.Driver.probe` opens its device once and raises
:class:`DeviceOpenError` on failure, with the device's name, the reason and the fix in one line,
e.g.::

    wheels: cannot open socketcan:vcan0: the kernel has no CAN support loaded (OSError 97:
    Address family not supported by protocol); fix: sudo modprobe vcan; sudo ip link add dev vcan0
    type vcan; sudo ip link set up vcan0

The reader threads use the same diagnosis for the ``DISCONNECTED`` status they emit while they
keep retrying, so a device that disappears mid-run is reported the same way.
"""
from __future__ import annotations

import errno
import os
from pathlib import Path

__all__ = ["DeviceOpenError", "can_open_error", "serial_by_id_entries", "serial_open_error"]

#: Where udev publishes stable names of USB serial adapters.
SERIAL_BY_ID = Path("/dev/serial/by-id")

#: python-can interfaces whose optional Python package is not a python-can dependency.
CAN_INTERFACE_PACKAGES = {"udp_multicast": "msgpack", "pcan": "uptime", "gs_usb": "gs_usb pyusb",
                          "serial": "pyserial", "seeedstudio": "pyserial", "slcan": "pyserial",
                          "cantact": "cantact", "canalystii": "canalystii", "etas": "python-can[etas]"}


class DeviceOpenError(Exception):
    """A device that cannot be opened: ``device`` (the driver's name), ``target`` (port or bus),
    ``reason`` (what went wrong) and ``fix`` (what to do). ``str()`` is one line naming all four."""

    def __init__(self, device: str, target: str, reason: str, fix: str) -> None:
        self.device, self.target, self.reason, self.fix = device, target, reason, fix
        super().__init__(f"{device}: cannot open {target}: {reason}; fix: {fix}")


def _errno_of(exc: BaseException) -> int | None:
    for e in (exc, exc.__cause__, exc.__context__):
        if isinstance(e, OSError) and e.errno is not None:
            return e.errno
        num = getattr(e, "errno", None)
        if isinstance(num, int):
            return num
    return None


def serial_by_id_entries() -> list[str]:
    """The names under ``/dev/serial/by-id`` (empty when the folder is absent)."""
    try:
        return sorted(p.name for p in SERIAL_BY_ID.iterdir())
    except OSError:
        return []


def serial_open_error(device: str, port: str, exc: BaseException) -> DeviceOpenError:
    """Diagnose pyserial's failure to open ``port`` (``SerialException``/``OSError``/``ValueError``)."""
    num = _errno_of(exc)
    text = str(exc)
    if num in (errno.EAGAIN, errno.EWOULDBLOCK) or "exclusively lock" in text:
        return DeviceOpenError(device, port, "the port is in use by another process (opened exclusively)",
                               f"stop the other reader (see: fuser -v {port})")
    if num == errno.ENOENT or (not port.startswith(("socket://", "rfc2217://", "loop://", "spy://"))
                               and "://" not in port and not os.path.exists(port)):
        entries = serial_by_id_entries()
        seen = (f"{SERIAL_BY_ID} has: {', '.join(str(SERIAL_BY_ID / e) for e in entries)}" if entries
                else f"{SERIAL_BY_ID} is empty or absent: no USB serial adapter is plugged in")
        return DeviceOpenError(device, port, "no such device", f"plug the device in or set its port; {seen}")
    if num in (errno.EACCES, errno.EPERM):
        return DeviceOpenError(device, port, "permission denied",
                               "add the user to the dialout group (sudo usermod -aG dialout $USER, then log in "
                               "again) or install a udev rule giving the device a group you are in")
    if isinstance(exc, ValueError):
        return DeviceOpenError(device, port, f"invalid serial settings ({exc})", "check the port's baudrate")
    return DeviceOpenError(device, port, text or type(exc).__name__, "check the cable, the port and the baudrate")


def can_open_error(device: str, interface: str, channel: object, exc: BaseException) -> DeviceOpenError:
    """Diagnose python-can's failure to open ``interface``:``channel``."""
    target = f"{interface}:{channel}"
    text = str(exc)
    missing = getattr(exc, "name", None) if isinstance(exc, ImportError) else None
    if missing is None and "not installed" in text:
        missing = text.split()[0]
    if missing or isinstance(exc, ImportError):
        package = CAN_INTERFACE_PACKAGES.get(interface, missing or "?")
        return DeviceOpenError(device, target, f"the Python package {missing or package} is missing ({text})",
                               f"pip install {package}")
    num = _errno_of(exc)
    if interface == "socketcan":
        ch = str(channel)
        if num == errno.EAFNOSUPPORT:
            fix = (f"sudo modprobe vcan; sudo ip link add dev {ch} type vcan; sudo ip link set up {ch}"
                   if ch.startswith("vcan") else f"sudo modprobe can can_raw, then bring {ch} up")
            return DeviceOpenError(device, target, f"the kernel has no CAN support loaded (OSError {num}: "
                                   f"{os.strerror(num)})", fix)
        if num == errno.ENODEV:
            fix = (f"sudo modprobe vcan; sudo ip link add dev {ch} type vcan; sudo ip link set up {ch}"
                   if ch.startswith("vcan") else
                   f"plug the adapter in, then sudo ip link set {ch} up type can bitrate 500000 (see: ip link show)")
            return DeviceOpenError(device, target, f"no CAN interface named {ch}", fix)
        if num == errno.ENETDOWN:
            return DeviceOpenError(device, target, f"{ch} is down", f"sudo ip link set {ch} up type can bitrate 500000")
    if num in (errno.EACCES, errno.EPERM):
        return DeviceOpenError(device, target, "permission denied", "run with the rights the interface needs")
    return DeviceOpenError(device, target, text or type(exc).__name__,
                           "check the interface name, the channel and that the adapter is connected")
