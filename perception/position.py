"""Where a superpixel lies, as a histogram block next to the colour and texture ones.

A camera fixed to a vehicle looks at the ground near it in the lower part of the image and at
whatever stands above the ground far off (trees, sky) in the upper part, so where a superpixel lies
is a strong cue for traversability that colour and texture do not carry. Two measures of it, each
a small normalised histogram that joins the Bhattacharyya distance as one more block
(``inbc.bhattacharyya_distance`` averages the blocks' distances, so the position weighs as much
as the colour or the texture block whatever its number of bins):

- :func:`ground_distance_histograms`, wherever a camera model exists (onboard, always): each
  superpixel's centroid is taken back through the camera model to flat ground and its distance
  ahead (``x`` in ``base``) binned softly on a log scale from ``near_m`` to ``far_m``; a centroid
  at or above the horizon (its ray never meets the ground) goes to the far bin, which the ground
  reaches continuously as it recedes. It depends on the ground point only, not on the camera, so
  two robots with different cameras (heights, pitches, lenses, resolutions) give the same block
  for the same ground, and one robot's samples mean the same to another's learner.
- :func:`position_histograms`, where there is no camera model (the YCOR frames): the centroid's
  image row as a fraction of the height. Its meaning belongs to one camera.

The binning is soft (linear interpolation between the centres of ``bins`` equal bands), so the
block changes continuously with the row and two superpixels a few pixels apart stay close. With
2 bins the block is ``(1 - t, t)`` clipped to the bin centres, ``t`` the row as a fraction of the
height; more bins make it more local (measured in docs/ycor-benchmarks.md: 2 to 4 bins are the
best, 8 and 16 worse).

Only the distance ahead (or the row) is used: the side says which side of the trail a superpixel is
on, not whether it can be driven.

The log scale gives each bin the same ratio of distances, as perspective spaces flat ground down
the image. With the onboard defaults (2 bins centred on 1 and 8 m, ``perception.position_near_m``
and ``position_far_m``; 8 m is as far as the footprint labels, ``footprint.max_distance_m``) the
block is half and half 2.8 m ahead for every camera; the 2-bin row block is half and half on the
middle row, which is ground 3.6 m ahead of the simulated car (camera 1 m high) and 1.8 m ahead of
the small robot (0.5 m).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from perception.features import SuperpixelFeatures
from perception.geometry import CameraModel

__all__ = ["ground_distance_histograms", "position_histograms", "soft_bins", "with_ground_position", "with_position"]


def soft_bins(u: np.ndarray, bins: int) -> np.ndarray:
    """``(S, bins)`` float32: each position ``u`` (in bin units, clipped to ``[0, bins - 1]``)
    split between the two nearest bin centres in proportion to its distance to them."""
    u = np.clip(np.asarray(u, dtype=np.float64), 0.0, bins - 1.0)
    lo = np.floor(u).astype(np.int64)
    hi = np.minimum(lo + 1, bins - 1)
    w_hi = u - lo
    out = np.zeros((u.size, bins), dtype=np.float64)
    idx = np.arange(u.size)
    np.add.at(out, (idx, lo), 1.0 - w_hi)
    np.add.at(out, (idx, hi), w_hi)
    return out.astype(np.float32)


def ground_distance_histograms(camera: CameraModel, centroids: np.ndarray, bins: int = 2,
                               near_m: float = 1.0, far_m: float = 8.0) -> np.ndarray:
    """Soft histogram of the flat-ground distance ahead of each superpixel's centroid.

    Args:
        camera: the camera model the centroids are pixels of (``CameraModel.pixels_to_ground``).
        centroids: ``(S, 2)`` ``(column, row)`` pixels (``SuperpixelFeatures.centroids``).
        bins: number of bins (>= 1); bin 0 is centred on ``near_m``, bin ``bins - 1`` on ``far_m``,
            the others spaced evenly on a log scale between them.
        near_m, far_m: the range (metres ahead of the ``base`` origin, ``0 < near_m < far_m``).

    Returns:
        ``(S, bins)`` float32, each row sums to 1: the distance's weight split between the two
        nearest bin centres (log scale); ground nearer than ``near_m`` (or behind the base origin)
        all in bin 0, ground beyond ``far_m`` and centroids at or above the horizon all in the far
        bin.
    """
    c = np.asarray(centroids, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 2:
        raise ValueError(f"centroids must have shape (S, 2), got {c.shape}")
    if not np.isfinite(c).all():
        raise ValueError("centroids contains NaN or inf")
    if int(bins) < 1:
        raise ValueError(f"bins must be >= 1, got {bins}")
    if not 0 < near_m < far_m:
        raise ValueError(f"the range must have 0 < near_m < far_m, got {near_m} and {far_m}")
    bins = int(bins)
    if bins == 1 or len(c) == 0:
        return np.ones((len(c), bins), np.float32)
    xy, valid = camera.pixels_to_ground(c)
    ahead = np.where(valid, xy[:, 0], np.inf)  # no ground: as far as it gets
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.log(np.maximum(ahead, near_m) / near_m) / np.log(far_m / near_m) * (bins - 1)
    return soft_bins(np.where(np.isfinite(u), u, bins - 1.0), bins)


def position_histograms(rows: np.ndarray, height: int, bins: int = 2) -> np.ndarray:
    """Soft histogram of the image row of each superpixel.

    Args:
        rows: ``(S,)`` centroid rows in pixels (``SuperpixelFeatures.centroids[:, 1]``).
        height: image height in pixels.
        bins: number of equal horizontal bands (>= 1).

    Returns:
        ``(S, bins)`` float32, each row sums to 1: the row's weight is split between the two
        nearest band centres in proportion to its distance to them (all of it to the top or bottom
        band beyond their centres).
    """
    rows = np.asarray(rows, dtype=np.float64)
    if rows.ndim != 1:
        raise ValueError(f"rows must have shape (S,), got {rows.shape}")
    if not np.isfinite(rows).all():
        raise ValueError("rows contains NaN or inf")
    if int(height) < 1:
        raise ValueError(f"height must be >= 1, got {height}")
    if int(bins) < 1:
        raise ValueError(f"bins must be >= 1, got {bins}")
    bins = int(bins)
    # position in band units, 0 at the centre of the top band, bins - 1 at the bottom one
    return soft_bins((rows + 0.5) / float(height) * bins - 0.5, bins)


def with_position(features: SuperpixelFeatures, height: int, bins: int = 2) -> SuperpixelFeatures:
    """``features`` with a ``"position"`` block of :func:`position_histograms` appended to ``hist``
    (``(S, D)`` -> ``(S, D + bins)``; the other blocks keep their columns)."""
    return _append_position(features, position_histograms(features.centroids[:, 1], height, bins))


def with_ground_position(features: SuperpixelFeatures, camera: CameraModel, bins: int = 2,
                         near_m: float = 1.0, far_m: float = 8.0) -> SuperpixelFeatures:
    """``features`` with a ``"position"`` block of :func:`ground_distance_histograms` appended to
    ``hist``, as :func:`with_position`."""
    return _append_position(features, ground_distance_histograms(camera, features.centroids, bins, near_m, far_m))


def _append_position(features: SuperpixelFeatures, pos: np.ndarray) -> SuperpixelFeatures:
    bins = pos.shape[1]
    start = features.hist.shape[1]
    slices = dict(features.block_slices)
    if "position" in slices:
        raise ValueError("features already have a 'position' block")
    slices["position"] = slice(start, start + bins)
    hist = np.ascontiguousarray(np.concatenate([features.hist, pos], axis=1), dtype=np.float32)
    return replace(features, hist=hist, block_slices=slices)
