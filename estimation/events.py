"""Non-traversable terrain events from proprioception: bumper presses, wheel slip and velocity
tracking (``estimation.velocity_tracking``: told to go, did not).

``EventDetector.feed(message, states)`` takes each message together with the states the estimator
returned for it (``states = estimator.feed(message)``) and returns the ``TerrainEvent``s it caused.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from drivers.messages import BumperState, VelocityCommand, WheelSpeeds
from drivers.settings import check_settings
from estimation.slip import SlipConfig, SlipDetector
from estimation.state import EventKind, TerrainEvent, VehicleState
from estimation.velocity_tracking import TrackingConfig, VelocityTracker


@dataclass(frozen=True)
class BumperEventConfig:
    """Debounce of the bumper switch; bad values raise ``ValueError`` naming the field."""

    debounce_s: float = field(default=0.05, metadata={
        "range": (0.0, 5.0), "unit": "s", "doc": "a press must hold this long (0: fire on the first pressed reading)"})
    release_s: float = field(default=0.1, metadata={
        "range": (0.0, 10.0), "unit": "s", "doc": "the switch must stay open this long before a new press can fire"})

    def __post_init__(self) -> None:
        check_settings(self)


class BumperDetector:
    """One ``TerrainEvent`` per debounced press, carrying the pose at the press.

    A press starts at the first pressed reading (after a fired press, only once the switch has
    been open for ``release_s``: contact chatter is one press); it is confirmed once a reading (or
    ``tick``) at least ``debounce_s`` later finds it still pressed. A press that opens before that
    is a bounce and gives nothing. The event's ``t`` and ``state`` are the press's first reading,
    ``t_detected`` the confirmation.
    """

    def __init__(self, config: BumperEventConfig | None = None) -> None:
        self.config = config if config is not None else BumperEventConfig()
        self.reset()

    def reset(self) -> None:
        self._press_t: float | None = None
        self._press_state: VehicleState | None = None
        self._press_mask = 0
        self._armed = True  # a new press may fire (False after a fired press, until re-armed)
        self._open_since: float | None = None  # when the switch opened after a fired press
        self._last_t: float | None = None

    def update(self, msg: BumperState, state: VehicleState | None) -> TerrainEvent | None:
        """Take one bumper reading and the current estimate; return an event when a press confirms."""
        t = float(msg.t_host)
        if self._last_t is not None and t < self._last_t:
            return None  # out of order: ignore
        self._last_t = t
        if not msg.pressed:
            self._press_t, self._press_state = None, None  # a bounce, or the end of a press
            if not self._armed and self._open_since is None:
                self._open_since = t
            return None
        if not self._armed:
            if self._open_since is None or t - self._open_since < self.config.release_s:
                self._open_since = None  # closed again too soon: still the same contact
                return None
            self._armed, self._open_since = True, None
        if self._press_t is None:
            self._press_t, self._press_state, self._press_mask = t, state, 0
        self._press_mask |= msg.mask
        return self.tick(t)

    def tick(self, t: float) -> TerrainEvent | None:
        """Let time pass (any message's time); confirm a press that has held ``debounce_s``."""
        if self._press_t is None or not self._armed or t - self._press_t < self.config.debounce_s - 1e-9:
            return None
        if self._press_state is None:
            return None  # no pose yet: an event without a place cannot label anything
        self._armed = False
        press_t = self._press_t
        self._press_t = None
        return TerrainEvent(t=press_t, kind=EventKind.BUMPER, state=self._press_state,
                            detail=f"bumper mask 0x{self._press_mask:x}", t_detected=t)


class EventDetector:
    """Slip, bumper and tracking events from the message stream plus the estimator's states."""

    def __init__(self, slip: SlipConfig | None = None, bumper: BumperEventConfig | None = None,
                 tracking: TrackingConfig | None = None) -> None:
        self.slip = SlipDetector(slip)
        self.bumper = BumperDetector(bumper)
        self.tracking = VelocityTracker(tracking)
        self.state: VehicleState | None = None
        self.events: list[TerrainEvent] = []

    def feed(self, message: object, states: Sequence[VehicleState] = ()) -> list[TerrainEvent]:
        """Process one message (after the estimator has produced ``states`` for it)."""
        if states:
            self.state = states[-1]
        out: list[TerrainEvent] = []
        if isinstance(message, VelocityCommand):
            self.tracking.command(message)
        for s in states:
            ev = self.tracking.update(s)
            if ev is not None:
                out.append(ev)
        if isinstance(message, WheelSpeeds):
            ev = self.slip.update(message, self.state)
            if ev is not None:
                out.append(ev)
        if isinstance(message, BumperState):
            ev = self.bumper.update(message, self.state)
        else:
            t = getattr(message, "t_host", None)
            ev = self.bumper.tick(float(t)) if t is not None else None
        if ev is not None:
            out.append(ev)
        self.events.extend(out)
        return out
