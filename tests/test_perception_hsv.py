"""perception.hsv: OpenCV's uint8 RGB2HSV_FULL, exactly, in torch integers."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from perception.hsv import rgb_to_hsv_u8


def _ours(image: np.ndarray) -> np.ndarray:
    return rgb_to_hsv_u8(torch.from_numpy(image).permute(2, 0, 1)).permute(1, 2, 0).numpy()


def test_equals_opencv_on_random_colours_greys_and_the_hue_wrap():
    rng = np.random.default_rng(3)
    random = rng.integers(0, 256, (512, 512, 3), dtype=np.uint8)
    levels = np.arange(256, dtype=np.uint8)
    greys = np.repeat(levels[:, None], 3, axis=1)  # s = 0, hue 0
    wrap = np.stack([np.full(256, 255), np.zeros(256), levels], axis=1)  # red -> magenta: h near 256
    ramps = np.concatenate([greys, wrap, np.roll(wrap, 1, axis=1), np.roll(wrap, 2, axis=1)]).astype(np.uint8)
    for image in (random, ramps[None]):
        np.testing.assert_array_equal(_ours(image), cv2.cvtColor(image, cv2.COLOR_RGB2HSV_FULL))


def test_batched_input_keeps_its_shape():
    batch = torch.randint(0, 256, (2, 3, 5, 7), dtype=torch.uint8)
    out = rgb_to_hsv_u8(batch)
    assert out.shape == batch.shape and out.dtype == torch.uint8
    assert torch.equal(out[1], rgb_to_hsv_u8(batch[1]))


@pytest.mark.parametrize("bad", [torch.zeros(3, 4, 4), torch.zeros(4, 4, 3, dtype=torch.uint8), np.zeros((3, 4, 4))])
def test_bad_input_is_named(bad):
    with pytest.raises(ValueError, match=r"\(\*, 3, H, W\) uint8 tensor"):
        rgb_to_hsv_u8(bad)
