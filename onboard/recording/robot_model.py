"""The vehicle for ROS 2: its fixed transforms (``/tf_static``) and a URDF (``robot_description``).

Frames (REP-103/105): ``base_link`` on the ground under the rear axle, x forward, y left, z up;
``camera`` the optical frame of the calibration (z forward, x right, y down); ``imu`` and ``gnss``
at ``base_link`` with its axes: the configuration has no mounting position for either (the IMU
drivers already give readings in ``base_link`` axes, and the estimator uses the antenna's fix as
the position of ``base_link``), so their transforms are the identity and say exactly that.

The URDF has the body (a box :data:`BODY_HEIGHT_M` high from the configured length, width and
rear overhang), four wheels (cylinders of the configured radius at the wheelbase and track, each
on a ``continuous`` joint named as in ``/joint_states``) and the sensor frames on fixed joints.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

import numpy as np

from estimation.vehicle import VehicleGeometry
from onboard.recording.vehicle_scene import BODY_HEIGHT_M

__all__ = ["StaticTransform", "static_transforms", "urdf", "WHEEL_NAMES"]

WHEEL_NAMES = ["wheel_front_left", "wheel_front_right", "wheel_rear_left", "wheel_rear_right"]
WHEEL_WIDTH_M = 0.08
_IDENTITY = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class StaticTransform:
    """``child`` in ``parent``: translation (m) and rotation (quaternion x, y, z, w)."""

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]


def static_transforms(camera: StaticTransform | None) -> list[StaticTransform]:
    """The fixed transforms: ``base_link -> camera`` (the calibration, when known), ``-> imu``, ``-> gnss``."""
    fixed = [StaticTransform("base_link", frame, (0.0, 0.0, 0.0), _IDENTITY) for frame in ("imu", "gnss")]
    return ([camera] if camera is not None else []) + fixed


def _origin(xyz: Sequence[float], quat: Sequence[float] = _IDENTITY) -> str:
    from scipy.spatial.transform import Rotation

    rpy = Rotation.from_quat(quat).as_euler("xyz")  # extrinsic x, y, z: URDF's roll, pitch, yaw
    return (f'<origin xyz="{" ".join(f"{v:.6g}" for v in xyz)}" '
            f'rpy="{" ".join(f"{v:.6g}" for v in rpy)}"/>')


def _shape(geometry: str, xyz: Sequence[float], quat: Sequence[float] = _IDENTITY) -> str:
    return "".join(f"<{part}>{_origin(xyz, quat)}<geometry>{geometry}</geometry></{part}>"
                   for part in ("visual", "collision"))


def urdf(vehicle: VehicleGeometry, transforms: Sequence[StaticTransform], name: str = "inbc_vehicle") -> str:
    """The URDF of ``vehicle`` with the sensor frames of ``transforms`` (from ``base_link``)."""
    lines = ['<?xml version="1.0"?>', f"<robot name={quoteattr(name)}>", '  <link name="base_link"/>']
    body = (vehicle.length_m / 2 - vehicle.rear_overhang_m, 0.0, BODY_HEIGHT_M / 2)  # as /vehicle draws it
    box = f'<box size="{vehicle.length_m:.6g} {vehicle.width_m:.6g} {BODY_HEIGHT_M:.6g}"/>'
    lines += [f'  <link name="body">{_shape(box, (0, 0, 0))}</link>',
              '  <joint name="body_joint" type="fixed"><parent link="base_link"/><child link="body"/>'
              f'{_origin(body)}</joint>']
    wheel_axis = np.array([np.sin(np.pi / 4), 0.0, 0.0, np.cos(np.pi / 4)]).tolist()  # the cylinder's z along base y
    cylinder = f'<cylinder radius="{vehicle.wheel_radius_m:.6g}" length="{WHEEL_WIDTH_M:.6g}"/>'
    for wheel, (x, y) in zip(WHEEL_NAMES, vehicle.wheel_positions()):
        lines += [f'  <link name="{wheel}_link">{_shape(cylinder, (0, 0, 0), wheel_axis)}</link>',
                  f'  <joint name="{wheel}" type="continuous"><parent link="base_link"/><child link="{wheel}_link"/>'
                  f'{_origin((float(x), float(y), vehicle.wheel_radius_m))}<axis xyz="0 1 0"/></joint>']
    for tf in transforms:
        lines += [f'  <link name="{tf.child}"/>',
                  f'  <joint name="{tf.child}_joint" type="fixed"><parent link="{tf.parent}"/>'
                  f'<child link="{tf.child}"/>{_origin(tf.translation, tf.rotation)}</joint>']
    return "\n".join(lines + ["</robot>"]) + "\n"
