"""The real RAV4 drive through the vehicle path: ``onboard/rav4.example.toml`` builds the drivers
(the Toyota DBC with ``strict = false`` and ``[wheels.mapping]``, the VectorNav IMU), the candump log
plays on a python-can bus (``can.LogReader`` + ``can.MessageSync``) and the IMU CSV through a
VN-100 serial emulator: the wheel speeds decoded equal ``wheel_speeds.csv``, the IMU samples equal
the CSV in forward-left-up axes, and the configured estimator follows the car's speed."""
from __future__ import annotations

import numpy as np
import pytest

from bench.rav4_vehicle import play, rav4_config, speed_rmse
from drivers.messages import ImuSample, WheelSpeeds
from drivers.vectornav import VectorNavConfig


@pytest.fixture(scope="module")
def drive(shared_data):
    config = rav4_config()
    return config, play(config, speed=8.0)


def test_the_rav4_configuration_builds_the_mapped_decoder_and_the_vectornav(drive):
    config, run = drive
    assert isinstance(config.imu, VectorNavConfig) and config.wheels.mapping is not None
    assert set(run["drivers"]) == {"imu", "wheels"}  # gnss and bumper disabled in the file


def test_wheel_speeds_decoded_through_the_configuration_equal_the_csv(drive, shared_data):
    _, run = drive
    csv = np.loadtxt(shared_data / "vehicle-logs" / "comma2k19-rav4" / "wheel_speeds.csv", delimiter=",", skiprows=1)
    speeds = [m for m in run["messages"] if isinstance(m, WheelSpeeds)]
    stats = run["drivers"]["wheels"]
    assert run["can_frames"] == 17_409 and stats["frames"] == stats["messages"] == len(csv) == len(speeds)
    assert stats["ignored"] == 17_409 - len(csv) and stats["parse_errors"] == stats["drops"] == 0
    speeds.sort(key=lambda m: m.t_device)
    np.testing.assert_allclose([s.wheel_mps for s in speeds], csv[:, 1:5], rtol=0, atol=5e-7 + 1e-12)
    np.testing.assert_allclose([s.t_device for s in speeds], csv[:, 0], rtol=0, atol=1e-6)


def test_imu_samples_through_the_serial_emulator_equal_the_csv(drive):
    _, run = drive
    rows = run["imu_rows"]
    imu = [m for m in run["messages"] if isinstance(m, ImuSample)]
    assert len(imu) == len(rows) == run["imu_lines"] and run["drivers"]["imu"]["checksum_errors"] == 0
    flu = np.array([1.0, -1.0, -1.0])  # the driver turns the VN-100's forward-right-down into base axes
    # $VNYMR prints accelerations to 3 decimals and rates to 6
    np.testing.assert_allclose([m.accel for m in imu], np.round(rows[:, 1:4], 3) * flu, atol=1.5e-3)
    np.testing.assert_allclose([m.gyro for m in imu], np.round(rows[:, 4:7], 6) * flu, atol=1.5e-6)


def test_the_configured_estimator_follows_the_cars_speed(drive):
    config, run = drive
    result = speed_rmse(config, run["messages"])
    # the direct CSV feed gives 0.025 m/s (docs/estimation.md); played 8x faster the host's receive
    # jitter is stretched 8x, so the bound is loose: the IMU alone drifts by 8 m/s RMSE
    assert result["n_ref"] > 4900 and result["rmse_mps"] < 1.0


def test_the_bench_rewrites_no_tracked_result_unless_asked(drive, tmp_path, monkeypatch, capsys):
    import bench._common
    import bench.rav4_vehicle as bench_rav4

    _, run = drive
    monkeypatch.setattr(bench_rav4, "play", lambda config, speed: run)  # the drive played once, above
    monkeypatch.setattr(bench._common, "RESULTS", tmp_path)
    assert bench_rav4.main(["--speed", "8"]) == 0
    assert "| 8x |" in capsys.readouterr().out and list(tmp_path.iterdir()) == []
    assert bench_rav4.main(["--speed", "8", "--json", "rav4_vehicle"]) == 0
    assert [p.name for p in tmp_path.iterdir()] == ["rav4_vehicle.json"]
