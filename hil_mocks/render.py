"""Render camera frames of the terrain world from the vehicle's pose, with exact ground truth.

Flat ground makes the ground part cheap: every pixel below the horizon sees one fixed ground point
in ``base`` (the camera is rigid on the vehicle), computed once through the camera's inverse
homography (``CameraModel.pixels_to_ground``). The world's ground is painted once into a colour
map at texel resolution (textures tiled per terrain kind, shadows baked in); per frame the fixed
ground points are moved into the world by the pose and the colour map and the kind grid are
sampled with ``cv2.remap`` (bilinear for colour, nearest for the ground truth). Upright obstacles
(trees, bushes) are drawn afterwards as textured billboards, far to near, so nearer ones occlude
farther ones and the ground behind them. Pixels whose ray never meets the ground are sky; ground
beyond ``max_range_m`` is drawn as the tree line on the horizon.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from hil_mocks.terrain import Terrain, TextureSet
from hil_mocks.world import TerrainWorld
from perception.geometry import CameraModel, Pose2D, world_to_base


@dataclass(frozen=True)
class RenderedFrame:
    image: np.ndarray  # (H, W, 3) uint8 RGB
    truth: np.ndarray  # (H, W) uint8 Terrain kind of each pixel


def paint_ground(world: TerrainWorld, textures: TextureSet) -> np.ndarray:
    """The world's ground as an ``(Hc, Wc, 3)`` uint8 colour map, one pixel per texel.

    Each cell takes its kind's texture tiled in world coordinates; the shadow map darkens it.
    """
    scale = world.resolution_m / textures.metres_per_texel
    if abs(scale - round(scale)) > 1e-6:
        raise ValueError("world resolution must be a whole number of texels")
    k = int(round(scale))
    h, w = world.kinds.shape
    n = textures.size
    cols = np.arange(w * k) % n
    out = np.empty((h * k, w * k, 3), dtype=np.uint8)
    for r in range(h):  # one row of cells at a time keeps the temporaries small
        band_kinds = np.repeat(world.kinds[r], k)[None, :]
        band_rows = (np.arange(r * k, (r + 1) * k) % n)[:, None]
        out[r * k:(r + 1) * k] = textures.stack[band_kinds, band_rows, cols[None, :]]
    if world.shadow is not None:
        # soft shadow edges: blur at cell resolution, then interpolate up to texels
        soft = cv2.GaussianBlur(world.shadow.astype(np.float32), (0, 0), sigmaX=2.0)
        rows = np.flatnonzero(soft.min(axis=1) < 0.999)
        if len(rows):  # only the bands of cells that have shade
            r0, r1 = rows[0], rows[-1] + 1
            shade = cv2.resize(soft[r0:r1], (w * k, (r1 - r0) * k), interpolation=cv2.INTER_LINEAR)
            band = out[r0 * k:r1 * k]
            band[:] = (band * shade[..., None]).astype(np.uint8)
    return out


class FrameRenderer:
    """Renders ``(H, W, 3)`` frames of ``world`` seen by ``camera`` at a planar pose.

    Args:
        camera: the vehicle's calibrated camera (its image size is the frame size).
        world: the terrain world.
        textures: one texture per terrain kind.
        max_range_m: ground farther than this is drawn as the tree line on the horizon.
        noise_std: standard deviation of additive pixel noise (8-bit levels).
        seed: seed of the noise.
    """

    def __init__(self, camera: CameraModel, world: TerrainWorld, textures: TextureSet,
                 max_range_m: float = 60.0, noise_std: float = 2.0, seed: int = 0) -> None:
        self.camera, self.world, self.textures = camera, world, textures
        self.noise_std = float(noise_std)
        self._rng = np.random.default_rng(seed)
        h, w = camera.height, camera.width
        vv, uu = np.mgrid[0:h, 0:w]
        pixels = np.c_[uu.ravel(), vv.ravel()].astype(np.float64)
        ground, valid = camera.pixels_to_ground(pixels)
        valid &= ground[:, 0] > 0
        dist = np.hypot(ground[:, 0], ground[:, 1])
        self._ground_mask = (valid & (dist <= max_range_m)).reshape(h, w)
        self._far_mask = (valid & (dist > max_range_m)).reshape(h, w)
        self._gx = ground[:, 0].reshape(h, w).astype(np.float32)
        self._gy = ground[:, 1].reshape(h, w).astype(np.float32)
        self._colour_map = paint_ground(world, textures)
        sky_colour = textures.stack[Terrain.SKY].reshape(-1, 3).mean(axis=0).astype(np.float32)
        ramp = np.linspace(0.85, 1.1, h, dtype=np.float32)[:, None, None]
        background = np.clip(np.broadcast_to(sky_colour * ramp, (h, w, 3)), 0, 255).astype(np.uint8)
        n = textures.size
        tree = textures.stack[Terrain.TREE]
        tree_line = tree[np.arange(h)[:, None] % n, np.arange(w)[None, :] % n]
        background[self._far_mask] = tree_line[self._far_mask]
        self._background = background
        self._background_truth = np.where(self._far_mask, np.uint8(Terrain.TREE), np.uint8(Terrain.SKY))
        self._off_ground = (~self._ground_mask).astype(np.uint8)  # cv2.copyTo mask: sky and tree line
        # A small bank of noise frames, drawn once: per-frame Gaussian draws cost more than the
        # rest of the rendering.
        noise = [np.round(self._rng.normal(0.0, self.noise_std, (h, w, 3))).astype(np.int16)
                 for _ in range(4)] if self.noise_std > 0 else []
        # Each noise frame split into its positive and negative parts (uint8): a saturating
        # cv2.add then cv2.subtract gives exactly clip(image + noise, 0, 255), since every pixel
        # has only one of the two, in two SIMD passes instead of four numpy ones.
        self._noise_parts = [(np.clip(n, 0, 255).astype(np.uint8), np.clip(-n, 0, 255).astype(np.uint8))
                             for n in noise]

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays the renderer holds (its ground colour map, most of it), all resident
        from the start: the simulated world's share of a process's memory."""
        arrays = [v for v in vars(self).values() if isinstance(v, np.ndarray)]
        arrays += [a for pair in self._noise_parts for a in pair]
        shadow = 0 if self.world.shadow is None else self.world.shadow.nbytes
        return sum(a.nbytes for a in arrays) + self.world.kinds.nbytes + shadow

    def render(self, pose: Pose2D, light: float = 1.0) -> RenderedFrame:
        """One frame at ``pose`` = (x, y, yaw) with a global brightness factor ``light``."""
        x, y, yaw = (float(v) for v in pose)  # numpy float64 scalars would promote the maps
        c, s = np.float32(np.cos(yaw)), np.float32(np.sin(yaw))
        texel = np.float32(self.textures.metres_per_texel)
        cell = np.float32(self.world.resolution_m)
        wx = (x - 0.5 * texel) + c * self._gx - s * self._gy  # map coordinates: texel centres
        wy = (y - 0.5 * texel) + s * self._gx + c * self._gy
        colour = cv2.remap(self._colour_map, wx / texel, wy / texel, cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REPLICATE)
        kinds = cv2.remap(self.world.kinds, wx / cell, wy / cell, cv2.INTER_NEAREST,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=int(Terrain.TREE))
        # the ground where the camera sees it, the background elsewhere (in place, no np.where copies)
        image = cv2.copyTo(self._background, self._off_ground, colour)
        truth = cv2.copyTo(self._background_truth, self._off_ground, kinds)
        self._draw_obstacles(image, truth, pose)
        if light != 1.0:
            image = cv2.convertScaleAbs(image, alpha=float(light))
        if self.noise_std > 0:
            up, down = self._noise_parts[int(self._rng.integers(len(self._noise_parts)))]
            image = cv2.subtract(cv2.add(image, up), down)
        return RenderedFrame(image, truth)

    def _draw_obstacles(self, image: np.ndarray, truth: np.ndarray, pose: Pose2D) -> None:
        obs = self.world.obstacles
        if not obs:
            return
        centres = world_to_base(np.array([[o.x, o.y] for o in obs]), pose)
        dist = np.hypot(centres[:, 0], centres[:, 1])
        radius = np.array([o.radius for o in obs])
        near = self.camera.position[0] + self.camera.near_m + 0.3
        order = np.argsort(-dist)
        h, w = truth.shape
        tex = self.textures
        for i in order:
            bx, by = centres[i]
            if bx - radius[i] < near or dist[i] > 60.0:
                continue
            ob = obs[i]
            side = np.array([-by, bx]) / dist[i] * ob.radius
            corners = np.array([
                [bx + side[0], by + side[1], 0.0], [bx - side[0], by - side[1], 0.0],
                [bx - side[0], by - side[1], ob.height], [bx + side[0], by + side[1], ob.height],
            ])
            px = self.camera.to_camera(corners)
            if np.any(px[:, 2] <= self.camera.near_m):
                continue
            pixels, _ = self.camera.project(corners)
            u0, v0 = np.floor(pixels.min(axis=0)).astype(int)
            u1, v1 = np.ceil(pixels.max(axis=0)).astype(int)
            if u1 < 0 or v1 < 0 or u0 >= w or v0 >= h or u1 - u0 < 1 or v1 - v0 < 1:
                continue
            # Texture crop anchored on the obstacle so it looks the same from frame to frame.
            t = tex.stack[ob.kind]
            off = int(abs(hash((round(ob.x, 2), round(ob.y, 2))))) % (tex.size // 2)
            patch = cv2.resize(t[off:off + tex.size // 2, off:off + tex.size // 2],
                               (u1 - u0, v1 - v0), interpolation=cv2.INTER_LINEAR)
            cu0, cv0, cu1, cv1 = max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)
            image[cv0:cv1, cu0:cu1] = patch[cv0 - v0:cv1 - v0, cu0 - u0:cu1 - u0]
            truth[cv0:cv1, cu0:cu1] = ob.kind
