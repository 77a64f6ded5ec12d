"""Non-traversable events from velocity tracking: the robot was told to go and did not.

The commanded forward speed (a ``VelocityCommand``: a ROS ``cmd_vel`` Twist, a CAN signal, the
simulated vehicle's speed target) is compared with the estimated speed of the ``VehicleState``s.
A *shortfall* is a state whose speed is below ``(1 - shortfall) * command``; a spell of shortfall
that lasts ``min_duration_s`` fires one ``TerrainEvent`` (kind ``tracking``) at the pose where the
spell began, the ground just ahead of which would not carry the robot (blocked, bogged down,
spinning). This is the signal that needs neither a bumper nor wheel speeds: any robot with a
velocity command and an odometry estimate (legged ones included) has it.

Guards (no judgement, the spell ends): no command, a command older than ``max_command_age_s``
(a teleop or planner that stopped publishing), a command below ``min_command_mps`` or reversing
(the zone the events label lies ahead), a vague estimate (speed 1-sigma above ``max_speed_std``).
The acceleration after a new command is part of ``min_duration_s``: a robot that accelerates at
``a`` needs ``(1 - shortfall) * v / a`` seconds to leave the shortfall, keep the duration above it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from drivers.messages import VelocityCommand
from drivers.settings import check_settings
from estimation.state import EventKind, TerrainEvent, VehicleState

__all__ = ["TrackingConfig", "VelocityTracker", "tracking_ratio"]


@dataclass(frozen=True)
class TrackingConfig:
    """Settings of :class:`VelocityTracker`; a value outside its range raises
    ``drivers.settings.SettingError`` naming the field."""

    shortfall: float = field(default=0.5, metadata={
        "range": (0.05, 1.0), "doc": "the share of the commanded speed the robot must miss for a state to count"})
    min_duration_s: float = field(default=1.0, metadata={
        "range": (0.05, 60.0), "unit": "s", "doc": "a shortfall must last this long to fire an event"})
    min_command_mps: float = field(default=0.2, metadata={
        "range": (0.01, 50.0), "unit": "m/s", "doc": "a slower command is not a command to go"})
    max_command_age_s: float = field(default=0.5, metadata={
        "range": (0.01, 60.0), "unit": "s", "doc": "an older command is no command (the sender stopped)"})
    max_speed_std: float = field(default=0.5, metadata={
        "range": (0.01, 50.0), "unit": "m/s", "doc": "a vaguer speed estimate is not judged"})

    def __post_init__(self) -> None:
        check_settings(self)


def tracking_ratio(estimated_mps: float, commanded_mps: float) -> float:
    """The share of the command achieved, ``estimated / commanded`` (1: on command, 0: standing)."""
    return estimated_mps / commanded_mps


class VelocityTracker:
    """One ``TerrainEvent`` per spell of shortfall lasting ``min_duration_s`` (module docstring).

    Feed commands with :meth:`command` and states with :meth:`update` in time order; the event's
    ``t`` and ``state`` are the spell's first state, ``t_detected`` the state at which it fired.
    """

    def __init__(self, config: TrackingConfig | None = None) -> None:
        self.config = config if config is not None else TrackingConfig()
        self.reset()

    def reset(self) -> None:
        self._command: VelocityCommand | None = None
        self._spell: VehicleState | None = None
        self._lowest = math.inf
        self._fired = False
        self.last_ratio: float | None = None

    @property
    def in_spell(self) -> bool:
        return self._spell is not None

    def command(self, cmd: VelocityCommand) -> None:
        """The latest command (an older one than the current is ignored)."""
        if math.isfinite(cmd.t_host) and math.isfinite(cmd.linear_mps) and (
                self._command is None or cmd.t_host >= self._command.t_host):
            self._command = cmd

    def _active_command(self, state: VehicleState) -> float | None:
        c, cmd = self.config, self._command
        if cmd is None or state.t - cmd.t_host > c.max_command_age_s or cmd.linear_mps < c.min_command_mps:
            return None
        if not math.isfinite(state.speed) or state.speed_std > c.max_speed_std:
            return None
        return cmd.linear_mps

    def update(self, state: VehicleState) -> TerrainEvent | None:
        """Judge one state against the command; an event when a spell reaches ``min_duration_s``."""
        c = self.config
        commanded = self._active_command(state)
        if commanded is None:
            self._end()
            return None
        ratio = tracking_ratio(state.speed, commanded)
        self.last_ratio = ratio
        if ratio >= 1.0 - c.shortfall:
            self._end()
            return None
        if self._spell is None:
            self._spell, self._lowest, self._fired = state, math.inf, False
        self._lowest = min(self._lowest, ratio)
        held = state.t - self._spell.t
        if self._fired or held < c.min_duration_s - 1e-9:
            return None
        self._fired = True
        return TerrainEvent(t=self._spell.t, kind=EventKind.TRACKING, state=self._spell, t_detected=state.t,
                            detail=f"tracking: {max(self._lowest, 0.0):.2f} of {commanded:.2f} m/s commanded "
                                   f"for {held:.2f} s")

    def _end(self) -> None:
        self._spell, self._fired = None, False
