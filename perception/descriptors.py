"""More per-superpixel descriptors beside the HSV + LBP histograms of :mod:`perception.features`.

Each function returns an ``(S, b)`` float32 block whose rows sum to 1 (a histogram, or an energy
distribution), so every block fits the per-block Bhattacharyya distance and the Hellinger
embedding of the learners as the colour and texture blocks do. All of a frame's superpixels are
computed at once with ``torch.bincount`` over ``superpixel * b + bin``; no loop over superpixels.

Blocks (:data:`DESCRIPTORS`; ``superpixel_descriptors`` computes any subset):

- ``"opponent"``: joint histogram of the two chromatic opponent channels
  ``O1 = (R - G) / sqrt 2`` and ``O2 = (R + G - 2 B) / sqrt 6`` (van de Sande et al., PAMI 2010),
  divided by the intensity so shading does not move a pixel's bin.
- ``"lab"``: joint CIELAB a* x b* histogram (OpenCV's uint8 Lab: Kornia's float conversion is far
  over the frame budget on one thread; docs/perception.md).
- ``"lbp2"``, ``"lbp4"``: riu2 LBP of the grey image averaged down 2x / 4x (coarser texture than
  the R = 1 LBP of the default features), read at each superpixel's pixels of that scale.
- ``"orient"``, ``"orient2"``: oriented energy of the first-derivative steerable basis (Freeman and
  Adelson 1991) at the full and the half scale: ``E(theta) = sum (cos theta gx + sin theta gy)^2``
  over the superpixel, from its structure tensor sums, at ``n_orientations`` angles in [0, pi),
  normalised to sum 1. It says how directional the texture is and along which axis (grass blades
  stand up, trail ruts run along the view), which LBP's rotation invariance throws away.
- ``"contrast"``: histogram of the Sobel gradient magnitude in log-spaced grey-level steps, i.e.
  local contrast, which LBP (signs of differences only) ignores.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from functools import cache

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from .features import SuperpixelFeatures, lbp_codes, lbp_n_bins, rgb_to_tensor, to_gray_levels
from .superpixels import check_rgb_image

__all__ = [
    "DESCRIPTORS", "CONTRAST_EDGES", "descriptor_widths", "superpixel_descriptors", "opponent_histograms",
    "lab_histograms", "scaled_lbp_histograms", "oriented_energy", "contrast_histograms", "with_descriptors",
]

#: Gradient magnitude steps of the ``"contrast"`` block (Sobel magnitude / 4, in grey levels).
CONTRAST_EDGES = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)
DESCRIPTORS = ("opponent", "lab", "lbp2", "lbp4", "orient", "orient2", "contrast")
_OPPONENT_RANGE = 0.5  # |O1| / I and |O2| / I of natural scenes sit well inside this
_LAB_LOW, _LAB_SPAN = 96, 64  # uint8 a*, b* of natural scenes sit in 96..160 (128 = grey)


def _label_index(labels: np.ndarray | torch.Tensor, n: int) -> torch.Tensor:
    """``(H, W)`` superpixel ids -> ``(H*W,)`` int64, checked against ``0..n-1``."""
    flat = torch.as_tensor(np.ascontiguousarray(labels) if isinstance(labels, np.ndarray) else labels)
    if flat.dtype.is_floating_point or flat.dtype == torch.bool:
        raise ValueError(f"labels must be integer superpixel ids, got dtype {flat.dtype}")
    flat = flat.to(torch.int64).reshape(-1)
    if flat.numel() and (int(flat.min()) < 0 or int(flat.max()) >= n):
        raise ValueError(f"labels must lie in 0..{n - 1}, got {int(flat.min())}..{int(flat.max())}")
    return flat


def _histogram(flat: torch.Tensor, bins: torch.Tensor, n: int, n_bins: int,
               weights: torch.Tensor | None = None) -> torch.Tensor:
    """``(n, n_bins)`` float32 rows summing to 1; a superpixel with no mass gets a uniform row."""
    index = flat * n_bins + bins.reshape(-1).to(torch.int64)
    w = None if weights is None else weights.reshape(-1).to(torch.float64)
    counts = torch.bincount(index, weights=w, minlength=n * n_bins).reshape(n, n_bins).to(torch.float64)
    total = counts.sum(1, keepdim=True)
    return torch.where(total > 0, counts / total.clamp_min(1e-300), torch.full_like(counts, 1.0 / n_bins)).float()


def _joint_bins(a: torch.Tensor, b: torch.Tensor, low: float, span: float, n: int) -> torch.Tensor:
    qa = ((a - low) * (n / span)).floor().clamp_(0, n - 1).to(torch.int64)
    qb = ((b - low) * (n / span)).floor().clamp_(0, n - 1).to(torch.int64)
    return qa * n + qb


def opponent_histograms(image_t: torch.Tensor, labels, n: int, bins: int = 6) -> torch.Tensor:
    """Joint ``bins x bins`` histogram of the intensity-normalised opponent channels.

    Args:
        image_t: ``(1, 3, H, W)`` RGB in ``[0, 1]``; labels: ``(H, W)`` ids ``0..n-1``.

    Returns:
        ``(n, bins * bins)`` float32, rows sum to 1; bin ``i * bins + j`` holds ``O1 / I`` in step
        ``i`` and ``O2 / I`` in step ``j`` of ``[-0.5, 0.5)`` (clamped), ``I = (R + G + B) / 3``.
    """
    r, g, b = image_t[0, 0], image_t[0, 1], image_t[0, 2]
    intensity = ((r + g + b) / 3.0).clamp_min(1.0 / 255.0)
    o1 = (r - g) / (np.sqrt(2.0) * intensity)
    o2 = (r + g - 2.0 * b) / (np.sqrt(6.0) * intensity)
    code = _joint_bins(o1, o2, -_OPPONENT_RANGE, 2 * _OPPONENT_RANGE, bins)
    return _histogram(_label_index(labels, n), code, n, bins * bins)


def lab_histograms(image: np.ndarray, labels, n: int, bins: int = 6) -> torch.Tensor:
    """Joint ``bins x bins`` CIELAB a* x b* histogram (L* left out: the HSV block has brightness).

    Args:
        image: ``(H, W, 3)`` uint8 RGB; labels: ``(H, W)`` ids ``0..n-1``.

    Returns:
        ``(n, bins * bins)`` float32, rows sum to 1; a*, b* (OpenCV uint8, 128 = grey) in ``bins``
        steps of 96..160, clamped.
    """
    lab = torch.from_numpy(cv2.cvtColor(check_rgb_image(image), cv2.COLOR_RGB2LAB))
    code = _joint_bins(lab[..., 1].float(), lab[..., 2].float(), _LAB_LOW, _LAB_SPAN, bins)
    return _histogram(_label_index(labels, n), code, n, bins * bins)


def _downscaled(gray: torch.Tensor, labels: torch.Tensor, scale: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``(1, 1, H // k, W // k)`` grey averaged over k x k cells (rounded to levels) and the label
    at each cell's centre pixel, ``(H // k * W // k,)``."""
    small = torch.round(F.avg_pool2d(gray, scale)) if scale > 1 else gray
    height, width = small.shape[2:]
    c = scale // 2
    ids = labels[c : c + height * scale : scale, c : c + width * scale : scale]
    return small, ids.reshape(-1)


def scaled_lbp_histograms(gray: torch.Tensor, labels, n: int, scale: int = 2) -> torch.Tensor:
    """riu2 LBP histogram (P = 8, R = 1, 3x3 sampling) of the grey image averaged down ``scale`` x.

    Args:
        gray: ``(1, 1, H, W)`` grey levels 0..255; labels: ``(H, W)`` ids ``0..n-1``.

    Returns:
        ``(n, 10)`` float32, rows sum to 1 (a superpixel with no pixel at that scale: uniform).
    """
    height, width = gray.shape[2:]
    ids = _label_index(labels, n).reshape(height, width)
    small, small_ids = _downscaled(gray, ids, scale)
    codes = lbp_codes(small, "riu2", "nearest")
    return _histogram(small_ids, codes, n, lbp_n_bins("riu2"))


def _sobel(gray: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(1, 1, H, W)`` -> the ``(H, W)`` x and y Sobel derivatives (replicated border)."""
    kx = torch.tensor([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]], dtype=gray.dtype)
    kernel = torch.stack([kx, kx.T])[:, None]  # (2, 1, 3, 3)
    d = F.conv2d(F.pad(gray, (1, 1, 1, 1), mode="replicate"), kernel)
    return d[0, 0], d[0, 1]


def oriented_energy(gray: torch.Tensor, labels, n: int, n_orientations: int = 4, scale: int = 1) -> torch.Tensor:
    """Share of each orientation in the superpixel's first-derivative steerable energy.

    ``E(theta) = sum_pixels (cos theta gx + sin theta gy)^2 = c^2 Sxx + 2 c s Sxy + s^2 Syy``, so
    the ``n_orientations`` energies come from three weighted bincounts (the structure tensor).

    Args:
        gray: ``(1, 1, H, W)`` grey levels; labels: ``(H, W)`` ids ``0..n-1``; scale: the grey
            image is averaged down this many times first (coarser structure).

    Returns:
        ``(n, n_orientations)`` float32, rows sum to 1; column ``k`` is ``theta = k pi / n`` (0:
        the intensity changes along x, i.e. vertical edges). A flat superpixel gets a uniform row.
    """
    height, width = gray.shape[2:]
    ids = _label_index(labels, n).reshape(height, width)
    small, small_ids = _downscaled(gray.to(torch.float32), ids, scale)
    gx, gy = _sobel(small)
    sums = [torch.bincount(small_ids, weights=w.reshape(-1).to(torch.float64), minlength=n)
            for w in (gx * gx, gx * gy, gy * gy)]
    theta = torch.arange(n_orientations, dtype=torch.float64) * (np.pi / n_orientations)
    c, s = torch.cos(theta)[None], torch.sin(theta)[None]
    energy = (c * c * sums[0][:, None] + 2 * c * s * sums[1][:, None] + s * s * sums[2][:, None]).clamp_min(0.0)
    total = energy.sum(1, keepdim=True)
    return torch.where(total > 1e-9, energy / total.clamp_min(1e-300),
                       torch.full_like(energy, 1.0 / n_orientations)).float()


def _octave_table(edges: Sequence[float]) -> np.ndarray | None:
    """Bin of each integer magnitude 0..255 when ``edges`` are the octaves 1, 2, 4, ... (else None)."""
    e = np.asarray(edges, np.float64)
    if not (e.size and e[0] == 1.0 and np.all(e[1:] == 2 * e[:-1]) and e[-1] <= 128):
        return None
    return np.searchsorted(e, np.arange(256), side="right").astype(np.int64)


def contrast_histograms(gray: torch.Tensor, labels, n: int, edges: Sequence[float] = CONTRAST_EDGES) -> torch.Tensor:
    """Histogram of the Sobel gradient magnitude (``|g| / 4``, grey levels) in the steps ``edges``.

    Args:
        gray: ``(1, 1, H, W)`` grey levels 0..255; labels: ``(H, W)`` ids ``0..n-1``.

    Returns:
        ``(n, len(edges) + 1)`` float32, rows sum to 1; bin ``k`` holds magnitudes in
        ``[edges[k-1], edges[k])`` (bin 0 below ``edges[0]``: flat).
    """
    flat = _label_index(labels, n)
    table = _octave_table(edges)
    if table is None:
        gx, gy = _sobel(gray.to(torch.float32))
        magnitude = torch.sqrt(gx * gx + gy * gy) / 4.0
        code = torch.bucketize(magnitude, torch.tensor(list(edges), dtype=torch.float32), right=True)
        return _histogram(flat, code, n, len(edges) + 1)
    # octave edges (the default): OpenCV's Sobel and magnitude, then a table look-up of the
    # integer part, about a fifth of the torch path's cost (docs/perception.md)
    g = np.ascontiguousarray(gray[0, 0].numpy(), dtype=np.float32)
    sx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    sy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    mag = cv2.magnitude(sx, sy)
    np.multiply(mag, 0.25, out=mag)
    np.minimum(mag, 255.0, out=mag)
    code = torch.from_numpy(np.take(table, mag.astype(np.uint8)))
    return _histogram(flat, code, n, len(edges) + 1)


def descriptor_widths(n_orientations: int = 4, colour_bins: int = 6) -> dict[str, int]:
    """Width of each block of :data:`DESCRIPTORS`."""
    return {"opponent": colour_bins ** 2, "lab": colour_bins ** 2, "lbp2": 10, "lbp4": 10,
            "orient": n_orientations, "orient2": n_orientations, "contrast": len(CONTRAST_EDGES) + 1}


def superpixel_descriptors(
    image: np.ndarray,
    labels: np.ndarray,
    names: Sequence[str] = DESCRIPTORS,
    n: int | None = None,
    n_orientations: int = 4,
    colour_bins: int = 6,
) -> dict[str, np.ndarray]:
    """The blocks ``names`` of every superpixel of a frame.

    Args:
        image: ``(H, W, 3)`` uint8 RGB; labels: ``(H, W)`` integer ids ``0..S-1``; n: S (default
            ``labels.max() + 1``).

    Returns:
        name -> ``(S, b)`` float32 numpy block (rows sum to 1), in the order of ``names``.
    """
    image = check_rgb_image(image)
    if not isinstance(labels, np.ndarray) or labels.shape != image.shape[:2]:
        shape = labels.shape if isinstance(labels, np.ndarray) else type(labels).__name__
        raise ValueError(f"labels must be an array of shape {image.shape[:2]}, got {shape}")
    unknown = [name for name in names if name not in DESCRIPTORS]
    if unknown:
        raise ValueError(f"unknown descriptor(s) {unknown}; known: {list(DESCRIPTORS)}")
    n = int(labels.max()) + 1 if n is None else int(n)
    image_t = rgb_to_tensor(image)
    gray = cache(lambda: to_gray_levels(image_t))  # once, and only for the texture descriptors
    make = {
        "opponent": lambda: opponent_histograms(image_t, labels, n, colour_bins),
        "lab": lambda: lab_histograms(image, labels, n, colour_bins),
        "lbp2": lambda: scaled_lbp_histograms(gray(), labels, n, 2),
        "lbp4": lambda: scaled_lbp_histograms(gray(), labels, n, 4),
        "orient": lambda: oriented_energy(gray(), labels, n, n_orientations, 1),
        "orient2": lambda: oriented_energy(gray(), labels, n, n_orientations, 2),
        "contrast": lambda: contrast_histograms(gray(), labels, n),
    }
    return {name: np.ascontiguousarray(make[name]().numpy(), dtype=np.float32) for name in names}


def with_descriptors(features: SuperpixelFeatures, image: np.ndarray, labels: np.ndarray,
                     names: Sequence[str]) -> SuperpixelFeatures:
    """``features`` with the blocks ``names`` appended to ``hist`` (``(S, D)`` -> ``(S, D + sum b)``),
    one named block each; the other blocks keep their columns."""
    blocks = superpixel_descriptors(image, labels, names, n=features.n)
    slices, start = dict(features.block_slices), features.hist.shape[1]
    for name, block in blocks.items():
        if name in slices:
            raise ValueError(f"features already have a {name!r} block")
        slices[name] = slice(start, start + block.shape[1])
        start += block.shape[1]
    hist = np.ascontiguousarray(np.concatenate([features.hist, *blocks.values()], axis=1), dtype=np.float32)
    return replace(features, hist=hist, block_slices=slices)
