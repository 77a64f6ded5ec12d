"""Where a superpixel lies in the image, as a histogram block next to the colour and texture ones.

A camera fixed to a vehicle looks at the ground in the lower part of the image and at whatever
stands above the ground (trees, sky) in the upper part, so the image row is a strong cue for
traversability that colour and texture do not carry. :func:`position_histograms` turns the row of
each superpixel's centroid into a small normalised histogram, so it joins the Bhattacharyya
distance as one more block (``inbc.bhattacharyya_distance`` averages the blocks' distances, so
the position weighs as much as the colour or the texture block whatever its number of bins).

The binning is soft (linear interpolation between the centres of ``bins`` equal bands), so the
block changes continuously with the row and two superpixels a few pixels apart stay close. With
2 bins the block is ``(1 - t, t)`` clipped to the bin centres, ``t`` the row as a fraction of the
height; more bins make it more local (measured in docs/ycor-benchmarks.md: 2 to 4 bins are the
best, 8 and 16 worse).

Only the row is used: the column says which side of the trail a superpixel is on, not whether it
can be driven.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from perception.features import SuperpixelFeatures

__all__ = ["position_histograms", "with_position"]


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
    u = np.clip((rows + 0.5) / float(height) * bins - 0.5, 0.0, bins - 1.0)
    lo = np.floor(u).astype(np.int64)
    hi = np.minimum(lo + 1, bins - 1)
    w_hi = u - lo
    out = np.zeros((rows.size, bins), dtype=np.float64)
    idx = np.arange(rows.size)
    np.add.at(out, (idx, lo), 1.0 - w_hi)
    np.add.at(out, (idx, hi), w_hi)
    return out.astype(np.float32)


def with_position(features: SuperpixelFeatures, height: int, bins: int = 2) -> SuperpixelFeatures:
    """``features`` with a ``"position"`` block of :func:`position_histograms` appended to ``hist``
    (``(S, D)`` -> ``(S, D + bins)``; the other blocks keep their columns)."""
    pos = position_histograms(features.centroids[:, 1], height, bins)
    start = features.hist.shape[1]
    slices = dict(features.block_slices)
    if "position" in slices:
        raise ValueError("features already have a 'position' block")
    slices["position"] = slice(start, start + bins)
    hist = np.ascontiguousarray(np.concatenate([features.hist, pos], axis=1), dtype=np.float32)
    return replace(features, hist=hist, block_slices=slices)
