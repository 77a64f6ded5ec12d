"""GNSS fixes in the direct drive (``direct_drive(gnss_hz=...)``) and the estimator anchored by
them (``estimator.world_frame = "enu"``): its positions are the world's, shifted by where the
first fix was taken."""
from __future__ import annotations

import math

import numpy as np

from drivers.messages import GnssFix
from estimation.estimator import lla_to_local
from hil_mocks.sim_sensors import SensorModel
from onboard.config.vehicle import Config
from onboard.core.pipeline import Pipeline
from onboard.simulation.drive import build_scene, direct_drive


def test_the_direct_drive_sends_fixes_only_when_asked():
    cfg = Config()
    scene = build_scene(cfg)
    assert not any(isinstance(m, GnssFix) for m in direct_drive(scene, cfg, t_end=2.0))
    fixes = [m for m in direct_drive(scene, cfg, t_end=2.0, gnss_hz=5.0) if isinstance(m, GnssFix)]
    assert len(fixes) == 10 and all(f.valid and f.fix_quality == 1 for f in fixes)
    assert np.allclose(np.diff([f.t_host for f in fixes]), 0.2)


def test_an_enu_estimator_places_the_vehicle_where_the_world_has_it():
    cfg = Config().replace(estimator={"world_frame": "enu"})
    scene = build_scene(cfg)
    pipe = Pipeline(cfg, scene.camera)
    truth: list = []
    errors = []
    for msg in direct_drive(scene, cfg, t_end=30.0, gnss_hz=5.0, stop=lambda t: truth.append(t) or False):
        pipe.feed(msg)
        if isinstance(msg, GnssFix) and msg.t_host > 15.0:
            origin = pipe.estimator.gnss_origin
            east, north = lla_to_local(*SensorModel().lat_lon(0.0, 0.0), *origin)
            s = pipe.last_state
            errors.append(math.hypot(s.x - east - truth[-1].x, s.y - north - truth[-1].y))
    assert pipe.estimator.gnss_origin is not None and errors
    assert np.median(errors) < 1.5  # the fixes' noise is 0.5 m a coordinate
