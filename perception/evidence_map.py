"""A world-frame traversability map that accumulates each frame's evidence (log-odds).

Each frame's bird's-eye grid (:class:`perception.grid.GroundGrid`, base frame) is moved into the
world by the vehicle's pose and added to a fixed world grid as log-odds, so a cell seen twenty
times from different places knows more than a cell seen once:

    L <- forgetting * L + w * logit(p)          (for each cell the frame sees)
    p_map = sigmoid(L)

- ``forgetting`` in ``(0, 1]`` discounts a cell's earlier evidence each time it is seen again
  (1: sum everything; 0: keep only the last view, the map of today's grid). Cells the frame does
  not see keep their evidence: the vehicle leaving a place is no reason to doubt it.
- ``w`` (:func:`view_weights`) is the share of a reference view's pixels the cell covers: flat
  ground at range ``r`` from a camera ``h`` high is seen at a grazing angle ``t`` with
  ``sin t = h / sqrt(h^2 + r^2)``, and a ground patch covers about ``sin t / r^2`` of the image
  (its solid angle), so ``w = min(1, (sin t / r^2) / (sin t0 / r0^2))`` with full weight up to
  ``reference_distance_m``. Far cells, few pixels and grazing views, count little.
- ``p`` is clipped to ``[p_clip, 1 - p_clip]`` before the logit, so one frame moves a cell by a
  bounded amount.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perception.geometry import base_to_world

__all__ = ["EvidenceMap", "view_weights"]


def view_weights(range_m: np.ndarray, camera_height_m: float, reference_distance_m: float) -> np.ndarray:
    """``(M,)`` evidence weight in ``(0, 1]`` of ground cells at ground ``range_m`` from the camera."""
    r = np.maximum(np.asarray(range_m, np.float64), 1e-6)
    r0 = float(reference_distance_m)
    h = float(camera_height_m)
    if not (r0 > 0 and h > 0):
        raise ValueError(f"reference_distance_m and camera_height_m must be > 0, got {r0}, {h}")
    coverage = (h / np.hypot(h, r)) / r ** 2
    return np.minimum(1.0, coverage / ((h / np.hypot(h, r0)) / r0 ** 2))


@dataclass
class EvidenceMap:
    """Log-odds evidence on a world grid: cell ``[i, j]`` spans ``x_min + i res .. + res``,
    ``y_min + j res .. + res``.

    Attributes:
        x_min, y_min, resolution_m: the grid's corner and cell size (m); shape: ``(X, Y)`` cells.
        forgetting: discount of a cell's earlier evidence at each new view, in ``[0, 1]``.
        p_clip: the clip of each observation's p before the logit.
    """

    x_min: float
    y_min: float
    resolution_m: float
    shape: tuple[int, int]
    forgetting: float = 0.9
    p_clip: float = 0.02

    def __post_init__(self) -> None:
        if not 0.0 <= self.forgetting <= 1.0:
            raise ValueError(f"forgetting must be in [0, 1], got {self.forgetting}")
        if not 0.0 < self.p_clip < 0.5:
            raise ValueError(f"p_clip must be in (0, 0.5), got {self.p_clip}")
        if not self.resolution_m > 0 or min(self.shape) < 1:
            raise ValueError(f"resolution_m must be > 0 and shape positive, got {self.resolution_m}, {self.shape}")
        self.log_odds = np.zeros(self.shape, np.float64)
        self.weight = np.zeros(self.shape, np.float64)  # discounted sum of the weights (confidence)
        self.views = np.zeros(self.shape, np.int64)

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell indices ``(i, j)`` of world points ``(M, 2)`` and which of them lie on the grid."""
        xy = np.asarray(xy, np.float64)
        i = np.floor((xy[:, 0] - self.x_min) / self.resolution_m).astype(np.int64)
        j = np.floor((xy[:, 1] - self.y_min) / self.resolution_m).astype(np.int64)
        inside = (i >= 0) & (i < self.shape[0]) & (j >= 0) & (j < self.shape[1])
        return i, j, inside

    def cell_centres(self) -> np.ndarray:
        """``(X, Y, 2)`` world (x, y) of every cell centre."""
        xs = self.x_min + (np.arange(self.shape[0]) + 0.5) * self.resolution_m
        ys = self.y_min + (np.arange(self.shape[1]) + 0.5) * self.resolution_m
        return np.stack(np.meshgrid(xs, ys, indexing="ij"), -1)

    def observe(self, xy: np.ndarray, p: np.ndarray, weight: np.ndarray | None = None) -> int:
        """Add one frame's observations: world points ``(M, 2)``, their p ``(M,)`` (NaN: not seen,
        skipped) and weights ``(M,)`` (default 1). Several points of one frame in a cell count
        once, with their weighted mean log-odds and their largest weight. Returns the cells updated."""
        p = np.asarray(p, np.float64).ravel()
        w = np.ones_like(p) if weight is None else np.asarray(weight, np.float64).ravel()
        if p.shape != w.shape or np.asarray(xy).shape != (p.size, 2):
            raise ValueError(f"xy must be (M, 2) with p and weight (M,), got {np.shape(xy)}, {p.shape}, {w.shape}")
        if (w < 0).any() or not np.isfinite(w).all():
            raise ValueError("weights must be finite and >= 0")
        i, j, keep = self.cells(xy)
        keep &= np.isfinite(p) & (w > 0)
        if not keep.any():
            return 0
        flat = i[keep] * self.shape[1] + j[keep]
        lo = np.log(np.clip(p[keep], self.p_clip, 1 - self.p_clip))
        logit = lo - np.log1p(-np.clip(p[keep], self.p_clip, 1 - self.p_clip))
        cell, inverse = np.unique(flat, return_inverse=True)
        wk = w[keep]
        w_sum = np.bincount(inverse, weights=wk)
        l_mean = np.bincount(inverse, weights=wk * logit) / w_sum
        w_max = np.zeros(cell.size)
        np.maximum.at(w_max, inverse, wk)
        L, W, V = self.log_odds.reshape(-1), self.weight.reshape(-1), self.views.reshape(-1)
        L[cell] = self.forgetting * L[cell] + w_max * l_mean
        W[cell] = self.forgetting * W[cell] + w_max
        V[cell] += 1
        return int(cell.size)

    def observe_grid(self, grid: np.ndarray, base_xy: np.ndarray, pose: tuple[float, float, float],
                     camera_xy: np.ndarray, camera_height_m: float, reference_distance_m: float) -> int:
        """Add a base-frame grid ``(X', Y')`` of p (NaN unseen) whose cell centres are
        ``base_xy`` ``(X', Y', 2)``, seen from the camera at base ``camera_xy`` ``(2,)``, the
        vehicle at world ``pose`` (x, y, yaw)."""
        pts = np.asarray(base_xy, np.float64).reshape(-1, 2)
        rng = np.hypot(pts[:, 0] - camera_xy[0], pts[:, 1] - camera_xy[1])
        w = view_weights(rng, camera_height_m, reference_distance_m)
        return self.observe(base_to_world(pts, pose), np.asarray(grid).reshape(-1), w)

    def probability(self, window: tuple[slice, slice] = (slice(None), slice(None))) -> np.ndarray:
        """``(X, Y)`` float32 p(traversable) of the map, or of the cells ``window`` selects; NaN
        where no evidence has arrived."""
        p = 1.0 / (1.0 + np.exp(-np.clip(self.log_odds[window], -50, 50)))
        return np.where(self.views[window] > 0, p, np.nan).astype(np.float32)
