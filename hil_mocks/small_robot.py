"""A second simulated robot: a small differential-drive robot with no bumper and a velocity command.

Its two driven wheels report one speed per side (``VehicleTruth.wheel_mps`` is
``(left, right, left, right)``, the yaw rate times half the track either side, as for the car).
Unlike the car, whose controller slows down on slippery ground and stops after a bump, this
robot is *told* to drive the route's speed and the ground decides what it reaches: in mud and
tall grass it bogs down to :data:`BOGGED` of the command (its wheels spinning at eq. 21's slip),
and a bush blocks it (speed 0, still commanded) for ``stop_after_bump_s`` before it gives way.
That shortfall is what its velocity tracking learns from (``estimation.velocity_tracking``).
"""
from __future__ import annotations

from estimation.vehicle import VehicleGeometry
from hil_mocks.vehicle import VehicleSimulator
from hil_mocks.world import Route, TerrainWorld

__all__ = ["BOGGED", "DiffDriveSimulator", "SIMULATORS", "SMALL_DIFF"]

#: the small robot's body: 0.5 m long, 0.4 m wide, 0.36 m between its wheels, 8 cm wheels
SMALL_DIFF = VehicleGeometry(length_m=0.5, width_m=0.4, rear_overhang_m=0.1, wheelbase_m=0.3, track_m=0.36,
                             wheel_radius_m=0.08)
#: the share of the command a small robot reaches on slippery ground
BOGGED = 0.4


class DiffDriveSimulator(VehicleSimulator):
    """The small robot on the route (module docstring); blocked 2.5 s by each bush it touches."""

    commands = True  # it publishes a velocity command

    def __init__(self, world: TerrainWorld, route: Route, geometry: VehicleGeometry | None = None,
                 lookahead_m: float = 1.5, stop_after_bump_s: float = 2.5, *, brushes_per_min: float = 0.0,
                 seed: int = 0) -> None:
        super().__init__(world, route, geometry, lookahead_m, stop_after_bump_s, brushes_per_min=brushes_per_min,
                         seed=seed)

    def speeds(self, slip: float, stopped: bool) -> tuple[float, float]:
        command = 0.0 if self.done else self.route.speed_mps
        return command, 0.0 if stopped else command * (BOGGED if slip else 1.0)


#: the simulated robots by ``sim.robot``
SIMULATORS: dict[str, type[VehicleSimulator]] = {"car": VehicleSimulator, "small-diff": DiffDriveSimulator}
