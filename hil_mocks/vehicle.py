"""A simulated vehicle driving a route through the terrain world: its true motion and what its
sensors would feel.

Kinematics: a unicycle (x, y, yaw, speed) steered by pure pursuit towards the route, with a
first-order speed controller (it slows down on slippery ground and stops briefly when the bumper
closes, then goes on). Wheels: each wheel's surface speed ``r * omega`` is the ground speed at the
wheel (yaw rate times half the track either side) divided by ``1 - s``, where ``s`` is the slip
ratio of eq. 21 for the ground under that wheel (mud and tall grass slip, the rest does not). The
bumper closes while the front of the vehicle touches an obstacle, and (``brushes_per_min``) for
:data:`BRUSH_S` at random times, a Poisson process drawn from ``seed``: a branch brushing it or a
bump on rough ground, the events a real robot gets wrong (the vehicle does not stop for them).

``VehicleSimulator.step`` advances the truth by ``dt`` and returns a ``VehicleTruth``; sensor
emulators turn truth samples into wire traffic with their own noise and bias.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimation.vehicle import VehicleGeometry  # the one declaration of the body (the onboard [vehicle] table)
from hil_mocks.terrain import Terrain
from hil_mocks.world import Route, TerrainWorld

#: seconds the bumper stays closed at a brush (long enough for the event detector to confirm it)
BRUSH_S = 0.4

#: Slip ratio of the driven wheels on each kind of ground (eq. 21); absent kinds do not slip.
SLIP_RATIO: dict[Terrain, float] = {Terrain.MUD: 0.45, Terrain.TALL_GRASS: 0.3}


@dataclass(frozen=True)
class VehicleTruth:
    t: float
    x: float
    y: float
    yaw: float
    speed: float  # m/s along base x
    yaw_rate: float  # rad/s
    accel: float  # m/s^2 along base x
    wheel_mps: tuple[float, float, float, float]  # r * omega per wheel (fl, fr, rl, rr)
    bumper: bool
    slip: float  # slip ratio of the ground under the vehicle
    terrain: Terrain
    environment: str
    command_mps: float = 0.0  # the speed the robot was told to drive (its controller's target)

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.x, self.y, self.yaw


class VehicleSimulator:
    """Drives ``route`` through ``world``: call ``step(dt)`` until ``done``."""

    commands = False  # whether the robot publishes its velocity command (the car does not)

    def __init__(self, world: TerrainWorld, route: Route, geometry: VehicleGeometry | None = None,
                 lookahead_m: float = 1.5, stop_after_bump_s: float = 1.0, *, brushes_per_min: float = 0.0,
                 seed: int = 0) -> None:
        if brushes_per_min < 0:
            raise ValueError(f"brushes_per_min must be >= 0, got {brushes_per_min}")
        self.world, self.route = world, route
        self.brushes_per_min = brushes_per_min
        self._brush_rng = np.random.default_rng([seed, 0xB0B])
        self._next_brush = self._brush_gap()
        self._brush_until = -1.0
        self.brushes = 0  # brushes begun so far
        self.geometry = geometry or VehicleGeometry()
        self.lookahead_m = lookahead_m
        self.stop_after_bump_s = stop_after_bump_s
        wp = route.waypoints
        self.t = 0.0
        self.x, self.y = float(wp[0, 0]), float(wp[0, 1])
        self.yaw = float(np.arctan2(wp[1, 1] - wp[0, 1], wp[1, 0] - wp[0, 0]))
        self.speed = 0.0
        self._target = 1
        self._bump_until = -1.0
        self._bumped: set[int] = set()

    def _brush_gap(self) -> float:
        return float(self._brush_rng.exponential(60.0 / self.brushes_per_min)) if self.brushes_per_min else np.inf

    def _brushed(self) -> bool:
        """Whether a brush holds the bumper closed now (one begins when its time comes)."""
        if self.t >= self._next_brush:
            self._brush_until = self.t + BRUSH_S
            self._next_brush = self.t + BRUSH_S + self._brush_gap()
            self.brushes += 1
        return self.t < self._brush_until

    @property
    def done(self) -> bool:
        return self._target >= len(self.route.waypoints)

    def _steer(self) -> float:
        wp = self.route.waypoints
        pos = np.array([self.x, self.y])
        while self._target < len(wp) and np.linalg.norm(wp[self._target] - pos) < self.lookahead_m:
            self._target += 1
        goal = wp[min(self._target, len(wp) - 1)]
        heading = np.arctan2(goal[1] - self.y, goal[0] - self.x)
        alpha = (heading - self.yaw + np.pi) % (2 * np.pi) - np.pi
        # pure pursuit: curvature = 2 sin(alpha) / lookahead
        return 2.0 * np.sin(alpha) / self.lookahead_m

    def step(self, dt: float) -> VehicleTruth:
        if dt <= 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        geo = self.geometry
        front = np.array([self.x, self.y]) + geo.length_m * np.array([np.cos(self.yaw), np.sin(self.yaw)])
        hit = self.world.obstacle_hit(front, margin=geo.width_m / 2)
        # each obstacle stops the vehicle once; afterwards it pushes through (the bush gives way)
        if hit is not None and id(hit) not in self._bumped:
            self._bumped.add(id(hit))
            self._bump_until = self.t + self.stop_after_bump_s
        terrain = Terrain(int(self.world.kind_at(np.array([self.x, self.y]))))
        slip = SLIP_RATIO.get(terrain, 0.0)
        command, target = self.speeds(slip, self.t < self._bump_until)
        accel = float(np.clip((target - self.speed) / 0.5, -2.0, 1.0))
        self.speed = max(self.speed + accel * dt, 0.0)
        yaw_rate = self._steer() * self.speed if not self.done else 0.0
        self.yaw = float((self.yaw + yaw_rate * dt + np.pi) % (2 * np.pi) - np.pi)
        self.x += self.speed * np.cos(self.yaw) * dt
        self.y += self.speed * np.sin(self.yaw) * dt
        self.t += dt
        ground = self.speed + yaw_rate * geo.track_m / 2 * np.array([-1.0, 1.0, -1.0, 1.0])
        fl, fr, rl, rr = (float(w) for w in ground / (1.0 - slip))
        return VehicleTruth(
            t=self.t, x=self.x, y=self.y, yaw=self.yaw, speed=self.speed, yaw_rate=yaw_rate,
            accel=accel, wheel_mps=(fl, fr, rl, rr), bumper=hit is not None or self._brushed(),
            slip=slip, terrain=terrain, environment=self.world.environment_at(self.x), command_mps=command,
        )

    def speeds(self, slip: float, stopped: bool) -> tuple[float, float]:
        """``(commanded, reached)`` speed: the car slows down itself on slippery ground and stops
        after a bump, so what it reaches is what it commands."""
        target = 0.0 if stopped or self.done else self.route.speed_mps * (0.7 if slip else 1.0)
        return target, target
