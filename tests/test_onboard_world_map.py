"""The map that remembers (onboard.core.world_map): each frame's grid accumulated in the odometry
frame at the frame's pose, attached by the wiring, written when a session ends."""
from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.config.vehicle import Config, GridSection
from onboard.core.frames import FrameResult
from onboard.core.world_map import WorldMap, base_cell_centres
from perception.evidence_map import view_weights

GRID = GridSection(x_min_m=0.0, x_max_m=2.0, y_half_m=1.0, resolution_m=0.5, map_forgetting=0.5,
                   map_reference_m=4.0, map_half_extent_m=10.0, map_resolution_m=0.5)
CAMERA = np.array([0.0, 0.0, 1.0])


def frame(p: float, pose, frame_id: int = 0) -> FrameResult:
    grid = np.full(GRID.shape, p, np.float32)
    grid[0, 0] = np.nan  # a cell the camera does not see
    return FrameResult(frame_id, float(frame_id), np.zeros((1, 1, 3), np.uint8), np.zeros((1, 1), np.int32), {},
                       grid, pose=pose)


def logit(p: float) -> float:
    return math.log(p / (1 - p))


def test_a_cell_seen_again_accumulates_its_evidence_with_forgetting():
    world = WorldMap(GRID, CAMERA)
    (view,) = world.observe(None, [frame(0.9, (0.0, 0.0, 0.0), 0)])  # the first frame publishes a view
    world.observe(None, [frame(0.8, (0.0, 0.0, 0.0), 1)])
    m = world.map
    # the base cell centred at (1.25, 0.25) lies in world cell (22, 20) at the origin pose
    i, j = int((1.25 + 10.0) / 0.5), int((0.25 + 10.0) / 0.5)
    w = float(view_weights(np.array([math.hypot(1.25, 0.25)]), 1.0, 4.0)[0])
    assert w == 1.0 and m.views[i, j] == 2
    assert m.log_odds[i, j] == pytest.approx(0.5 * logit(0.9) + logit(0.8))
    assert world.frames == 2 and world.cells_seen() == GRID.shape[0] * GRID.shape[1] - 1  # the unseen cell not
    # moved 5 m ahead: new cells, and the cells left behind keep what they knew
    world.observe(None, [frame(0.1, (5.0, 0.0, 0.0), 2)])
    assert m.views[i, j] == 2 and m.log_odds[i, j] == pytest.approx(0.5 * logit(0.9) + logit(0.8))
    assert m.views[int((6.25 + 10.0) / 0.5), j] == 1 and m.probability()[int((6.25 + 10.0) / 0.5), j] < 0.5


def test_the_pose_places_the_grid_and_frames_without_one_are_skipped():
    world = WorldMap(GRID, CAMERA)
    world.observe(None, [frame(0.9, None)])
    assert world.frames == 0 and world.cells_seen() == 0
    world.observe(None, [frame(0.9, (0.0, 0.0, math.pi / 2))])  # facing world +y: ahead is +y
    seen = np.argwhere(world.map.views > 0)
    centres = world.map.cell_centres()[seen[:, 0], seen[:, 1]]
    assert (centres[:, 1] > 0).all() and np.abs(centres[:, 0]).max() < 1.0
    with pytest.raises(ValueError, match="grid"):
        world.observe(None, [dataclass_with_grid(np.zeros((3, 3), np.float32))])


def dataclass_with_grid(grid):
    import dataclasses

    return dataclasses.replace(frame(0.5, (0.0, 0.0, 0.0)), grid=grid)


def test_saved_map_reads_back_and_the_wiring_attaches_it(tmp_path, shared_data):
    from onboard.core.wiring import build_pipeline
    from onboard.simulation.drive import build_scene, direct_drive

    world = WorldMap(GRID, CAMERA)
    world.observe(None, [frame(0.9, (0.0, 0.0, 0.0))])
    written = world.save(tmp_path)
    assert [p.name for p in written] == ["world_map.npz", "world_map.png"]
    saved = np.load(written[0])
    np.testing.assert_array_equal(saved["p"], world.map.probability())
    assert float(saved["x_min"]) == -10.0 and float(saved["resolution_m"]) == 0.5
    assert not list(tmp_path.glob("*.partial*"))
    config = Config().replace(sim={"env_length_m": 12.0, "camera_fps": 2.0}, camera={"fps": 2.0})
    scene = build_scene(config, ycor_root=shared_data / "ycor" / "train")
    pipe = build_pipeline(config, scene.camera)
    (onboard_map,) = [o for o in pipe.observers if isinstance(o, WorldMap)]
    for msg in direct_drive(scene, config, t_start=8.0, t_end=11.0):
        pipe.feed(msg)
    assert onboard_map.frames >= 5 and onboard_map.cells_seen() > 1000
    off = build_pipeline(config.replace(grid={"map_forgetting": 0.0}), scene.camera)
    assert not any(isinstance(o, WorldMap) for o in off.observers)


def test_a_map_too_large_is_refused_naming_the_keys():
    with pytest.raises(ValueError, match="map_half_extent_m"):
        GridSection(map_half_extent_m=5000.0, map_resolution_m=0.1)
    GridSection(map_half_extent_m=5000.0, map_resolution_m=0.1, map_forgetting=0.0)  # no map: no limit


def test_base_cell_centres_are_the_grids():
    centres = base_cell_centres(GRID)
    assert centres.shape == (*GRID.shape, 2)
    assert tuple(centres[0, 0]) == (0.25, -0.75)


def test_a_view_around_the_vehicle_is_published_every_few_seconds():
    from onboard.core.world_map import PUBLISH_S, WorldMapView

    world = WorldMap(GRID, CAMERA)
    views = [v for k in range(12) for v in world.observe(None, [frame(0.9, (0.0, 0.0, 0.0), k)])]  # t = 0..11 s
    assert [v.t for v in views] == [0.0, PUBLISH_S, 2 * PUBLISH_S] and all(isinstance(v, WorldMapView) for v in views)
    view = world.view(11.0, 0.0, 0.0, half_m=3.0)  # clipped to the map, the same cells as the map's
    i0 = int(round((view.x_min - world.map.x_min) / world.map.resolution_m))
    j0 = int(round((view.y_min - world.map.y_min) / world.map.resolution_m))
    np.testing.assert_array_equal(view.p, world.map.probability()[i0:i0 + view.p.shape[0], j0:j0 + view.p.shape[1]])
    assert view.p.shape == (13, 13) and np.isfinite(view.p).sum() == world.cells_seen()
    edge = world.view(0.0, 9.9, 9.9, half_m=3.0)
    assert edge.p.shape == (7, 7)  # clipped at the map's far corner
