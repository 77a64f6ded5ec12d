"""The camera model of a rosbag2: its ``CameraInfo`` and its ``/tf_static`` (camera to base).

``replay`` of a bag takes these when the configuration gives no ``calibration.camera_info``:

- intrinsics: the first ``sensor_msgs/CameraInfo`` of the ``camera_info`` role (``k``, ``d``,
  ``r``, ``p``, the size; ``plumb_bob`` distortion, or none);
- extrinsics: the chain of ``/tf_static`` transforms from the base frame (``tf_static.base_frame``,
  else ``base_footprint`` when the tree has it, else ``base_link``) to the CameraInfo's
  ``header.frame_id``. A frame whose name contains ``optical`` is an optical frame (REP 103: z
  forward, x right, y down) and is turned into the camera body frame (x forward, y left, z up)
  that ``calibration.files.Extrinsics`` holds. The height of the camera is its z in the base
  frame: REP 120's ``base_footprint`` lies on the ground, ``base_link`` may not.

Without a ``tf_static`` role the configured (or default) extrinsics are kept, and said so.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from calibration.files import R_BODY_OPTICAL, CameraInfo, Extrinsics
from onboard.recording.bag_roles import BagError

__all__ = ["base_frame", "camera_info_from_msg", "extrinsics_from_tf", "static_transforms"]

Transform = tuple[str, np.ndarray, Rotation]  # parent, translation, rotation (parent <- child)


def camera_info_from_msg(msg: Any, topic: str) -> CameraInfo:
    """A ``sensor_msgs/CameraInfo`` as the calibration's :class:`CameraInfo` (``BagError`` if unusable)."""
    model = msg.distortion_model or "plumb_bob"
    d = np.zeros(5)
    coeffs = np.asarray(msg.d, float)
    if model == "plumb_bob" and coeffs.size == 5:
        d[:] = coeffs
    elif coeffs.size and np.any(coeffs != 0):
        raise BagError(f"{topic}: distortion model {model!r} is not supported (plumb_bob or none)")
    try:
        return CameraInfo(int(msg.width), int(msg.height), np.asarray(msg.k, float).reshape(3, 3), d,
                          camera_name=msg.header.frame_id or "camera", distortion_model="plumb_bob",
                          R=np.asarray(msg.r, float).reshape(3, 3) if np.any(msg.r) else np.eye(3),
                          P=np.asarray(msg.p, float).reshape(3, 4) if np.any(msg.p) else None, source=topic)
    except ValueError as exc:
        raise BagError(f"{topic}: not a usable camera model: {' '.join(str(exc).split())}") from None


def static_transforms(messages: Iterable[Any]) -> dict[str, Transform]:
    """``{child: (parent, translation, rotation)}`` of every ``TFMessage`` given (later ones win)."""
    tree: dict[str, Transform] = {}
    for msg in messages:
        for tf in msg.transforms:
            t, q = tf.transform.translation, tf.transform.rotation
            tree[tf.child_frame_id.lstrip("/")] = (tf.header.frame_id.lstrip("/"), np.array([t.x, t.y, t.z]),
                                                   Rotation.from_quat([q.x, q.y, q.z, q.w]))
    return tree


def base_frame(tree: Mapping[str, Transform], base: str | None = None) -> str:
    """``base`` when given, else ``base_footprint`` when the tree has it, else ``base_link``."""
    if base:
        return base
    frames = set(tree) | {parent for parent, _, _ in tree.values()}
    return "base_footprint" if "base_footprint" in frames else "base_link"


def extrinsics_from_tf(tree: Mapping[str, Transform], camera_frame: str, base: str | None = None) -> Extrinsics:
    """The camera body frame's pose in the base frame, from the chain of static transforms."""
    base = base_frame(tree, base)
    frame = camera_frame.lstrip("/")
    translation, rotation = np.zeros(3), Rotation.identity()
    chain = [frame]
    while frame != base:
        if frame not in tree or len(chain) > 64:
            raise BagError(f"tf_static: no chain of transforms from {base!r} to the camera frame {camera_frame!r} "
                           f"(frames: {', '.join(sorted(set(tree) | {p for p, _, _ in tree.values()})) or 'none'})")
        parent, t, r = tree[frame]
        translation, rotation = r.apply(translation) + t, r * rotation  # parent <- child, composed
        frame = parent
        chain.append(frame)
    if "optical" in camera_frame:
        rotation = rotation * Rotation.from_matrix(R_BODY_OPTICAL.T)  # base <- optical <- body
    return Extrinsics(translation, rotation, parent_frame="base", child_frame=camera_frame)
