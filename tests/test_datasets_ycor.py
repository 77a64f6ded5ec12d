"""YCOR loader: frame list and blocks, palette labels, class table, superpixel ground truth."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from datasets import ycor


@pytest.fixture(scope="module")
def root(shared_data):
    return shared_data / "ycor" / "train"


def test_frames_and_blocks_follow_the_readme(root):
    ids = ycor.list_frames(root)
    assert len(ids) == 160 and ids == sorted(ids)
    blocks = ycor.blocks(root)
    assert list(blocks) == ["0-19", "99-118", "152-171", "300-319", "412-431", "614-633", "1106-1125", "1160-1179"]
    for name, members in blocks.items():
        first, last = (int(v) for v in name.split("-"))
        assert members == list(range(first, last + 1))
    assert sorted(i for m in blocks.values() for i in m) == ids


def test_load_frame_reads_palette_indices(root):
    rgb, classes = ycor.load_frame(root, 412)
    assert rgb.shape == (544, 1024, 3) and rgb.dtype == np.uint8
    assert classes.shape == (544, 1024) and classes.dtype == np.uint8
    assert classes.max() < ycor.N_CLASSES
    # the class table's colours are the PNG's palette: expanding the palette gives them back
    with Image.open(root / "iid000412" / "labels.png") as im:
        colours = np.asarray(im.convert("RGB"))
    table = np.array([c.colour for c in ycor.YCOR_CLASSES], np.uint8)
    np.testing.assert_array_equal(table[classes], colours)


def test_load_frame_resizes_labels_with_nearest(root):
    _, full = ycor.load_frame(root, 1106)
    rgb, classes = ycor.load_frame(root, 1106, size=(640, 480))
    assert rgb.shape == (480, 640, 3) and classes.shape == (480, 640)
    assert set(np.unique(classes)) <= set(np.unique(full))  # no blended, invented classes
    # class proportions survive the resize
    np.testing.assert_allclose(
        np.bincount(classes.ravel(), minlength=9) / classes.size,
        np.bincount(full.ravel(), minlength=9) / full.size,
        atol=0.01,
    )
    # asking for the frame's own size loads it as it is (no resampling pass)
    rgb_full, _ = ycor.load_frame(root, 1106)
    same_rgb, same = ycor.load_frame(root, 1106, size=full.shape[::-1])
    np.testing.assert_array_equal(same_rgb, rgb_full)
    np.testing.assert_array_equal(same, full)


def test_missing_frame_and_bad_root(root, tmp_path):
    with pytest.raises(FileNotFoundError, match="iid000050"):
        ycor.load_frame(root, 50)
    with pytest.raises(FileNotFoundError):
        ycor.list_frames(tmp_path / "nowhere")
    with pytest.raises(ValueError, match="size"):
        ycor.load_frame(root, 0, size=(0, 10))


def test_class_table_choices():
    assert [c.index for c in ycor.YCOR_CLASSES] == list(range(9))
    trav = ycor.traversability_of(np.arange(9))
    np.testing.assert_array_equal(trav, [-1, 1, 1, 1, -1, 0, 0, 0, 0])
    assert ycor.traversability_of(np.arange(9), puddle=ycor.NON_TRAVERSABLE)[ycor.PUDDLE] == 0
    assert ycor.traversability_of(np.arange(9), sky=ycor.IGNORE)[ycor.SKY] == -1
    assert ycor.TERRAIN_KINDS == {
        1: "paved/smooth trail",
        2: "grass",
        3: "dirt/rough trail",
        6: "low vegetation/tall grass",
        7: "high vegetation",
        8: "sky",
    }
    with pytest.raises(ValueError, match="classes must lie"):
        ycor.traversability_of(np.array([9]))
    with pytest.raises(ValueError, match="integer"):
        ycor.traversability_of(np.array([1.0]))
    with pytest.raises(ValueError, match="puddle"):
        ycor.traversability_of(np.array([1]), puddle=2)


def test_superpixel_ground_truth_is_the_majority_vote():
    classes = np.array(
        [
            [1, 1, 2, 7, 7, 7],
            [1, 2, 2, 7, 8, 8],
            [0, 0, 0, 5, 8, 8],
        ],
        np.uint8,
    )
    sp = np.array(
        [
            [0, 0, 0, 1, 1, 1],
            [0, 0, 0, 1, 2, 2],
            [3, 3, 3, 1, 2, 2],
        ]
    )
    # sp 0: three 1s and three 2s -> tie, lower index wins; sp 1: 7,7,7,7,5 -> 7;
    # sp 2: all sky; sp 3: all void
    np.testing.assert_array_equal(ycor.superpixel_ground_truth(classes, sp, 4), [1, 7, 8, 0])
    counts = ycor.superpixel_class_counts(classes, sp, 4)
    assert counts.shape == (4, 9) and counts[1, 5] == 1 and counts[1, 7] == 4
    # pixels agreeing with their superpixel's majority: 3 + 4 + 4 + 3 of 18
    assert ycor.achievable_accuracy(classes, sp, 4) == pytest.approx(14 / 18)
    with pytest.raises(ValueError, match="differ in shape"):
        ycor.superpixel_ground_truth(classes, sp[:, :-1], 4)
    with pytest.raises(ValueError, match="sp_labels must lie"):
        ycor.superpixel_ground_truth(classes, sp, 3)


def test_ground_truth_on_real_superpixels(root):
    from perception.superpixels import segment

    rgb, classes = ycor.load_frame(root, 300, size=(256, 136))
    sp = segment(rgb, size=12, iterations=5)
    n = sp.max() + 1
    gt = ycor.superpixel_ground_truth(classes, sp, n)
    # brute force, one superpixel at a time
    for s in range(0, n, 9):
        assert gt[s] == np.bincount(classes[sp == s], minlength=9).argmax()
    assert ycor.achievable_accuracy(classes, sp, n) > 0.9
