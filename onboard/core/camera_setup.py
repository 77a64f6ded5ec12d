"""The camera model a configuration describes, at the size the camera really delivers.

``calibration.camera_info`` and ``calibration.extrinsics`` (the simulated vehicle's files when
unset) give the model; frames of another size than the calibration are taken with the intrinsics
scaled when the aspect ratio is the same, and refused with the fix otherwise
(``calibration.files.scale_camera_info``). Nothing here imports the simulator.
"""
from __future__ import annotations

from pathlib import Path

from drivers.camera import IMAGE_SUFFIXES
from onboard.config.vehicle import Config, ConfigError
from perception.geometry import CameraModel

__all__ = ["camera_model", "frame_size_of"]


def camera_model(config: Config, frame_size: tuple[int, int] | None = None) -> CameraModel:
    """The configured camera; ``frame_size`` ``(width, height)``: the frames' real size."""
    from calibration import default_camera_info, default_extrinsics
    from calibration.files import load_camera_info, load_extrinsics, scale_camera_info

    c = config.calibration
    try:
        info = load_camera_info(c.camera_info or default_camera_info())
        extrinsics = load_extrinsics(c.extrinsics or default_extrinsics())
        if frame_size is not None:
            info = scale_camera_info(info, *frame_size)
    except (OSError, ValueError) as exc:
        key = "calibration.extrinsics" if "extrinsics" in str(exc).split(":")[0] else "calibration.camera_info"
        raise ConfigError(f"{key}: {' '.join(str(exc).split())}") from None
    return CameraModel(info, extrinsics)


def frame_size_of(source: str) -> tuple[int, int] | None:
    """``(width, height)`` of the frames of an image folder or a video file (its first frame);
    ``None`` for a device index or a stream, whose size is known once it is open."""
    import cv2

    path = Path(source)
    if path.is_dir():
        images = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not images:
            raise ConfigError(f"camera.source: no images ({', '.join(IMAGE_SUFFIXES)}) in {path}")
        image = cv2.imread(str(images[0]), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise ConfigError(f"camera.source: cannot read {images[0]} as an image")
        return int(image.shape[1]), int(image.shape[0])
    if path.is_file():
        cap = cv2.VideoCapture(str(path))
        try:
            ok, frame = cap.read()
        finally:
            cap.release()
        if not ok:
            raise ConfigError(f"camera.source: cannot read a frame from {path}")
        return int(frame.shape[1]), int(frame.shape[0])
    return None
