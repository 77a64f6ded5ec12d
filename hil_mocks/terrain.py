"""Terrain kinds of the simulated world and their textures, cut from real YCOR photographs.

The simulated world uses the paper's kinds of ground. Each kind borrows its look from the YCOR
class that matches it (``../shared/data/ycor``, CC BY 4.0: Maturana, Chou, Uenoyama, Scherer,
"Real-time semantic mapping for autonomous off-road navigation", FSR 2018): square patches whose
pixels are (almost) all of that class are cut from the frames and tiled into one texture per kind.
Patches come from the lower half of the frames for ground kinds (less perspective compression)
and from anywhere for vegetation and sky.

The textures are derived from the data at run time and cached outside the repository, so the
repository ships no YCOR pixels.
"""
from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

import numpy as np

from datasets import ycor


class Terrain(IntEnum):
    """Kinds of ground and obstacle in the simulated world (values index the texture stack)."""

    PAVED = 0
    DIRT = 1
    LEAVES = 2  # leaves and low grass
    TALL_GRASS = 3
    BUSH = 4
    TREE = 5
    MUD = 6
    SKY = 7


#: What a small ground robot can drive on: the ground truth of the simulation.
TRAVERSABLE = frozenset({Terrain.PAVED, Terrain.DIRT, Terrain.LEAVES})
#: Ground where the wheels slip (eq. 21's slip ratio rises).
SLIPPERY = frozenset({Terrain.MUD, Terrain.TALL_GRASS})
#: Kinds that close the bumper switch when the robot drives into them.
SOLID = frozenset({Terrain.BUSH, Terrain.TREE})

# YCOR palette index per kind (see ../shared/data/README.md): smooth trail, rough trail, grass,
# low vegetation, high vegetation, puddle, sky.
YCOR_SOURCE: dict[Terrain, int] = {
    Terrain.PAVED: 1,
    Terrain.DIRT: 3,
    Terrain.LEAVES: 2,
    Terrain.TALL_GRASS: 6,
    Terrain.BUSH: 6,
    Terrain.TREE: 7,
    Terrain.MUD: 4,
    Terrain.SKY: 8,
}
_GROUND_FROM_LOWER_HALF = {Terrain.PAVED, Terrain.DIRT, Terrain.LEAVES, Terrain.MUD}


def traversable_mask(kinds: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: True where the terrain kind is traversable."""
    return np.isin(kinds, [int(k) for k in TRAVERSABLE])


@dataclass(frozen=True)
class TextureSet:
    """One tileable ``(T, T, 3)`` uint8 texture per ``Terrain`` kind, stacked ``(K, T, T, 3)``."""

    stack: np.ndarray
    metres_per_texel: float = 0.01

    @property
    def size(self) -> int:
        return int(self.stack.shape[1])


def _window_sums(mask: np.ndarray, size: int, stride: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sum of ``mask`` over every ``size`` window on a ``stride`` grid, with the corners."""
    integral = np.pad(mask.astype(np.int32).cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    ys = np.arange(0, mask.shape[0] - size + 1, stride)
    xs = np.arange(0, mask.shape[1] - size + 1, stride)
    y0, x0 = np.meshgrid(ys, xs, indexing="ij")
    total = (integral[y0 + size, x0 + size] - integral[y0, x0 + size]
             - integral[y0 + size, x0] + integral[y0, x0])
    return total, y0, x0


def candidate_windows(ycor_root: Path, kinds: list[Terrain] | None = None, *, size: int = 64,
                      min_purity: float = 0.97, max_clipped: float = 0.05,
                      cache_dir: Path | None = None) -> dict[Terrain, np.ndarray]:
    """Every qualifying ``size`` window per kind as ``(N, 3)`` int32 rows ``(frame, y, x)``, in frame
    order (one pass over the YCOR frames, about 20 s of CPU; cached as ``.npz`` beside the textures,
    so each new texture seed only loads the frames its patches come from).

    A window qualifies when at least ``min_purity`` of its pixels carry the kind's YCOR class and
    at most ``max_clipped`` are over- or under-exposed (all channels >= 250 or <= 5).

    Raises:
        FileNotFoundError: ``ycor_root`` holds no YCOR frames.
    """
    kinds = list(Terrain) if kinds is None else kinds
    if not Path(ycor_root).is_dir() or not (frames := ycor.list_frames(ycor_root)):
        raise FileNotFoundError(f"no YCOR frames (iid*/rgb.jpg, labels.png) under {ycor_root}: the shared data "
                                "must be beside the project (../shared/data) or named by INBC_SHARED_DATA")
    cache_dir = default_cache_dir() if cache_dir is None else Path(cache_dir)
    names = ",".join(k.name for k in kinds)
    spec = f"{Path(ycor_root).resolve()}|{frames}|{names}|{size}|{min_purity}|{max_clipped}|w1"
    key = hashlib.sha1(spec.encode()).hexdigest()[:12]
    path = cache_dir / f"windows-{key}.npz"
    if path.is_file():
        with np.load(path) as cached:
            return {k: cached[k.name] for k in kinds}
    area = size * size
    found: dict[Terrain, list[np.ndarray]] = {k: [] for k in kinds}
    for frame in frames:
        rgb, classes = ycor.load_frame(ycor_root, frame)
        clipped = (rgb.min(axis=2) >= 250) | (rgb.max(axis=2) <= 5)
        bad, _, _ = _window_sums(clipped, size, size // 2)
        for kind in kinds:
            mask = classes == YCOR_SOURCE[kind]
            if kind in _GROUND_FROM_LOWER_HALF:
                mask[: mask.shape[0] // 2] = False
            total, y0, x0 = _window_sums(mask, size, size // 2)
            keep = (total >= min_purity * area) & (bad <= max_clipped * area)
            found[kind].append(np.stack([np.full(int(keep.sum()), frame), y0[keep], x0[keep]], axis=1))
    out = {k: np.concatenate(v).astype(np.int32) for k, v in found.items()}
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")  # one per process: writers may race
    np.savez(tmp, **{k.name: v for k, v in out.items()})  # type: ignore[arg-type]  # numpy: ** may fill allow_pickle
    os.replace(tmp, path)
    return out


def extract_patches(ycor_root: Path, kinds: list[Terrain] | None = None, *, size: int = 64,
                    count: int = 16, min_purity: float = 0.97, max_clipped: float = 0.05,
                    seed: int = 0, cache_dir: Path | None = None) -> dict[Terrain, np.ndarray]:
    """Cut ``count`` ``(size, size, 3)`` patches per kind from the YCOR frames, drawn with ``seed``
    from the :func:`candidate_windows` (so another seed draws patches from other frames).

    Raises:
        FileNotFoundError: ``ycor_root`` holds no YCOR frames.
        ValueError: too few qualifying windows for a kind.
    """
    kinds = list(Terrain) if kinds is None else kinds
    windows = candidate_windows(ycor_root, kinds, size=size, min_purity=min_purity, max_clipped=max_clipped,
                                cache_dir=cache_dir)
    rng = np.random.default_rng(seed)
    picks = {}
    for kind in kinds:
        if len(windows[kind]) < count:
            raise ValueError(f"only {len(windows[kind])} qualifying {size}px windows of YCOR class "
                             f"{YCOR_SOURCE[kind]} for {kind.name}; need {count}")
        picks[kind] = windows[kind][rng.choice(len(windows[kind]), size=count, replace=False)]
    needed = np.unique(np.concatenate(list(picks.values()))[:, 0])
    images = {int(f): ycor.load_frame(ycor_root, int(f))[0] for f in needed}
    return {kind: np.stack([images[f][y:y + size, x:x + size] for f, y, x in rows]) for kind, rows in picks.items()}


def mosaic(patches: np.ndarray, seed: int = 0) -> np.ndarray:
    """Tile ``(n, s, s, 3)`` patches into a ``(g*s, g*s, 3)`` square (g = floor(sqrt(n))).

    Each patch is scaled to the median per-channel mean of all patches (so the mosaic shows the
    kind's texture, not a checkerboard of the source frames' exposures) and mirrored at random so
    repeats are less obvious. Lighting is added later, by the renderer's shadows and light level.
    """
    rng = np.random.default_rng(seed)
    means = patches.reshape(len(patches), -1, 3).mean(axis=1)
    gain = np.median(means, axis=0) / np.maximum(means, 1.0)
    patches = np.clip(patches * gain[:, None, None, :], 0, 255).astype(np.uint8)
    g = int(np.sqrt(len(patches)))
    if g < 1:
        raise ValueError("need at least one patch")
    rows = []
    for r in range(g):
        row = []
        for c in range(g):
            p = patches[r * g + c]
            if rng.random() < 0.5:
                p = p[:, ::-1]
            if rng.random() < 0.5:
                p = p[::-1]
            row.append(p)
        rows.append(np.concatenate(row, axis=1))
    return np.ascontiguousarray(np.concatenate(rows, axis=0))


def default_cache_dir() -> Path:
    return Path(os.environ.get("INBC_CACHE", Path.home() / ".cache" / "inbc-traversability"))


def load_textures(ycor_root: Path, *, patch: int = 64, count: int = 16, seed: int = 0,
                  cache_dir: Path | None = None) -> TextureSet:
    """Textures for every ``Terrain`` kind, built once from YCOR and cached as ``.npy``.

    The cache key holds the parameters, so changing them rebuilds; the file is written
    atomically.
    """
    cache_dir = default_cache_dir() if cache_dir is None else Path(cache_dir)
    key = hashlib.sha1(f"{Path(ycor_root).resolve()}|{patch}|{count}|{seed}|v3".encode()).hexdigest()[:12]
    path = cache_dir / f"textures-{key}.npy"
    if path.is_file():
        return TextureSet(np.load(path))
    patches = extract_patches(ycor_root, size=patch, count=count, seed=seed, cache_dir=cache_dir)
    stack = np.stack([mosaic(patches[kind], seed + int(kind)) for kind in Terrain])
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npy")  # one per process: writers may race
    np.save(tmp, stack)
    os.replace(tmp, path)
    return TextureSet(stack)
