"""Calibration utilities on rendered checkerboards and synthetic logs with known answers.

Checkerboards are rendered here, independently of the code under test: every output pixel (2x
supersampled) is undistorted with a numpy fixed-point inverse of plumb-bob, cast as a ray through
explicit rotation matrices, intersected with the board plane, and looked up in a generated board
texture (``cv2.remap``), then averaged down and given Gaussian noise (sigma 2 grey levels).

Tolerances (stated in docs/calibration.md):
- intrinsics (320x240, 9 views): fx, fy within 0.3 %; cx, cy within 1 px; k1 within 0.01, k2 within
  0.03; RMS below 0.2 px; the fitted model maps rays to within 1.5 px of the true one everywhere.
- extrinsics (640x480, board on the ground 1.9 m ahead): height within 5 mm, x/y within 1 cm,
  roll/pitch/yaw within 0.2 deg; the homography within 0.5 px of the true one over the ground.
- wheel radius: within 1e-4 m from a measured distance, 0.2 % from GNSS.
- IMU: gyro bias within 5e-4 rad/s, roll/pitch within 0.05 deg, accel bias within 0.01 m/s^2.
"""
from __future__ import annotations

import math
import subprocess
import sys

import cv2
import numpy as np
import pytest
import yaml

from calibration import default_camera_info, default_extrinsics
from calibration.__main__ import main
from calibration.extrinsics import BoardPlacement, calibrate_extrinsics
from calibration.files import (
    CameraInfo,
    Extrinsics,
    load_camera_info,
    load_extrinsics,
    load_imu_calibration,
    load_wheel_calibration,
    save_camera_info,
    save_extrinsics,
)
from calibration.imu_bias import imu_bias
from calibration.intrinsics import Checkerboard, calibrate_intrinsics
from calibration.wheel_radius import wheel_radius
from perception.geometry import CameraModel

# ---- rendering (independent of the code under test) -------------------------------------------


def board_texture(board: Checkerboard, px: int) -> np.ndarray:
    """(cols+1) x (rows+1) squares inside a one-square white border; inner corner (i, j) sits at
    texture position ((i + 2) px, (j + 2) px) in pixel-edge units."""
    img = np.full(((board.rows + 3) * px, (board.cols + 3) * px), 255, np.uint8)
    for j in range(board.rows + 1):
        for i in range(board.cols + 1):
            if (i + j) % 2 == 0:
                img[(j + 1) * px:(j + 2) * px, (i + 1) * px:(i + 2) * px] = 0
    return img


def ideal_rays(K, D, size, ss=2, iters=12):
    """(H*ss, W*ss, 3) undistorted camera rays through supersampled pixel centres."""
    w, h = size
    v, u = np.mgrid[0:h * ss, 0:w * ss].astype(np.float64)
    u, v = (u + 0.5) / ss - 0.5, (v + 0.5) / ss - 0.5
    xd, yd = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    k1, k2, p1, p2, k3 = D
    x, y = xd.copy(), yd.copy()
    for _ in range(iters):
        r2 = x * x + y * y
        rad = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
        x, y = (xd - 2 * p1 * x * y - p2 * (r2 + 2 * x * x)) / rad, (yd - p1 * (r2 + 2 * y * y) - 2 * p2 * x * y) / rad
    return np.stack([x, y, np.ones_like(x)], -1)


def render_board(board, rays, size, board_xy_of_ray, px=24, noise=2.0, seed=0):
    """Render: ``board_xy_of_ray(rays) -> (bx, by, hit)`` in board metres (corner 0 at origin)."""
    w, h = size
    bx, by, hit = board_xy_of_ray(rays)
    s = board.square_m
    mapx = ((bx / s + 2) * px - 0.5).astype(np.float32)
    mapy = ((by / s + 2) * px - 0.5).astype(np.float32)
    mapx[~hit] = -1e6
    img = cv2.remap(board_texture(board, px), mapx, mapy, cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=140)
    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA).astype(np.float64)
    img += np.random.default_rng(seed).normal(0, noise, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def rot_xyz(rx, ry, rz):
    """Rz @ Ry @ Rx (degrees), written out."""
    a, b, c = np.radians([rx, ry, rz])
    Rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    Ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    Rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


OPTICAL_IN_BODY = np.column_stack([[0, -1, 0], [0, 0, -1], [1, 0, 0]])

# ---- intrinsics ---------------------------------------------------------------------------------

INTR_BOARD = Checkerboard(8, 5, 0.03)
INTR_K = np.array([[260.0, 0, 161.3], [0, 262.0, 118.7], [0, 0, 1]])
INTR_D = np.array([-0.12, 0.03, 0.0, 0.0, 0.0])
INTR_SIZE = (320, 240)
VIEWS = [
    (0, 0, 0, 0, 0),
    (30, 0, 0, 0, 0.02),
    (-30, 0, 0, 0, -0.02),
    (0, 30, 0, 0.03, 0),
    (0, -30, 0, -0.03, 0),
    (20, 20, 20, 0.06, 0.04),
    (-20, 25, -15, -0.06, 0.04),
    (25, -20, 10, 0.06, -0.04),
    (-20, -20, 30, -0.06, -0.04),
]


@pytest.fixture(scope="module")
def views():
    rays = ideal_rays(INTR_K, INTR_D, INTR_SIZE)
    centre = np.array([(INTR_BOARD.cols - 1) / 2, (INTR_BOARD.rows - 1) / 2, 0]) * INTR_BOARD.square_m
    out = []
    for k, (rx, ry, rz, dx, dy) in enumerate(VIEWS):
        R = rot_xyz(rx, ry, rz)
        t = np.array([dx, dy, 0.36]) - R @ centre

        def board_xy(r, R=R, t=t):
            b = r @ np.linalg.inv(np.column_stack([R[:, 0], R[:, 1], t])).T
            return b[..., 0] / b[..., 2], b[..., 1] / b[..., 2], b[..., 2] > 0

        out.append((f"view{k:02d}.png", render_board(INTR_BOARD, rays, INTR_SIZE, board_xy, seed=k)))
    return out


def _write_images(folder, images):
    folder.mkdir()
    for name, img in images:
        cv2.imwrite(str(folder / name), img)
    return folder


def test_intrinsics_are_recovered_from_rendered_boards(views):
    result = calibrate_intrinsics(views, INTR_BOARD)
    K, D = result.camera_info.K, result.camera_info.D
    assert len(result.images_used) == len(VIEWS) and not result.images_rejected
    np.testing.assert_allclose([K[0, 0], K[1, 1]], [INTR_K[0, 0], INTR_K[1, 1]], rtol=0.003)
    np.testing.assert_allclose([K[0, 2], K[1, 2]], [INTR_K[0, 2], INTR_K[1, 2]], atol=1.0)
    assert abs(D[0] - INTR_D[0]) < 0.01 and abs(D[1] - INTR_D[1]) < 0.03 and D[4] == 0.0
    assert result.rms_px < 0.2
    # the fitted model maps the true camera's rays to the same pixels across the image
    grid = np.mgrid[0:320:16, 0:240:16].reshape(2, -1).T.astype(np.float64)
    rays = cv2.undistortPoints(grid.reshape(-1, 1, 2), INTR_K, INTR_D).reshape(-1, 2)
    back, _ = cv2.projectPoints(np.c_[rays, np.ones(len(rays))], np.zeros(3), np.zeros(3), K, D)
    assert np.linalg.norm(back.reshape(-1, 2) - grid, axis=1).max() < 1.5


def test_intrinsics_cli_writes_a_camera_info_that_loads(views, tmp_path, capsys):
    folder = _write_images(tmp_path / "imgs", views)
    out = tmp_path / "camera_info.yaml"
    rc = main(["intrinsics", "--images", str(folder), "--pattern", "8x5", "--square", "0.03",
               "--output", str(out), "--camera-name", "front"])
    assert rc == 0
    assert "reprojection RMS" in capsys.readouterr().out
    info = load_camera_info(out)
    assert (info.width, info.height, info.camera_name) == (320, 240, "front")
    np.testing.assert_allclose(info.K[0, 0], 260.0, rtol=0.003)
    raw = yaml.safe_load(out.read_text())  # the ROS layout, field by field
    assert raw["distortion_model"] == "plumb_bob" and raw["camera_matrix"]["rows"] == 3
    assert len(raw["projection_matrix"]["data"]) == 12


def test_no_corners_found_is_an_error_and_writes_nothing(tmp_path, capsys):
    rng = np.random.default_rng(0)
    blanks = [(f"blank{k}.png", rng.integers(90, 110, (240, 320), dtype=np.uint8)) for k in range(5)]
    folder = _write_images(tmp_path / "imgs", blanks)
    out = tmp_path / "camera_info.yaml"
    rc = main(["intrinsics", "--images", str(folder), "--pattern", "8x5", "--square", "0.03", "--output", str(out)])
    assert rc == 2
    assert "no 8x5 checkerboard corners found in any of the 5 images" in capsys.readouterr().err
    assert not out.exists()


def test_too_few_images_is_an_error_and_leaves_the_old_file(views, tmp_path, capsys):
    blank = np.full((240, 320), 100, np.uint8)
    folder = _write_images(tmp_path / "imgs", views[:3] + [("zz_blank.png", blank)])
    out = tmp_path / "camera_info.yaml"
    out.write_text("previous calibration\n")
    rc = main(["intrinsics", "--images", str(folder), "--pattern", "8x5", "--square", "0.03", "--output", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "too few images with the board: 3 found, 5 needed" in err and "zz_blank.png" in err
    assert out.read_text() == "previous calibration\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["camera_info.yaml", "imgs"]  # no temp file left


def test_empty_folder_and_wrong_pattern_are_errors(tmp_path):
    (tmp_path / "empty").mkdir()
    assert main(["intrinsics", "--images", str(tmp_path / "empty"), "--pattern", "8x5", "--square", "0.03",
                 "--output", str(tmp_path / "o.yaml")]) == 2
    with pytest.raises(ValueError, match="COLSxROWS"):
        Checkerboard.parse("8by5", 0.03)


# ---- extrinsics ---------------------------------------------------------------------------------

EXT_BOARD = Checkerboard(7, 4, 0.12)
EXT_SIZE = (640, 480)
EXT_K = np.array([[400.0, 0, 319.5], [0, 400.0, 239.5], [0, 0, 1]])
EXT_D = np.array([-0.05, 0.01, 0.0, 0.0, 0.0])
TRUE_XYZ = np.array([0.3, 0.02, 1.0])
TRUE_RPY = (0.8, 17.0, -1.5)


@pytest.fixture(scope="module")
def ground_rays():
    """(H*2, W*2, 3) rays in base through every supersampled pixel of the true camera."""
    rays = ideal_rays(EXT_K, EXT_D, EXT_SIZE)
    R_base_optical = rot_xyz(*TRUE_RPY) @ OPTICAL_IN_BODY
    return rays @ R_base_optical.T


def render_ground_board(rays_base, placement: BoardPlacement, seed=0):
    def board_xy(r):
        lam = (placement.z - TRUE_XYZ[2]) / np.where(r[..., 2] < 0, r[..., 2], -1e-9)
        gx, gy = TRUE_XYZ[0] + lam * r[..., 0] - placement.x, TRUE_XYZ[1] + lam * r[..., 1] - placement.y
        c, s = math.cos(math.radians(placement.yaw_deg)), math.sin(math.radians(placement.yaw_deg))
        bx = c * gx + s * gy + (EXT_BOARD.cols - 1) / 2 * EXT_BOARD.square_m
        by = -s * gx + c * gy + (EXT_BOARD.rows - 1) / 2 * EXT_BOARD.square_m
        return bx, by, r[..., 2] < 0
    return render_board(EXT_BOARD, rays_base, EXT_SIZE, board_xy, px=32, seed=seed)


def _true_ground_pixels(ground_xy):
    R_cam_base = (rot_xyz(*TRUE_RPY) @ OPTICAL_IN_BODY).T
    cam = (np.c_[ground_xy, np.zeros(len(ground_xy))] - TRUE_XYZ) @ R_cam_base.T
    return (cam @ EXT_K.T)[:, :2] / cam[:, 2:3]


@pytest.mark.parametrize("yaw", [90.0, 270.0, 4.0])  # the same line both ways round, and along x
def test_extrinsics_recover_height_pitch_roll_and_homography(ground_rays, yaw):
    placement = BoardPlacement(1.9, 0.1, yaw)
    image = render_ground_board(ground_rays, placement)
    info = CameraInfo(640, 480, EXT_K, EXT_D)
    result = calibrate_extrinsics(image, info, EXT_BOARD, placement)
    assert abs(result.height_m - 1.0) < 0.005
    np.testing.assert_allclose(result.extrinsics.translation[:2], TRUE_XYZ[:2], atol=0.01)
    np.testing.assert_allclose([result.roll_deg, result.pitch_deg, result.yaw_deg], TRUE_RPY, atol=0.2)
    assert result.rms_px < 0.3
    ground = np.array([[1.5, -0.6], [2.5, 0.8], [4.0, 0.0], [6.0, -1.5], [1.3, 0.3]])
    h = np.c_[ground, np.ones(len(ground))] @ result.homography.T
    np.testing.assert_allclose(h[:, :2] / h[:, 2:], _true_ground_pixels(ground), atol=0.5)


def test_extrinsics_cli_file_feeds_the_camera_model(ground_rays, tmp_path, capsys):
    placement = BoardPlacement(1.9, 0.1, 90.0)
    cv2.imwrite(str(tmp_path / "ground.png"), render_ground_board(ground_rays, placement))
    save_camera_info(tmp_path / "cam.yaml", CameraInfo(640, 480, EXT_K, EXT_D))
    out = tmp_path / "extrinsics.yaml"
    rc = main(["extrinsics", "--camera-info", str(tmp_path / "cam.yaml"), "--image", str(tmp_path / "ground.png"),
               "--pattern", "7x4", "--square", "0.12", "--board-center", "1.9,0.1", "--board-yaw", "90",
               "--output", str(out)])
    assert rc == 0 and "camera height" in capsys.readouterr().out
    raw = yaml.safe_load(out.read_text())
    assert abs(raw["derived"]["camera_height_m"] - 1.0) < 0.005
    cam = CameraModel.from_files(tmp_path / "cam.yaml", out)
    ground = np.array([[2.0, 0.0], [3.0, -0.5]])
    h = np.c_[ground, np.ones(2)] @ cam.homography.T
    np.testing.assert_allclose(h[:, :2] / h[:, 2:], _true_ground_pixels(ground), atol=0.5)


def test_extrinsics_bad_inputs(ground_rays, tmp_path):
    info = CameraInfo(640, 480, EXT_K, EXT_D)
    with pytest.raises(ValueError, match="square"):
        calibrate_extrinsics(np.zeros((480, 640), np.uint8), info, Checkerboard(5, 5, 0.1), BoardPlacement(2, 0))
    with pytest.raises(ValueError, match="no 7x4 checkerboard corners"):
        calibrate_extrinsics(np.full((480, 640), 90, np.uint8), info, EXT_BOARD, BoardPlacement(2, 0))
    with pytest.raises(ValueError, match="does not match"):
        calibrate_extrinsics(np.zeros((240, 320), np.uint8), info, EXT_BOARD, BoardPlacement(2, 0))
    cv2.imwrite(str(tmp_path / "blank.png"), np.full((480, 640), 90, np.uint8))
    save_camera_info(tmp_path / "cam.yaml", info)
    out = tmp_path / "extrinsics.yaml"
    assert main(["extrinsics", "--camera-info", str(tmp_path / "cam.yaml"), "--image", str(tmp_path / "blank.png"),
                 "--pattern", "7x4", "--square", "0.12", "--board-center", "1.9,0.1", "--output", str(out)]) == 2
    assert not out.exists()


# ---- wheel radius -----------------------------------------------------------------------------

RADII = np.array([0.1502, 0.1499, 0.1497, 0.1503])
TPR = 1024


def tick_log(distance=25.0, radii=RADII, modulus=4096, rate_hz=50.0, speed=1.0, seed=0):
    n = int(distance / speed * rate_hz) + 1
    s = np.linspace(0.0, distance, n)
    offsets = np.random.default_rng(seed).integers(0, modulus, 4)
    ticks = np.floor(s[:, None] / (2 * math.pi * radii) * TPR).astype(np.int64) + offsets
    return np.arange(n) / rate_hz, ticks % modulus


def _write_ticks(path, t, ticks, header="t,front_left,front_right,rear_left,rear_right"):
    rows = [header] + [",".join([f"{tt:.3f}", *map(str, row)]) for tt, row in zip(t, ticks)]
    path.write_text("\n".join(rows) + "\n")


def test_wheel_radius_from_a_measured_distance_through_counter_wraps():
    t, ticks = tick_log()
    result = wheel_radius(ticks, 25.0, TPR, modulus=4096)
    np.testing.assert_allclose(result.calibration.wheel_radii_m, RADII, atol=1e-4)
    assert abs(result.calibration.radius_m - RADII.mean()) < 1e-4
    assert result.spread < 0.01 and "mean radius" in result.report()


def test_a_counter_that_wraps_below_the_modulus_given_is_named_with_the_fix():
    _, ticks = tick_log()  # wraps at 4096
    with pytest.raises(ValueError, match="wheels disagree") as refused:
        wheel_radius(ticks, 25.0, TPR)  # the default modulus, 65536
    assert "the counters never reach 4096" in str(refused.value) and "--modulus 4096" in str(refused.value)
    _, curved = tick_log(radii=RADII * np.array([0.95, 1.0, 0.95, 1.0]))
    with pytest.raises(ValueError, match="wheels disagree") as curve:
        wheel_radius(curved, 25.0, TPR, modulus=4096)  # the modulus is right, the drive curved: no hint
    assert "--modulus" not in str(curve.value)


def test_wheel_radius_from_gnss_distance(tmp_path):
    t, ticks = tick_log(distance=40.0)
    _write_ticks(tmp_path / "ticks.csv", t, ticks, header="t,fl,fr,rl,rr")
    # a straight line heading 30 deg east of north, fixes at 1 Hz (mean-earth sphere)
    lat0, lon0, r_earth = 47.0, 8.0, 6371008.8
    tg = np.arange(-1.0, t[-1] + 2.0, 1.0)
    dist = np.clip(tg, 0.0, t[-1]) * 1.0
    north, east = dist * math.cos(math.radians(30)), dist * math.sin(math.radians(30))
    lat = lat0 + np.degrees(north / r_earth)
    lon = lon0 + np.degrees(east / (r_earth * math.cos(math.radians(lat0))))
    (tmp_path / "gnss.csv").write_text(
        "t,lat,lon\n" + "".join(f"{a:.2f},{b:.10f},{c:.10f}\n" for a, b, c in zip(tg, lat, lon))
    )
    out = tmp_path / "wheel.yaml"
    rc = main(["wheel-radius", "--ticks", str(tmp_path / "ticks.csv"), "--gnss", str(tmp_path / "gnss.csv"),
               "--ticks-per-rev", str(TPR), "--modulus", "4096", "--output", str(out)])
    assert rc == 0
    calib = load_wheel_calibration(out)
    assert calib.method == "gnss" and abs(calib.distance_m - 40.0) < 0.05
    assert abs(calib.radius_m - RADII.mean()) / RADII.mean() < 0.002


def test_wheel_radius_refuses_a_curve_a_dead_wheel_and_a_bad_log(tmp_path, capsys):
    _, curved = tick_log(radii=RADII * np.array([0.95, 1.0, 0.95, 1.0]))  # left wheels travelled further
    with pytest.raises(ValueError, match="wheels disagree"):
        wheel_radius(curved, 25.0, TPR, modulus=4096)
    t, ticks = tick_log()
    ticks[:, 2] = ticks[0, 2]  # rear_left encoder silent
    with pytest.raises(ValueError, match="rear_left"):
        wheel_radius(ticks, 25.0, TPR, modulus=4096)
    without = wheel_radius(ticks, 25.0, TPR, modulus=4096, wheels=["fl", "fr", "rr"]).calibration
    assert math.isnan(without.wheel_radii_m[2]) and abs(without.radius_m - RADII[[0, 1, 3]].mean()) < 1e-4
    (tmp_path / "ticks.csv").write_text("t,front_left,front_right,rear_left\n0,1,2,3\n1,2,3,4\n")
    out = tmp_path / "wheel.yaml"
    rc = main(["wheel-radius", "--ticks", str(tmp_path / "ticks.csv"), "--distance", "10", "--ticks-per-rev", "1024",
               "--output", str(out)])
    assert rc == 2 and "missing column(s) rear_right" in capsys.readouterr().err and not out.exists()


# ---- IMU bias ---------------------------------------------------------------------------------

G = 9.80665
GYRO_BIAS = np.array([0.004, -0.007, 0.0021])


def imu_log(roll_deg=1.5, pitch_deg=-2.0, accel_bias=(0.0, 0.0, 0.0), seconds=10.0, rate=100.0, seed=0):
    rng = np.random.default_rng(seed)
    n = int(seconds * rate)
    r, p = math.radians(roll_deg), math.radians(pitch_deg)
    f = G * np.array([-math.sin(p), math.sin(r) * math.cos(p), math.cos(r) * math.cos(p)])
    accel = f + np.asarray(accel_bias) + rng.normal(0, 0.02, (n, 3))
    gyro = GYRO_BIAS + rng.normal(0, 0.003, (n, 3))
    return np.arange(n) / rate, accel, gyro


def _write_imu(path, t, accel, gyro):
    path.write_text("t,ax,ay,az,gx,gy,gz\n" + "".join(
        ",".join(f"{v:.6f}" for v in (tt, *a, *g)) + "\n" for tt, a, g in zip(t, accel, gyro)))


def test_imu_gyro_bias_and_gravity_alignment_are_recovered():
    scale_error = 0.06  # along gravity: indistinguishable from nothing but a scale/bias error
    r, p = math.radians(1.5), math.radians(-2.0)
    up = np.array([-math.sin(p), math.sin(r) * math.cos(p), math.cos(r) * math.cos(p)])
    calib = imu_bias(*imu_log(accel_bias=scale_error * up))
    np.testing.assert_allclose(calib.gyro_bias, GYRO_BIAS, atol=5e-4)
    assert abs(calib.roll_deg - 1.5) < 0.05 and abs(calib.pitch_deg + 2.0) < 0.05
    np.testing.assert_allclose(calib.accel_bias, scale_error * up, atol=0.01)


def test_imu_level_mode_recovers_a_full_accel_bias_and_frd_axes_agree(tmp_path):
    bias = np.array([0.05, -0.03, 0.08])
    t, accel, gyro = imu_log(roll_deg=0.0, pitch_deg=0.0, accel_bias=bias)
    calib = imu_bias(t, accel, gyro, level=True)
    np.testing.assert_allclose(calib.accel_bias, bias, atol=0.01)
    assert calib.roll_deg == 0.0 and calib.pitch_deg == 0.0
    frd = np.array([1.0, -1.0, -1.0])
    _write_imu(tmp_path / "imu.csv", t, accel * frd, gyro * frd)  # the same log from a forward-right-down IMU
    out = tmp_path / "imu.yaml"
    assert main(["imu-bias", "--log", str(tmp_path / "imu.csv"), "--axes", "frd", "--level", "--output", str(out)]) == 0
    loaded = load_imu_calibration(out)
    np.testing.assert_allclose(loaded.gyro_bias, calib.gyro_bias, atol=1e-6)
    np.testing.assert_allclose(loaded.accel_bias, calib.accel_bias, atol=1e-5)


@pytest.mark.parametrize("motion, match", [
    ("turn", "gyro z std"),
    ("drive_off", "accel x"),
    ("slow_turn", "plausible bias"),
    ("units_g", "not gravity"),
])
def test_a_moving_stationary_log_is_refused(motion, match, tmp_path, capsys):
    t, accel, gyro = imu_log()
    if motion == "turn":  # a 0.3 rad/s turn for 2 s in the middle
        gyro[(t > 4) & (t < 6), 2] += 0.3
    elif motion == "drive_off":  # pulls away gently (0.3 m/s^2) for the last 3 s
        accel[t > 7, 0] += 0.3
    elif motion == "slow_turn":  # a steady 0.08 rad/s turn: smooth, but no gyro has that bias
        gyro[:, 2] += 0.08
    else:
        accel = accel / G
    with pytest.raises(ValueError, match=match):
        imu_bias(t, accel, gyro)
    _write_imu(tmp_path / "imu.csv", t, accel, gyro)
    out = tmp_path / "imu.yaml"
    assert main(["imu-bias", "--log", str(tmp_path / "imu.csv"), "--output", str(out)]) == 2
    assert "error:" in capsys.readouterr().err and not out.exists()


def test_imu_log_too_short_is_refused():
    with pytest.raises(ValueError, match="too short"):
        imu_bias(*imu_log(seconds=2.0))


# ---- files ------------------------------------------------------------------------------------

def test_default_sim_calibration_loads():
    info = load_camera_info(default_camera_info())
    extr = load_extrinsics(default_extrinsics())
    assert (info.width, info.height) == (640, 480) and info.K[0, 0] == info.K[1, 1] == 400.0
    assert extr.height_m == 1.0 and abs(extr.rpy_deg[1] - 17.0) < 1e-9


def _camera_yaml():
    return yaml.safe_load(default_camera_info().read_text())


@pytest.mark.parametrize("edit, field", [
    (lambda d: d.pop("camera_matrix"), "camera_matrix: missing field"),
    (lambda d: d["camera_matrix"]["data"].pop(), "camera_matrix.data: expected 9 numbers"),
    (lambda d: d.update(image_width="640"), "image_width: expected an integer"),
    (lambda d: d.update(distortion_model="fisheye"), "distortion_model: only 'plumb_bob'"),
    (lambda d: d["distortion_coefficients"].update(data=[0.1, 0.0]), "distortion_coefficients: plumb_bob needs 5"),
    (lambda d: d["camera_matrix"]["data"].__setitem__(2, 900.0), "principal point"),
    (lambda d: d.pop("projection_matrix"), "projection_matrix: missing field"),
])
def test_camera_info_errors_name_the_field(tmp_path, edit, field):
    data = _camera_yaml()
    edit(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError, match=field):
        load_camera_info(path)


@pytest.mark.parametrize("edit, field", [
    (lambda d: d["translation"].pop("z"), "translation.z: missing field"),
    (lambda d: d.pop("rotation_rpy_deg"), "rotation_rpy_deg: missing field"),
    (lambda d: d.update(parent_frame="odom"), "parent_frame"),
    (lambda d: d.update(rotation_quaternion={"x": 0, "y": 0, "z": 0, "w": 1}), "disagrees"),
    (lambda d: d.update(format="something/2"), "format"),
])
def test_extrinsics_errors_name_the_field(tmp_path, edit, field):
    data = yaml.safe_load(default_extrinsics().read_text())
    edit(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError, match=field):
        load_extrinsics(path)


def test_extrinsics_round_trip_and_quaternion_only(tmp_path):
    extr = Extrinsics.from_rpy([0.3, -0.1, 1.2], 1.0, 18.0, -3.0)
    save_extrinsics(tmp_path / "e.yaml", extr, derived={"note": "informational"})
    back = load_extrinsics(tmp_path / "e.yaml")
    np.testing.assert_allclose(back.rpy_deg, [1.0, 18.0, -3.0], atol=1e-9)
    data = yaml.safe_load((tmp_path / "e.yaml").read_text())
    data.pop("rotation_rpy_deg")
    (tmp_path / "q.yaml").write_text(yaml.safe_dump(data))
    np.testing.assert_allclose(load_extrinsics(tmp_path / "q.yaml").rpy_deg, [1.0, 18.0, -3.0], atol=1e-6)


def test_cli_runs_as_a_module():
    proc = subprocess.run([sys.executable, "-m", "calibration", "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0
    for command in ("intrinsics", "extrinsics", "wheel-radius", "imu-bias"):
        assert command in proc.stdout
