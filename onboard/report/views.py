"""The overlay video's frame: the camera with its traversability overlay and, beside it, the
bird's-eye grid as a person reads it (forward up, metric axes, the vehicle, a colour bar).

Drawn with OpenCV on the frame itself (a video frame per camera frame; matplotlib would cost tens
of milliseconds each). Colours are those of :func:`onboard.recording.recorder.grid_rgba` and the overlay:
red (0, not traversable) to green (1, traversable); unseen cells dark grey.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from perception.overlay import overlay

__all__ = ["GridExtent", "grid_image", "grid_panel", "panel_width", "compose_view"]

_RED, _GREEN, _UNSEEN = np.array([230, 0, 0]), np.array([0, 220, 0]), 40
_FONT = cv2.FONT_HERSHEY_SIMPLEX


@dataclass(frozen=True)
class GridExtent:
    """The grid's area in ``base`` (metres): x from ``x_min`` to ``x_max`` ahead, y within ``±y_half``."""

    x_min: float = 0.0
    x_max: float = 10.0
    y_half: float = 5.0

    @classmethod
    def of(cls, grid_section) -> GridExtent:
        """From the configuration's ``[grid]`` section."""
        return cls(grid_section.x_min_m, grid_section.x_max_m, grid_section.y_half_m)


def _colour(p: np.ndarray) -> np.ndarray:
    return np.clip(p[..., None] * _GREEN + (1 - p[..., None]) * _RED, 0, 255).astype(np.uint8)


def _grid_rgb(grid: np.ndarray) -> np.ndarray:
    """``(X, Y, 3)`` RGB of a ``(X, Y)`` grid, forward up, left on the left (one pixel a cell)."""
    g = grid[::-1, ::-1]  # rows: far x at the top; columns: +y (left) on the left
    rgb = np.full((*g.shape, 3), _UNSEEN, np.uint8)
    known = np.isfinite(g)
    rgb[known] = _colour(g[known])
    return rgb


def grid_image(grid: np.ndarray, size: int = 240) -> np.ndarray:
    """``(size, size, 3)`` RGB bird's-eye view of a ``(X, Y)`` grid: forward up, left on the left."""
    return cv2.resize(_grid_rgb(grid), (size, size), interpolation=cv2.INTER_NEAREST)


def _ticks(lo: float, hi: float, n: int = 5) -> np.ndarray:
    step = max(1.0, float(np.round((hi - lo) / n)))
    return np.arange(np.ceil(lo / step) * step, hi + 1e-9, step)


_TOP, _LEFT, _BAR_W, _BOTTOM, _RIGHT = 12, 38, 14, 34, 54  # margins (px): axes labels, the colour bar


def panel_width(extent: GridExtent, height: int) -> int:
    """The width at which :func:`grid_panel` draws the grid to the panel's full height."""
    e = extent
    scale = (height - _TOP - _BOTTOM) / (e.x_max - min(e.x_min, -0.6))
    return int(np.ceil(2 * e.y_half * scale)) + _LEFT + _RIGHT


def grid_panel(grid: np.ndarray, extent: GridExtent, height: int, width: int) -> np.ndarray:
    """``(height, width, 3)`` RGB panel: the grid drawn to scale with metric axes (x ahead, y left),
    the vehicle at the base origin and a colour bar of p(traversable)."""
    panel = np.full((height, width, 3), 20, np.uint8)
    e = extent
    top, left, bar_w = _TOP, _LEFT, _BAR_W
    right, bottom = width - _RIGHT, height - _BOTTOM
    # metres -> pixels, one scale for both axes; the vehicle (x = 0) is drawn even when x_min > 0
    x_lo = min(e.x_min, -0.6)
    scale = min((right - left) / (2 * e.y_half), (bottom - top) / (e.x_max - x_lo))
    cx = left + (right - left) / 2

    def px(x: float, y: float) -> tuple[int, int]:
        return int(round(cx - y * scale)), int(round(bottom - (x - x_lo) * scale))

    (u0, v0), (u1, v1) = px(e.x_max, e.y_half), px(e.x_min, -e.y_half)
    panel[v0:v1, u0:u1] = cv2.resize(_grid_rgb(grid), (u1 - u0, v1 - v0), interpolation=cv2.INTER_NEAREST)
    white = (230, 230, 230)
    for x in _ticks(e.x_min, e.x_max):
        u, v = px(x, e.y_half)
        cv2.line(panel, (u - 4, v), (u, v), white, 1)
        cv2.putText(panel, f"{x:g}", (2, v + 4), _FONT, 0.35, white, 1, cv2.LINE_AA)
    for y in _ticks(-e.y_half, e.y_half):
        u, v = px(e.x_min, y)
        cv2.line(panel, (u, v), (u, v + 4), white, 1)
        cv2.putText(panel, f"{y:g}", (u - 6, v + 15), _FONT, 0.35, white, 1, cv2.LINE_AA)
    cv2.putText(panel, "x (m)", (2, height - 18), _FONT, 0.35, white, 1, cv2.LINE_AA)
    cv2.putText(panel, "y (m, left +)", (left, height - 4), _FONT, 0.35, white, 1, cv2.LINE_AA)
    # the vehicle: a triangle pointing forward at the base origin (rear axle)
    u, v = px(0.0, 0.0)
    s = max(4, int(0.35 * scale))
    cv2.fillPoly(panel, [np.array([(u, v - 2 * s), (u - s, v + s), (u + s, v + s)], np.int32)], (80, 160, 255))
    # colour bar: p(traversable) 1 at the top, 0 at the bottom
    b0, b1 = right + 22, right + 22 + bar_w
    ramp = _colour(np.linspace(1, 0, bottom - top))[:, None, :]
    panel[top:bottom, b0:b1] = np.repeat(ramp, bar_w, axis=1)
    for p, v in ((1.0, top + 4), (0.5, (top + bottom) // 2), (0.0, bottom)):
        cv2.putText(panel, f"{p:g}", (b1 + 2, v), _FONT, 0.35, white, 1, cv2.LINE_AA)
    cv2.putText(panel, "p(trav.)", (b0 - 16, height - 4), _FONT, 0.35, white, 1, cv2.LINE_AA)
    return panel


def compose_view(result, learner: str | None = None, text: str = "", extent: GridExtent | None = None) -> np.ndarray:
    """The camera frame with its traversability overlay, the grid panel beside it (same height)."""
    view = overlay(result.image, result.prob_map(learner))
    h = view.shape[0]
    e = extent or GridExtent()
    ph = max(h, 240)  # the panel's text needs about this many rows; smaller frames get it scaled down
    side = grid_panel(result.grid, e, ph, panel_width(e, ph))
    if ph != h:
        side = cv2.resize(side, (max(1, round(side.shape[1] * h / ph)), h), interpolation=cv2.INTER_AREA)
    out = np.ascontiguousarray(np.concatenate([view, side], axis=1))
    if text:
        cv2.putText(out, text, (8, 22), _FONT, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
    return out
