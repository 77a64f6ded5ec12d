"""The bird's-eye traversability grid in the base frame, gathered from the image (flat ground)."""
from __future__ import annotations

import numpy as np

from perception.geometry import CameraModel

__all__ = ["GroundGrid"]


class GroundGrid:
    """Cells ``[i, j]`` at ``x = x_min + (i + .5) res``, ``y = -y_half + (j + .5) res`` (y left).

    The pixel under each cell centre is computed once from the camera, so a grid is a gather.
    """

    def __init__(self, camera: CameraModel, x_min_m: float, x_max_m: float, y_half_m: float,
                 resolution_m: float) -> None:
        self.x_min_m, self.y_half_m, self.resolution_m = x_min_m, y_half_m, resolution_m
        xs = np.arange(x_min_m + resolution_m / 2, x_max_m, resolution_m)
        ys = np.arange(-y_half_m + resolution_m / 2, y_half_m, resolution_m)
        xx, yy = np.meshgrid(xs, ys, indexing="ij")
        pixels, self._valid = camera.ground_to_pixels(np.c_[xx.ravel(), yy.ravel()])
        self._u = np.clip(np.round(pixels[:, 0]).astype(np.int64), 0, camera.width - 1)
        self._v = np.clip(np.round(pixels[:, 1]).astype(np.int64), 0, camera.height - 1)
        self.shape = (len(xs), len(ys))

    def from_map(self, prob_map: np.ndarray) -> np.ndarray:
        """``(X, Y)`` float32 grid of an ``(H, W)`` map; NaN where the camera does not see the ground."""
        out = np.where(self._valid, prob_map[self._v, self._u], np.nan).astype(np.float32)
        return out.reshape(self.shape)

    def from_segments(self, segments: np.ndarray, p: np.ndarray) -> np.ndarray:
        """:meth:`from_map` of the map that paints ``p`` (``(S,)``) over ``segments`` (``(H, W)``),
        gathering only the grid's pixels."""
        cells = np.asarray(p, dtype=np.float32)[segments[self._v, self._u]]
        return np.where(self._valid, cells, np.nan).astype(np.float32).reshape(self.shape)
