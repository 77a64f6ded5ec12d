"""CameraModel against an independent numpy pinhole + plumb-bob model and per-pixel ray casting."""
from __future__ import annotations

import math

import numpy as np
import pytest
from matplotlib.path import Path as MplPath
from scipy.ndimage import binary_dilation, binary_erosion

from calibration import default_camera_info, default_extrinsics
from perception.geometry import CameraModel, base_to_world, world_to_base

W, H, F = 640, 480, 400.0
CAM_XYZ = (0.3, 0.05, 1.0)
RPY = (1.5, 17.0, -2.0)  # a little roll and yaw so that no symmetry hides a sign error
DIST = (-0.08, 0.012, 0.0008, -0.0005, 0.0)


# ---- independent reference: explicit matrices and the plumb-bob formula --------------------

def _rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def reference_camera(rpy_deg=RPY, xyz=CAM_XYZ):
    """(R_base_optical, camera centre): body = Rz Ry Rx; optical axes are body (-y, -z, x)."""
    r, p, y = np.radians(rpy_deg)
    R_body = _rot_z(y) @ _rot_y(p) @ _rot_x(r)
    optical_in_body = np.column_stack([[0, -1, 0], [0, 0, -1], [1, 0, 0]])
    return R_body @ optical_in_body, np.asarray(xyz, float)


def reference_project(points, dist=DIST, rpy_deg=RPY, xyz=CAM_XYZ):
    R, C = reference_camera(rpy_deg, xyz)
    cam = (np.asarray(points, float) - C) @ R  # = R^T (p - C)
    x, y = cam[:, 0] / cam[:, 2], cam[:, 1] / cam[:, 2]
    k1, k2, p1, p2, k3 = dist
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.c_[F * xd + (W - 1) / 2, F * yd + (H - 1) / 2], cam[:, 2]


def reference_pixel_ground(rpy_deg=RPY, xyz=CAM_XYZ):
    """Ground point (base xy) under every pixel centre of an undistorted camera, and a mask of
    pixels whose ray goes down to the ground."""
    R, C = reference_camera(rpy_deg, xyz)
    v, u = np.mgrid[0:H, 0:W].astype(float)
    rays = np.stack([(u - (W - 1) / 2) / F, (v - (H - 1) / 2) / F, np.ones_like(u)], -1) @ R.T
    down = rays[..., 2] < -1e-9
    lam = np.where(down, -C[2] / np.where(down, rays[..., 2], -1.0), 0.0)
    return C[:2] + lam[..., None] * rays[..., :2], down


@pytest.fixture(scope="module")
def camera():
    return CameraModel.from_params(W, H, F, dist=DIST, translation=CAM_XYZ, rpy_deg=RPY)


@pytest.fixture(scope="module")
def pinhole():
    return CameraModel.from_params(W, H, F, translation=CAM_XYZ, rpy_deg=RPY)


def _grid(x0, x1, y0, y1, step):
    xs, ys = np.meshgrid(np.arange(x0, x1, step), np.arange(y0, y1, step))
    return np.c_[xs.ravel(), ys.ravel()]


# ---- projection -------------------------------------------------------------------------------

def test_project_matches_reference_pinhole_and_distortion(camera):
    ground = _grid(1.0, 8.0, -3.0, 3.0, 0.25)
    points = np.c_[ground, np.zeros(len(ground))]
    pixels, valid = camera.project(points)
    ref, depth = reference_project(points)
    inside = (depth > 0) & (ref[:, 0] > 0) & (ref[:, 0] < W - 1) & (ref[:, 1] > 0) & (ref[:, 1] < H - 1)
    assert inside.sum() > 100
    np.testing.assert_allclose(pixels[inside], ref[inside], atol=1e-6)
    assert np.array_equal(valid[inside], np.ones(inside.sum(), bool))


def test_points_behind_the_camera_or_outside_the_image_are_invalid(camera):
    behind = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.3, 0.05, 0.0], [0.35, 0.05, 1.2]])
    _, valid = camera.project(behind)
    assert not valid.any()
    far_left = np.array([[2.0, 6.0, 0.0], [2.0, -6.0, 0.0], [200.0, 0.0, 80.0]])
    pixels, valid = camera.project(far_left)
    assert not valid.any()
    ahead = np.array([[3.0, 0.0, 0.0]])
    pixels, valid = camera.project(ahead)
    assert valid.all() and 0 < pixels[0, 0] < W and 0 < pixels[0, 1] < H


def test_homography_is_k_r1_r2_t_and_inverts(pinhole):
    ground = _grid(1.5, 6.0, -1.5, 1.5, 0.5)
    h = np.c_[ground, np.ones(len(ground))] @ pinhole.homography.T
    via_h = h[:, :2] / h[:, 2:]
    ref, _ = reference_project(np.c_[ground, np.zeros(len(ground))], dist=(0, 0, 0, 0, 0))
    np.testing.assert_allclose(via_h, ref, atol=1e-6)
    back = np.c_[via_h, np.ones(len(via_h))] @ pinhole.homography_inv.T
    np.testing.assert_allclose(back[:, :2] / back[:, 2:], ground, atol=1e-9)


def test_pixels_to_ground_round_trips_through_distortion(camera):
    ground = _grid(1.5, 7.0, -1.0, 1.0, 0.3)
    pixels, valid = camera.ground_to_pixels(ground)
    assert valid.all()
    back, ok = camera.pixels_to_ground(pixels)
    assert ok.all()
    np.testing.assert_allclose(back, ground, atol=1e-5)


def test_pixels_above_the_horizon_do_not_hit_the_ground(pinhole):
    _, down = reference_pixel_ground()
    sky = np.argwhere(~down)[:: 97][:, ::-1].astype(float)  # (u, v) of pixels looking up
    ground = np.argwhere(down)[:: 997][:, ::-1].astype(float)
    assert len(sky) and len(ground)
    _, ok_sky = pinhole.pixels_to_ground(sky)
    _, ok_ground = pinhole.pixels_to_ground(ground)
    assert not ok_sky.any() and ok_ground.all()


def test_default_sim_camera_looks_down_17_degrees_from_one_metre():
    cam = CameraModel.from_files(default_camera_info(), default_extrinsics())
    assert (cam.width, cam.height) == (640, 480)
    np.testing.assert_allclose(cam.position, [0.3, 0.0, 1.0])
    centre, ok = cam.pixels_to_ground(np.array([[319.5, 239.5]]))
    assert ok.all()
    np.testing.assert_allclose(centre[0], [0.3 + 1.0 / math.tan(math.radians(17.0)), 0.0], atol=1e-9)


# ---- polygons -----------------------------------------------------------------------------------

def _reference_mask(polygon_base):
    ground, down = reference_pixel_ground()
    inside = MplPath(polygon_base).contains_points(ground.reshape(-1, 2)).reshape(H, W)
    return inside & down


def _within_pixels(mask, ref, px):
    k = np.ones((3, 3), bool)
    return (not (mask.astype(bool) & ~binary_dilation(ref, k, iterations=px)).any()
            and not (binary_erosion(ref, k, iterations=px) & ~mask.astype(bool)).any())


def test_polygon_mask_matches_ray_casting_to_a_pixel(pinhole):
    poly = np.array([[1.6, -0.8], [4.0, -0.5], [5.0, 0.9], [2.0, 0.6]])
    mask = pinhole.ground_mask([poly])
    ref = _reference_mask(poly)
    assert ref.sum() > 5000
    assert _within_pixels(mask, ref, 1)
    assert abs(int(mask.sum()) - int(ref.sum())) < 0.03 * ref.sum()


def test_polygon_straddling_the_camera_keeps_only_the_visible_part(pinhole):
    poly = np.array([[-3.0, -0.4], [3.0, -0.4], [3.0, 0.4], [-3.0, 0.4]])  # reaches behind the camera
    mask = pinhole.ground_mask([poly])
    ref = _reference_mask(poly)
    assert ref.sum() > 1000 and _within_pixels(mask, ref, 1)


def test_polygon_behind_the_camera_marks_nothing_even_where_naive_projection_lands_inside(pinhole):
    poly = np.array([[-20.0, -1.0], [-5.0, -1.0], [-5.0, 1.0], [-20.0, 1.0]])
    naive, depth = reference_project(np.c_[poly, np.zeros(4)], dist=(0, 0, 0, 0, 0))
    assert (depth < 0).all()
    naive_in_image = (naive[:, 0] >= 0) & (naive[:, 0] < W) & (naive[:, 1] >= 0) & (naive[:, 1] < H)
    assert naive_in_image.all()  # the trap: dividing by a negative depth lands in the image
    assert pinhole.ground_mask([poly]).sum() == 0


def test_distorted_polygon_edges_follow_the_distortion(camera):
    poly = np.array([[1.4, -1.2], [6.0, -1.2], [6.0, 1.2], [1.4, 1.2]])
    mask = camera.ground_mask([poly]).astype(bool)
    inner = _grid(1.45, 5.95, -1.15, 1.15, 0.02)
    outer = np.vstack([_grid(1.0, 7.0, 1.3, 2.0, 0.02), _grid(1.0, 7.0, -2.0, -1.3, 0.02),
                       _grid(6.1, 7.0, -1.2, 1.2, 0.02)])
    k = np.ones((3, 3), bool)
    for pts, want, img in ((inner, True, binary_dilation(mask, k, iterations=2)),
                           (outer, False, binary_erosion(mask, k, iterations=2))):
        px, depth = reference_project(np.c_[pts, np.zeros(len(pts))])
        vis = (depth > 0) & (px[:, 0] >= 0) & (px[:, 0] <= W - 1) & (px[:, 1] >= 0) & (px[:, 1] <= H - 1)
        assert vis.sum() > 500
        ij = np.round(px[vis]).astype(int)
        assert np.all(img[ij[:, 1], ij[:, 0]] == want)


def test_world_base_transforms_invert():
    pose = (3.0, -2.0, 2.5)
    pts = np.array([[1.0, 0.0], [0.0, 1.0], [-0.5, 0.7]])
    world = base_to_world(pts, pose)
    np.testing.assert_allclose(world[0], [3.0 + math.cos(2.5), -2.0 + math.sin(2.5)])
    np.testing.assert_allclose(world_to_base(world, pose), pts, atol=1e-12)


def test_points_where_distortion_folds_back_are_invalid():
    # k1 = -0.25: r_d = r (1 - r^2/4) rises to r = 1.15 and falls back to 0 at r = 2, so a ray at
    # x/z = 2 would be drawn on the principal point by the polynomial
    cam = CameraModel.from_params(400, 300, 400.0, dist=(-0.25, 0, 0, 0, 0), translation=(0, 0, 1.0), rpy_deg=(0, 0, 0))
    trap = np.array([[1.0, -2.0, 1.0]])  # base: 1 m ahead, 2 m right, at camera height
    pixels, valid = cam.project(trap)
    assert np.allclose(pixels, [[199.5, 149.5]], atol=1e-6)  # the polynomial puts it mid-image
    assert not valid.any()
    _, valid_ahead = cam.project(np.array([[4.0, -0.5, 1.0]]))
    assert valid_ahead.all()


# ---- horizon ------------------------------------------------------------------------------------

def test_elevation_is_the_ray_angle_above_the_base_plane(camera):
    R, _ = reference_camera()
    pixels = np.argwhere(np.ones((H, W), bool))[:: 331][:, ::-1].astype(float)  # (u, v)
    normalised = camera.undistort(pixels)
    rays = np.c_[normalised, np.ones(len(pixels))] @ R.T
    expected = np.degrees(np.arctan2(rays[:, 2], np.hypot(rays[:, 0], rays[:, 1])))
    np.testing.assert_allclose(camera.elevation_deg(pixels), expected, atol=1e-9)


def test_above_horizon_mask_holds_the_rays_that_never_meet_flat_ground(pinhole):
    _, down = reference_pixel_ground()
    level = pinhole.above_horizon_mask(0.0)
    np.testing.assert_array_equal(level, ~down)
    margin = pinhole.above_horizon_mask(5.0)
    assert margin.sum() < level.sum() and not (margin & ~level).any()


def test_sim_camera_horizon_is_row_117_and_the_margin_line_bends_down_at_the_sides():
    cam = CameraModel.from_files(default_camera_info(), default_extrinsics())  # no roll, pitch 17
    level = cam.above_horizon_mask(0.0)
    horizon = 239.5 - 400.0 * math.tan(math.radians(17.0))  # 117.2: the horizon is a straight row
    assert level[: math.floor(horizon) + 1].all() and not level[math.floor(horizon) + 1 :].any()
    margin = cam.above_horizon_mask(5.0)
    centre = 239.5 - 400.0 * math.tan(math.radians(22.0))  # 77.9 on the centre column
    column = margin[:, 319]
    assert column[: math.floor(centre) + 1].all() and not column[math.floor(centre) + 1 :].any()
    # off-centre rays run sideways, so rising 5 degrees takes a higher pixel at the image sides
    assert margin[:, 0].sum() < column.sum() and not (margin & ~level).any()
