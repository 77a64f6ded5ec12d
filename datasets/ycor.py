"""Loader for the Yamaha-CMU Off-Road (YCOR) frames in ``../shared/data/ycor/train/``.

Data: 160 real ATV camera frames (1024x544 JPEG) with per-pixel labels, CC BY 4.0; cite Maturana,
Chou, Uenoyama, Scherer, "Real-time semantic mapping for autonomous off-road navigation", FSR 2018.

Class table and our choices (traversability for a small ground robot):

===== ======================== =============== ================================
index class                    traversability  paper's terrain kind (Table 5)
===== ======================== =============== ================================
0     void (ATV hood)          IGNORE          -
1     smooth trail             TRAVERSABLE     paved / smooth trail
2     traversable grass        TRAVERSABLE     grass
3     rough trail              TRAVERSABLE     dirt / rough trail
4     puddle / slippery trail  IGNORE (*)      -
5     obstacle                 NON_TRAVERSABLE -
6     low vegetation (non-tr.) NON_TRAVERSABLE low vegetation / tall grass
7     high vegetation          NON_TRAVERSABLE high vegetation
8     sky                      NON_TRAVERSABLE sky (**)
===== ======================== =============== ================================

(*) Puddles are ignored: YCOR marks both shallow drivable water and slippery mud with it, so
neither label would be right for all of them; ``traversability_of(..., puddle=NON_TRAVERSABLE)``
gives the cautious alternative.
(**) Sky is non-traversable: the paper keeps it as a terrain class and a robot must never plan
into it. It is an easy negative that raises ROC AUC; ``traversability_of(..., sky=IGNORE)`` leaves
it out of an evaluation.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

TRAVERSABLE = 1
NON_TRAVERSABLE = 0
IGNORE = -1


@dataclass(frozen=True)
class YcorClass:
    index: int
    name: str
    colour: tuple[int, int, int]
    traversability: int
    terrain: str | None  # the paper's terrain kind, None where the paper has none


YCOR_CLASSES: tuple[YcorClass, ...] = (
    YcorClass(0, "void", (255, 255, 255), IGNORE, None),
    YcorClass(1, "smooth trail", (178, 176, 153), TRAVERSABLE, "paved/smooth trail"),
    YcorClass(2, "traversable grass", (128, 255, 0), TRAVERSABLE, "grass"),
    YcorClass(3, "rough trail", (156, 76, 30), TRAVERSABLE, "dirt/rough trail"),
    YcorClass(4, "puddle", (255, 0, 128), IGNORE, None),
    YcorClass(5, "obstacle", (255, 0, 0), NON_TRAVERSABLE, None),
    YcorClass(6, "low vegetation", (0, 160, 0), NON_TRAVERSABLE, "low vegetation/tall grass"),
    YcorClass(7, "high vegetation", (40, 80, 0), NON_TRAVERSABLE, "high vegetation"),
    YcorClass(8, "sky", (1, 88, 255), NON_TRAVERSABLE, "sky"),
)
N_CLASSES = len(YCOR_CLASSES)
VOID, SMOOTH_TRAIL, GRASS, ROUGH_TRAIL, PUDDLE, OBSTACLE, LOW_VEGETATION, HIGH_VEGETATION, SKY = range(9)

#: class index -> the paper's terrain kind (only classes that have one).
TERRAIN_KINDS: dict[int, str] = {c.index: c.terrain for c in YCOR_CLASSES if c.terrain is not None}

#: the eight blocks of 20 neighbouring frame ids (data README), name -> first id.
BLOCK_STARTS: dict[str, int] = {
    "0-19": 0,
    "99-118": 99,
    "152-171": 152,
    "300-319": 300,
    "412-431": 412,
    "614-633": 614,
    "1106-1125": 1106,
    "1160-1179": 1160,
}
BLOCK_LENGTH = 20

_FRAME_DIR = re.compile(r"^iid\d{6}$")


def default_root() -> Path:
    """``../shared/data/ycor/train`` beside the repository (``INBC_SHARED_DATA`` overrides)."""
    shared = Path(os.environ.get("INBC_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
    return shared / "ycor" / "train"


def _root(root: str | os.PathLike | None) -> Path:
    path = default_root() if root is None else Path(root)
    if not path.is_dir():
        raise FileNotFoundError(f"YCOR root {path} is not a directory")
    return path


def frame_name(frame_id: int) -> str:
    """Folder name of a frame id (``12`` -> ``iid000012``)."""
    return f"iid{int(frame_id):06d}"


def list_frames(root: str | os.PathLike | None = None) -> list[int]:
    """Sorted frame ids that have both ``rgb.jpg`` and ``labels.png`` under ``root``."""
    path = _root(root)
    ids = [
        int(d.name[3:])
        for d in path.iterdir()
        if _FRAME_DIR.match(d.name) and (d / "rgb.jpg").is_file() and (d / "labels.png").is_file()
    ]
    return sorted(ids)


def blocks(root: str | os.PathLike | None = None) -> dict[str, list[int]]:
    """The README's 8 blocks of 20 neighbouring ids, limited to the frames present under ``root``."""
    present = set(list_frames(root))
    return {
        name: [i for i in range(start, start + BLOCK_LENGTH) if i in present]
        for name, start in BLOCK_STARTS.items()
    }


def load_frame(
    root: str | os.PathLike | None, frame_id: int, size: tuple[int, int] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """One frame: ``(rgb (H, W, 3) uint8, classes (H, W) uint8)``.

    Args:
        root: the ``ycor/train`` folder (None: ``default_root()``).
        frame_id: numeric id (``iidNNNNNN``).
        size: optional ``(width, height)`` to resize to (image: area/bilinear, labels: nearest).
    """
    folder = _root(root) / frame_name(frame_id)
    if not folder.is_dir():
        raise FileNotFoundError(f"YCOR frame {frame_id} not found at {folder}")
    with Image.open(folder / "rgb.jpg") as im:
        rgb = im.convert("RGB")
    with Image.open(folder / "labels.png") as im:
        if im.mode != "P":
            raise ValueError(f"{folder / 'labels.png'} is mode {im.mode!r}; expected a palette ('P') PNG")
        labels = im.copy()  # the palette index is the class
    if rgb.size != labels.size:
        raise ValueError(f"frame {frame_id}: rgb {rgb.size} and labels {labels.size} differ in size")
    if size is not None and tuple(int(v) for v in size) != rgb.size:  # the frame's own size: as loaded
        width, height = (int(v) for v in size)
        if width < 1 or height < 1:
            raise ValueError(f"size must be a positive (width, height), got {size}")
        shrink = width * height < rgb.size[0] * rgb.size[1]
        rgb = rgb.resize((width, height), Image.Resampling.BOX if shrink else Image.Resampling.BILINEAR)
        labels = labels.resize((width, height), Image.Resampling.NEAREST)
    classes = np.asarray(labels, dtype=np.uint8).copy()
    if classes.size and int(classes.max()) >= N_CLASSES:
        raise ValueError(f"frame {frame_id}: label index {int(classes.max())} is not a YCOR class")
    return np.asarray(rgb, dtype=np.uint8).copy(), classes


def traversability_table(puddle: int = IGNORE, sky: int = NON_TRAVERSABLE) -> np.ndarray:
    """``(N_CLASSES,)`` int8 lookup class -> TRAVERSABLE / NON_TRAVERSABLE / IGNORE."""
    for name, value in (("puddle", puddle), ("sky", sky)):
        if value not in (TRAVERSABLE, NON_TRAVERSABLE, IGNORE):
            raise ValueError(f"{name} must be TRAVERSABLE (1), NON_TRAVERSABLE (0) or IGNORE (-1), got {value}")
    table = np.array([c.traversability for c in YCOR_CLASSES], dtype=np.int8)
    table[PUDDLE] = puddle
    table[SKY] = sky
    return table


def traversability_of(
    classes: np.ndarray | int, puddle: int = IGNORE, sky: int = NON_TRAVERSABLE
) -> np.ndarray:
    """Map class indices (any shape) to int8 traversability (1, 0, or -1 = ignore)."""
    arr = np.asarray(classes)
    if arr.dtype.kind not in "iu":
        raise ValueError(f"classes must be integer class indices, got dtype {arr.dtype}")
    if arr.size and (int(arr.min()) < 0 or int(arr.max()) >= N_CLASSES):
        raise ValueError(f"classes must lie in 0..{N_CLASSES - 1}, got {int(arr.min())}..{int(arr.max())}")
    return traversability_table(puddle, sky)[arr]


def superpixel_class_counts(classes: np.ndarray, sp_labels: np.ndarray, n: int) -> np.ndarray:
    """``(S, N_CLASSES)`` int64 pixel count of each class in each superpixel (one bincount)."""
    classes = np.asarray(classes)
    sp_labels = np.asarray(sp_labels)
    if classes.shape != sp_labels.shape:
        raise ValueError(f"classes {classes.shape} and sp_labels {sp_labels.shape} differ in shape")
    if sp_labels.size and (int(sp_labels.min()) < 0 or int(sp_labels.max()) >= n):
        raise ValueError(f"sp_labels must lie in 0..n-1 = 0..{n - 1}")
    if classes.size and int(classes.max()) >= N_CLASSES:
        raise ValueError(f"classes must lie in 0..{N_CLASSES - 1}")
    index = sp_labels.astype(np.int64).ravel() * N_CLASSES + classes.astype(np.int64).ravel()
    return np.bincount(index, minlength=n * N_CLASSES).reshape(n, N_CLASSES)


def superpixel_ground_truth(classes: np.ndarray, sp_labels: np.ndarray, n: int) -> np.ndarray:
    """``(S,)`` uint8 majority class of each superpixel's pixels (ties: the lower class index).

    Void counts like any class, so a superpixel mostly on the ATV hood is void (ignored).
    """
    return superpixel_class_counts(classes, sp_labels, n).argmax(axis=1).astype(np.uint8)


def achievable_accuracy(classes: np.ndarray, sp_labels: np.ndarray, n: int) -> float:
    """Fraction of pixels whose class equals their superpixel's majority class (ASA)."""
    counts = superpixel_class_counts(classes, sp_labels, n)
    total = counts.sum()
    return float(counts.max(axis=1).sum() / total) if total else float("nan")
