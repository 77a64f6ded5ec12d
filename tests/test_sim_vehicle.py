"""The simulated vehicle's motion, wheel slip and bumper."""
import numpy as np
import pytest

from hil_mocks.terrain import Terrain
from hil_mocks.vehicle import VehicleSimulator
from hil_mocks.world import build_route_world


@pytest.fixture(scope="module")
def drive():
    world, route = build_route_world(env_length_m=15.0, speed_mps=2.0)
    sim = VehicleSimulator(world, route)
    truth = []
    while not sim.done and sim.t < 300:
        truth.append(sim.step(0.02))
    return world, route, sim, truth


def test_route_is_driven_out_and_back(drive):
    world, route, sim, truth = drive
    assert sim.done
    assert np.hypot(truth[-1].x - route.waypoints[-1, 0], truth[-1].y - route.waypoints[-1, 1]) < 2.0
    envs = [t.environment for t in truth]
    order = [e for i, e in enumerate(envs) if i == 0 or e != envs[i - 1]]
    assert order == ["T1", "T2", "T3", "T2", "T1"]


def test_wheel_speeds_follow_eq21_slip(drive):
    _, _, _, truth = drive
    moving = [t for t in truth if t.speed > 0.5]
    slipping = [t for t in moving if t.terrain == Terrain.MUD]
    assert slipping, "the route crosses mud"
    for t in slipping + moving[:50]:
        mean_wheel = np.mean(t.wheel_mps)
        assert 1 - t.speed / mean_wheel == pytest.approx(t.slip, abs=1e-9)
    assert all(t.slip == 0 for t in moving if t.terrain in (Terrain.PAVED, Terrain.DIRT))


def test_bumper_closes_at_the_bush_and_the_vehicle_stops(drive):
    world, _, _, truth = drive
    pressed = [i for i, t in enumerate(truth) if t.bumper]
    assert pressed
    first = truth[pressed[0]]
    assert first.environment == "T3"
    # within a second of the press, the vehicle has come to (nearly) a stop
    later = truth[pressed[0] + int(0.9 / 0.02)]
    assert later.speed < 0.3 * first.speed + 0.05


def test_step_rejects_bad_dt(drive):
    world, route, _, _ = drive
    with pytest.raises(ValueError, match="dt"):
        VehicleSimulator(world, route).step(0.0)


def _closures(truth) -> list[tuple[float, float]]:
    """(start, end) of each stretch of the bumper closed."""
    out, start = [], None
    for a, b in zip(truth, truth[1:]):
        if b.bumper and not a.bumper:
            start = b.t
        if a.bumper and not b.bumper and start is not None:
            out.append((start, b.t))
    return out


def test_brushes_close_the_bumper_at_random_without_stopping_the_vehicle(drive):
    from hil_mocks.vehicle import BRUSH_S

    world, route, _, plain = drive
    sim = VehicleSimulator(world, route, brushes_per_min=20.0, seed=3)
    truth = [sim.step(0.02) for _ in range(len(plain))]
    brushed = {round(t.t, 6) for t in truth if t.bumper} - {round(t.t, 6) for t in plain if t.bumper}
    assert brushed, "the bumper closed where the plain drive's did not"
    assert [(t.x, t.y, t.speed) for t in truth] == [(t.x, t.y, t.speed) for t in plain]  # no stop, same path
    minutes = truth[-1].t / 60
    assert 0.4 * 20 * minutes < sim.brushes < 1.8 * 20 * minutes  # a Poisson count about the rate
    lengths = [b - a for a, b in _closures(truth) if not any(p.bumper for p in plain if a <= p.t <= b)]
    assert lengths and all(abs(n - BRUSH_S) < 0.05 for n in lengths)


def test_brushes_are_drawn_from_the_seed(drive):
    world, route, _, plain = drive

    def closed(seed: int) -> list[bool]:
        sim = VehicleSimulator(world, route, brushes_per_min=10.0, seed=seed)
        return [sim.step(0.02).bumper for _ in range(3000)]

    assert closed(1) == closed(1) and closed(1) != closed(2)
    with pytest.raises(ValueError, match="brushes_per_min"):
        VehicleSimulator(world, route, brushes_per_min=-1.0)
