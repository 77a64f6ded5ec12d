"""bench.fleet's projection to 1,000 drives: waves of tasks over the nodes' workers, workers per
node bounded by memory (the bench itself replays 8 drives twice and is run by hand)."""
from __future__ import annotations

from bench.fleet import project


def _measured(rss_mb: float) -> dict:
    return {"ray_init_s": 10.0, "worker_start_s": 5.0, "overhead_per_task_s": 0.5,
            "per_drive": {"frames_median": 80, "cpu_s_median_sequential": 10.0, "cpu_ms_per_frame_sequential": 100.0,
                          "recording_mb_median": 8.0, "worker_max_rss_mb": rss_mb}}


def test_more_nodes_take_less_time_and_memory_bounds_the_workers():
    rows = project(_measured(rss_mb=700.0), drive_s=120.0, nodes=(1, 4), cores=16, ram_gb=64.0)
    bench_rows = [r for r in rows if r["drive"].startswith("bench")]
    one, four = bench_rows
    assert one["workers_per_node"] == 16  # 64 GB hold 16 workers of 0.7 GB
    # 1,000 drives in ceil(1000 / 16) = 63 waves of 10.5 s, after 15 s of start
    assert abs(one["hours"] - (15.0 + 63 * 10.5) / 3600) < 1e-9
    assert four["hours"] < one["hours"] / 3.5
    long = [r for r in rows if r["drive"].startswith("default")][0]
    assert abs(long["hours"] - (15.0 + 63 * (120 * 4 * 0.1 + 0.5)) / 3600) < 1e-9  # CPU per frame x frames
    heavy = project(_measured(rss_mb=8192.0), drive_s=120.0, nodes=(1,), cores=16, ram_gb=64.0)[0]
    assert heavy["workers_per_node"] == 8  # memory, not cores, bounds them
