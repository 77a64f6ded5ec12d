"""Superpixels: SLIC through OpenCV ``ximgproc`` (default), SEEDS, and optionally ``fast-slic``.

``segment`` turns an RGB uint8 image into a label map whose ids are contiguous ``0..S-1`` and
whose superpixels are each 4-connected, whatever the backend.

Backends
--------
``"slic"``
    ``cv2.ximgproc.createSuperpixelSLIC`` with ``algorithm=cv2.ximgproc.SLIC`` (plain SLIC, not
    SLICO), on the CIELAB image, as in Achanta et al. 2012 and the INBC paper: ``size`` is the
    grid step ``region_size`` (the paper's *s*, in pixels) and ``ruler`` the spatial regularizer
    (the compactness *m*; SLICO would ignore it, which is why plain SLIC is used).
    ``enforceLabelConnectivity`` absorbs fragments below 25 % of a superpixel's nominal area.
``"seeds"``
    ``cv2.ximgproc.createSuperpixelSEEDS`` on the HSV image (the authors' recommended space), with
    ``(H*W)/size**2`` superpixels requested, 4 block levels (fewer when SEEDS's power-of-two grid
    would otherwise give under 80 % of the requested count), shape prior 2 and ``iterations``
    iterations (4 is typical). ``ruler`` has no SEEDS counterpart and is ignored. Faster than SLIC.
``"fast-slic"``
    ``fast_slic`` (AVX2 build when the CPU has it), ``num_components=(H*W)/size**2``,
    ``compactness=ruler`` (fast-slic's compactness is on its own scale; 10 is its default), 1 thread.
    Not a declared dependency: it needs Cython preinstalled and builds only with
    ``pip install cython && pip install --no-build-isolation fast-slic``.

Post-processing (all backends): connected components of equal label (4-connectivity, through
``skimage.measure.label``) are relabelled in raster order, so a backend that leaves a label split in
two pieces yields two superpixels, and the ids become contiguous. With ``scale < 1`` the image is
resized (``INTER_AREA``) before segmentation and the label map brought back with nearest-neighbour
interpolation; nearest upsampling keeps every region 4-connected and every id present, so the
relabel pass runs at the reduced size (cheaper).
"""
from __future__ import annotations

import threading
from typing import Literal, TypedDict

import cv2
import numpy as np
from skimage.measure import label as _connected_label

Backend = Literal["slic", "seeds", "fast-slic"]
BACKENDS: tuple[str, ...] = ("slic", "seeds", "fast-slic")
#: each backend's usual iterations: SLIC's 10 (the paper's), SEEDS's 4, fast-slic's 10
USUAL_ITERATIONS: dict[str, int] = {"slic": 10, "seeds": 4, "fast-slic": 10}

_local = threading.local()  # per-thread cache of SEEDS engines (their state is per image size)


def check_rgb_image(image: object, name: str = "image") -> np.ndarray:
    """Validate an RGB uint8 ``(H, W, 3)`` array and return it C-contiguous; ValueError otherwise."""
    if not isinstance(image, np.ndarray):
        raise ValueError(f"{name} must be a numpy array (H, W, 3) uint8, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise ValueError(f"{name} must have dtype uint8, got {image.dtype}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"{name} must have shape (H, W, 3) (RGB), got {image.shape}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"{name} is empty: shape {image.shape}")
    return np.ascontiguousarray(image)


def fast_slic_available() -> bool:
    """Whether the optional ``fast-slic`` backend is importable."""
    try:
        import fast_slic  # noqa: F401 - the import is the test
    except ImportError:
        return False
    return True


class SegmentOptions(TypedDict):
    """Keyword options of :func:`segment` (what :func:`realtime_kwargs` returns)."""

    backend: Backend
    iterations: int
    scale: float


def realtime_kwargs() -> SegmentOptions:
    """``segment`` settings for the 30 Hz budget (bench/superpixels.py): fast-slic at half
    resolution when installed, else SEEDS at half resolution: both within the frame budget at
    the accuracy of SLIC, whose 10 iterations at full resolution (the default) are far over it
    (docs/perception.md, ``python -m bench.superpixels``)."""
    backend: Backend = "fast-slic" if fast_slic_available() else "seeds"
    return {"backend": backend, "iterations": USUAL_ITERATIONS[backend], "scale": 0.5}


def relabel_connected(labels: np.ndarray) -> np.ndarray:
    """Split every label into its 4-connected pieces; ids contiguous ``0..S-1`` in raster order.

    Args:
        labels: ``(H, W)`` integer label map (any ids).

    Returns:
        ``(H, W)`` int32 map in which each id is one 4-connected region.
    """
    # background=-1: no valid label is treated as background (skimage's default would drop 0).
    out = _connected_label(labels, background=-1, connectivity=1)
    out = out.astype(np.int32, copy=False)
    out -= 1
    return out


def _n_superpixels(height: int, width: int, size: int) -> int:
    return max(1, int(round(height * width / float(size * size))))


def _slic(image: np.ndarray, size: int, ruler: float, iterations: int) -> np.ndarray:
    lab = cv2.cvtColor(image, cv2.COLOR_RGB2Lab)
    engine = cv2.ximgproc.createSuperpixelSLIC(lab, cv2.ximgproc.SLIC, size, float(ruler))
    engine.iterate(iterations)
    engine.enforceLabelConnectivity(25)
    return engine.getLabels()


def _seeds(image: np.ndarray, size: int, iterations: int) -> np.ndarray:
    height, width = image.shape[:2]
    key = (width, height, _n_superpixels(height, width, size))
    cache: dict = _local.__dict__.setdefault("seeds", {})
    engine = cache.get(key)
    if engine is None:
        # SEEDS quantises its grid to blocks of 2**(levels-1) pixels, so it may return far fewer
        # superpixels than asked; take the most levels (finest hierarchy) that still give >= 80 %.
        for levels in (4, 3, 2):
            # prior 2 and 5 histogram bins: OpenCV's sample defaults.
            engine = cv2.ximgproc.createSuperpixelSEEDS(width, height, 3, key[2], levels, 2, 5, False)
            if engine.getNumberOfSuperpixels() >= 0.8 * key[2]:
                break
        if len(cache) > 8:
            cache.clear()
        cache[key] = engine
    assert engine is not None
    # iterate() re-initialises from the new image, so a cached engine gives the same result.
    engine.iterate(cv2.cvtColor(image, cv2.COLOR_RGB2HSV), iterations)
    return engine.getLabels()


def _fast_slic(image: np.ndarray, size: int, ruler: float, iterations: int) -> np.ndarray:
    try:
        import fast_slic
    except ImportError as exc:  # pragma: no cover - depends on the optional install
        raise ValueError(
            "backend 'fast-slic' is not installed: pip install cython && "
            "pip install --no-build-isolation fast-slic"
        ) from exc
    try:  # the AVX2 module refuses to import on a CPU without AVX2
        from fast_slic.avx2 import SlicAvx2 as cls
    except ImportError:  # pragma: no cover - CPU dependent
        cls = fast_slic.Slic
    height, width = image.shape[:2]
    engine = cls(num_components=_n_superpixels(height, width, size), compactness=float(ruler), num_threads=1)
    return engine.iterate(image, max_iter=iterations)


_MIN_WORK_SIDE = 16  # OpenCV SLIC crashed on 12x12 images, SEEDS hung on 4x4


def segment(
    image: np.ndarray,
    size: int = 30,
    ruler: float = 10.0,
    iterations: int = 10,
    backend: Backend = "slic",
    scale: float = 1.0,
    enforce_connectivity: bool = True,
) -> np.ndarray:
    """Superpixel label map of an RGB image.

    Args:
        image: ``(H, W, 3)`` uint8 RGB.
        size: superpixel grid step in pixels of the full-resolution image (the paper's *s*); at
            ``scale < 1`` the backend gets ``round(size * scale)`` so the superpixels keep their size
            in full-resolution pixels.
        ruler: SLIC spatial regularizer (compactness); ``fast-slic`` compactness; unused by SEEDS.
        iterations: backend iterations (SLIC: 10 in the paper, 5 is nearly as good; SEEDS: 4).
        backend: ``"slic"``, ``"seeds"`` or ``"fast-slic"`` (see the module docstring).
        scale: ``0 < scale <= 1``; process at this fraction of the resolution and bring the labels
            back to ``(H, W)`` with nearest-neighbour interpolation.
        enforce_connectivity: relabel 4-connected pieces (guarantees connected, contiguous ids).
            Turn off only to measure the backend alone; ids are still made contiguous.

    Returns:
        ``(H, W)`` int32 labels, ids contiguous ``0..S-1``, each superpixel 4-connected.

    Raises:
        ValueError: for a non-uint8, non-RGB or empty image, or a bad size, scale, iterations or
            backend.
    """
    image = check_rgb_image(image)
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 2:
        raise ValueError(f"size must be an integer >= 2 pixels, got {size!r}")
    if not (isinstance(scale, (int, float)) and 0.0 < scale <= 1.0):
        raise ValueError(f"scale must be in (0, 1], got {scale!r}")
    if not isinstance(iterations, (int, np.integer)) or iterations < 1:
        raise ValueError(f"iterations must be a positive integer, got {iterations!r}")
    if not ruler > 0:
        raise ValueError(f"ruler must be positive, got {ruler!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")

    height, width = image.shape[:2]
    work, work_size = image, int(size)
    if scale < 1.0:
        small = (max(1, round(width * scale)), max(1, round(height * scale)))
        work = cv2.resize(image, small, interpolation=cv2.INTER_AREA)
        work_size = max(2, int(round(size * scale)))

    if min(work.shape[:2]) < _MIN_WORK_SIDE:
        # OpenCV crashes (SLIC, 12x12) or never returns (SEEDS, 4x4) on such images
        raise ValueError(f"image of {width}x{height} pixels is too small for superpixels at scale {scale}: "
                         f"the working image must be at least {_MIN_WORK_SIDE} pixels on each side")
    if backend == "slic":
        labels = _slic(work, work_size, ruler, int(iterations))
    elif backend == "seeds":
        labels = _seeds(work, work_size, int(iterations))
    else:
        labels = _fast_slic(work, work_size, ruler, int(iterations))

    if enforce_connectivity:
        labels = relabel_connected(labels)
    else:
        _, labels = np.unique(labels, return_inverse=True)
        labels = labels.reshape(work.shape[:2]).astype(np.int32)

    if labels.shape != (height, width):
        labels = cv2.resize(labels, (width, height), interpolation=cv2.INTER_NEAREST)
    return np.ascontiguousarray(labels, dtype=np.int32)
