"""Wheel slip ratio (INBC paper eq. 21) and the 1-second rule that turns slip into a terrain event.

    s = 1 - v / (r * omega) = 1 - v / wheel_mps

``v`` is the ground speed of the wheel's contact point from the estimator (the body speed, plus
``side * yaw_rate * track_width / 2`` when ``track_width`` is set; per side, the two-side
rule of :mod:`estimation.differential_slip`), ``wheel_mps`` the wheel's
surface speed. A spinning wheel (driving slip) has ``s -> 1``; a rolling one ``s ~ 0``. Braking slip
(``s < 0``, unbounded as the wheel locks) is not an event here: the paper's rule is about wheels
that spin on ground that will not carry the robot.

Guards (the ratio is ``None``): a wheel nearly still (``|wheel_mps| < min_wheel_speed``, where the
ratio is numerically meaningless), reversing (wheel or vehicle speed negative), a bad estimate
(speed 1-sigma above ``max_speed_std``, or a state older than ``max_state_age_s``), non-finite input.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from drivers.messages import WheelSpeeds
from drivers.settings import check_settings
from estimation.differential_slip import side_slip_ratios, side_speeds
from estimation.slip_ratio import slip_ratio
from estimation.state import EventKind, TerrainEvent, VehicleState

WHEEL_NAMES = ("fl", "fr", "rl", "rr")
WHEEL_SIDE = (-1.0, 1.0, -1.0, 1.0)
SIDE_NAMES = ("left", "right")


@dataclass(frozen=True)
class SlipConfig:
    """Settings of ``SlipDetector``; bad values raise ``ValueError`` naming the field."""

    threshold: float = field(default=0.2, metadata={
        "range": (0.01, 0.99), "doc": "slip ratio above which a wheel (or side) counts as slipping"})
    min_duration_s: float = field(default=1.0, metadata={
        "range": (0.01, 60.0), "unit": "s", "doc": "the paper's rule: slipping for at least this long"})
    min_wheel_speed: float = field(default=0.3, metadata={
        "range": (0.01, 50.0), "unit": "m/s", "doc": "below it the ratio is not computed"})
    max_speed_std: float = field(default=0.5, metadata={
        "range": (0.01, 50.0), "unit": "m/s", "doc": "a vaguer speed estimate gives no ratio"})
    max_state_age_s: float = field(default=0.2, metadata={
        "range": (0.001, 10.0), "unit": "s", "doc": "an older state (vs. the wheel reading) gives no ratio"})
    max_gap_s: float = field(default=0.25, metadata={
        "range": (0.001, 10.0), "unit": "s", "doc": "a longer gap between wheel readings ends a spell"})
    track_width: float = field(default=0.0, metadata={
        "range": (0.0, 5.0), "unit": "m", "doc": "> 0 corrects each wheel's ground speed for the yaw rate"})
    per: str = field(default="wheel", metadata={
        "choices": ("wheel", "side"), "doc": "ratio per wheel, or per side (mean of its wheels; two-side robots)"})
    skid_factor: float = field(default=1.0, metadata={
        "range": (0.5, 5.0),
        "doc": "per side: effective track / track (1 differential drive, > 1 skid-steer, tracked)"})

    def __post_init__(self) -> None:
        check_settings(self)


class SlipDetector:
    """Fires one ``TerrainEvent`` per slip spell that lasts at least ``min_duration_s``.

    A spell starts at the first wheel reading whose largest (guarded) ratio exceeds ``threshold``
    and ends at the first reading where none does, where no ratio can be computed, or after a gap
    of more than ``max_gap_s``. The event's ``t`` and ``state`` are the spell's start (where the
    robot was when it began to slip), ``t_detected`` the reading at which the rule fired.
    """

    def __init__(self, config: SlipConfig | None = None) -> None:
        self.config = config if config is not None else SlipConfig()
        self.reset()

    def reset(self) -> None:
        self._spell_t: float | None = None
        self._spell_state: VehicleState | None = None
        self._spell_peak = 0.0
        self._spell_names: set[str] = set()
        self._fired = False
        self._last_t: float | None = None
        self.last_ratios: tuple[float | None, ...] = ()

    @property
    def in_spell(self) -> bool:
        return self._spell_t is not None

    def ratios(self, wheels: WheelSpeeds, state: VehicleState | None) -> tuple[float | None, ...]:
        """Guarded slip ratios per wheel (fl, fr, rl, rr) or per side (left, right)."""
        c = self.config
        n = 4 if c.per == "wheel" else 2
        if state is None or not math.isfinite(state.speed) or state.speed_std > c.max_speed_std \
                or abs(wheels.t_host - state.t) > c.max_state_age_s:
            return (None,) * n
        w = wheels.wheel_mps
        half = 0.5 * c.track_width * state.yaw_rate
        if c.per == "wheel":
            return tuple(slip_ratio(state.speed + WHEEL_SIDE[i] * half, w[i], min_wheel_speed=c.min_wheel_speed)
                         for i in range(4))
        return side_slip_ratios(*side_speeds(wheels), state.speed, state.yaw_rate, c.track_width,
                                skid_factor=c.skid_factor, min_wheel_speed=c.min_wheel_speed)

    def update(self, wheels: WheelSpeeds, state: VehicleState | None) -> TerrainEvent | None:
        """Take one wheel reading and the current estimate; return an event when the rule fires."""
        c = self.config
        t = float(wheels.t_host)
        if self._last_t is not None and t <= self._last_t:
            return None  # duplicate or out of order: the spell clock only moves forward
        if self._last_t is not None and t - self._last_t > c.max_gap_s:
            self._end_spell()
        self._last_t = t
        ratios = self.ratios(wheels, state)
        self.last_ratios = ratios
        names = WHEEL_NAMES if c.per == "wheel" else SIDE_NAMES
        over = [(r, names[i]) for i, r in enumerate(ratios) if r is not None and r > c.threshold]
        if not over:
            self._end_spell()
            return None
        if self._spell_t is None:
            self._spell_t, self._spell_state, self._fired = t, state, False
            self._spell_peak, self._spell_names = 0.0, set()
        self._spell_peak = max(self._spell_peak, max(r for r, _ in over))
        self._spell_names.update(n for _, n in over)
        if not self._fired and t - self._spell_t >= c.min_duration_s - 1e-9:
            self._fired = True
            assert self._spell_state is not None
            detail = (f"slip {','.join(n for n in names if n in self._spell_names)} "
                      f"peak ratio {self._spell_peak:.2f} > {c.threshold:.2f} for {t - self._spell_t:.2f} s")
            return TerrainEvent(t=self._spell_t, kind=EventKind.SLIP, state=self._spell_state,
                                detail=detail, t_detected=t)
        return None

    def _end_spell(self) -> None:
        self._spell_t = None
        self._spell_state = None
        self._fired = False
