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


def test_merged_start_comparison_reads_the_first_seconds_of_each_environment():
    from types import SimpleNamespace

    from bench.fleet_merged_start import compare

    def drive(first_auc: float, later_auc: float):
        ms = [SimpleNamespace(t=0.5 * i, environment="T1" if i < 40 else "T2",
                              auc={"5s": first_auc if (0.5 * i) % 20 < 10 else later_auc}) for i in range(80)]
        rows = [{"segment": s, "memory": "5s", "adapt_s": a} for s, a in (("T1 out", 2.0), ("T2 out", 3.0))]
        return {"rows": rows}, ms

    res = compare(drive(0.6, 0.9), drive(0.8, 0.9))
    got = [(r["segment"], round(r["empty_first_auc"], 9), round(r["merged_first_auc"], 9)) for r in res["rows"]]
    assert got == [("T1 out", 0.6, 0.8), ("T2 out", 0.6, 0.8)]  # frames within 10 s of entering each environment
    assert res["better_on_every_change"] and res["no_worse_after_settle"]
    worse = compare(drive(0.6, 0.9), drive(0.8, 0.7))
    assert worse["better_on_every_change"] and not worse["no_worse_after_settle"]
