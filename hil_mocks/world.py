"""A terrain world seen from above, and the route a simulated vehicle drives through it.

The world is a grid of ``Terrain`` kinds (``resolution_m`` per cell, x east, y north, origin at
cell (0, 0)) plus upright obstacles (trees and bushes as vertical cylinders) and a shadow map.
``build_route_world`` lays out the paper's environments one after another along x, in the order
given (``route_order``: a fixed order or one drawn from a seed; T1, T2, T3 by default):

- T1: mainly paved road with tree shadows and trees beside it,
- T2: leaves and low grass, with tall grass beside the track,
- T3: a dirt road with bushes, dense vegetation and mud patches,

and a route that drives out through them on one lane, turns round and comes back on the other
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


ENVIRONMENTS = ("T1", "T2", "T3")


def route_order(spec: str, seed: int = 0) -> tuple[str, ...]:
    """The environments' order along the route: ``"T1,T2,T3"`` (any order, each at most once, at
    least one) or ``"shuffle"``: all three in an order drawn from ``seed``."""
    if spec.strip() == "shuffle":
        return tuple(ENVIRONMENTS[i] for i in np.random.default_rng([seed, 1729]).permutation(len(ENVIRONMENTS)))
    order = tuple(part.strip() for part in spec.split(","))
    if not order or any(e not in ENVIRONMENTS for e in order) or len(set(order)) != len(order):
        raise ValueError(f"route must be 'shuffle' or distinct names of {', '.join(ENVIRONMENTS)} "
                         f"separated by commas, got {spec!r}")
    return order


@dataclass
class _Layout:
    """What the environment builders share: the grid being filled, its size and the track."""

    kinds: np.ndarray
    shadow: np.ndarray
    res: float
    rng: np.random.Generator
    width_x: float
    width_y: float
    obstacles: list[Obstacle] = field(default_factory=list)

    @property
    def mid(self) -> float:
        return self.width_y / 2


def _build_t1(w: _Layout, env: Environment) -> None:
    """T1: paved road (4 m wide) between grass verges, rows of trees casting shadows on the road."""
    mid, trees = w.mid, []
    _fill_rect(w.kinds, w.res, env.x0, env.x1, 0, w.width_y, Terrain.LEAVES)
    _fill_rect(w.kinds, w.res, env.x0, env.x1, mid - 2.0, mid + 2.0, Terrain.PAVED)
    for x in np.arange(env.x0 + 2.0, env.x1, 6.0):
        for side in (-1, 1):
            ox, oy = x + w.rng.uniform(-1, 1), mid + side * w.rng.uniform(3.5, 5.0)
            trees.append(Obstacle(ox, oy, w.rng.uniform(0.25, 0.4), w.rng.uniform(5, 8), Terrain.TREE))
    hh, ww = w.kinds.shape
    yy, xx = (np.mgrid[0:hh, 0:ww] + 0.5) * w.res
    for ob in trees:  # crowns' shadows, cast towards +y (sun in the south)
        crown = ((xx - ob.x) ** 2 / 2.5 ** 2 + (yy - (ob.y + 2.5)) ** 2 / 1.8 ** 2) <= 1.0
        w.shadow[crown] = np.minimum(w.shadow[crown], 0.45)
    w.obstacles += trees


def _build_t2(w: _Layout, env: Environment) -> None:
    """T2: leaves and low grass everywhere, a faint track, tall grass clumps off the track."""
    mid = w.mid
    _fill_blobs(w.kinds, w.res, w.rng, env.x0, env.x1, mid + 3.0, w.width_y, Terrain.TALL_GRASS, 25, (1.0, 2.5))
    _fill_blobs(w.kinds, w.res, w.rng, env.x0, env.x1, 0, mid - 3.0, Terrain.TALL_GRASS, 25, (1.0, 2.5))
    for x in np.arange(env.x0 + 3.0, env.x1, 9.0):
        for side in (-1, 1):
            w.obstacles.append(Obstacle(x + w.rng.uniform(-2, 2), mid + side * w.rng.uniform(5.0, 8.0),
                                        w.rng.uniform(0.3, 0.5), w.rng.uniform(6, 9), Terrain.TREE))


def _build_t3(w: _Layout, env: Environment) -> Obstacle:
    """T3: dirt road (3.5 m) with dense vegetation beside it, bushes at the road edge, mud across
    each lane, and a bush right on the outbound lane (the robot grazes it on the way out)."""
    mid = w.mid
    _fill_rect(w.kinds, w.res, env.x0, env.x1, 0, w.width_y, Terrain.TALL_GRASS)
    _fill_rect(w.kinds, w.res, env.x0, env.x1, mid - 1.75, mid + 1.75, Terrain.DIRT)
    for x in np.arange(env.x0 + 4.0, env.x1 - 4.0, 5.0):
        for side in (-1, 1):
            w.obstacles.append(Obstacle(x + w.rng.uniform(-1, 1), mid + side * w.rng.uniform(2.3, 3.0),
                                        w.rng.uniform(0.4, 0.7), w.rng.uniform(0.8, 1.4), Terrain.BUSH))
    # mud 8 m in and 14 m before the end (the turn-around) when T3 is last; kept inside T3 elsewhere
    first, last = np.clip([env.x0 + 8.0, env.x1 - 14.0], env.x0 + 1.0, env.x1 - 1.5)
    for k, x in enumerate(np.linspace(first, last, 3)):
        lane = mid - 0.9 if k % 2 == 0 else mid + 0.9
        _fill_blobs(w.kinds, w.res, w.rng, x, x + 0.5, lane - 0.2, lane + 0.2, Terrain.MUD, 1, (1.2, 1.5))
    return Obstacle(env.x0 + 0.5 * (env.x1 - env.x0), mid - 0.9 + 0.75, 0.5, 1.0, Terrain.BUSH)


_BUILDERS = {"T1": _build_t1, "T2": _build_t2, "T3": _build_t3}


def build_route_world(env_length_m: float = 45.0, speed_mps: float = 1.5, resolution_m: float = 0.1,
                      seed: int = 0, order: tuple[str, ...] = ENVIRONMENTS) -> tuple[TerrainWorld, Route]:
    """The world of the environments in ``order`` (default T1 -> T2 -> T3) and an out-and-back
    route through it.

    The track runs along y = ``mid``; the outbound lane is at ``mid - 0.9`` and the return lane
    at ``mid + 0.9``. The first environment also covers the 6 m behind the start, the last the
    12 m turn-around; each is ``env_length_m`` long otherwise. The total drive is about
    ``2 * len(order) * env_length_m / speed_mps`` seconds. ``seed`` draws the obstacles, grass
    clumps and mud patches.
    """
    if env_length_m <= 5 or speed_mps <= 0 or resolution_m <= 0:
        raise ValueError("env_length_m must be > 5 m, speed_mps and resolution_m > 0")
    order = route_order(",".join(order))  # validates
    lead = 6.0  # ground behind the start, so the first frames see terrain
    width_x = lead + len(order) * env_length_m + 12.0
    width_y = 30.0
    res = resolution_m
    kinds = np.full((int(width_y / res), int(width_x / res)), Terrain.LEAVES, dtype=np.uint8)
    w = _Layout(kinds, np.ones(kinds.shape, dtype=np.float32), res, np.random.default_rng(seed), width_x, width_y)
    bounds = [0.0, *(lead + (i + 1) * env_length_m for i in range(len(order) - 1)), width_x]
    envs = [Environment(name, bounds[i], bounds[i + 1]) for i, name in enumerate(order)]
    grazed = [bush for env in envs if (bush := _BUILDERS[env.name](w, env)) is not None]

    # Route: out on the lower lane, a loop at the far end, back on the upper lane. In T1 the
    # robot leaves the road for a stretch of each verge (between the road edge at 2 m and the
    # tree line at >= 3.1 m from the centre line), so that it learns, as a robot exploring would,
    # that the grass it has driven on is traversable; without it the verges are traversable by
    # the ground truth but nothing the robot knows says so.
    mid = w.mid
    x_start, x_turn = 2.0, width_x - 6.0
    out_y, back_y = mid - 0.9, mid + 0.9
    xs = np.arange(x_start, x_turn, 0.5)
    out, back = np.c_[xs, np.full(len(xs), out_y)], np.c_[xs[::-1], np.full(len(xs), back_y)]
    t1 = next((env for env in envs if env.name == "T1"), None)
    if t1 is not None:
        L1 = t1.x1 - t1.x0
        out[:, 1] += (-VERGE_LANE_M + 0.9) * _detour(xs, t1.x0 + 0.25 * L1, t1.x0 + 0.55 * L1)
        back[:, 1] += (VERGE_LANE_M - 0.9) * _detour(xs[::-1], t1.x0 + 0.45 * L1, t1.x0 + 0.75 * L1)
    angles = np.linspace(-np.pi / 2, np.pi / 2, 25)
    loop = np.c_[x_turn + 0.9 * np.cos(angles), mid + 0.9 * np.sin(angles)]
    world = TerrainWorld(kinds, res, w.obstacles + grazed, w.shadow, envs)
    return world, Route(np.vstack([out, loop, back]), speed_mps)
