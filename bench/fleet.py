"""Fleet replay: N short simulated drives replayed sequentially and on local Ray, and what 1,000
drives would take on a cluster.

    python -m bench.fleet [--drives 8] [--workers 2] [--env-length 6] [--duration 20] [--json fleet]
    python -m bench.fleet --reproject      # the projection again from bench/results/fleet.json

The drives are ``onboard.fleet.drives.simulate_fleet``'s (seeds 1..N, routes drawn from the seeds,
textures from other YCOR frames per seed), recorded straight from the truth. They are replayed
with ``onboard.fleet.ray_replay`` twice: one after the other in this process (``run_sequential``) and as Ray
tasks on a local Ray with ``--workers`` CPUs (``run_ray``; Ray is started before the clock, its
start is timed apart). Reported: the wall-time ratio, the per-task overhead (worker time not
spent inside a task, and the round trip of an empty task), whether the numbers are the same bit
for bit (``onboard.fleet.report.deterministic_numbers``), the per-drive cost (wall, CPU, frames,
recording size, reading and decoding alone, worker memory), and the projected time for 1,000
drives on K nodes from the measured per-drive cost.

Prints markdown tables and writes ``bench/results/<json>.json``. CPU-heavy: one run of each path;
the machine's load average is recorded beside the figures.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from bench._common import RESULTS, markdown_table, single_thread, write_json


def _quiet(*_: Any) -> None:
    pass


def _noop(i: int) -> int:
    return i


def _empty_task_ms(ray, n: int = 50) -> float:
    """Median round trip of an empty Ray task (submit, schedule, run, fetch), one at a time."""
    remote = ray.remote(num_cpus=1)(_noop)
    ray.get(remote.remote(0))  # a worker warm
    times = []
    for i in range(n):
        t0 = time.perf_counter()
        ray.get(remote.remote(i))
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def _read_s(path: Path) -> float:
    """Seconds to read and decode a recording's inputs alone (MCAP, JSON, JPEG, PNG truth)."""
    from onboard.recording.source import read_inputs

    t0 = time.perf_counter()
    for _ in read_inputs(path):
        pass
    return time.perf_counter() - t0


def measure(drives: int, workers: int, env_length: float, duration: float, directory: Path) -> dict[str, Any]:
    import ray

    from onboard.config.vehicle import Config
    from onboard.fleet.drives import simulate_fleet
    from onboard.fleet.ray_replay import make_tasks, run_ray, run_sequential
    from onboard.fleet.report import deterministic_numbers, reduce

    load = [os.getloadavg()[0]]
    cfg = Config().replace(sim={"env_length_m": env_length, "max_duration_s": duration})
    t0 = time.monotonic()
    recordings = simulate_fleet(directory / "drives", drives, cfg, first_seed=1)
    record_s = time.monotonic() - t0

    seq_tasks = make_tasks(recordings, directory / "seq")
    t0 = time.monotonic()
    seq = run_sequential(seq_tasks, _quiet)
    seq_wall = time.monotonic() - t0
    load.append(os.getloadavg()[0])

    t0 = time.monotonic()
    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    init_s = time.monotonic() - t0
    try:
        empty_ms = _empty_task_ms(ray)
        t0 = time.monotonic()
        on_ray = run_ray(make_tasks(recordings, directory / "ray"), workers=workers, progress=_quiet)
        ray_wall = time.monotonic() - t0
    finally:
        ray.shutdown()
    load.append(os.getloadavg()[0])

    a, b = reduce(seq), reduce(on_ray)
    same = deterministic_numbers(a) == deterministic_numbers(b)
    ok = [r for r in on_ray if r["status"] == "ok"]
    frames = [r["frames"] for r in seq]
    in_tasks = sum(r["wall_s"] + r.get("import_s", 0.0) for r in on_ray)
    return {
        "drives": drives, "workers": workers, "env_length_m": env_length, "duration_s": duration,
        "record_s": record_s, "load_average_1min": load, "ray_init_s": init_s, "empty_task_ms": empty_ms,
        "sequential_wall_s": seq_wall, "ray_wall_s": ray_wall, "speedup": seq_wall / ray_wall,
        # worker time outside tasks and their imports: scheduling, transfers, the tail of the last wave
        "overhead_per_task_s": (ray_wall * workers - in_tasks) / len(on_ray),
        "worker_start_s": sum(r.get("import_s", 0.0) for r in on_ray) / workers,  # imports, once per worker
        "same_numbers": same, "failed": len(on_ray) - len(ok),
        "per_drive": {
            "frames_median": statistics.median(frames),
            "wall_s_median_sequential": statistics.median(r["wall_s"] for r in seq),
            "wall_s_median_ray": statistics.median(r["wall_s"] for r in on_ray),
            "cpu_s_median_sequential": statistics.median(r["cpu_s"] for r in seq),
            "cpu_s_median_ray": statistics.median(r["cpu_s"] for r in on_ray),
            "cpu_ms_per_frame_sequential": 1e3 * sum(r["cpu_s"] for r in seq) / sum(frames),
            "cpu_ms_per_frame_ray": 1e3 * sum(r["cpu_s"] for r in on_ray) / max(sum(r["frames"] for r in ok), 1),
            "recording_mb_median": statistics.median(p.stat().st_size / 2**20 for p in recordings),
            "read_s_median": statistics.median(_read_s(p) for p in recordings[:3]),
            "worker_max_rss_mb": max(r.get("max_rss_mb", 0.0) for r in ok) if ok else None,
        },
        "pooled": a["pooled"][0],
    }


def default_drive_s() -> float:
    """Length of the default simulated drive (``make demo``), seconds."""
    from hil_mocks.world import build_route_world
    from onboard.config.vehicle import Config

    s = Config().sim
    _, route = build_route_world(env_length_m=s.env_length_m, speed_mps=s.speed_mps, seed=s.seed)
    return min(s.max_duration_s, route.length() / s.speed_mps)


def project(res: dict[str, Any], drive_s: float, fps: float = 4.0, n: int = 1000, nodes=(1, 4, 16, 64),
            cores: int = 16, ram_gb: float = 64.0) -> list[dict[str, Any]]:
    """Hours for ``n`` drives on ``nodes`` x ``cores``-core nodes, of the bench's length (its median
    CPU per drive) and of the default drive (``drive_s`` at ``fps``: the measured CPU per frame x
    its frames), in waves of ``workers per node x nodes`` tasks after Ray's start and one worker
    start; workers per node = min(cores, RAM / worker memory). A task takes its CPU time: each
    worker has its own core on such a node (on the shared bench machine wall time was 2-3x CPU)."""
    d = res["per_drive"]
    per_frame_s = d["cpu_ms_per_frame_sequential"] / 1e3
    overhead = max(res["overhead_per_task_s"], 0.0)
    rss_gb = (d["worker_max_rss_mb"] or 1024) / 1024
    per_node = max(1, min(cores, int(ram_gb / rss_gb)))
    rows = []
    for label, task_s, mb in (
            (f"bench drive ({d['frames_median']:.0f} frames)", d["cpu_s_median_sequential"], d["recording_mb_median"]),
            (f"default {drive_s:.0f} s drive ({drive_s * fps:.0f} frames)", drive_s * fps * per_frame_s,
             d["recording_mb_median"] * drive_s * fps / d["frames_median"])):
        for k in nodes:
            waves = math.ceil(n / (k * per_node))
            hours = (res["ray_init_s"] + res["worker_start_s"] + waves * (task_s + overhead)) / 3600
            rows.append({"drive": label, "nodes": k, "workers_per_node": per_node, "hours": hours,
                         "read_mb_per_s_per_node": per_node * mb / task_s, "total_gb": n * mb / 1024})
    return rows


def report(res: dict[str, Any], proj: list[dict[str, Any]]) -> str:
    d = res["per_drive"]
    head = markdown_table(
        ["path", "wall s", "per drive wall s (median)", "per drive CPU s (median)", "CPU ms/frame"],
        [["sequential (this process)", res["sequential_wall_s"], d["wall_s_median_sequential"],
          d["cpu_s_median_sequential"], d["cpu_ms_per_frame_sequential"]],
         [f"local Ray, {res['workers']} workers", res["ray_wall_s"], d["wall_s_median_ray"],
          d["cpu_s_median_ray"], d["cpu_ms_per_frame_ray"]]])
    facts = markdown_table(["figure", "value"], [
        ["drives x frames (median)", f"{res['drives']} x {d['frames_median']:.0f}"],
        ["wall-time ratio sequential / Ray", res["speedup"]],
        ["same numbers bit for bit", res["same_numbers"]],
        ["Ray start (s, not in the Ray wall time)", res["ray_init_s"]],
        ["overhead per task (s): worker time outside tasks and imports", res["overhead_per_task_s"]],
        ["worker start (s): imports in a fresh worker, once per worker", res["worker_start_s"]],
        ["empty task round trip (ms, median of 50)", res["empty_task_ms"]],
        ["recording size per drive (MB, median)", d["recording_mb_median"]],
        ["reading + decoding one recording alone (s, median)", d["read_s_median"]],
        ["worker memory, max RSS (MB)", d["worker_max_rss_mb"]],
        ["pooled near-field AUC per memory over the drives", ", ".join(
            f"{m} {v:.3f}" for m, v in res["pooled"]["pooled_auc"].items() if v is not None)],
        ["median s to AUC 0.8 after an environment change (reached)", ", ".join(
            f"{m} {a['median_s']} ({a['reached']}/{a['of']})" for m, a in res["pooled"]["adapt_s"].items())],
        ["load average (1 min) before / after sequential / after Ray",
         " / ".join(f"{x:.1f}" for x in res["load_average_1min"])],
    ])
    projection = markdown_table(["drive", "nodes", "workers per node", "hours for 1,000", "read MB/s per node",
                                 "total GB"],
                                [[r["drive"], r["nodes"], r["workers_per_node"], r["hours"],
                                  r["read_mb_per_s_per_node"], r["total_gb"]] for r in proj])
    return (f"### Replay of {res['drives']} drives\n\n{head}\n\n{facts}\n\n"
            f"### Projected: 1,000 drives on K nodes (16 cores, 64 GB each)\n\n{projection}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--drives", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--env-length", type=float, default=6.0, help="metres per environment")
    ap.add_argument("--duration", type=float, default=20.0, help="seconds per drive")
    ap.add_argument("--json", default="fleet")
    ap.add_argument("--reproject", action="store_true",
                    help="no replays: the projection again from the measurements in bench/results/<json>.json")
    args = ap.parse_args(argv)
    if args.reproject:
        res = json.loads((RESULTS / f"{args.json}.json").read_text())
        res = {k: v for k, v in res.items() if k != "projection"}  # measured_at and machine kept
        proj = project(res, default_drive_s())
        print(report(res, proj))
        print(f"\nwrote {write_json(args.json, {**res, 'projection': proj})} (measured values kept)")
        return 0
    single_thread()
    with tempfile.TemporaryDirectory(prefix="bench_fleet_") as tmp:
        res = measure(args.drives, args.workers, args.env_length, args.duration, Path(tmp))
    proj = project(res, default_drive_s())
    print(report(res, proj))
    print(f"\nwrote {write_json(args.json, {**res, 'projection': proj})}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
