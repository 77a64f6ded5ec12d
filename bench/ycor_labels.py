"""The labels a robot could have on a YCOR frame: footprint, bumper/slip events, horizon, hood.

YCOR publishes no calibration, so the camera geometry is a flat-ground pinhole fixed once for all
frames (fractions of the image; x from the left, y from the top):

- the ground's horizon at ``CORRIDOR["horizon"]`` = 0.35 H (the YCOR horizon sits at 0.3-0.4 H);
- the vehicle's path (its corridor) is centred and, as a strip of constant width on flat ground,
  its half-width in the image grows linearly below the horizon:
  ``|x - 0.5| <= CORRIDOR["slope"] * (y - horizon)``; the slope 0.27 makes the corridor as wide
  as the footprint trapezoid's top edge (0.40-0.60 W at 0.72 H);
- the hood (``HOOD``): the pixels that are void in at least half of the ``ycor/tune`` frames, a
  fixed region at the bottom centre (rows >= 0.96 H, 0.30-0.88 W). A superpixel whose centroid
  lies in it is masked, whatever its ground truth.

An emulated bumper or slip event (:func:`event_samples`): per frame, a zone of the corridor at a
sampled distance (rows ``[y0, y0 + ZONE_HEIGHT]``, ``y0`` uniform in ``ZONE_TOPS``, ahead of the
footprint) is what the robot drives into next. The event fires when the zone is blocked (its
non-void, non-puddle pixels are mostly obstacle or vegetation in the ground truth: the robot would
hit it or spin) or, with probability ``false_rate``, anyway (a slip on loose ground, a bump on a
branch). Then every superpixel centred in the zone becomes a negative, whatever its class: that
is what the onboard labeller does with the zone ahead of the vehicle. The ground truth decides only
whether the robot meets an obstacle, never which superpixels are labelled.

Driven through (:func:`driven_through`, an option of the benchmark): a frame with no event whose
corridor between ``DRIVEN_ROWS`` is not blocked is ground the robot drives over in the next second
without a bump or a slip, so in hindsight every superpixel centred there is traversable, whatever
its class, as the footprint is.

``mode="classes"`` reproduces the earlier emulation (for comparison only): superpixels of the band
0.55-0.72 H, full width, whose ground truth is obstacle or vegetation, each kept with probability
``false_rate``.
"""
from __future__ import annotations

from typing import Any

import numpy as np

CORRIDOR = {"horizon": 0.35, "slope": 0.27, "centre": 0.5}
HOOD: dict[str, Any] = {"y_top": 0.96, "x": (0.30, 0.88)}
ZONE_TOPS = (0.55, 0.66)  # the zone's top row is drawn uniformly in this range
ZONE_HEIGHT = 0.06
BLOCKING_CLASSES = (5, 6, 7)  # obstacle, low vegetation, high vegetation
IGNORED_CLASSES = (0, 4)  # void, puddle: neither block nor clear the path
CLASS_EVENT_CLASSES = BLOCKING_CLASSES  # mode="classes"
CLASS_EVENT_BAND = (0.55, 0.72)
EVENT_MODES = ("honest", "classes")
DRIVEN_ROWS = (0.55, 0.72)  # the corridor from the event zones' top to the footprint's


def in_hood(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``(N,) bool``: points (fractions of width and height) inside the fixed hood region."""
    x, y = np.asarray(x), np.asarray(y)
    return (y >= HOOD["y_top"]) & (x >= HOOD["x"][0]) & (x <= HOOD["x"][1])


def in_corridor(x: np.ndarray, y: np.ndarray, y0: float, y1: float) -> np.ndarray:
    """``(N,) bool``: points (fractions) in the vehicle's corridor between rows ``y0`` and ``y1``."""
    x, y = np.asarray(x), np.asarray(y)
    half = CORRIDOR["slope"] * np.maximum(y - CORRIDOR["horizon"], 0.0)
    return (y >= y0) & (y < y1) & (np.abs(x - CORRIDOR["centre"]) <= half)


def zone_blocked(class_counts: np.ndarray) -> bool:
    """Whether a zone whose superpixels hold ``class_counts`` ``(n, 9)`` pixels is mostly blocking
    (obstacle or vegetation) among its pixels that are neither void nor puddle."""
    total = np.asarray(class_counts, dtype=np.int64).sum(0)
    blocking = total[list(BLOCKING_CLASSES)].sum()
    counted = total.sum() - total[list(IGNORED_CLASSES)].sum()
    return bool(counted > 0 and blocking >= 0.5 * counted)


def event_samples(x: np.ndarray, y: np.ndarray, class_counts: np.ndarray, gt: np.ndarray, band: np.ndarray,
                  rng: np.random.Generator, false_rate: float, mode: str = "honest",
                  min_cover: float = 0.5) -> tuple[np.ndarray, str | None]:
    """Indices of one frame's superpixels that an emulated event labels non-traversable.

    Args:
        x, y: ``(S,)`` centroids as fractions of the width and height.
        class_counts: ``(S, 9)`` ground-truth pixels of each class (only to decide whether the
            sampled zone blocks the path; ``mode="honest"``).
        gt: ``(S,)`` majority class, band: ``(S,)`` share in the event band (``mode="classes"`` only).
        rng: the emulation's generator (one zone draw and one coin per frame).
        false_rate: probability of an event when the path is clear (``honest``), or of keeping each
            chosen superpixel (``classes``).

    Returns:
        ``(indices, cause)``: cause ``"blocked"``, ``"spurious"`` or None (no event).
    """
    if mode not in EVENT_MODES:
        raise ValueError(f"event mode must be one of {EVENT_MODES}, got {mode!r}")
    if mode == "classes":
        hit = (band >= min_cover) & np.isin(gt, CLASS_EVENT_CLASSES) & (rng.random(gt.size) < false_rate)
        return np.flatnonzero(hit), ("blocked" if hit.any() else None)
    y0 = rng.uniform(*ZONE_TOPS)
    coin = rng.random() < false_rate
    zone = np.flatnonzero(in_corridor(x, y, y0, y0 + ZONE_HEIGHT))
    if zone.size == 0:
        return zone, None
    if zone_blocked(class_counts[zone]):
        return zone, "blocked"
    return (zone, "spurious") if coin else (zone[:0], None)


def driven_through(x: np.ndarray, y: np.ndarray, class_counts: np.ndarray) -> np.ndarray:
    """Indices of the superpixels centred in the corridor between ``DRIVEN_ROWS`` (hood masked),
    or none when that stretch is blocked (:func:`zone_blocked`: the robot would have hit or spun
    there). The caller labels them traversable only in a frame where no event fired."""
    x, y = np.asarray(x), np.asarray(y)
    stretch = np.flatnonzero(in_corridor(x, y, *DRIVEN_ROWS) & ~in_hood(x, y))
    if stretch.size == 0 or zone_blocked(np.asarray(class_counts)[stretch]):
        return stretch[:0]
    return stretch
