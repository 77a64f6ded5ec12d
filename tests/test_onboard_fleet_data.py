"""Simulated fleet data: route orders, seeds that draw distinct drives, deterministic recordings."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hil_mocks.terrain import Terrain, candidate_windows, extract_patches
from hil_mocks.world import ENVIRONMENTS, build_route_world, route_order
from onboard.cli import main
from onboard.config.vehicle import Config
from onboard.fleet.drives import record_direct
from onboard.recording.source import read_inputs, read_metadata


def test_route_order_is_fixed_or_drawn_from_the_seed():
    assert route_order("T3, T1,T2") == ("T3", "T1", "T2")
    assert route_order("T2") == ("T2",)
    drawn = {route_order("shuffle", seed) for seed in range(12)}
    assert all(sorted(order) == sorted(ENVIRONMENTS) for order in drawn)
    assert len(drawn) >= 4  # seeds give different orders
    assert route_order("shuffle", 5) == route_order("shuffle", 5)
    for bad in ("T1,T1", "T4", "", "T1,,T2"):
        with pytest.raises(ValueError, match="route must be"):
            route_order(bad)


def test_config_names_the_field_of_a_bad_route():
    assert Config().replace(sim={"route": "shuffle"}).sim.route == "shuffle"
    with pytest.raises(ValueError, match="sim: route must be"):
        Config().replace(sim={"route": "T1,T5"})


@pytest.mark.parametrize("order", [("T3", "T1", "T2"), ("T2", "T3"), ("T1", "T2", "T3")])
def test_world_lays_the_environments_out_in_route_order(order):
    L = 10.0
    world, route = build_route_world(env_length_m=L, seed=3, order=order)
    assert [e.name for e in world.environments] == list(order)
    assert world.environments[0].x0 == 0.0 and world.environments[-1].x1 == pytest.approx(world.extent[0])
    # the outbound lane crosses them in that order
    out = route.waypoints[: len(route.waypoints) // 2]
    seen = list(dict.fromkeys(world.environment_at(x) for x in out[:, 0]))
    assert seen == list(order)
    kinds_on_lane = {e.name: set(np.unique(world.kind_at(out[(out[:, 0] >= e.x0) & (out[:, 0] < e.x1)])).tolist())
                     for e in world.environments}
    for name, kinds in kinds_on_lane.items():  # each environment keeps its ground whatever its place
        assert {"T1": Terrain.PAVED, "T2": Terrain.LEAVES, "T3": Terrain.DIRT}[name] in kinds
    if "T3" in order:
        t3 = next(e for e in world.environments if e.name == "T3")
        assert any(t3.x0 <= ob.x < t3.x1 and ob.kind == Terrain.BUSH for ob in world.obstacles)
        mud = np.argwhere(world.kinds == Terrain.MUD)[:, 1] * world.resolution_m
        assert mud.size and (mud >= t3.x0).all() and (mud < t3.x1).all()


def test_texture_seeds_draw_patches_from_other_frames(shared_data):
    # the default patch settings: their candidate windows are the ones the simulated world caches
    root = shared_data / "ycor" / "train"
    windows = candidate_windows(root)
    a, b, again = (extract_patches(root, count=4, seed=s) for s in (1, 2, 1))
    for kind in Terrain:
        assert not np.array_equal(a[kind], b[kind])
        assert np.array_equal(a[kind], again[kind])
    frames = windows[Terrain.DIRT][:, 0]
    assert len(np.unique(frames)) > 10  # the seeds draw from many frames


def _inputs(path):
    return [(type(m).__name__, m.t_host, getattr(m, "image", None)) for m in read_inputs(path)]


def test_recorded_drives_are_deterministic_per_seed_and_distinct_across_seeds(shared_data, tmp_path):
    cfg = Config().replace(sim={"env_length_m": 6.0, "max_duration_s": 2.0, "route": "shuffle"})
    first = record_direct(cfg.replace(sim={"seed": 4}), tmp_path / "a.mcap")
    record_direct(cfg.replace(sim={"seed": 4}), tmp_path / "b.mcap")
    record_direct(cfg.replace(sim={"seed": 6}), tmp_path / "c.mcap")
    assert first["frames"] == 8 and first["drive_s"] == pytest.approx(2.0)
    assert first["route"] == ",".join(route_order("shuffle", 4))
    a, b, c = _inputs(tmp_path / "a.mcap"), _inputs(tmp_path / "b.mcap"), _inputs(tmp_path / "c.mcap")
    assert [x[:2] for x in a] == [x[:2] for x in b]
    assert all(np.array_equal(x[2], y[2]) for x, y in zip(a, b) if x[2] is not None)
    frames_a = [x[2] for x in a if x[2] is not None]
    frames_c = [x[2] for x in c if x[2] is not None]
    assert not np.array_equal(frames_a[0], frames_c[0])
    meta = read_metadata(tmp_path / "a.mcap")
    assert meta["mode"] == "sim" and json.loads(meta["config"])["sim"]["seed"] == 4


def test_sim_direct_records_the_drive_and_replays_it(shared_data, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["sim", "--direct", "--seed", "2", "--route", "T2,T1", "--env-length", "6", "--duration", "3",
                 "--no-video", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 12 and (out / "drive.mcap").is_file() and (out / "model.safetensors").is_file()
    assert [env for _, env in summary["environment_changes"]][0] == "T2"
    cfg = json.loads(read_metadata(out / "drive.mcap")["config"])
    assert (cfg["sim"]["seed"], cfg["sim"]["route"]) == (2, "T2,T1")
    assert "route T2,T1, seed 2" in capsys.readouterr().err
