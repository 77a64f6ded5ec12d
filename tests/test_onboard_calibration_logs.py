"""The calibration logs exported from a recording: ``python -m onboard export-calibration-logs``
writes ticks.csv, imu.csv and gnss.csv that ``python -m calibration`` fits from as they are."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from calibration.__main__ import main as calibration_main
from calibration.files import load_imu_calibration, load_wheel_calibration
from drivers.messages import GnssFix, ImuSample, WheelTicks
from onboard.cli import main
from onboard.recording.recorder import Recorder

sys.path.insert(0, str(Path(__file__).parent))
from test_calibration import RADII, TPR, tick_log

GYRO_BIAS = (0.004, -0.007, 0.002)


def _record(path: Path) -> None:
    t, ticks = tick_log()  # 25 m straight, counters wrapping at 4096
    rng = np.random.default_rng(3)
    with Recorder(path, metadata={"mode": "run"}) as rec:
        for i in range(600):  # 6 s standing still before the drive, 100 Hz
            accel = tuple(float(v) for v in np.array([0.0, 0.0, 9.80665]) + rng.normal(0, 0.01, 3))
            gyro = tuple(float(b + v) for b, v in zip(GYRO_BIAS, rng.normal(0, 0.001, 3)))
            rec.write_input(ImuSample(t_host=100.0 + i / 100, accel=accel, gyro=gyro))
        for tt, row in zip(t, ticks):
            rec.write_input(WheelTicks(t_host=106.0 + float(tt), ticks=tuple(int(v) for v in row), counter=0,
                                       modulus=4096))
        for k in range(5):
            rec.write_input(GnssFix(t_host=106.0 + 6 * k, lat=47.0 + 1e-5 * k, lon=8.0, valid=True, fix_quality=1))
        rec.write_input(GnssFix(t_host=135.0, lat=None, lon=None))  # no fix: not exported


def test_the_exported_logs_feed_the_calibration_tools(tmp_path, capsys):
    rec = tmp_path / "drive.mcap"
    _record(rec)
    assert main(["export-calibration-logs", str(rec), str(tmp_path / "logs")]) == 0
    out = capsys.readouterr().out
    assert "ticks.csv: 1251 rows" in out and "imu.csv: 600 rows" in out and "gnss.csv: 5 rows" in out
    assert "wrap at 4096: python -m calibration wheel-radius --modulus 4096" in out
    logs = tmp_path / "logs"
    assert (logs / "ticks.csv").read_text().splitlines()[0] == "t,front_left,front_right,rear_left,rear_right"

    assert (
        calibration_main(
            [
                "wheel-radius",
                "--ticks",
                str(logs / "ticks.csv"),
                "--distance",
                "25",
                "--ticks-per-rev",
                str(TPR),
                "--modulus",
                "4096",
                "--output",
                str(tmp_path / "w.yaml"),
            ]
        )
        == 0
    )
    assert abs(load_wheel_calibration(tmp_path / "w.yaml").radius_m - RADII.mean()) < 1e-4
    assert calibration_main(["imu-bias", "--log", str(logs / "imu.csv"), "--level",
                             "--output", str(tmp_path / "imu.yaml")]) == 0
    np.testing.assert_allclose(load_imu_calibration(tmp_path / "imu.yaml").gyro_bias, GYRO_BIAS, atol=5e-4)
    assert not math.isnan(float((logs / "gnss.csv").read_text().splitlines()[1].split(",")[1]))


def test_a_recording_without_those_messages_is_one_line(tmp_path, capsys):
    rec = tmp_path / "empty.mcap"
    with Recorder(rec, metadata={"mode": "run"}) as r:
        r.write_input(GnssFix(t_host=1.0, lat=None, lon=None))
    assert main(["export-calibration-logs", str(rec), str(tmp_path / "logs")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"inbc-onboard: error: {rec}: no /wheel_ticks, /imu or /gnss messages to export"]
    assert not (tmp_path / "logs").exists()
