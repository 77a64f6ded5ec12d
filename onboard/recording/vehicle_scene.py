"""The vehicle in Foxglove's 3D panel: a ``foxglove.SceneUpdate`` in ``base_link``.

Three entities, frame-locked to ``base_link`` (they move with the vehicle as ``/tf`` moves it):
``vehicle`` (the body as a translucent box, from the configured length, width and rear overhang,
:data:`BODY_HEIGHT_M` high), ``footprint`` (the rectangle the labeller sweeps over the ground)
and ``event_zone`` (the zone a bumper or slip event labels, just ahead of it).
"""
from __future__ import annotations

from foxglove import messages as fm

from perception.footprint import FootprintConfig

__all__ = ["vehicle_scene", "BODY_HEIGHT_M"]

#: the box drawn for the body (the configuration has no height; the scene is for orientation)
BODY_HEIGHT_M = 0.4


def _outline(corners, color: fm.Color) -> fm.LinePrimitive:
    points = [fm.Point3(x=float(x), y=float(y), z=0.01) for x, y in corners]
    return fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineLoop, thickness=0.03, points=points, color=color)


def vehicle_scene(footprint: FootprintConfig, timestamp: fm.Timestamp) -> fm.SceneUpdate:
    """The body, its footprint and its event zone, in ``base_link`` (origin under the rear axle)."""
    length, width = footprint.length_m, footprint.width_m
    centre_x = length / 2 - footprint.rear_overhang_m
    body = fm.CubePrimitive(
        pose=fm.Pose(position=fm.Vector3(x=centre_x, y=0.0, z=BODY_HEIGHT_M / 2),
                     orientation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
        size=fm.Vector3(x=length, y=width, z=BODY_HEIGHT_M), color=fm.Color(r=0.2, g=0.4, b=0.9, a=0.5))

    def entity(name: str, **primitives) -> fm.SceneEntity:
        return fm.SceneEntity(timestamp=timestamp, frame_id="base_link", id=name, frame_locked=True, **primitives)

    return fm.SceneUpdate(entities=[
        entity("vehicle", cubes=[body]),
        entity("footprint", lines=[_outline(footprint.footprint_base(), fm.Color(r=1.0, g=1.0, b=1.0, a=1.0))]),
        entity("event_zone", lines=[_outline(footprint.event_zone_base(), fm.Color(r=1.0, g=0.6, b=0.0, a=1.0))]),
    ])
