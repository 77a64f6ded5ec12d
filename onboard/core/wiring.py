"""One wiring: the drivers and the pipeline built from a configuration, for every vehicle.

The real vehicle (``python -m onboard run``) and the simulated one (``python -m onboard sim``)
are wired by the same functions: :func:`build_drivers` turns the ``[imu]``, ``[bumper]``,
``[gnss]``, ``[wheels]`` and ``[camera]`` sections (the drivers' own configuration dataclasses)
into drivers through the drivers' registry (``drivers.registry.make_driver``), all delivering
into one sink; :func:`camera_model` / :func:`vehicle_camera` read the calibration and
:func:`build_pipeline` makes the pipeline (optionally resumed from a model file). The simulated
vehicle only differs in its configuration (``onboard.simulation.drive.emulated``): its ports are the
emulators' pseudo-terminals, its bus python-can's ``virtual`` one, its IMU a VN-100 and its ECU
the reference encoder ECU, and its camera frames come from the renderer instead of a
:class:`~drivers.camera.CameraDriver` (``camera=None``).

This module imports nothing from the simulator (``onboard.simulation.drive``, ``hil_mocks``): the vehicle
path stays free of the renderer and the terrain world (``tests/test_onboard_wiring.py`` checks
it in a fresh interpreter).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drivers.base import Driver, MessageSink
from onboard.config.vehicle import Config
from perception.geometry import CameraModel

__all__ = ["DeviceTarget", "build_drivers", "build_pipeline", "camera_model", "camera_source", "device_targets",
           "required_devices", "vehicle_camera"]


@dataclass(frozen=True)
class DeviceTarget:
    """What a device's driver opens: ``kind`` is ``"serial"``, ``"can"`` or ``"camera"``;
    ``where`` the port, ``interface:channel`` or camera source; ``key`` the configuration key
    that sets it (named in console messages)."""

    device: str
    kind: str
    where: str
    key: str


def camera_model(config: Config, frame_size: tuple[int, int] | None = None) -> CameraModel:
    """The configured camera (``calibration.camera_info`` / ``extrinsics``, the simulated camera's
    where unset), at ``frame_size`` ``(width, height)`` when given
    (:func:`onboard.core.camera_setup.camera_model`: same aspect ratio rescaled, another refused)."""
    from onboard.core.camera_setup import camera_model as model

    return model(config, frame_size)


def vehicle_camera(config: Config) -> CameraModel:
    """The camera of a real vehicle: :func:`camera_model` at the size ``camera.source`` delivers
    (read from an image folder or a video file; a device gets the calibrated size requested)."""
    from onboard.core.camera_setup import frame_size_of

    return camera_model(config, frame_size_of(config.camera.source))


def required_devices(config: Config) -> tuple[str, ...]:
    """Devices a run cannot do without: those labelling waits for (``onboard.core.labelling_inputs``:
    the configured inputs labelling uses, or ``perception.require_fresh``) and the camera. GNSS is
    optional unless listed there."""
    from onboard.core.labelling_inputs import configured_inputs, labelling_inputs

    return tuple(dict.fromkeys((*labelling_inputs(config, configured_inputs(config)), "camera")))


def device_targets(config: Config, *, camera: bool = True) -> dict[str, DeviceTarget]:
    """What each configured device opens, by device name (the drivers' names)."""
    c = config
    out = {"imu": DeviceTarget("imu", "serial", c.imu.port, "imu.port")}
    if c.bumper is not None:
        out["bumper"] = DeviceTarget("bumper", "serial", c.bumper.port, "bumper.port")
    out["wheels"] = DeviceTarget("wheels", "can", f"{c.wheels.interface}:{c.wheels.channel}",
                                 "wheels.interface/wheels.channel")
    if c.gnss is not None:
        out["gnss"] = DeviceTarget("gnss", "serial", c.gnss.port, "gnss.port")
    if camera:
        out["camera"] = DeviceTarget("camera", "camera", c.camera.source, "camera.source")
    return out


def build_drivers(config: Config, sink: MessageSink | None, *, camera: CameraModel | None = None) -> dict[str, Driver]:
    """The configured drivers by device name, not started, all delivering into ``sink``.

    ``imu`` (VectorNav or WitMotion, by ``[imu] protocol``), ``gnss`` and ``bumper`` when
    enabled, ``wheels`` (the reference encoder ECU, or a vehicle DBC through ``[wheels.mapping]``),
    and ``camera`` when a ``camera`` model is given (a device is asked for its size). The
    sections are the drivers' own configuration objects, so nothing is mapped by hand.
    """
    from drivers.registry import make_driver
    from drivers.vectornav import VectorNavConfig

    c = config
    out: dict[str, Driver] = {"imu": make_driver("vectornav" if isinstance(c.imu, VectorNavConfig) else "witmotion",
                                                 c.imu, sink)}
    if c.bumper is not None:
        out["bumper"] = make_driver("bumper", c.bumper, sink)
    out["wheels"] = make_driver("can_wheels", c.wheels, sink)
    if c.gnss is not None:
        out["gnss"] = make_driver("nmea", c.gnss, sink)
    if camera is not None:
        from drivers.camera import CameraDriver

        out["camera"] = CameraDriver(camera_source(c, (camera.width, camera.height)), sink=sink,
                                     stale_timeout_s=c.camera.stale_timeout_s)
    return out


def camera_source(config: Config, size: tuple[int, int] | None = None) -> Any:
    """The frame source of ``camera.source``: a digit is a V4L2 device index (asked for ``size``
    ``(width, height)``), a folder a folder of images, anything else a video file, URL or
    GStreamer pipeline."""
    from drivers.camera import ImageFolderSource, VideoCaptureSource

    c = config.camera
    src, fps = c.source, c.fps
    if src.isdigit():
        w, h = size if size is not None else (None, None)
        return VideoCaptureSource(int(src), width=w, height=h, fps=fps, loop=c.loop, max_retries=c.max_retries)
    if Path(src).is_dir():
        return ImageFolderSource(src, fps=fps, loop=c.loop)
    return VideoCaptureSource(src, fps=fps, loop=c.loop, max_retries=c.max_retries)


def feed_observers(config: Config, camera: CameraModel, *, scored: bool = False) -> list[Any]:
    """What watches a pipeline's feed: the ground-truth evaluator when ``scored`` (where truth
    exists: the simulated drive, its recordings), and the world map
    (:class:`~onboard.core.world_map.WorldMap`) unless ``grid.map_forgetting`` is 0."""
    from onboard.core.scoring import Evaluator
    from onboard.core.world_map import WorldMap

    observers: list[Any] = [Evaluator.for_config(config, camera)] if scored else []
    if config.grid.map_forgetting > 0:  # the map that remembers
        observers.append(WorldMap.for_config(config, camera))
    return observers


def build_pipeline(config: Config, camera: CameraModel, model: str | Path | None = None, *,
                   scored: bool = False):
    """The pipeline for ``config`` and ``camera``, resumed from ``model`` when given, with its
    :func:`feed_observers` (``scored``: the ground-truth evaluator among them)."""
    from onboard.core.persistence import load_model
    from onboard.core.pipeline import Pipeline

    pipeline = Pipeline(config, camera, observers=feed_observers(config, camera, scored=scored))
    if model:
        load_model(pipeline, model)
    return pipeline
