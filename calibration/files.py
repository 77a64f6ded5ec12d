"""Calibration files: dataclasses, YAML load/save, and validation that names the bad field.

Four files, all YAML (layouts in ``docs/calibration.md``):

- ``CameraInfo``: the ROS ``sensor_msgs/CameraInfo`` YAML layout that ``camera_calibration`` and
  ``camera_info_manager`` read and write (``image_width``, ``image_height``, ``camera_name``,
  ``camera_matrix``, ``distortion_model``, ``distortion_coefficients``, ``rectification_matrix``,
  ``projection_matrix``; matrices as ``{rows, cols, data}``).
- ``Extrinsics``: the camera's pose in the ``base`` frame (on the ground under the rear axle, x
  forward, y left, z up): a translation and a rotation, as roll/pitch/yaw in degrees and/or a
  quaternion. The rotation is that of the camera *body* frame (x along the optical axis, y left,
  z up: ROS ``camera_link``), so a camera looking straight ahead has zero rotation and a camera
  tilted down has positive pitch. The optical frame (x right, y down, z forward: what OpenCV
  projects with) follows from it by the fixed rotation ``R_BODY_OPTICAL``.
- ``WheelCalibration``: wheel radius (mean and per wheel) and encoder ticks per revolution.
- ``ImuCalibration``: gyro and accelerometer bias and the IMU's roll/pitch against gravity.

Every loader raises ``ValueError("<file>: <field>: <problem>")`` for a missing or malformed field;
every saver validates first and writes atomically (a temporary file in the same folder, then
``os.replace``), so a failed save leaves any earlier file untouched and never a half-written one.
"""
from __future__ import annotations

import dataclasses
import math
import os
import secrets
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

EXTRINSICS_FORMAT = "inbc-extrinsics/1"
WHEEL_FORMAT = "inbc-wheel-radius/1"
IMU_FORMAT = "inbc-imu-bias/1"

# Columns: the optical frame's axes (x right, y down, z forward) expressed in the body frame
# (x forward, y left, z up). R_body_optical @ v_optical = v_body.
R_BODY_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

WHEEL_NAMES = ("front_left", "front_right", "rear_left", "rear_right")


# --------------------------------------------------------------------------------------------
# Field readers: each names the field (dotted path) in its error.


class _Reader:
    """Reads fields out of a parsed YAML mapping, naming the file and field in every error."""

    def __init__(self, data: Any, source: str) -> None:
        if not isinstance(data, Mapping):
            raise ValueError(f"{source}: expected a YAML mapping at the top level, got {type(data).__name__}")
        self.data = data
        self.source = source

    def error(self, name: str, problem: str) -> ValueError:
        return ValueError(f"{self.source}: {name}: {problem}")

    def get(self, name: str, mapping: Mapping | None = None, prefix: str = "") -> Any:
        mapping = self.data if mapping is None else mapping
        if name not in mapping or mapping[name] is None:
            raise self.error(prefix + name, "missing field")
        return mapping[name]

    def mapping(self, name: str, mapping: Mapping | None = None, prefix: str = "") -> Mapping:
        value = self.get(name, mapping, prefix)
        if not isinstance(value, Mapping):
            raise self.error(prefix + name, f"expected a mapping, got {type(value).__name__}")
        return value

    def number(self, name: str, mapping: Mapping | None = None, prefix: str = "", *,
               positive: bool = False, nonneg: bool = False) -> float:
        value = self.get(name, mapping, prefix)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(prefix + name, f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(prefix + name, f"must be finite, got {value}")
        if positive and value <= 0:
            raise self.error(prefix + name, f"must be > 0, got {value}")
        if nonneg and value < 0:
            raise self.error(prefix + name, f"must be >= 0, got {value}")
        return value

    def integer(self, name: str, mapping: Mapping | None = None, prefix: str = "", *,
                positive: bool = False) -> int:
        value = self.get(name, mapping, prefix)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(prefix + name, f"expected an integer, got {value!r}")
        if positive and value <= 0:
            raise self.error(prefix + name, f"must be > 0, got {value}")
        return int(value)

    def string(self, name: str, mapping: Mapping | None = None, prefix: str = "") -> str:
        value = self.get(name, mapping, prefix)
        if not isinstance(value, str):
            raise self.error(prefix + name, f"expected a string, got {value!r}")
        return value

    def vector(self, name: str, length: int | None = None, mapping: Mapping | None = None,
               prefix: str = "") -> np.ndarray:
        value = self.get(name, mapping, prefix)
        return self._numbers(value, prefix + name, length)

    def _numbers(self, value: Any, name: str, length: int | None) -> np.ndarray:
        if not isinstance(value, (list, tuple)):
            raise self.error(name, f"expected a list of numbers, got {type(value).__name__}")
        if any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
            raise self.error(name, "expected a list of numbers")
        array = np.asarray(value, dtype=np.float64)
        if length is not None and array.size != length:
            raise self.error(name, f"expected {length} numbers, got {array.size}")
        if not np.all(np.isfinite(array)):
            raise self.error(name, "numbers must be finite")
        return array

    def matrix(self, name: str, rows: int, cols: int) -> np.ndarray:
        """A ROS-style ``{rows, cols, data}`` matrix."""
        block = self.mapping(name)
        r = self.integer("rows", block, f"{name}.")
        c = self.integer("cols", block, f"{name}.")
        if (r, c) != (rows, cols):
            raise self.error(name, f"expected a {rows}x{cols} matrix, got rows={r} cols={c}")
        data = self._numbers(self.get("data", block, f"{name}."), f"{name}.data", rows * cols)
        return data.reshape(rows, cols)

    def xyz(self, name: str, keys: tuple[str, ...]) -> np.ndarray:
        block = self.mapping(name)
        return np.array([self.number(k, block, f"{name}.") for k in keys])


#: a calibration file's limits: those of a configuration file (``onboard.config.loader``)
MAX_FILE_BYTES, MAX_DEPTH = 1 << 20, 6


def _load_yaml(path: str | Path) -> tuple[Any, str]:
    """A calibration file's top-level mapping, read under the limits of a configuration file:
    size, nesting, aliases and repeated keys (:mod:`calibration.safe_yaml`)."""
    from calibration.safe_yaml import YamlRefused, load_yaml

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"calibration file not found: {path}")
    if path.stat().st_size > MAX_FILE_BYTES:
        raise ValueError(f"{path}: larger than {MAX_FILE_BYTES} bytes; not a calibration file")
    try:
        data = load_yaml(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text ({exc.reason})") from None
    except YamlRefused as exc:
        raise ValueError(f"{path}: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: the top level must be a mapping of fields, got {type(data).__name__}")
    if _nesting(data) > MAX_DEPTH:
        raise ValueError(f"{path}: nested deeper than {MAX_DEPTH} levels; no field is that deep")
    return data, str(path)


def _nesting(value: Any) -> int:
    deepest, stack = 0, [(value, 0)]
    while stack and deepest <= MAX_DEPTH:
        v, d = stack.pop()
        deepest = max(deepest, d)
        children = v.values() if isinstance(v, dict) else v if isinstance(v, list) else ()
        stack.extend((x, d + 1) for x in children)
    return deepest


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # a fresh random name opened O_EXCL, as mkstemp does, but created with the process umask's
    # mode (mkstemp always creates 0600)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
    try:
        with open(tmp, "x") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _save_validated(path: str | Path, data: dict, parse) -> None:
    """Dump ``data``, check it parses back through ``parse`` (the loader's validation), write atomically."""
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None)
    parse(yaml.safe_load(text), str(path))
    atomic_write_text(path, text)


def _floats(array: np.ndarray) -> list[float]:
    return [float(v) for v in np.asarray(array, dtype=np.float64).ravel()]


def _ros_matrix(array: np.ndarray) -> dict:
    array = np.asarray(array, dtype=np.float64)
    return {"rows": int(array.shape[0]), "cols": int(array.shape[1]), "data": _floats(array)}


# --------------------------------------------------------------------------------------------
# Camera intrinsics (ROS camera_info layout)


@dataclass(frozen=True)
class CameraInfo:
    """Pinhole intrinsics and plumb-bob distortion, as in ROS ``camera_info`` YAML.

    ``K`` is ``(3, 3)``; ``D`` is ``(5,)`` ``(k1, k2, p1, p2, k3)`` (OpenCV's order); ``R`` the
    ``(3, 3)`` rectification matrix (identity for a monocular camera); ``P`` the ``(3, 4)``
    projection matrix.
    """

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray = field(default_factory=lambda: np.zeros(5))
    camera_name: str = "camera"
    distortion_model: str = "plumb_bob"
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    P: np.ndarray | None = None
    source: str = field(default="camera_info", repr=False, compare=False)  # names the file in errors

    def __post_init__(self) -> None:
        for name in ("K", "D", "R", "P"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, np.asarray(value, dtype=np.float64))
        validate_camera_info(self, self.source)

    @property
    def projection(self) -> np.ndarray:
        """``P``, or ``[K | 0]`` when the file has none."""
        if self.P is not None:
            return self.P
        return np.hstack([self.K, np.zeros((3, 1))])

    def to_dict(self) -> dict:
        return {
            "image_width": int(self.width),
            "image_height": int(self.height),
            "camera_name": self.camera_name,
            "camera_matrix": _ros_matrix(self.K),
            "distortion_model": self.distortion_model,
            "distortion_coefficients": {"rows": 1, "cols": int(self.D.size), "data": _floats(self.D)},
            "rectification_matrix": _ros_matrix(self.R),
            "projection_matrix": _ros_matrix(self.projection),
        }


#: relative difference of the width and height ratios under which two sizes share an aspect ratio
ASPECT_TOLERANCE = 0.01


def scale_camera_info(info: CameraInfo, width: int, height: int) -> CameraInfo:
    """``info`` for frames of ``width`` x ``height`` pixels: the same camera, resized.

    Rule: the frame must have the calibration's aspect ratio (width and height ratios ``sx``,
    ``sy`` within 1 % of each other: a resize, not a crop); then ``fx``, skew and ``cx`` scale by
    ``sx``, ``fy`` and ``cy`` by ``sy``, with the pixel-centre convention
    ``c' = (c + 0.5) s - 0.5`` (OpenCV's (0, 0) is the centre of the top-left pixel), and the
    projection matrix alike; distortion acts on normalised coordinates and is kept. Another
    aspect ratio (a crop or a different sensor mode) cannot be derived and raises ``ValueError``
    with the fix: calibrate at that size.
    """
    width, height = int(width), int(height)
    if (width, height) == (info.width, info.height):
        return info
    sx, sy = width / info.width, height / info.height
    if abs(sx - sy) > ASPECT_TOLERANCE * max(sx, sy):
        raise ValueError(
            f"{info.source}: frames are {width}x{height} but the calibration is {info.width}x{info.height} "
            f"(aspect {width / height:.3f} vs {info.width / info.height:.3f}: not a resize); fix: calibrate at "
            f"{width}x{height} with python -m calibration intrinsics --images DIR --pattern COLSxROWS "
            f"--square M --output camera_info.yaml and set calibration.camera_info, or set the camera to "
            f"{info.width}x{info.height}")
    scale = np.diag([sx, sy, 1.0])
    shift = np.array([[1.0, 0.0, 0.5 * (sx - 1.0)], [0.0, 1.0, 0.5 * (sy - 1.0)], [0.0, 0.0, 1.0]])
    to_new = shift @ scale  # pixel (u, v, 1) of the calibration -> pixel of the resized frame
    return dataclasses.replace(info, width=width, height=height, K=to_new @ info.K,
                               P=None if info.P is None else to_new @ info.P)


def resize_fix(info: CameraInfo, width: int, height: int) -> str:
    """What to do about frames of ``width`` x ``height`` from a camera calibrated at another size
    (one line, for an error message): the rule of :func:`scale_camera_info`."""
    try:
        scale_camera_info(info, width, height)
    except ValueError as exc:
        return "fix:" + str(exc).split("; fix:", 1)[1]
    return (f"the aspect ratio is the calibration's: start with the intrinsics scaled to {width}x{height} "
            "(onboard.core.camera_setup.camera_model(config, frame_size))")


def validate_camera_info(info: CameraInfo, source: str = "camera_info") -> None:
    def bad(name: str, problem: str) -> ValueError:
        return ValueError(f"{source}: {name}: {problem}")

    if not isinstance(info.width, (int, np.integer)) or info.width <= 0:
        raise bad("image_width", f"must be a positive integer, got {info.width!r}")
    if not isinstance(info.height, (int, np.integer)) or info.height <= 0:
        raise bad("image_height", f"must be a positive integer, got {info.height!r}")
    K = np.asarray(info.K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise bad("camera_matrix", f"must be a finite 3x3 matrix, got shape {K.shape}")
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if fx <= 0 or fy <= 0:
        raise bad("camera_matrix", f"focal lengths must be > 0, got fx={fx} fy={fy}")
    if not (0 <= cx <= info.width and 0 <= cy <= info.height):
        raise bad("camera_matrix", f"principal point ({cx}, {cy}) lies outside the {info.width}x{info.height} image")
    if abs(K[1, 0]) > 0 or abs(K[2, 0]) > 0 or abs(K[2, 1]) > 0 or abs(K[2, 2] - 1.0) > 1e-9:
        raise bad("camera_matrix", "must be upper triangular with K[2,2] = 1")
    if info.distortion_model != "plumb_bob":
        raise bad("distortion_model", f"only 'plumb_bob' is supported, got {info.distortion_model!r}")
    D = np.asarray(info.D, dtype=np.float64)
    if D.shape != (5,) or not np.all(np.isfinite(D)):
        raise bad("distortion_coefficients", f"plumb_bob needs 5 finite numbers (k1 k2 p1 p2 k3), got shape {D.shape}")
    if np.asarray(info.R).shape != (3, 3):
        raise bad("rectification_matrix", "must be 3x3")
    if info.P is not None and np.asarray(info.P).shape != (3, 4):
        raise bad("projection_matrix", "must be 3x4")


def _parse_camera_info(data: Any, source: str) -> CameraInfo:
    r = _Reader(data, source)
    width = r.integer("image_width", positive=True)
    height = r.integer("image_height", positive=True)
    name = r.string("camera_name")
    K = r.matrix("camera_matrix", 3, 3)
    model = r.string("distortion_model")
    dist_block = r.mapping("distortion_coefficients")
    D = r._numbers(r.get("data", dist_block, "distortion_coefficients."), "distortion_coefficients.data", None)
    R = r.matrix("rectification_matrix", 3, 3)
    P = r.matrix("projection_matrix", 3, 4)
    return CameraInfo(width, height, K, D, name, model, R, P, source=source)


def load_camera_info(path: str | Path) -> CameraInfo:
    return _parse_camera_info(*_load_yaml(path))


def save_camera_info(path: str | Path, info: CameraInfo) -> None:
    _save_validated(path, info.to_dict(), _parse_camera_info)


# --------------------------------------------------------------------------------------------
# Camera-to-base extrinsics


@dataclass(frozen=True)
class Extrinsics:
    """Pose of the camera body frame in ``base``: ``p_base = R_base_body @ p_body + translation``.

    ``rotation`` is a ``scipy.spatial.transform.Rotation`` (base <- camera body). Use
    ``from_rpy`` to build one from roll/pitch/yaw (extrinsic x-y-z, i.e. yaw applied last).
    """

    translation: np.ndarray
    rotation: Rotation
    parent_frame: str = "base"
    child_frame: str = "camera"

    def __post_init__(self) -> None:
        t = np.asarray(self.translation, dtype=np.float64).reshape(-1)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ValueError(f"extrinsics: translation: expected 3 finite numbers, got {self.translation!r}")
        object.__setattr__(self, "translation", t)
        if not isinstance(self.rotation, Rotation) or not self.rotation.single:
            raise ValueError("extrinsics: rotation: expected a single scipy Rotation")

    @classmethod
    def from_rpy(cls, translation, roll_deg: float, pitch_deg: float, yaw_deg: float, **kw) -> Extrinsics:
        return cls(
            np.asarray(translation, float),
            Rotation.from_euler("xyz", [roll_deg, pitch_deg, yaw_deg], degrees=True),
            **kw,
        )

    @property
    def rpy_deg(self) -> np.ndarray:
        """``(roll, pitch, yaw)`` in degrees (extrinsic x-y-z)."""
        return self.rotation.as_euler("xyz", degrees=True)

    @property
    def R_base_optical(self) -> np.ndarray:
        """Rotation taking optical-frame vectors (x right, y down, z forward) to base."""
        return self.rotation.as_matrix() @ R_BODY_OPTICAL

    @property
    def height_m(self) -> float:
        return float(self.translation[2])

    def to_dict(self, derived: Mapping | None = None) -> dict:
        roll, pitch, yaw = self.rpy_deg
        qx, qy, qz, qw = self.rotation.as_quat()
        data = {
            "format": EXTRINSICS_FORMAT,
            "parent_frame": self.parent_frame,
            "child_frame": self.child_frame,
            "translation": {
                "x": float(self.translation[0]),
                "y": float(self.translation[1]),
                "z": float(self.translation[2]),
            },
            "rotation_rpy_deg": {"roll": float(roll), "pitch": float(pitch), "yaw": float(yaw)},
            "rotation_quaternion": {"x": float(qx), "y": float(qy), "z": float(qz), "w": float(qw)},
        }
        if derived:
            data["derived"] = dict(derived)
        return data


def _parse_extrinsics(data: Any, source: str) -> Extrinsics:
    r = _Reader(data, source)
    fmt = r.string("format")
    if fmt != EXTRINSICS_FORMAT:
        raise r.error("format", f"expected {EXTRINSICS_FORMAT!r}, got {fmt!r}")
    parent = r.string("parent_frame")
    if parent != "base":
        raise r.error("parent_frame", f"the camera pose must be given in 'base', got {parent!r}")
    child = r.string("child_frame")
    translation = r.xyz("translation", ("x", "y", "z"))
    has_rpy = data.get("rotation_rpy_deg") is not None
    has_quat = data.get("rotation_quaternion") is not None
    if not (has_rpy or has_quat):
        raise r.error("rotation_rpy_deg", "missing field (give rotation_rpy_deg or rotation_quaternion)")
    rotation = None
    if has_quat:
        q = r.xyz("rotation_quaternion", ("x", "y", "z", "w"))
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > 1e-3:
            raise r.error("rotation_quaternion", f"must be a unit quaternion, norm is {norm:.6f}")
        rotation = Rotation.from_quat(q / norm)
    if has_rpy:
        rpy = r.xyz("rotation_rpy_deg", ("roll", "pitch", "yaw"))
        from_rpy = Rotation.from_euler("xyz", rpy, degrees=True)
        if rotation is not None and (rotation.inv() * from_rpy).magnitude() > math.radians(1e-3):
            raise r.error("rotation_rpy_deg", "disagrees with rotation_quaternion (give one, or make them agree)")
        rotation = from_rpy
    return Extrinsics(translation, rotation, parent_frame=parent, child_frame=child)


def load_extrinsics(path: str | Path) -> Extrinsics:
    return _parse_extrinsics(*_load_yaml(path))


def save_extrinsics(path: str | Path, extrinsics: Extrinsics, derived: Mapping | None = None) -> None:
    """Write the extrinsics; ``derived`` (camera height, homography, ...) is informational only."""
    _save_validated(path, extrinsics.to_dict(derived), _parse_extrinsics)


# --------------------------------------------------------------------------------------------
# Wheel radius


@dataclass(frozen=True)
class WheelCalibration:
    """Wheel radius: ``radius_m`` is the mean over ``wheel_radii_m`` (front_left, front_right,
    rear_left, rear_right; ``nan`` for a wheel that was not measured)."""

    radius_m: float
    ticks_per_rev: float
    wheel_radii_m: tuple[float, float, float, float]
    method: str = "distance"
    distance_m: float = float("nan")

    def __post_init__(self) -> None:
        if not (math.isfinite(self.radius_m) and self.radius_m > 0):
            raise ValueError(f"wheel calibration: radius_m: must be > 0, got {self.radius_m}")
        if not (math.isfinite(self.ticks_per_rev) and self.ticks_per_rev > 0):
            raise ValueError(f"wheel calibration: ticks_per_rev: must be > 0, got {self.ticks_per_rev}")
        if len(self.wheel_radii_m) != 4:
            raise ValueError("wheel calibration: wheel_radii_m: expected 4 values")

    def to_dict(self) -> dict:
        return {
            "format": WHEEL_FORMAT,
            "radius_m": float(self.radius_m),
            "ticks_per_rev": float(self.ticks_per_rev),
            "wheel_radii_m": {name: (None if not math.isfinite(r) else float(r))
                              for name, r in zip(WHEEL_NAMES, self.wheel_radii_m)},
            "method": self.method,
            "distance_m": float(self.distance_m),
        }


def _parse_wheel(data: Any, source: str) -> WheelCalibration:
    r = _Reader(data, source)
    fmt = r.string("format")
    if fmt != WHEEL_FORMAT:
        raise r.error("format", f"expected {WHEEL_FORMAT!r}, got {fmt!r}")
    radius = r.number("radius_m", positive=True)
    tpr = r.number("ticks_per_rev", positive=True)
    block = r.mapping("wheel_radii_m")
    radii = []
    for name in WHEEL_NAMES:
        if name not in block:
            raise r.error(f"wheel_radii_m.{name}", "missing field (null when not measured)")
        radii.append(float("nan") if block[name] is None else r.number(name, block, "wheel_radii_m.", positive=True))
    method = r.string("method")
    if method not in ("distance", "gnss"):
        raise r.error("method", f"expected 'distance' or 'gnss', got {method!r}")
    distance = r.number("distance_m", positive=True)
    fl, fr, rl, rr = radii
    return WheelCalibration(radius, tpr, (fl, fr, rl, rr), method, distance)


def load_wheel_calibration(path: str | Path) -> WheelCalibration:
    return _parse_wheel(*_load_yaml(path))


def save_wheel_calibration(path: str | Path, calib: WheelCalibration) -> None:
    _save_validated(path, calib.to_dict(), _parse_wheel)


# --------------------------------------------------------------------------------------------
# IMU bias


@dataclass(frozen=True)
class ImuCalibration:
    """Stationary IMU calibration in the IMU's axes (x forward, y left, z up after any axis
    conversion): subtract ``gyro_bias`` (rad/s) and ``accel_bias`` (m/s^2) from the readings;
    ``roll_deg``/``pitch_deg`` is the IMU's tilt against gravity while the vehicle stood still."""

    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    roll_deg: float
    pitch_deg: float
    gravity_mps2: float = 9.80665
    duration_s: float = float("nan")
    samples: int = 0

    def __post_init__(self) -> None:
        for name in ("gyro_bias", "accel_bias"):
            value = np.asarray(getattr(self, name), dtype=np.float64).reshape(-1)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise ValueError(f"imu calibration: {name}: expected 3 finite numbers")
            object.__setattr__(self, name, value)
        for name in ("roll_deg", "pitch_deg", "gravity_mps2"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"imu calibration: {name}: must be finite")

    def to_dict(self) -> dict:
        return {
            "format": IMU_FORMAT,
            "gyro_bias_radps": _floats(self.gyro_bias),
            "accel_bias_mps2": _floats(self.accel_bias),
            "roll_deg": float(self.roll_deg),
            "pitch_deg": float(self.pitch_deg),
            "gravity_mps2": float(self.gravity_mps2),
            "duration_s": float(self.duration_s),
            "samples": int(self.samples),
        }


def _parse_imu(data: Any, source: str) -> ImuCalibration:
    r = _Reader(data, source)
    fmt = r.string("format")
    if fmt != IMU_FORMAT:
        raise r.error("format", f"expected {IMU_FORMAT!r}, got {fmt!r}")
    return ImuCalibration(
        gyro_bias=r.vector("gyro_bias_radps", 3),
        accel_bias=r.vector("accel_bias_mps2", 3),
        roll_deg=r.number("roll_deg"),
        pitch_deg=r.number("pitch_deg"),
        gravity_mps2=r.number("gravity_mps2", positive=True),
        duration_s=r.number("duration_s", positive=True),
        samples=r.integer("samples", positive=True),
    )


def load_imu_calibration(path: str | Path) -> ImuCalibration:
    return _parse_imu(*_load_yaml(path))


def save_imu_calibration(path: str | Path, calib: ImuCalibration) -> None:
    _save_validated(path, calib.to_dict(), _parse_imu)
