"""Whole-loop benchmark of the onboard executable: sustained frame rate, frame-to-map latency, memory.

    python -m bench.loop [--live-s 30] [--fps 30 10] [--camera live prerendered] [--long-s 300] [--quick] [--baseline] [--pu]

1. **Live** (``--live-s`` seconds, real time): the simulated vehicle with every driver active
   (encoder ECU on the virtual bus at 50 Hz, VectorNav IMU at 100 Hz, GNSS at 5 Hz and bumper on
   pseudo-terminals), its camera delivering 640x480 frames at ``--fps`` into the shared queue, the
   pipeline on one thread dropping frames it cannot keep up with. Reports frames offered and
   processed per second, drops, latency from frame capture (``t_host``) to its traversability
   map (median, p95), the pipeline thread's time per frame (``FrameResult.process_s``: with the
   runtime's ``presegment`` worker on, the default, the superpixels were computed ahead on the
   worker thread and are not in it; ``--no-presegment`` puts them back) and the load average.
   One row per camera source, side by side in the same run:

   - ``live``: the simulator renders each frame in the process when it is due (what
     ``python -m onboard`` does). The render (about 12 ms a frame, at 30 Hz a third of a core)
     is simulator work competing for the same two cores, which a real camera does not take.
   - ``prerendered``: the drive's frames are rendered from the same deterministic truth at the
     same capture times before the clock starts and a camera thread delivers them at their
     capture times (``SimulatedVehicle(camera_source="prerendered")``): the robot's own cost.
2. **Long drive** (``--long-s`` seconds of sim time, fed directly, as fast as it goes): the route
   driven again and again with both learners (5 s and 100 s memory); the process's resident
   memory is sampled every 10 s of sim time; reported: first, last, the slope of a line fitted to
   the second half (MB per minute of drive), and the held samples.

Targets of the issue (reported, never asserted): 30 Hz goal, 10 Hz floor, memory flat.
Prints markdown tables and writes ``bench/results/loop.json``. One torch thread; glibc's malloc
set up as ``python -m onboard`` sets it (2 arenas, :mod:`onboard.malloc_tuning`);
``--mmap-threshold`` fixes glibc's threshold for mapping blocks on their own.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from bench._common import SHARED_DATA, markdown_table, rss_mb, single_thread, write_json
from onboard.malloc_tuning import fix_mmap_threshold, limit_malloc_arenas


#: ``--baseline``: the perception without horizon samples, the image-row block or the smoothing of
#: the map, as section -> key overrides of the configuration
BASELINE_PERCEPTION = {"footprint": {"horizon_samples": 0}, "perception": {"position_bins": 0, "smoothing": 0.0}}


def live(seconds: float, fps: float, camera_source: str = "live", presegment: bool = True,
         perception: dict | None = None) -> dict:
    from drivers.base import MessageSink
    from onboard.config import Config
    from onboard.pipeline import FrameResult, Pipeline
    from onboard.runtime import Runtime
    from onboard.sim import SimulatedVehicle, build_scene

    cfg = Config().replace(sim={"env_length_m": 28.0, "camera_fps": fps}, camera={"fps": fps},
                           **(perception or {}))
    scene = build_scene(cfg, ycor_root=SHARED_DATA / "ycor" / "train")
    pipe = Pipeline(cfg, scene.camera)
    sink = MessageSink(maxsize=200_000)
    outs: list = []
    vehicle = SimulatedVehicle(scene, cfg, sink, max_duration_s=seconds, camera_source=camera_source)
    prerender_s = 0.0
    if camera_source == "prerendered":
        start = time.perf_counter()
        vehicle.prerender()  # before the clock starts; not part of the measured loop
        prerender_s = time.perf_counter() - start
    runtime = Runtime(pipe, sink, progress=None, collect=outs, presegment=presegment)
    load_before = os.getloadavg()[0]
    with vehicle:
        t0 = time.monotonic()
        runtime.run(done=vehicle.done.is_set)
        wall = time.monotonic() - t0
        drivers = {n: d.stats.snapshot()["messages"] for n, d in vehicle.drivers.items()}
    frames = [o for o in outs if isinstance(o, FrameResult)]
    lat = np.asarray(runtime.stats.latency_s) * 1e3
    proc = np.asarray([f.process_s for f in frames]) * 1e3
    return {
        "camera_source": camera_source, "presegment": presegment, "prerender_s": round(prerender_s, 1),
        "frames_presegmented": runtime.stats.frames_presegmented,
        "load_avg_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
        "seconds": round(wall, 1), "camera_fps": fps, "frames_offered": vehicle.frames_rendered,
        "offered_fps": round(vehicle.frames_rendered / wall, 2), "processed_fps": round(len(frames) / wall, 2),
        "frames_dropped": runtime.stats.frames_dropped,
        "latency_ms_median": float(np.median(lat)) if lat.size else None,
        "latency_ms_p95": float(np.percentile(lat, 95)) if lat.size else None,
        "pipeline_ms_median": float(np.median(proc)) if proc.size else None,
        "driver_messages_per_s": {n: round(c / wall, 1) for n, c in drivers.items()},
    }


def long_drive(sim_seconds: float) -> dict:
    from onboard.config import Config
    from onboard.pipeline import FrameResult, Pipeline
    from onboard.sim import build_scene, direct_drive

    cfg = Config().replace(sim={"env_length_m": 28.0, "camera_fps": 4.0}, camera={"fps": 4.0})
    scene = build_scene(cfg, ycor_root=SHARED_DATA / "ycor" / "train")
    pipe = Pipeline(cfg, scene.camera)
    samples: list[tuple[float, float, dict]] = []
    offset, next_sample, proc = 0.0, 0.0, []
    start = time.perf_counter()
    while offset < sim_seconds:
        last_t = offset
        for msg in direct_drive(scene, cfg):
            msg = _shift(msg, offset)
            last_t = msg.t_host
            if last_t > sim_seconds:
                break
            for out in pipe.feed(msg):
                if isinstance(out, FrameResult):
                    proc.append(out.process_s)
            if last_t >= next_sample:
                next_sample += 10.0
                samples.append((last_t, rss_mb(), {lr.name: len(lr.memory) for lr in pipe.learners}))
        offset = last_t + 0.01  # the route again, the clock going on
    wall = time.perf_counter() - start
    t = np.array([s[0] for s in samples])
    m = np.array([s[1] for s in samples])
    half = t >= t[-1] / 2
    slope = float(np.polyfit(t[half] / 60.0, m[half], 1)[0]) if half.sum() >= 3 else None
    return {"sim_seconds": round(float(t[-1]), 1), "wall_s": round(wall, 1), "rss_mb_first": round(float(m[0]), 1),
            "rss_mb_max": round(float(m.max()), 1), "rss_mb_last": round(float(m[-1]), 1),
            "rss_slope_mb_per_min_second_half": None if slope is None else round(slope, 2),
            "held_last": samples[-1][2], "pipeline_ms_median": float(np.median(proc) * 1e3),
            "rss_trace": [(round(float(a), 1), round(float(b), 1)) for a, b in zip(t, m)]}


def _ms(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f}"


def _shift(msg, offset: float):
    import dataclasses

    return msg if offset == 0 else dataclasses.replace(msg, t_host=msg.t_host + offset)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--live-s", type=float, default=30.0)
    ap.add_argument("--fps", type=float, nargs="+", default=[30.0, 10.0])
    ap.add_argument("--camera", nargs="+", choices=["live", "prerendered"], default=["live", "prerendered"],
                    help="camera sources to measure, side by side (default both)")
    ap.add_argument("--no-presegment", action="store_true",
                    help="segment frames on the pipeline thread (the runtime's worker thread off)")
    ap.add_argument("--long-s", type=float, default=300.0)
    ap.add_argument("--quick", action="store_true", help="live 20 s at 30 Hz, long drive 120 s")
    ap.add_argument("--baseline", action="store_true",
                    help="also run each live row with the baseline perception (no horizon samples, "
                         "no image-row block, no smoothing), interleaved, for a side-by-side cost")
    ap.add_argument("--pu", action="store_true",
                    help="also run each live row with learner.classifier = 'pu' (inbc.PULogistic), interleaved")
    ap.add_argument("--mmap-threshold", type=int, default=0,
                    help="bytes: blocks of this size and more mapped on their own (default 0: glibc's own "
                         "threshold, as python -m onboard leaves it)")
    args = ap.parse_args(argv)
    if args.quick:
        args.live_s, args.fps, args.long_s = 20.0, [30.0], 120.0
    single_thread()
    limit_malloc_arenas()  # as python -m onboard, before the drivers' threads
    if args.mmap_threshold > 0:
        fix_mmap_threshold(args.mmap_threshold)
    variants = [("default", None)] + ([("baseline", BASELINE_PERCEPTION)] if args.baseline else [])
    variants += [("pu classifier", {"learner": {"classifier": "pu"}})] if args.pu else []
    rows = [dict(live(args.live_s, f, source, not args.no_presegment, perception), perception=name)
            for f in args.fps for source in args.camera for name, perception in variants]
    results = {"live": rows, "long": long_drive(args.long_s) if args.long_s > 0 else None}
    print("## Live loop, all drivers active, 640x480 (one torch thread)\n")
    print(markdown_table(
        ["camera", "perception", "camera Hz", "offered fps", "processed fps", "dropped", "latency median ms",
         "latency p95 ms", "pipeline ms/frame", "load avg (1 min)"],
        [[r["camera_source"], r["perception"], r["camera_fps"], r["offered_fps"], r["processed_fps"], r["frames_dropped"],
          _ms(r["latency_ms_median"]), _ms(r["latency_ms_p95"]), _ms(r["pipeline_ms_median"]),
          " -> ".join(f"{v:.2f}" for v in r["load_avg_1min"])] for r in results["live"]]))
    write_json("loop", results)
    if results["long"] is None:
        return 0
    lg = results["long"]
    print("\n## Long drive (fed directly), memory\n")
    print(markdown_table(["sim s", "wall s", "RSS first MB", "RSS max MB", "RSS last MB", "slope MB/min (2nd half)",
                          "held samples at end", "pipeline ms/frame"],
                         [[lg["sim_seconds"], lg["wall_s"], lg["rss_mb_first"], lg["rss_mb_max"], lg["rss_mb_last"],
                           lg["rss_slope_mb_per_min_second_half"], lg["held_last"], lg["pipeline_ms_median"]]]))
    write_json("loop", results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
