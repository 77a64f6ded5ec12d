"""The device drivers a configuration names, built from its sections (not started).

One entry per configured device: ``imu`` (VectorNav or WitMotion, by ``[imu] protocol``),
``gnss`` and ``bumper`` when enabled, ``wheels`` (the CAN decoder: the reference encoder ECU, or a
vehicle DBC through ``[can.mapping]``) and ``camera``. The configuration is the drivers' own
config objects, so nothing is mapped by hand here.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from onboard.config import IMU_PROTOCOLS, Config

__all__ = ["camera_source", "make_drivers"]


def make_drivers(config: Config, sink: Any, *, camera: bool = True, camera_size: tuple[int, int] | None = None) -> dict[str, Any]:
    """``name -> driver`` for every configured device, each delivering into ``sink``, built through
    the drivers' registry (``drivers.registry.make_driver``) from the configuration's own objects."""
    from drivers.registry import make_driver

    c = config
    protocol = next(name for name, cls in IMU_PROTOCOLS.items() if type(c.imu) is cls)
    out: dict[str, Any] = {"imu": make_driver(protocol, c.imu, sink)}
    if c.gnss is not None:
        out["gnss"] = make_driver("nmea", c.gnss, sink)
    if c.bumper is not None:
        out["bumper"] = make_driver("bumper", c.bumper, sink)
    out["wheels"] = make_driver("can_wheels", c.can, sink)
    if camera:
        from drivers.camera import CameraDriver

        out["camera"] = CameraDriver(camera_source(c, camera_size), sink=sink, stale_timeout_s=c.camera.stale_timeout_s)
    return out


def camera_source(config: Config, size: tuple[int, int] | None = None) -> Any:
    """The frame source of ``[camera] source``: a device index, an image folder or a video."""
    from drivers.camera import ImageFolderSource, VideoCaptureSource

    c = config.camera
    src, fps = c.source, c.fps
    if src.isdigit():
        w, h = size if size is not None else (None, None)
        return VideoCaptureSource(int(src), width=w, height=h, fps=fps, loop=c.loop, max_retries=c.max_retries)
    if Path(src).is_dir():
        return ImageFolderSource(src, fps=fps, loop=c.loop)
    return VideoCaptureSource(src, fps=fps, loop=c.loop, max_retries=c.max_retries)
