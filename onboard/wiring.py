"""One wiring: the drivers and the pipeline built from a configuration, for every vehicle.

The real vehicle (``python -m onboard run``) and the simulated one (``python -m onboard sim``)
are wired by the same functions: :func:`build_drivers` turns the ``[imu]``, ``[bumper]``,
``[gnss]``, ``[can]`` and ``[camera]`` sections into started-later driver objects that all
deliver into one sink, :func:`camera_model` reads the camera's calibration files and
:func:`build_pipeline` makes the pipeline (optionally resumed from a model file). The simulated
vehicle only differs in its configuration: its ports are the emulators' pseudo-terminals, its
bus python-can's ``virtual`` one, and its camera frames come from the renderer instead of a
:class:`~drivers.camera.CameraDriver` (``camera=None``).

This module imports nothing from the simulator (``onboard.sim``, ``hil_mocks``): the vehicle
path stays free of the renderer and the terrain world (``tests/test_onboard_wiring.py`` checks
it in a fresh interpreter).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drivers.base import Driver, MessageSink
from onboard.config import Config
from perception.geometry import CameraModel

__all__ = ["DeviceTarget", "build_camera_driver", "build_drivers", "build_pipeline", "camera_model",
           "device_targets", "required_devices"]


@dataclass(frozen=True)
class DeviceTarget:
    """What a device's driver opens: ``kind`` is ``"serial"``, ``"can"`` or ``"camera"``;
    ``where`` the port, ``interface:channel`` or camera source; ``key`` the configuration key
    that sets it (named in console messages)."""

    device: str
    kind: str
    where: str
    key: str


def camera_model(config: Config) -> CameraModel:
    """The camera of ``[camera]``: its ``camera_info`` and ``extrinsics`` files, or the
    simulated camera's calibration (``calibration/defaults``) where a key is empty."""
    from calibration import default_camera_info, default_extrinsics

    c = config.camera
    return CameraModel.from_files(c.camera_info or default_camera_info(), c.extrinsics or default_extrinsics())


def required_devices(config: Config) -> tuple[str, ...]:
    """Devices a run cannot do without: those labelling waits for (``perception.require_fresh``)
    and, on a real vehicle, the camera. GNSS is optional."""
    return tuple(dict.fromkeys((*config.perception.require_fresh, "camera")))


def device_targets(config: Config, *, camera: bool = True) -> dict[str, DeviceTarget]:
    """What each configured device opens, by device name (the drivers' names)."""
    c = config
    out = {
        "imu": DeviceTarget("imu", "serial", c.imu.port, "imu.port"),
        "bumper": DeviceTarget("bumper", "serial", c.bumper.port, "bumper.port"),
        "wheels": DeviceTarget("wheels", "can", f"{c.can.interface}:{c.can.channel}", "can.interface/can.channel"),
    }
    if c.gnss.enabled:
        out["gnss"] = DeviceTarget("gnss", "serial", c.gnss.port, "gnss.port")
    if camera:
        out["camera"] = DeviceTarget("camera", "camera", c.camera.source, "camera.source")
    return out


def build_drivers(config: Config, sink: MessageSink, *, camera: CameraModel | None = None) -> dict[str, Driver]:
    """The configured drivers by device name, not started, all delivering into ``sink``.

    ``imu`` (VectorNav VN-100), ``bumper``, ``wheels`` (CAN), ``gnss`` when ``gnss.enabled``,
    and ``camera`` when a ``camera`` model is given (its size is requested from a V4L2 device).
    """
    from drivers.bumper import BumperConfig, BumperDriver
    from drivers.can_wheels import CanWheelsConfig, CanWheelsDriver
    from drivers.gnss import GnssConfig, GnssDriver
    from drivers.vectornav import VectorNavConfig, VectorNavDriver

    c = config
    can_kw: dict[str, Any] = {"channel": c.can.channel, "interface": c.can.interface, "name": "wheels",
                              "ticks_per_rev": float(c.vehicle.ticks_per_rev),
                              "wheel_radius_m": c.vehicle.wheel_radius_m, "stale_timeout_s": c.can.stale_timeout_s}
    if c.can.dbc:
        can_kw["dbc"] = c.can.dbc
    drivers: dict[str, Driver] = {
        "imu": VectorNavDriver(VectorNavConfig(port=c.imu.port, baudrate=c.imu.baudrate,
                                               stale_timeout_s=c.imu.stale_timeout_s), sink=sink),
        "bumper": BumperDriver(BumperConfig(port=c.bumper.port, baudrate=c.bumper.baudrate,
                                            stale_timeout_s=c.bumper.stale_timeout_s, emit_every_message=True),
                               sink=sink),
        "wheels": CanWheelsDriver(CanWheelsConfig(**can_kw), sink=sink),
    }
    if c.gnss.enabled:
        drivers["gnss"] = GnssDriver(GnssConfig(port=c.gnss.port, baudrate=c.gnss.baudrate), sink=sink)
    if camera is not None:
        drivers["camera"] = build_camera_driver(config, sink, camera)
    return drivers


def build_camera_driver(config: Config, sink: MessageSink, camera: CameraModel) -> Driver:
    """``camera.source``: a digit is a V4L2 device index, a folder a folder of images, anything
    else a video file, URL or GStreamer pipeline."""
    from drivers.camera import CameraDriver, ImageFolderSource, VideoCaptureSource

    c = config.camera
    src = c.source
    if src.isdigit():
        source = VideoCaptureSource(int(src), width=camera.width, height=camera.height, fps=c.fps)
    elif Path(src).is_dir():
        source = ImageFolderSource(src, fps=c.fps)
    else:
        source = VideoCaptureSource(src, fps=c.fps)
    return CameraDriver(source, sink=sink)


def build_pipeline(config: Config, camera: CameraModel, model: str | Path | None = None):
    """The pipeline for ``config`` and ``camera``, resumed from ``model`` when given."""
    from onboard.pipeline import Pipeline

    pipeline = Pipeline(config, camera)
    if model:
        pipeline.load_model(model)
    return pipeline
