"""The simulated world's textures, layout and camera rendering."""

import numpy as np
import pytest

from hil_mocks.render import FrameRenderer, paint_ground
from hil_mocks.terrain import Terrain, TextureSet, extract_patches, load_textures, mosaic, traversable_mask
from hil_mocks.world import Obstacle, TerrainWorld, build_route_world
from perception.geometry import CameraModel


def flat_textures(size: int = 16) -> TextureSet:
    """One flat colour per kind: kind k has red = 20 * k + 10, so colours identify kinds."""
    stack = np.zeros((len(Terrain), size, size, 3), dtype=np.uint8)
    for k in Terrain:
        stack[k] = (20 * int(k) + 10, 100, 50)
    return TextureSet(stack, metres_per_texel=0.05)


@pytest.fixture(scope="module")
def camera() -> CameraModel:
    return CameraModel.from_params(160, 120, 100.0, translation=(0.3, 0.0, 1.0), rpy_deg=(0, 17, 0))


def test_patches_are_pure_crops_of_the_kind(shared_data, tmp_path):
    root = tmp_path / "ycor"
    root.mkdir()
    for name in ("iid000010", "iid001106", "iid001116"):  # frames with open sky
        (root / name).symlink_to(shared_data / "ycor" / "train" / name)
    patches = extract_patches(root, [Terrain.TREE, Terrain.SKY], size=32, count=4, max_clipped=1.0, seed=1)
    assert set(patches) == {Terrain.TREE, Terrain.SKY}
    assert patches[Terrain.TREE].shape == (4, 32, 32, 3)
    # sky is brighter and bluer than trees in any real frame
    assert patches[Terrain.SKY].mean() > patches[Terrain.TREE].mean() + 30
    with pytest.raises(ValueError, match="qualifying"):
        extract_patches(root, [Terrain.TREE], size=32, count=100_000)
    with pytest.raises(FileNotFoundError):
        extract_patches(tmp_path / "missing", size=32, count=1)


def test_texture_cache_is_reused(shared_data, tmp_path):
    root = tmp_path / "ycor"
    root.mkdir()
    for frame in sorted((shared_data / "ycor" / "train").glob("iid*"))[:20]:
        (root / frame.name).symlink_to(frame)
    first = load_textures(root, patch=16, count=4, cache_dir=tmp_path / "cache")
    assert first.stack.shape == (len(Terrain), 32, 32, 3)
    assert len(list((tmp_path / "cache").glob("textures-*.npy"))) == 1
    again = load_textures(root, patch=16, count=4, cache_dir=tmp_path / "cache")
    np.testing.assert_array_equal(first.stack, again.stack)


def test_mosaic_equalises_exposure():
    dark = np.full((4, 8, 8, 3), 40, dtype=np.uint8)
    dark[2:] = 200
    tiled = mosaic(dark)
    assert tiled.shape == (16, 16, 3)
    assert tiled.std() < 1.0  # every patch scaled to the median mean


def test_route_world_has_the_three_environments_and_returns():
    world, route = build_route_world(env_length_m=20.0, seed=3)
    assert [e.name for e in world.environments] == ["T1", "T2", "T3"]
    kinds = set(np.unique(world.kinds).tolist())
    assert {Terrain.PAVED, Terrain.LEAVES, Terrain.TALL_GRASS, Terrain.DIRT, Terrain.MUD} <= kinds
    assert route.waypoints[0, 0] < 10 and route.waypoints[-1, 0] < 10  # out and back
    assert route.waypoints[:, 0].max() > world.environments[2].x0
    # every waypoint lies on traversable ground or mud (the route crosses mud on purpose)
    under = world.kind_at(route.waypoints)
    assert np.all(traversable_mask(under) | (under == Terrain.MUD))
    assert any(ob.kind == Terrain.BUSH and world.obstacle_hit(np.array([ob.x, ob.y - 0.75]), 0.3)
               for ob in world.obstacles)


def test_rendered_ground_truth_matches_world_at_projected_points(camera):
    kinds = np.zeros((200, 200), dtype=np.uint8)
    kinds[:, 100:] = Terrain.DIRT
    kinds[50:60, :] = Terrain.MUD
    world = TerrainWorld(kinds, resolution_m=0.1)
    renderer = FrameRenderer(camera, world, flat_textures(), noise_std=0.0)
    pose = (5.0, 4.0, 0.3)
    frame = renderer.render(pose)
    rng = np.random.default_rng(0)
    base = np.c_[rng.uniform(2, 12, 300), rng.uniform(-4, 4, 300)]
    pixels, valid = camera.ground_to_pixels(base)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    world_xy = base @ np.array([[c, s], [-s, c]]) + pose[:2]
    expected = world.kind_at(world_xy)
    u, v = np.round(pixels[valid]).astype(int).T
    got = frame.truth[v, u]
    # away from kind borders the rendered class is exact
    assert np.mean(got == expected[valid]) > 0.97
    # and colour identifies the kind (flat textures, no noise, no shadow; bilinear blends at borders)
    assert np.mean(frame.image[v, u, 0] == (20 * expected[valid] + 10)) > 0.97
    assert np.all(frame.truth[0] == Terrain.SKY)  # the camera looks slightly down: sky on top


def test_obstacle_occludes_ground_and_is_labelled(camera):
    world = TerrainWorld(np.zeros((200, 200), dtype=np.uint8), 0.1,
                         obstacles=[Obstacle(10.0, 10.0, 0.5, 2.0, Terrain.BUSH)])
    renderer = FrameRenderer(camera, world, flat_textures(), noise_std=0.0)
    frame = renderer.render((5.0, 10.0, 0.0))
    pixels, valid = camera.project(np.array([[5.0, 0.0, 1.0]]))
    assert valid[0]
    u, v = np.round(pixels[0]).astype(int)
    assert frame.truth[v, u] == Terrain.BUSH
    away = renderer.render((5.0, 10.0, np.pi))  # looking away: no bush in view
    assert not np.any(away.truth == Terrain.BUSH)


def test_rendering_is_deterministic_and_lit(camera):
    world, _ = build_route_world(env_length_m=10.0)
    a = FrameRenderer(camera, world, flat_textures(), seed=5).render((4.0, 14.1, 0.0), light=0.8)
    b = FrameRenderer(camera, world, flat_textures(), seed=5).render((4.0, 14.1, 0.0), light=0.8)
    np.testing.assert_array_equal(a.image, b.image)
    # numpy scalars (what the vehicle simulator produces) render the same as plain floats
    c = FrameRenderer(camera, world, flat_textures(), seed=5).render(
        (np.float64(4.0), np.float64(14.1), np.float64(0.0)), light=0.8)
    np.testing.assert_array_equal(a.image, c.image)
    bright = FrameRenderer(camera, world, flat_textures(), seed=5).render((4.0, 14.1, 0.0), light=1.0)
    assert bright.image.mean() > a.image.mean() + 5


def test_paint_ground_rejects_fractional_texel_scale():
    world = TerrainWorld(np.zeros((4, 4), dtype=np.uint8), 0.1)
    with pytest.raises(ValueError, match="whole number"):
        paint_ground(world, TextureSet(np.zeros((8, 4, 4, 3), np.uint8), metres_per_texel=0.03))


def test_the_renderer_counts_the_arrays_it_holds(camera):
    world, _ = build_route_world(env_length_m=10.0)
    renderer = FrameRenderer(camera, world, flat_textures(), seed=5)
    colour_map = paint_ground(world, flat_textures())
    h, w = camera.height, camera.width
    noise = 4 * 2 * h * w * 3  # four noise frames, each as two uint8 parts
    # per pixel: ground x, y (float32), two masks, the background (RGB) and its truth, the copy mask
    per_pixel = (4 + 4 + 1 + 1 + 3 + 1 + 1) * h * w
    assert world.shadow is not None
    assert renderer.nbytes == colour_map.nbytes + noise + per_pixel + world.kinds.nbytes + world.shadow.nbytes
