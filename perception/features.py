"""Per-superpixel colour (HSV) and texture (LBP) histograms, Kornia style on CPU torch tensors.

Everything for all superpixels of a frame is computed at once: each pixel contributes to bin
``superpixel_id * n_bins + bin`` of one ``torch.bincount``; there is no loop over superpixels.

Bin layout of ``SuperpixelFeatures.hist`` with the default ``FeatureConfig``
(``hsv_bins=(8, 4, 8)``, ``hsv_layout="hs+v"``, ``lbp_mapping="riu2"``), D = 50::

    columns  0..31  block "hsv", part 1: joint hue x saturation grid, column = h_bin * 4 + s_bin
                    (hue in 8 sectors of 45 deg starting at red, saturation in 4 equal steps)
    columns 32..39  block "hsv", part 2: value (brightness) in 8 equal steps
    columns 40..49  block "lbp": rotation-invariant uniform LBP codes 0..9 (riu2, P=8, R=1):
                    0..8 = number of neighbours >= centre for uniform patterns, 9 = non-uniform

Normalisation convention: every *block* named in ``block_slices`` sums to 1 for every superpixel
(so a whole row sums to ``len(block_slices)``, 2 by default). A block made of several parts (the
``"hs+v"`` and ``"h+s+v"`` layouts) weights its parts equally: each part is a normalised histogram
divided by the number of parts. The Bhattacharyya coefficient of a block is then the mean of its
parts' coefficients.

Why these defaults: a joint H x S grid separates green grass from green-brown trail and blue sky
better than marginal hue and saturation (the hue of a grey pixel is meaningless, and the joint grid
keeps low-saturation pixels in their own row), while V on its own axis separates shaded high
vegetation from sunlit grass without multiplying the bins (a full 8x4x8 joint histogram has 256
bins, far more than the ~900 pixels of a superpixel at s = 30 can fill). riu2 LBP (10 bins) is the
compact, rotation-invariant texture descriptor of Ojala et al. 2002; ``"uniform"`` (59 bins) is
available when orientation matters.

Backends (same bins, same D): HSV from ``kornia.color.rgb_to_hsv`` (default) or OpenCV's uint8
``RGB2HSV_FULL`` and ``RGB2GRAY`` (``color_backend="opencv"``); LBP diagonals bilinear and skimage-exact (default) or
the 3x3 corner pixels (``lbp_interpolation="nearest"``). ``FeatureConfig.realtime()`` picks the
cheaper pair; ``bench/superpixels.py`` measures both in time and in kNN AUC.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache, lru_cache
from typing import Literal

import cv2
import kornia
import numpy as np
import torch

from drivers.settings import check_settings

from .superpixels import check_rgb_image

try:  # kornia >= 0.8.3 moved it; kornia.utils still has it (deprecated)
    from kornia.image import image_to_tensor as _image_to_tensor
except ImportError:  # pragma: no cover - older kornia
    from kornia.utils import image_to_tensor as _image_to_tensor

LbpMapping = Literal["riu2", "uniform", "ri", "default"]
HsvLayout = Literal["hs+v", "h+s+v", "hsv"]

#: Which ``skimage.feature.local_binary_pattern(P=8, R=1, method=...)`` each mapping reproduces.
SKIMAGE_LBP_METHOD: dict[str, str] = {
    "riu2": "uniform",  # rotation-invariant uniform, 10 codes
    "uniform": "nri_uniform",  # uniform, not rotation invariant (u2), 59 codes
    "ri": "ror",  # rotation invariant, 36 distinct codes (values are the minimal rotations)
    "default": "default",  # raw 8-bit pattern, 256 codes
}

_P = 8  # neighbours


def rgb_to_tensor(image: np.ndarray) -> torch.Tensor:
    """RGB uint8 ``(H, W, 3)`` array -> ``(1, 3, H, W)`` float32 tensor in ``[0, 1]``."""
    image = check_rgb_image(image)
    return _image_to_tensor(image, keepdim=False).float().div_(255.0)


# --------------------------------------------------------------------------------------------
# LBP
# --------------------------------------------------------------------------------------------


def _bits(code: int) -> list[int]:
    return [(code >> i) & 1 for i in range(_P)]


def _riu2(code: int) -> int:
    s = _bits(code)
    # skimage counts transitions along the chain without the wrap-around pair; the circular count
    # is even, so "<= 2" gives the same verdict as the textbook U <= 2 test.
    changes = sum(abs(s[i] - s[i + 1]) for i in range(_P - 1))
    return sum(s) if changes <= 2 else _P + 1


def _nri_uniform(code: int) -> int:
    s = _bits(code)
    changes = sum(abs(s[i] - s[i + 1]) for i in range(_P - 1))
    if changes > 2:
        return _P * (_P - 1) + 2
    n_ones = sum(s)
    if n_ones == 0:
        return 0
    if n_ones == _P:
        return _P * (_P - 1) + 1
    first_one = s.index(1)
    first_zero = s.index(0)
    rot_index = n_ones - first_zero if first_one == 0 else _P - first_one
    return 1 + (n_ones - 1) * _P + rot_index


def _ror(code: int) -> int:
    best, value = code, code
    for _ in range(_P - 1):
        value = (value >> 1) | ((value & 1) << (_P - 1))
        best = min(best, value)
    return best


@cache
def _lbp_tables(mapping: str) -> tuple[torch.Tensor, torch.Tensor, int]:
    """``(code_lut (256,), bin_lut (256,), n_bins)``: raw pattern -> skimage code -> histogram bin."""
    if mapping not in SKIMAGE_LBP_METHOD:
        raise ValueError(f"mapping must be one of {tuple(SKIMAGE_LBP_METHOD)}, got {mapping!r}")
    fn = {"riu2": _riu2, "uniform": _nri_uniform, "ri": _ror, "default": lambda c: c}[mapping]
    codes = np.array([fn(c) for c in range(2**_P)], dtype=np.int64)
    values = np.unique(codes)  # compact, sorted bins (only "ri" has gaps)
    bins = np.searchsorted(values, codes)
    n_bins = {"riu2": _P + 2, "uniform": _P * (_P - 1) + 3}.get(mapping, len(values))
    if mapping in ("riu2", "uniform"):
        bins = codes  # codes are already 0..n_bins-1
    return torch.from_numpy(codes), torch.from_numpy(bins), int(n_bins)


def lbp_n_bins(mapping: LbpMapping = "riu2") -> int:
    """Number of histogram bins of an LBP mapping (riu2 10, uniform 59, ri 36, default 256)."""
    return _lbp_tables(mapping)[2]


def _frac(x: np.ndarray) -> np.ndarray:
    return x - np.floor(x)


def lbp_codes(
    gray: torch.Tensor, mapping: LbpMapping = "riu2", interpolation: Literal["bilinear", "nearest"] = "bilinear"
) -> torch.Tensor:
    """Local binary pattern codes, 8 neighbours on a circle of radius 1.

    Reproduces ``skimage.feature.local_binary_pattern(img, P=8, R=1, method=SKIMAGE_LBP_METHOD
    [mapping])`` pixel for pixel (written here because Kornia has no LBP): neighbour ``p`` sits at
    angle ``2*pi*p/8`` (p = 0 to the right, counter-clockwise in the image), the four diagonal
    neighbours are bilinearly interpolated at distance 1 with skimage's exact float64 arithmetic,
    bit ``p`` is set when ``neighbour >= centre``, and pixels outside the image read as 0
    (skimage's constant-zero border: on the outermost row/column the outside neighbours are 0,
    so those bits are set only where the centre is 0).

    Args:
        gray: ``(B, 1, H, W)`` grey levels, any real dtype (integer levels 0..255 recommended,
            as skimage recommends integer images; ties then behave predictably on flat areas).
        mapping: ``"riu2"`` (10 codes), ``"uniform"`` (59), ``"ri"`` (36 distinct values in
            0..255) or ``"default"`` (0..255).
        interpolation: ``"bilinear"`` (skimage-exact, float64) or ``"nearest"`` (the classic 3x3
            LBP whose diagonals are the corner pixels: cheaper, but not skimage's R = 1).

    Returns:
        ``(B, 1, H, W)`` int64 codes with the same values as scikit-image.
    """
    if not isinstance(gray, torch.Tensor) or gray.ndim != 4 or gray.shape[1] != 1:
        shape = tuple(gray.shape) if isinstance(gray, torch.Tensor) else type(gray).__name__
        raise ValueError(f"gray must be a (B, 1, H, W) tensor, got {shape}")
    if gray.shape[2] == 0 or gray.shape[3] == 0:
        raise ValueError(f"gray is empty: shape {tuple(gray.shape)}")
    code_lut, _, _ = _lbp_tables(mapping)
    if interpolation == "nearest":
        return code_lut[_raw_lbp_nearest(gray).long()]
    if interpolation != "bilinear":
        raise ValueError(f"interpolation must be 'bilinear' or 'nearest', got {interpolation!r}")
    return code_lut[_raw_lbp_bilinear(gray).long()]


# Neighbour p at angle 2*pi*p/8 -> (row offset, col offset), skimage's rounding to 5 decimals.
_OFFSETS = [
    (float(np.round(-np.sin(2 * np.pi * p / _P), 5)), float(np.round(np.cos(2 * np.pi * p / _P), 5)))
    for p in range(_P)
]
_AXIS = {p: (int(r), int(c)) for p, (r, c) in enumerate(_OFFSETS) if r == int(r) and c == int(c)}
_DIAGONAL_D = _OFFSETS[1][1]  # 0.70711


def _raw_lbp_bilinear(gray: torch.Tensor, stripe_rows: int = 64) -> torch.Tensor:
    """Raw 8-bit pattern (uint8) with skimage's bilinear sampling and float64 arithmetic.

    skimage samples neighbour p at (r + rp, c + cp) with corners floor/ceil and weights
    ``dr = (r + rp) - floor(r + rp)`` (these differ in the last bit from row to row, hence the
    per-row/column weight vectors) and evaluates
    ``(1 - dr) * ((1 - dc) * tl + dc * tr) + dr * ((1 - dc) * bl + dc * br)``; the same operations
    in the same order give the same doubles, so ties on flat areas resolve the same way. The two
    right (left) diagonals share the horizontal interpolation of one column pair, computed once.
    """
    height, width = gray.shape[2:]
    centre = gray.to(torch.float64)
    padded = torch.nn.functional.pad(centre, (1, 1, 1, 1), value=0.0)
    cols = np.arange(width, dtype=np.float64)
    d = _DIAGONAL_D

    def weights(x: np.ndarray, shape: tuple[int, ...]) -> tuple[torch.Tensor, torch.Tensor]:
        w = _frac(x)
        return torch.from_numpy(1.0 - w).view(shape), torch.from_numpy(w).view(shape)

    right = weights(cols + d, (1, 1, 1, width))  # columns c + 0.70711: corners c, c+1
    left = weights(cols - d, (1, 1, 1, width))  # columns c - 0.70711: corners c-1, c
    code = torch.zeros(centre.shape, dtype=torch.uint8)
    # Stripes of rows keep the float64 temporaries in cache (about 1.7x faster on this CPU); the
    # row weights use absolute row numbers, so the result does not depend on the stripe height.
    for r0 in range(0, height, stripe_rows):
        r1 = min(height, r0 + stripe_rows)
        n_rows = r1 - r0
        pad = padded[:, :, r0 : r1 + 2]  # image rows r0-1 .. r1 (zeros outside the image)
        mid = centre[:, :, r0:r1]
        out = code[:, :, r0:r1]
        for p, (dy, dx) in _AXIS.items():
            neighbour = pad[:, :, 1 + dy : 1 + dy + n_rows, 1 + dx : 1 + dx + width]
            out |= torch.ge(neighbour, mid).to(torch.uint8) << p
        rows = np.arange(r0, r1, dtype=np.float64)
        up = weights(rows - d, (1, 1, n_rows, 1))  # rows r - 0.70711: corners r-1 (top), r
        down = weights(rows + d, (1, 1, n_rows, 1))  # rows r + 0.70711: corners r, r+1
        for (w0, w1), first_col, (p_up, p_down) in ((right, 1, (1, 7)), (left, 0, (3, 5))):
            horiz = pad[..., first_col : first_col + width] * w0
            horiz += pad[..., first_col + 1 : first_col + 1 + width] * w1  # horiz row y: image row r0 + y - 1
            for p, (wr0, wr1), top in ((p_up, up, 0), (p_down, down, 1)):
                neighbour = horiz[:, :, top : top + n_rows] * wr0
                neighbour += horiz[:, :, top + 1 : top + 1 + n_rows] * wr1
                # neighbour - centre >= 0 equals neighbour >= centre for finite doubles
                out |= torch.ge(neighbour, mid).to(torch.uint8) << p
    return code


def _raw_lbp_nearest(gray: torch.Tensor) -> torch.Tensor:
    """Raw 8-bit pattern (uint8) of the classic 3x3 LBP: diagonals read the corner pixels.

    Not skimage's R = 1 (which interpolates the diagonals at distance 1); about 3x cheaper.
    Same neighbour order and zero border as ``_raw_lbp_bilinear``.
    """
    height, width = gray.shape[2:]
    # uint8 grey levels are compared as they are (4x less memory traffic than float32)
    centre = gray if gray.dtype == torch.uint8 else gray.to(torch.float32)
    padded = torch.nn.functional.pad(centre, (1, 1, 1, 1), value=0)
    code = torch.zeros(centre.shape, dtype=torch.uint8)
    for p, (dy, dx) in enumerate(_OFFSETS):
        ry, rx = int(np.sign(dy)), int(np.sign(dx))
        neighbour = padded[:, :, 1 + ry : 1 + ry + height, 1 + rx : 1 + rx + width]
        code |= torch.ge(neighbour, centre).to(torch.uint8) << p
    return code


# --------------------------------------------------------------------------------------------
# Histograms
# --------------------------------------------------------------------------------------------


def _as_label_tensor(labels: np.ndarray | torch.Tensor, height: int, width: int, n: int) -> torch.Tensor:
    if isinstance(labels, np.ndarray):
        labels = torch.from_numpy(np.ascontiguousarray(labels))
    if not isinstance(labels, torch.Tensor) or labels.shape != (height, width):
        shape = tuple(labels.shape) if hasattr(labels, "shape") else type(labels).__name__
        raise ValueError(f"labels must have shape {(height, width)} (the image's), got {shape}")
    if labels.dtype.is_floating_point or labels.dtype == torch.bool:
        raise ValueError(f"labels must be integer superpixel ids, got dtype {labels.dtype}")
    labels = labels.to(torch.int64).reshape(-1)
    if labels.numel() and (int(labels.min()) < 0 or int(labels.max()) >= n):
        raise ValueError(f"labels must lie in 0..n-1 = 0..{n - 1}, got {int(labels.min())}..{int(labels.max())}")
    return labels


def _counts(labels_flat: torch.Tensor, bins_flat: torch.Tensor, n: int, n_bins: int) -> torch.Tensor:
    """``(n, n_bins)`` float32 pixel counts per (superpixel, bin) in one bincount."""
    index = labels_flat * n_bins + bins_flat
    return torch.bincount(index, minlength=n * n_bins).reshape(n, n_bins).to(torch.float32)


def _normalise_rows(counts: torch.Tensor) -> torch.Tensor:
    total = counts.sum(dim=1, keepdim=True)
    return counts / total.clamp_min(1.0)  # an empty superpixel keeps an all-zero row


def _quantise(x: torch.Tensor, n_bins: int, upper: float) -> torch.Tensor:
    return (x * (n_bins / upper)).to(torch.int64).clamp_(0, n_bins - 1)


def hsv_n_bins(bins: tuple[int, int, int] = (8, 4, 8), layout: HsvLayout = "hs+v") -> int:
    """Width of the HSV block for ``bins=(h, s, v)`` and a layout."""
    h, s, v = bins
    return {"hs+v": h * s + v, "h+s+v": h + s + v, "hsv": h * s * v}[layout]


def _check_hsv_args(bins: tuple[int, int, int], layout: str, backend: str) -> tuple[int, int, int]:
    if layout not in ("hs+v", "h+s+v", "hsv"):
        raise ValueError(f"layout must be 'hs+v', 'h+s+v' or 'hsv', got {layout!r}")
    if backend not in ("kornia", "opencv"):
        raise ValueError(f"hsv backend must be 'kornia' or 'opencv', got {backend!r}")
    if len(bins) != 3 or any(not 1 <= int(b) <= 256 for b in bins):
        raise ValueError(f"bins must be three integers (h, s, v) in 1..256, got {bins!r}")
    return int(bins[0]), int(bins[1]), int(bins[2])


def _hsv_bin_indices(image_t: torch.Tensor, bins: tuple[int, int, int]) -> tuple[torch.Tensor, ...]:
    """Flat ``(H*W,)`` int64 hue, saturation and value bin of every pixel, Kornia's HSV."""
    hb, sb, vb = bins
    hsv = kornia.color.rgb_to_hsv(image_t)  # h in [0, 2*pi), s and v in [0, 1]
    return (
        _quantise(hsv[0, 0].reshape(-1), hb, 2 * math.pi),
        _quantise(hsv[0, 1].reshape(-1), sb, 1.0),
        _quantise(hsv[0, 2].reshape(-1), vb, 1.0),
    )


def hsv_histograms(
    image_t: torch.Tensor,
    labels: np.ndarray | torch.Tensor,
    n: int,
    bins: tuple[int, int, int] = (8, 4, 8),
    layout: HsvLayout = "hs+v",
    backend: Literal["kornia", "opencv"] = "kornia",
) -> torch.Tensor:
    """Normalised HSV histogram of every superpixel.

    Args:
        image_t: ``(1, 3, H, W)`` RGB float in ``[0, 1]`` (see ``rgb_to_tensor``).
        labels: ``(H, W)`` superpixel ids in ``0..n-1``.
        n: number of superpixels S.
        bins: ``(h_bins, s_bins, v_bins)``; hue sectors start at red (h = 0).
        layout: ``"hs+v"`` joint H x S grid (column ``h * s_bins + s``) then V (default),
            ``"h+s+v"`` three marginals, or ``"hsv"`` full joint (``(h * s_bins + s) * v_bins + v``).
        backend: ``"kornia"`` (``kornia.color.rgb_to_hsv`` in float) or ``"opencv"``
            (``cv2.cvtColor(RGB2HSV_FULL)`` on uint8: the same HSV, quantised to 256 levels
            first, so a pixel within 1/256 of a bin edge may land in the neighbouring bin; about
            10x cheaper than Kornia's float conversion on this CPU).

    Returns:
        ``(S, hsv_n_bins(bins, layout))`` float32; each row sums to 1 (parts weighted equally).
    """
    if not isinstance(image_t, torch.Tensor) or image_t.ndim != 4 or image_t.shape[:2] != (1, 3):
        shape = tuple(image_t.shape) if isinstance(image_t, torch.Tensor) else type(image_t).__name__
        raise ValueError(f"image_t must be a (1, 3, H, W) tensor, got {shape}")
    bins = _check_hsv_args(bins, layout, backend)
    flat = _as_label_tensor(labels, image_t.shape[2], image_t.shape[3], n)
    image_u8 = None
    if backend == "opencv":
        image_u8 = (image_t[0].permute(1, 2, 0) * 255.0).round_().to(torch.uint8).numpy()
    columns = _hsv_columns(image_u8, image_t, bins, layout, backend)
    width = hsv_n_bins(bins, layout)
    base = flat * width
    counts = torch.zeros(n * width, dtype=torch.int64)
    for col in columns:
        counts += torch.bincount(base + col, minlength=n * width)
    # Each part counts every pixel once, so dividing by (parts * pixel count) makes the parts sum
    # to 1/len(parts) each and the block to 1.
    return _normalise_rows(counts.view(n, width).to(torch.float32))


def lbp_histograms(
    gray: torch.Tensor,
    labels: np.ndarray | torch.Tensor,
    n: int,
    mapping: LbpMapping = "riu2",
    interpolation: Literal["bilinear", "nearest"] = "bilinear",
) -> torch.Tensor:
    """Normalised LBP-code histogram of every superpixel.

    Args:
        gray: ``(1, 1, H, W)`` grey levels (see ``lbp_codes``).
        labels: ``(H, W)`` superpixel ids in ``0..n-1``.
        n: number of superpixels S.
        mapping: LBP mapping; bins are the mapping's codes in increasing order
            (riu2: codes 0..9; uniform: 0..58; ri: the 36 rotation minima; default: 0..255).
        interpolation: diagonal sampling, see ``lbp_codes``.

    Returns:
        ``(S, lbp_n_bins(mapping))`` float32, rows sum to 1. Border pixels are included, with
        skimage's zero padding.
    """
    if not isinstance(gray, torch.Tensor) or gray.ndim != 4 or gray.shape[:2] != (1, 1):
        shape = tuple(gray.shape) if isinstance(gray, torch.Tensor) else type(gray).__name__
        raise ValueError(f"gray must be a (1, 1, H, W) tensor, got {shape}")
    _, bin_lut, n_bins = _lbp_tables(mapping)  # bin_lut is indexed by the raw 8-bit pattern
    flat = _as_label_tensor(labels, gray.shape[2], gray.shape[3], n)
    raw = lbp_codes(gray, "default", interpolation)
    return _normalise_rows(_counts(flat, bin_lut[raw].reshape(-1), n, n_bins))


def to_gray_levels(image_t: torch.Tensor) -> torch.Tensor:
    """``(1, 3, H, W)`` RGB in ``[0, 1]`` -> ``(1, 1, H, W)`` luma rounded to levels 0..255.

    Kornia's ``rgb_to_grayscale`` (ITU-R 601 weights); rounding to integer levels makes LBP ties on
    flat areas (sky, blown-out gravel) deterministic, as skimage recommends integer images.
    """
    return torch.round(kornia.color.rgb_to_grayscale(image_t) * 255.0)


# --------------------------------------------------------------------------------------------
# All features of a frame
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FeatureConfig:
    """What ``superpixel_features`` computes (see the module docstring for the bin layout)."""

    hsv_bins: tuple[int, int, int] = field(default=(8, 4, 8), metadata={
        "range": (1, 64), "doc": "hue, saturation, value bins"})
    hsv_layout: HsvLayout = "hs+v"
    lbp_mapping: LbpMapping = "riu2"
    lbp_interpolation: Literal["bilinear", "nearest"] = "bilinear"
    #: colour conversions (HSV and grey levels): Kornia on float tensors, or OpenCV on uint8
    color_backend: Literal["kornia", "opencv"] = "kornia"

    def __post_init__(self) -> None:
        check_settings(self)

    def block_slices(self) -> dict[str, slice]:
        """Column ranges of the blocks of ``SuperpixelFeatures.hist``."""
        n_hsv = hsv_n_bins(self.hsv_bins, self.hsv_layout)
        return {"hsv": slice(0, n_hsv), "lbp": slice(n_hsv, n_hsv + lbp_n_bins(self.lbp_mapping))}

    @classmethod
    def realtime(cls, **overrides) -> FeatureConfig:
        """Same bins and layout (same D), cheaper arithmetic: OpenCV's uint8 HSV and grey levels
        and the 3x3 LBP.
        About 2x cheaper than the default per frame (bench/superpixels.py), with the same
        leave-one-block-out kNN AUC on YCOR."""
        return cls(**{"color_backend": "opencv", "lbp_interpolation": "nearest", **overrides})

    @property
    def dim(self) -> int:
        """Feature width D."""
        return self.block_slices()["lbp"].stop


@dataclass(frozen=True)
class SuperpixelFeatures:
    """Features of the S superpixels of one frame (numpy, row s is superpixel id s).

    Attributes:
        hist: ``(S, D)`` float32, ``[hsv block | lbp block]``, each block of a row sums to 1.
        block_slices: block name -> column slice of ``hist`` (``"hsv"``, ``"lbp"``).
        pixel_counts: ``(S,)`` int64 pixels per superpixel.
        centroids: ``(S, 2)`` float32 mean pixel position, ``(x, y)`` = (column, row), the
            OpenCV / homography convention.
    """

    hist: np.ndarray
    block_slices: dict[str, slice] = field(default_factory=dict)
    pixel_counts: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    centroids: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))

    @property
    def n(self) -> int:
        return int(self.hist.shape[0])


def _hsv_parts(layout: str, bins: tuple[int, int, int]) -> list[tuple[int, list[tuple[int, int]]]]:
    """Column recipe of the HSV block: per part, ``(offset, [(channel, multiplier), ...])``; a
    pixel's column in that part is ``offset + sum(q[channel] * multiplier)`` with ``q`` its
    quantised (h, s, v). One recipe shared by both HSV backends and documented in one place."""
    hb, sb, vb = bins
    if layout == "hsv":
        return [(0, [(0, sb * vb), (1, vb), (2, 1)])]
    if layout == "hs+v":
        return [(0, [(0, sb), (1, 1)]), (hb * sb, [(2, 1)])]
    return [(0, [(0, 1)]), (hb, [(1, 1)]), (hb + sb, [(2, 1)])]


def _hsv_columns(
    image: np.ndarray | None, image_t: torch.Tensor | None, bins: tuple[int, int, int], layout: str, backend: str
) -> list[torch.Tensor]:
    """Per HSV part, the ``(H*W,)`` integer column of every pixel inside the HSV block."""
    parts = _hsv_parts(layout, bins)
    if backend == "opencv":
        assert image is not None
        hsv: np.ndarray = cv2.cvtColor(image, cv2.COLOR_RGB2HSV_FULL)  # uint8
        levels = np.arange(256, dtype=np.int32)
        quant = [(levels * b) >> 8 for b in bins]  # 0..255 -> bin
        out: list[torch.Tensor] = []
        for offset, terms in parts:
            col: np.ndarray | None = None
            for k, (channel, mult) in enumerate(terms):
                lut = (quant[channel] * mult + (offset if k == 0 else 0)).astype(np.int16)
                term = np.take(lut, hsv[..., channel])  # one table look-up per channel
                col = term if col is None else np.add(col, term, out=col)
            assert col is not None  # every part has a term
            out.append(torch.from_numpy(col.reshape(-1)))
        return out
    assert image_t is not None
    h, s, v = _hsv_bin_indices(image_t, bins)
    q = (h, s, v)
    out = []
    for offset, terms in parts:
        column = q[terms[0][0]] * terms[0][1] + offset
        for channel, mult in terms[1:]:
            column += q[channel] * mult if mult != 1 else q[channel]
        out.append(column)
    return out


@lru_cache(maxsize=8)
def _pixel_coordinates(height: int, width: int) -> tuple[torch.Tensor, torch.Tensor]:
    ys = torch.arange(height, dtype=torch.float64).repeat_interleave(width)
    xs = torch.arange(width, dtype=torch.float64).repeat(height)
    return xs, ys


def superpixel_features(
    image: np.ndarray,
    labels: np.ndarray,
    config: FeatureConfig = FeatureConfig(),
    n: int | None = None,
) -> SuperpixelFeatures:
    """HSV + LBP histograms, pixel counts and centroids of all superpixels of a frame.

    The result equals ``torch.cat([hsv_histograms(...), lbp_histograms(...)], 1)``, computed in
    one pass: every pixel adds 1 to row ``superpixel``, column ``block offset + bin`` of each part
    of the ``(S, D)`` count matrix (``bincount`` over ``superpixel * D + column``), then each
    block is divided by its number of parts times the superpixel's pixel count.

    Args:
        image: ``(H, W, 3)`` uint8 RGB.
        labels: ``(H, W)`` integer superpixel ids ``0..S-1`` (as from ``superpixels.segment``).
        config: bins, mappings and backends.
        n: number of superpixels S (default ``labels.max() + 1``).
    """
    image = check_rgb_image(image)
    if not isinstance(labels, np.ndarray) or labels.shape != image.shape[:2]:
        shape = labels.shape if isinstance(labels, np.ndarray) else type(labels).__name__
        raise ValueError(f"labels must be an array of shape {image.shape[:2]}, got {shape}")
    height, width = image.shape[:2]
    n = int(labels.max()) + 1 if n is None else int(n)
    bins = _check_hsv_args(config.hsv_bins, config.hsv_layout, config.color_backend)
    _, bin_lut, _ = _lbp_tables(config.lbp_mapping)
    flat = _as_label_tensor(labels, height, width, n)
    slices = config.block_slices()
    dim = config.dim

    if config.lbp_interpolation not in ("bilinear", "nearest"):
        raise ValueError(f"interpolation must be 'bilinear' or 'nearest', got {config.lbp_interpolation!r}")

    if config.color_backend == "opencv":  # uint8 throughout: no float image at all
        image_t = None
        gray = torch.from_numpy(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)).view(1, 1, height, width)
    else:
        image_t = rgb_to_tensor(image)
        gray = to_gray_levels(image_t)
    columns = _hsv_columns(image, image_t, bins, config.hsv_layout, config.color_backend)
    raw = _raw_lbp_bilinear(gray) if config.lbp_interpolation == "bilinear" else _raw_lbp_nearest(gray)
    lbp_columns = (bin_lut.numpy() + slices["lbp"].start).astype(np.int16)
    columns.append(torch.from_numpy(np.take(lbp_columns, raw.reshape(-1).numpy())))  # uint8 -> column

    # int32 codes when they fit: the (H*W,) additions and bincounts read half the memory
    # (docs/ycor-benchmarks.md, "Cost of the PU learner")
    code_dtype = torch.int32 if n * dim < 2**31 else torch.int64
    base = flat.to(code_dtype) * dim
    counts = torch.zeros(n * dim, dtype=torch.int64)
    for col in columns:
        counts += torch.bincount(base + col, minlength=n * dim)
    pixel_counts = counts.view(n, dim)[:, slices["lbp"]].sum(1)  # the LBP block counts every pixel once
    n_hsv_parts = len(_hsv_parts(config.hsv_layout, bins))
    scale = torch.ones(dim, dtype=torch.float32)
    scale[slices["hsv"]] = float(n_hsv_parts)
    hist = counts.view(n, dim).to(torch.float32) / (pixel_counts.clamp_min(1).to(torch.float32)[:, None] * scale)

    xs, ys = _pixel_coordinates(height, width)
    denom = pixel_counts.clamp_min(1).to(torch.float64)
    cx = torch.bincount(flat, weights=xs, minlength=n) / denom
    cy = torch.bincount(flat, weights=ys, minlength=n) / denom
    centroids = torch.stack([cx, cy], dim=1).to(torch.float32).numpy()
    return SuperpixelFeatures(
        hist=np.ascontiguousarray(hist.numpy(), dtype=np.float32),
        block_slices=slices,
        pixel_counts=pixel_counts.numpy(),
        centroids=centroids,
    )
