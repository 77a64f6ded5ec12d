"""HSV of uint8 RGB images in torch integer arithmetic, in Kornia's functional style.

``kornia.color.rgb_to_hsv`` works in float on ``[0, 1]`` images: on a 640x480 frame it costs
several times OpenCV's uint8 conversion on one thread (``python -m bench.hsv``). The features only
need each pixel's bins, so :func:`rgb_to_hsv_u8` computes OpenCV's ``RGB2HSV_FULL`` result
exactly, on uint8 tensors, with OpenCV's fixed-point division tables: hue in 256 steps of the
full circle, saturation and value in ``0..255``. No maintained library offers this in torch
(Kornia's is float only), hence this module.
"""
from __future__ import annotations

import torch

__all__ = ["rgb_to_hsv_u8"]

_SHIFT = 12  # OpenCV's hsv_shift: the division tables are fixed point with 12 fractional bits
_HALF = 1 << (_SHIFT - 1)


def _tables() -> tuple[torch.Tensor, torch.Tensor]:
    i = torch.arange(256, dtype=torch.float64)
    with torch.no_grad():
        sdiv = torch.where(i > 0, torch.round((255 << _SHIFT) / i.clamp_min(1)), 0.0).to(torch.int32)
        hdiv = torch.where(i > 0, torch.round((256 << _SHIFT) / (6.0 * i.clamp_min(1))), 0.0).to(torch.int32)
    return sdiv, hdiv


_SDIV, _HDIV = _tables()


def rgb_to_hsv_u8(image: torch.Tensor) -> torch.Tensor:
    r"""Convert uint8 RGB to uint8 HSV, as OpenCV's ``cv2.COLOR_RGB2HSV_FULL``.

    Args:
        image: ``(*, 3, H, W)`` uint8 RGB.

    Returns:
        ``(*, 3, H, W)`` uint8: hue in ``0..255`` (256 steps of the full circle, red at 0),
        saturation ``255 (max - min) / max`` and value ``max(r, g, b)``, each rounded as OpenCV
        rounds them.
    """
    if not isinstance(image, torch.Tensor) or image.dtype != torch.uint8 or image.ndim < 3 or image.shape[-3] != 3:
        shape = tuple(image.shape) if isinstance(image, torch.Tensor) else type(image).__name__
        dtype = getattr(image, "dtype", None)
        raise ValueError(f"image must be a (*, 3, H, W) uint8 tensor, got {shape} {dtype}")
    rgb = image.to(torch.int32)
    r, g, b = rgb.unbind(-3)
    v = torch.maximum(torch.maximum(r, g), b)
    diff = v - torch.minimum(torch.minimum(r, g), b)
    s = (diff * _SDIV[v] + _HALF) >> _SHIFT
    h = torch.where(v == r, g - b, torch.where(v == g, b - r + 2 * diff, r - g + 4 * diff))
    h = (h * _HDIV[diff] + _HALF) >> _SHIFT
    h = torch.where(h < 0, h + 256, h).clamp_(0, 255)
    return torch.stack((h, s, v), dim=-3).to(torch.uint8)
