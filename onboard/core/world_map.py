"""The map that remembers: every frame's grid accumulated in the odometry frame (a feed observer).

Each ``FrameResult``'s bird's-eye grid (the primary learner's p in the base frame) is placed by the
frame's pose from the estimator and added to one :class:`perception.evidence_map.EvidenceMap` as
log-odds, each cell weighted by its ground range and grazing angle from the camera
(``grid.map_reference_m``: full weight up to that range) and its earlier evidence discounted by
``grid.map_forgetting`` at each new view. So a cell seen twenty times from different distances
knows more than a cell seen once, and a cell the vehicle left keeps what it knew.

:class:`WorldMap` is a :class:`~onboard.core.pipeline.FeedObserver`: the pipeline knows nothing of
it; :func:`onboard.core.wiring.feed_observers` attaches it (a built pipeline's and replay's)
unless ``grid.map_forgetting`` is 0. A
session writes the map when it ends (:meth:`WorldMap.save`: ``world_map.npz`` and a picture).
Frames before the estimator's first state (no pose) are not added.

Every :data:`PUBLISH_S` seconds of message time it also adds a :class:`WorldMapView` to the feed's
outputs: the map within :data:`VIEW_HALF_M` of the vehicle, which the recorder writes as
``/traversability/map`` (the live view shows it as it grows).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from onboard.core.frames import FrameResult
from perception.evidence_map import EvidenceMap, view_weights
from perception.geometry import base_to_world

__all__ = ["PUBLISH_S", "VIEW_HALF_M", "WorldMap", "WorldMapView", "base_cell_centres"]

#: seconds of message time between two :class:`WorldMapView` outputs
PUBLISH_S = 5.0
#: metres each side of the vehicle a view covers (200 x 200 cells at the default 0.2 m: 320 kB recorded)
VIEW_HALF_M = 20.0


@dataclass(frozen=True, eq=False)
class WorldMapView:
    """Part of the world map around the vehicle at time ``t``: ``p`` ``(X, Y)`` float32
    p(traversable), NaN unseen; cell ``[i, j]`` spans ``x_min + i res .. + res`` and
    ``y_min + j res .. + res`` in the odometry frame."""

    t: float
    p: np.ndarray = field(repr=False)
    x_min: float
    y_min: float
    resolution_m: float


def base_cell_centres(grid: Any) -> np.ndarray:
    """``(X, Y, 2)`` base-frame (x, y) of the pipeline's grid cells (``perception.grid.GroundGrid``'s)."""
    xs = np.arange(grid.x_min_m + grid.resolution_m / 2, grid.x_max_m, grid.resolution_m)
    ys = np.arange(-grid.y_half_m + grid.resolution_m / 2, grid.y_half_m, grid.resolution_m)
    return np.stack(np.meshgrid(xs, ys, indexing="ij"), -1)


class WorldMap:
    """Accumulates each frame's grid into :attr:`map` (odometry frame, centred on its origin)."""

    def __init__(self, grid: Any, camera_position: np.ndarray) -> None:
        """``grid``: the configuration's ``[grid]`` section; ``camera_position``: ``(3,)`` the
        camera's position in the base frame (x, y, height)."""
        half, n = grid.map_half_extent_m, grid.map_cells
        self.map = EvidenceMap(-half, -half, grid.map_resolution_m, (n, n), forgetting=grid.map_forgetting)
        self.reference_m = float(grid.map_reference_m)
        self.base_xy = base_cell_centres(grid)
        # each base cell's evidence weight, from its range to the camera: the same every frame
        camera = np.asarray(camera_position, np.float64)
        ranges = np.hypot(self.base_xy[..., 0] - camera[0], self.base_xy[..., 1] - camera[1]).reshape(-1)
        self.weights = view_weights(ranges, float(camera[2]), self.reference_m)
        self.frames = 0  # frames added
        self._published_t = -np.inf

    @classmethod
    def for_config(cls, config: Any, camera: Any) -> WorldMap:
        return cls(config.grid, camera.position)

    def observe(self, message: Any, outputs: list[Any]) -> list[Any]:
        views = []
        for out in outputs:
            if isinstance(out, FrameResult) and out.pose is not None:
                if out.grid.shape != self.base_xy.shape[:2]:
                    raise ValueError(f"FrameResult {out.frame_id}: grid {out.grid.shape} is not the "
                                     f"configured grid's {self.base_xy.shape[:2]}")
                self.map.observe(base_to_world(self.base_xy.reshape(-1, 2), out.pose), out.grid.reshape(-1),
                                 self.weights)
                self.frames += 1
                if out.t - self._published_t >= PUBLISH_S:
                    self._published_t = out.t
                    views.append(self.view(out.t, out.pose[0], out.pose[1]))
        return views

    def view(self, t: float, x: float, y: float, half_m: float = VIEW_HALF_M) -> WorldMapView:
        """The map within ``half_m`` of ``(x, y)`` (clipped to the map)."""
        m = self.map
        ii, jj = m.cells(np.array([[x - half_m, y - half_m], [x + half_m, y + half_m]]))[:2]  # the corners' cells
        i0, i1 = int(np.clip(ii[0], 0, m.shape[0])), int(np.clip(ii[1] + 1, 0, m.shape[0]))
        j0, j1 = int(np.clip(jj[0], 0, m.shape[1])), int(np.clip(jj[1] + 1, 0, m.shape[1]))
        p = m.probability((slice(i0, i1), slice(j0, j1)))
        return WorldMapView(t, p, m.x_min + i0 * m.resolution_m, m.y_min + j0 * m.resolution_m, m.resolution_m)

    def cells_seen(self) -> int:
        return int((self.map.views > 0).sum())

    def save(self, out_dir: str | Path) -> list[Path]:
        """Write ``world_map.npz`` (``p`` (X, Y) float32, NaN unseen; ``views``; ``x_min``,
        ``y_min``, ``resolution_m``: cell ``[i, j]`` spans ``x_min + i res``, ``y_min + j res``)
        and ``world_map.png`` (x up, y left; green traversable, red not, grey unseen), each
        through a temporary file renamed into place; returns the paths written."""
        import cv2

        out_dir = Path(out_dir)
        m = self.map
        p = m.probability()
        path = out_dir / "world_map.npz"
        partial = out_dir / "world_map.partial.npz"
        np.savez_compressed(partial, p=p, views=m.views.astype(np.int32), x_min=m.x_min, y_min=m.y_min,
                            resolution_m=m.resolution_m)
        partial.replace(path)
        seen = np.isfinite(p)
        colour = np.full(p.shape + (3,), 96, np.uint8)  # BGR grey
        colour[seen, 1] = np.round(255 * p[seen]).astype(np.uint8)
        colour[seen, 2] = np.round(255 * (1 - p[seen])).astype(np.uint8)
        colour[seen, 0] = 0
        picture = np.ascontiguousarray(colour[::-1, ::-1])  # rows: x from far to near; columns: y from left
        if seen.any():  # cut to the seen cells and a margin
            rows, cols = np.nonzero(seen[::-1, ::-1])
            picture = picture[max(rows.min() - 10, 0):rows.max() + 11, max(cols.min() - 10, 0):cols.max() + 11]
        partial_png = out_dir / "world_map.partial.png"
        if not cv2.imwrite(str(partial_png), picture):
            return [path]
        partial_png.replace(out_dir / "world_map.png")
        return [path, out_dir / "world_map.png"]
