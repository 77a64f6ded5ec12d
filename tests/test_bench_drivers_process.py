"""``bench.drivers_process``'s table: the medians over a condition's rounds, in its columns."""
from __future__ import annotations

from bench.drivers_process import COLUMNS, summary_cells


def _row(late: float, fps: float, latency: float | None) -> dict:
    return {"wheel_late_ms": {"median": late, "p99": 2 * late, "max": 3 * late},
            "imu_gap_ms": {"p99": 10 + late, "max": 20 + late}, "stale_events": 0, "fps": fps,
            "latency_ms_median": latency}


def test_cells_are_the_medians_over_the_rounds_in_the_columns_order():
    cells = summary_cells([_row(1.0, 10.0, 100.0), _row(3.0, 8.0, 300.0), _row(2.0, 12.0, 200.0)])
    assert len(cells) == len(COLUMNS)
    assert cells == ["2.0", "4.0", "6.0", "12.0", "22.0", "0", "10.0", "200"]


def test_a_run_without_latency_shows_nan_not_a_crash():
    assert summary_cells([_row(1.0, 10.0, None)])[-1] == "nan"
