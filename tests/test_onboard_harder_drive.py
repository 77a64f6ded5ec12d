"""The harder drive's events (``sim.bumper_brushes_per_min``): spurious bumper closures reach the
pipeline as events, which label the clear ground ahead non-traversable, as a real robot's wrong
events do."""
from __future__ import annotations

from drivers.messages import BumperState
from onboard.config.vehicle import Config
from onboard.core.pipeline import Pipeline
from onboard.simulation.drive import build_scene, direct_drive


def _drive(rate: float) -> tuple[Pipeline, int]:
    cfg = Config().replace(sim={"bumper_brushes_per_min": rate, "env_length_m": 8.0})
    scene = build_scene(cfg)
    assert scene.brushes_per_min == rate
    pipe, presses, last = Pipeline(cfg, scene.camera), 0, 0
    for msg in direct_drive(scene, cfg, t_end=20.0):
        if isinstance(msg, BumperState):
            presses += int(bool(msg.mask) and not last)
            last = msg.mask
        pipe.feed(msg)
    return pipe, presses


def test_brushes_become_events_that_label_ground_non_traversable():
    plain, plain_presses = _drive(0.0)
    harder, presses = _drive(30.0)
    assert presses >= plain_presses + 4  # about 10 brushes in 20 s
    assert harder.stats.events >= plain.stats.events + 4  # each one confirmed as an event
    assert harder.stats.samples_non_traversable > plain.stats.samples_non_traversable
    # the footprint's samples are the same: only the events differ
    assert harder.stats.samples_traversable == plain.stats.samples_traversable
