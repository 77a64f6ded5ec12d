"""Calibration files written by ``python -m calibration`` are read by onboard and change what runs:
the IMU bias and tilt in the estimator, the wheel radius in the wheel decoder, and camera frames
of another size through the documented rescaling rule."""
from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from calibration import default_camera_info
from calibration.__main__ import main as calibrate
from calibration.files import CameraInfo, load_camera_info, scale_camera_info
from drivers.messages import ImuSample
from estimation.estimator import SpeedPoseEstimator
from onboard.config.vehicle import Config, ConfigError, load_config
from onboard.core.camera_setup import camera_model, frame_size_of

G = 9.80665
GYRO_BIAS = np.array([0.004, -0.007, 0.0021])


def stationary_imu(roll_deg=1.5, pitch_deg=-2.0, seconds=10.0, rate=100.0, seed=0):
    rng = np.random.default_rng(seed)
    n = int(seconds * rate)
    r, p = math.radians(roll_deg), math.radians(pitch_deg)
    f = G * np.array([-math.sin(p), math.sin(r) * math.cos(p), math.cos(r) * math.cos(p)])
    return np.arange(n) / rate, f + rng.normal(0, 0.02, (n, 3)), GYRO_BIAS + rng.normal(0, 0.003, (n, 3))


def write_imu_csv(path: Path, t, accel, gyro) -> None:
    path.write_text("t,ax,ay,az,gx,gy,gz\n" + "".join(
        ",".join(f"{v:.6f}" for v in (tt, *a, *g)) + "\n" for tt, a, g in zip(t, accel, gyro)))


def config_file(tmp_path: Path, text: str) -> Config:
    path = tmp_path / "vehicle.toml"
    path.write_text(text)
    return load_config(path)


def final_state(config, t, accel, gyro):
    est = SpeedPoseEstimator(config.replace(initial_speed=0.0, wheel_updates=False))
    msgs = [ImuSample(t_host=float(tt), accel=tuple(map(float, a)), gyro=tuple(map(float, g)))
            for tt, a, g in zip(t, accel, gyro)]
    return est.fit_stream(msgs)[-1]


def test_an_imu_bias_file_from_the_cli_levels_and_debiases_the_estimator(tmp_path, capsys):
    t, accel, gyro = stationary_imu()
    write_imu_csv(tmp_path / "imu.csv", t, accel, gyro)
    assert calibrate(["imu-bias", "--log", str(tmp_path / "imu.csv"), "--output", str(tmp_path / "imu.yaml")]) == 0
    cfg = config_file(tmp_path, '[calibration]\nimu_bias = "imu.yaml"\n')
    plain = Config()
    assert cfg.estimator != plain.estimator
    rot = np.asarray(cfg.estimator.imu_to_base)
    # the mounting rotation levels the IMU: the mean specific force is straight up in base
    np.testing.assert_allclose(rot @ accel.mean(0), [0.0, 0.0, G], atol=0.01)
    assert cfg.estimator.initial_gyro_bias == pytest.approx((rot @ GYRO_BIAS)[2], abs=3e-4)
    # standing still for 10 s on the IMU alone: the calibrated filter stays put, the plain one
    # integrates the tilt's share of gravity (-2 deg of pitch: 0.34 m/s^2) and the gyro bias
    calibrated = final_state(cfg.estimator, t, accel, gyro)
    uncorrected = final_state(plain.estimator, t, accel, gyro)
    assert abs(calibrated.speed) < 0.1 < 1.0 < abs(uncorrected.speed)
    assert abs(calibrated.yaw) < 0.3 * abs(uncorrected.yaw)
    # the recorded configuration names the file, not its applied numbers: it loads to the same
    from onboard.config.vehicle import config_from_dict, to_dict

    assert config_from_dict(to_dict(cfg)) == cfg


def test_a_wheel_radius_file_from_the_cli_sets_the_decoders_radius(tmp_path, capsys):
    radii = np.array([0.1602, 0.1599, 0.1597, 0.1603])
    n = 1251
    s = np.linspace(0.0, 25.0, n)
    ticks = np.floor(s[:, None] / (2 * math.pi * radii) * 1024).astype(np.int64) % 65536
    rows = ["t,front_left,front_right,rear_left,rear_right"] + [
        ",".join([f"{i / 50:.3f}", *map(str, row)]) for i, row in enumerate(ticks)]
    (tmp_path / "ticks.csv").write_text("\n".join(rows) + "\n")
    assert calibrate(["wheel-radius", "--ticks", str(tmp_path / "ticks.csv"), "--distance", "25.0",
                      "--ticks-per-rev", "1024", "--output", str(tmp_path / "wheel.yaml")]) == 0
    cfg = config_file(tmp_path, '[calibration]\nwheel_radius = "wheel.yaml"\n')
    assert cfg.wheels.wheel_radius_m == pytest.approx(radii.mean(), abs=2e-4)
    assert Config().wheels.wheel_radius_m == Config().vehicle.wheel_radius_m == 0.15
    with pytest.raises(
        ConfigError, match=r"calibration.wheel_radius: .*ticks_per_rev = 1024 but vehicle.ticks_per_rev = 2048"
    ):
        config_file(tmp_path, '[vehicle]\nticks_per_rev = 2048\n[calibration]\nwheel_radius = "wheel.yaml"\n')


def test_a_broken_calibration_file_is_one_line_naming_the_key(tmp_path):
    (tmp_path / "imu.yaml").write_text("format: inbc-imu-bias/1\ngyro_bias_radps: [0, 0]\n")
    with pytest.raises(ConfigError) as err:
        config_file(tmp_path, '[calibration]\nimu_bias = "imu.yaml"\n')
    assert "calibration.imu_bias" in str(err.value) and "\n" not in str(err.value)


# -- camera of any size --------------------------------------------------------------------------


def test_same_aspect_frames_scale_the_intrinsics_by_the_documented_rule():
    info = load_camera_info(default_camera_info())  # 640x480, fx = fy = 400, c = (319.5, 239.5)
    big = scale_camera_info(info, 1280, 960)
    assert (big.width, big.height) == (1280, 960)
    np.testing.assert_allclose(big.K, [[800, 0, 639.5], [0, 800, 479.5], [0, 0, 1]])
    np.testing.assert_array_equal(big.D, info.D)
    assert scale_camera_info(info, 640, 480) is info
    # a ground point lands on the same spot of the scene: pixel' = (pixel + 0.5) s - 0.5
    from calibration import default_extrinsics
    from calibration.files import load_extrinsics
    from perception.geometry import CameraModel

    ext = load_extrinsics(default_extrinsics())
    ground = np.array([[3.0, 0.4], [5.0, -1.0], [2.0, 0.0]])
    small_px, ok_small = CameraModel(info, ext).ground_to_pixels(ground)
    big_px, ok_big = CameraModel(big, ext).ground_to_pixels(ground)
    assert ok_small.all() and ok_big.all()
    np.testing.assert_allclose(big_px, (small_px + 0.5) * 2.0 - 0.5, atol=1e-9)
    half = scale_camera_info(CameraInfo(1920, 1080, [[1000, 0, 959.5], [0, 1000, 539.5], [0, 0, 1]]), 1280, 720)
    np.testing.assert_allclose(half.K[:2, :], [[2000 / 3, 0, 639.5], [0, 2000 / 3, 359.5]])


def test_another_aspect_ratio_is_refused_with_the_fix():
    info = load_camera_info(default_camera_info())
    with pytest.raises(ValueError) as err:
        scale_camera_info(info, 1024, 544)
    msg = str(err.value)
    assert "\n" not in msg and "1024x544" in msg and "640x480" in msg
    assert "python -m calibration intrinsics" in msg and "calibration.camera_info" in msg


def _image_folder(folder: Path, width: int, height: int) -> Path:
    folder.mkdir()
    for i in range(2):
        cv2.imwrite(str(folder / f"{i:04d}.png"), np.full((height, width, 3), 90 + i, np.uint8))
    return folder


def test_an_image_folder_camera_of_any_size(tmp_path):
    big = _image_folder(tmp_path / "big", 1280, 960)
    cfg = Config().replace(camera={"source": str(big)})
    assert frame_size_of(cfg.camera.source) == (1280, 960)
    camera = camera_model(cfg, frame_size_of(cfg.camera.source))
    assert (camera.width, camera.height) == (1280, 960) and camera.K[0, 0] == 800.0
    wide = _image_folder(tmp_path / "wide", 1024, 544)
    with pytest.raises(ConfigError, match=r"^calibration.camera_info: .*1024x544.*python -m calibration intrinsics"):
        camera_model(cfg, frame_size_of(str(wide)))
    assert frame_size_of("0") is None  # a device: its size is known once open


def test_a_frame_of_another_size_is_refused_by_the_pipeline_with_the_fix():
    from drivers.messages import CameraFrame
    from onboard.core.pipeline import Pipeline

    cfg = Config()
    pipe = Pipeline(cfg, camera_model(cfg))
    with pytest.raises(
        ValueError, match=r"got \(544, 1024, 3\); fix: calibrate at 1024x544 with python -m calibration"
    ):
        pipe.check_image(CameraFrame(t_host=0.0, image=np.zeros((544, 1024, 3), np.uint8), frame_id=3))
    with pytest.raises(
        ValueError, match=r"aspect ratio is the calibration's: start with the intrinsics scaled to 1280x960"
    ):
        pipe.check_image(CameraFrame(t_host=0.0, image=np.zeros((960, 1280, 3), np.uint8), frame_id=4))
