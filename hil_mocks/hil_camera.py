"""The hardware-in-the-loop camera: the route's frames rendered ahead into an image folder.

A camera cannot be a pseudo-terminal or a CAN bus, and this machine has no V4L2 loopback device,
so ``python -m hil_mocks`` serves its camera as what ``camera.source`` also takes: a folder of
images (``drivers.camera.ImageFolderSource``), read at ``camera.fps`` and looped. The frames are
those the simulated vehicle's camera (the default calibration, ``calibration.default_camera_info``)
sees along the first ``seconds`` of the same world, route and seed the other devices drive, at
``fps``: the folder plays them from the moment ``python -m onboard run`` opens it, so it shows
the route's terrain, but it is not locked to the devices' clock (a late start shifts it).
"""
from __future__ import annotations

from pathlib import Path

import cv2

from calibration import default_camera_info, default_extrinsics
from calibration.files import load_camera_info, load_extrinsics
from hil_mocks.render import FrameRenderer
from hil_mocks.terrain import load_textures
from hil_mocks.vehicle import VehicleGeometry, VehicleSimulator
from hil_mocks.world import Route, TerrainWorld
from perception.geometry import CameraModel

__all__ = ["render_route_frames"]


def render_route_frames(world: TerrainWorld, route: Route, folder: str | Path, *, seconds: float, fps: float,
                        seed: int = 0, ycor_root: str | Path | None = None) -> list[Path]:
    """Write ``frame_00000.jpg ...`` (``seconds * fps`` frames, RGB as JPEG) into ``folder``.

    ``ycor_root``: the YCOR frames the textures are cut from (default: the shared data's
    ``ycor/train``); ``FileNotFoundError`` saying where the data must be when it is missing.
    """
    if not seconds > 0 or not fps > 0:
        raise ValueError(f"camera seconds and fps must be > 0, got {seconds!r}, {fps!r}")
    if ycor_root is None:
        from datasets.paths import SHARED_DATA

        ycor_root = SHARED_DATA / "ycor" / "train"
    camera = CameraModel(load_camera_info(default_camera_info()), load_extrinsics(default_extrinsics()))
    renderer = FrameRenderer(camera, world, load_textures(Path(ycor_root), seed=seed), seed=seed)
    vehicle = VehicleSimulator(world, route, VehicleGeometry())
    truth = vehicle.step(1e-6)
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(max(1, round(seconds * fps))):
        while not vehicle.done and vehicle.t + 0.01 <= i / fps:
            truth = vehicle.step(0.01)
        image = renderer.render((float(truth.x), float(truth.y), float(truth.yaw))).image
        path = out / f"frame_{i:05d}.jpg"
        if not cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 92]):
            raise OSError(f"cannot write {path}")
        paths.append(path)
    return paths
