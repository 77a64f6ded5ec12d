"""A terrain world seen from above, and the route a simulated vehicle drives through it.

The world is a grid of ``Terrain`` kinds (``resolution_m`` per cell, x east, y north, origin at
cell (0, 0)) plus upright obstacles (trees and bushes as vertical cylinders) and a shadow map.
``build_route_world`` lays out the paper's environments one after another along x:

- T1: mainly paved road with tree shadows and trees beside it,
- T2: leaves and low grass, with tall grass beside the track,
- T3: a dirt road with bushes, dense vegetation and mud patches,

and a route that drives out through T1, T2, T3 on one lane, turns round and comes back on the other
lane, so the learner returns to environments it knew. The route deliberately grazes a few bushes
(the bumper closes) and crosses mud (the wheels slip), the robot's only non-traversable evidence.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hil_mocks.terrain import Terrain


@dataclass(frozen=True)
class Obstacle:
    """An upright obstacle: a vertical cylinder standing on the ground."""

    x: float
    y: float
    radius: float
    height: float
    kind: Terrain = Terrain.TREE


@dataclass(frozen=True)
class Environment:
    """A stretch of the world: ``name`` covers world x in ``[x0, x1)``."""

    name: str
    x0: float
    x1: float


@dataclass
class TerrainWorld:
    """The ground grid, obstacles and shadows of the simulated world."""

    kinds: np.ndarray  # (H, W) uint8 Terrain per cell; row = y, column = x
    resolution_m: float
    obstacles: list[Obstacle] = field(default_factory=list)
    shadow: np.ndarray | None = None  # (H, W) float32 brightness factor in (0, 1]
    environments: list[Environment] = field(default_factory=list)

    @property
    def extent(self) -> tuple[float, float]:
        """(width, height) in metres."""
        return self.kinds.shape[1] * self.resolution_m, self.kinds.shape[0] * self.resolution_m

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(N, 2)`` world points -> row, column (clipped) and an inside-the-map mask."""
        col = np.floor(xy[..., 0] / self.resolution_m).astype(np.int64)
        row = np.floor(xy[..., 1] / self.resolution_m).astype(np.int64)
        h, w = self.kinds.shape
        inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        return np.clip(row, 0, h - 1), np.clip(col, 0, w - 1), inside

    def kind_at(self, xy: np.ndarray, outside: Terrain = Terrain.TREE) -> np.ndarray:
        """Terrain kind under world points ``(..., 2)``; ``outside`` beyond the map."""
        row, col, inside = self.cells(np.asarray(xy, dtype=np.float64))
        return np.where(inside, self.kinds[row, col], np.uint8(outside)).astype(np.uint8)

    def shadow_at(self, xy: np.ndarray) -> np.ndarray:
        if self.shadow is None:
            return np.ones(np.shape(xy)[:-1], dtype=np.float32)
        row, col, inside = self.cells(np.asarray(xy, dtype=np.float64))
        return np.where(inside, self.shadow[row, col], np.float32(1.0))

    def environment_at(self, x: float) -> str:
        for env in self.environments:
            if env.x0 <= x < env.x1:
                return env.name
        return ""

    def obstacle_hit(self, xy: np.ndarray, margin: float) -> Obstacle | None:
        """The first obstacle within ``margin`` of its surface from the point ``(2,)``, if any."""
        for ob in self.obstacles:
            if np.hypot(xy[0] - ob.x, xy[1] - ob.y) <= ob.radius + margin:
                return ob
        return None


@dataclass(frozen=True)
class Route:
    """Waypoints ``(N, 2)`` in world metres and the speed (m/s) to drive them at."""

    waypoints: np.ndarray
    speed_mps: float

    def length(self) -> float:
        return float(np.sum(np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1)))


def _fill_rect(kinds: np.ndarray, res: float, x0: float, x1: float, y0: float, y1: float, kind: Terrain) -> None:
    c0, c1 = int(round(x0 / res)), int(round(x1 / res))
    r0, r1 = int(round(y0 / res)), int(round(y1 / res))
    kinds[max(r0, 0):max(r1, 0), max(c0, 0):max(c1, 0)] = kind


def _fill_blobs(kinds: np.ndarray, res: float, rng: np.random.Generator, x0: float, x1: float,
                y0: float, y1: float, kind: Terrain, count: int, radius: tuple[float, float]) -> None:
    """Scatter ``count`` round patches of ``kind`` in the box."""
    h, w = kinds.shape
    yy, xx = np.mgrid[0:h, 0:w]
    for _ in range(count):
        cx, cy = rng.uniform(x0, x1), rng.uniform(y0, y1)
        r = rng.uniform(*radius)
        c0, c1 = max(int((cx - r) / res), 0), min(int((cx + r) / res) + 1, w)
        r0, r1 = max(int((cy - r) / res), 0), min(int((cy + r) / res) + 1, h)
        sub = ((xx[r0:r1, c0:c1] + 0.5) * res - cx) ** 2 + ((yy[r0:r1, c0:c1] + 0.5) * res - cy) ** 2 <= r * r
        kinds[r0:r1, c0:c1][sub] = kind


VERGE_LANE_M = 2.6  # distance of the T1 verge detour from the road's centre line
_RAMP_M = 3.0  # length of a lane change


def _detour(x: np.ndarray, x0: float, x1: float) -> np.ndarray:
    """0 outside ``[x0, x1]``, 1 inside it, with smooth (cosine) lane changes of ``_RAMP_M``."""
    up = np.clip((x - x0) / _RAMP_M, 0.0, 1.0)
    down = np.clip((x1 - x) / _RAMP_M, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * np.minimum(up, down))


def build_route_world(env_length_m: float = 45.0, speed_mps: float = 1.5, resolution_m: float = 0.1,
                      seed: int = 0) -> tuple[TerrainWorld, Route]:
    """The T1 -> T2 -> T3 world and an out-and-back route through it.

    The track runs along y = ``mid``; the outbound lane is at ``mid - 0.9`` and the return lane
    at ``mid + 0.9``. The total drive is about ``6 * env_length_m / speed_mps`` seconds.
    """
    if env_length_m <= 5 or speed_mps <= 0 or resolution_m <= 0:
        raise ValueError("env_length_m must be > 5 m, speed_mps and resolution_m > 0")
    rng = np.random.default_rng(seed)
    lead = 6.0  # ground behind the start, so the first frames see terrain
    width_x = lead + 3 * env_length_m + 12.0
    width_y = 30.0
    res = resolution_m
    kinds = np.full((int(width_y / res), int(width_x / res)), Terrain.LEAVES, dtype=np.uint8)
    shadow = np.ones(kinds.shape, dtype=np.float32)
    mid = width_y / 2
    envs = [Environment("T1", 0.0, lead + env_length_m),
            Environment("T2", lead + env_length_m, lead + 2 * env_length_m),
            Environment("T3", lead + 2 * env_length_m, width_x)]
    obstacles: list[Obstacle] = []

    # T1: paved road (4 m wide) between grass verges, rows of trees casting shadows on the road.
    t1 = envs[0]
    _fill_rect(kinds, res, t1.x0, t1.x1, 0, width_y, Terrain.LEAVES)
    _fill_rect(kinds, res, t1.x0, t1.x1, mid - 2.0, mid + 2.0, Terrain.PAVED)
    for x in np.arange(t1.x0 + 2.0, t1.x1, 6.0):
        for side in (-1, 1):
            ox, oy = x + rng.uniform(-1, 1), mid + side * rng.uniform(3.5, 5.0)
            obstacles.append(Obstacle(ox, oy, rng.uniform(0.25, 0.4), rng.uniform(5, 8), Terrain.TREE))
    hh, ww = kinds.shape
    yy, xx = (np.mgrid[0:hh, 0:ww] + 0.5) * res
    for ob in obstacles:  # crowns' shadows, cast towards +y (sun in the south)
        crown = ((xx - ob.x) ** 2 / 2.5 ** 2 + (yy - (ob.y + 2.5)) ** 2 / 1.8 ** 2) <= 1.0
        shadow[crown] = np.minimum(shadow[crown], 0.45)

    # T2: leaves and low grass everywhere, a faint track, tall grass clumps off the track.
    t2 = envs[1]
    _fill_blobs(kinds, res, rng, t2.x0, t2.x1, mid + 3.0, width_y, Terrain.TALL_GRASS, 25, (1.0, 2.5))
    _fill_blobs(kinds, res, rng, t2.x0, t2.x1, 0, mid - 3.0, Terrain.TALL_GRASS, 25, (1.0, 2.5))
    for x in np.arange(t2.x0 + 3.0, t2.x1, 9.0):
        for side in (-1, 1):
            obstacles.append(Obstacle(x + rng.uniform(-2, 2), mid + side * rng.uniform(5.0, 8.0),
                                      rng.uniform(0.3, 0.5), rng.uniform(6, 9), Terrain.TREE))

    # T3: dirt road (3.5 m) with dense vegetation beside it, bushes at the road edge, mud.
    t3 = envs[2]
    _fill_rect(kinds, res, t3.x0, width_x, 0, width_y, Terrain.TALL_GRASS)
    _fill_rect(kinds, res, t3.x0, width_x, mid - 1.75, mid + 1.75, Terrain.DIRT)
    for x in np.arange(t3.x0 + 4.0, width_x - 4.0, 5.0):
        for side in (-1, 1):
            obstacles.append(Obstacle(x + rng.uniform(-1, 1), mid + side * rng.uniform(2.3, 3.0),
                                      rng.uniform(0.4, 0.7), rng.uniform(0.8, 1.4), Terrain.BUSH))
    for k, x in enumerate(np.linspace(t3.x0 + 8.0, width_x - 14.0, 3)):  # mud across each lane
        lane = mid - 0.9 if k % 2 == 0 else mid + 0.9
        _fill_blobs(kinds, res, rng, x, x + 0.5, lane - 0.2, lane + 0.2, Terrain.MUD, 1, (1.2, 1.5))

    # Route: out on the lower lane, a loop at the far end, back on the upper lane. In T1 the
    # robot leaves the road for a stretch of each verge (between the road edge at 2 m and the
    # tree line at >= 3.1 m from the centre line), so that it learns, as a robot exploring would,
    # that the grass it has driven on is traversable; without it the verges are traversable by
    # the ground truth but nothing the robot knows says so.
    x_start, x_turn = 2.0, width_x - 6.0
    out_y, back_y = mid - 0.9, mid + 0.9
    xs = np.arange(x_start, x_turn, 0.5)
    L1 = t1.x1 - t1.x0
    out = np.c_[xs, out_y + (-VERGE_LANE_M + 0.9) * _detour(xs, t1.x0 + 0.25 * L1, t1.x0 + 0.55 * L1)]
    angles = np.linspace(-np.pi / 2, np.pi / 2, 25)
    loop = np.c_[x_turn + 0.9 * np.cos(angles), mid + 0.9 * np.sin(angles)]
    xb = xs[::-1]
    back = np.c_[xb, back_y + (VERGE_LANE_M - 0.9) * _detour(xb, t1.x0 + 0.45 * L1, t1.x0 + 0.75 * L1)]
    # Graze a bush in T3 on the way out: a bush right on the outbound lane.
    bx = t3.x0 + 0.5 * (width_x - t3.x0)
    obstacles.append(Obstacle(bx, out_y + 0.75, 0.5, 1.0, Terrain.BUSH))
    world = TerrainWorld(kinds, res, obstacles, shadow, envs)
    return world, Route(np.vstack([out, loop, back]), speed_mps)
