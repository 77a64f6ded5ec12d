"""Whole-loop benchmark of the onboard executable: sustained frame rate, frame-to-map latency, memory.

    python -m bench.loop [--live-s 30] [--fps 30 10] [--camera live prerendered] [--long-s 300] [--quick]
                         [--baseline] [--pu] [--variant "learner.memories_s=[5.0]"] [--rounds 3] [--load 0 1 3]
                         [--nice 0 -5]

1. **Live** (``--live-s`` seconds, real time): the simulated vehicle with every driver active
   (encoder ECU on the virtual bus at 50 Hz, VectorNav IMU at 100 Hz, GNSS at 5 Hz and bumper on
   pseudo-terminals), its camera delivering 640x480 frames at ``--fps`` into the shared queue, the
   pipeline on one thread dropping frames it cannot keep up with. Reports frames offered and
   processed per second, drops, latency from frame capture (``t_host``) to its traversability
   map (median, p95), the pipeline thread's time per frame (``FrameResult.process_s``: with the
   runtime's ``presegment`` worker on, the default, the superpixels were computed ahead on the
   worker thread and are not in it; ``--no-presegment`` puts them back), the CPU each group of
   threads used per second of the drive (``/proc/self/task/*/stat``, sampled every 0.1 s: the
   pipeline thread, the worker, the simulator's threads, the drivers') and the load average.
   One row per camera source, side by side in the same run:

   - ``live``: the simulator renders each frame in the process when it is due (what
     ``python -m onboard`` does). The render (about 12 ms a frame, at 30 Hz a third of a core)
     is simulator work competing for the same two cores, which a real camera does not take.
   - ``prerendered``: the drive's frames are rendered from the same deterministic truth at the
     same capture times before the clock starts and a camera thread delivers them at their
     capture times (``SimulatedDrive(camera_source="prerendered")``): the robot's own cost.
2. **Long drive** (``--long-s`` seconds of sim time, fed directly, as fast as it goes): the route
   driven again and again with both learners (5 s and 100 s memory); the process's resident
   memory is sampled every 10 s of sim time; reported: first, last, the slope of a line fitted to
   the second half (MB per minute of drive), and the held samples.

``--load N [N ...]``: each live row beside N CPU-bound processes of another program (a Python busy
loop each, started before the row and killed after it), one row per N; the table adds the stale
events the drivers reported, the labelling pauses, the times the process said it fell behind
(:mod:`onboard.run.lag`) and the drivers' reader stalls. The issue's table, today's defaults::

    python -m bench.loop --camera prerendered --fps 30 --live-s 20 --long-s 0 --load 0 1 3

``--nice N [N ...]``: each live row with this process at niceness N (every thread), the busy
processes at 0; ``--nice 0 -5`` adds the rows of the service as ``deploy/inbc-onboard.service``
starts it (``Nice=-5``). ``--rounds`` medians are per row: camera, perception, load and niceness.

``--baseline``, ``--pu`` and each ``--variant`` (``section.key=value`` overrides, as
``bench.drive_ab`` takes them) add rows with another perception; ``--rounds`` repeats every row,
interleaved, and prints the medians over the rounds.

Targets of the issue (reported, never asserted): 30 Hz goal, 10 Hz floor, memory flat.
Prints markdown tables and writes ``bench/results/loop.json`` (``loop_load.json`` with ``--load``; ``--json``
names another).
One torch thread; glibc's malloc set up as ``python -m onboard`` sets it (2 arenas,
:mod:`onboard.service.malloc_tuning`);
``--mmap-threshold`` fixes glibc's threshold for mapping blocks on their own.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import resource
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np

from bench._common import SHARED_DATA, markdown_table, parse_variants, rss_mb, single_thread, write_json
from onboard.service.lean_imports import keep_out
from onboard.service.malloc_tuning import fix_mmap_threshold, limit_malloc_arenas

#: ``--baseline``: the perception without horizon samples, the image-row block or the smoothing of
#: the map, as section -> key overrides of the configuration
BASELINE_PERCEPTION = {"footprint": {"horizon_samples": 0}, "perception": {"position_bins": 0, "smoothing": 0.0}}


#: thread name prefix -> the group its CPU is reported in (the rest: "other")
THREAD_GROUPS = (("MainThread", "pipeline"), ("presegment", "worker"), ("sim-", "simulator"), ("emu-", "simulator"),
                 ("driver-", "drivers"), ("Notifier", "drivers"))
#: the groups as the table prints them
CPU_GROUPS = tuple(dict.fromkeys(g for _, g in THREAD_GROUPS)) + ("other",)
_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def _thread_cpu_s() -> dict[int, float]:
    """CPU seconds (user + system) of each live thread of this process, by native thread id."""
    out = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:  # the thread ended meanwhile
            continue
        out[int(tid)] = (int(fields[11]) + int(fields[12])) * _TICK_S
    return out


class ThreadCpu:
    """CPU per group of threads (:data:`THREAD_GROUPS`) between :meth:`start` and :meth:`stop`,
    sampled every ``every_s`` so that threads that end before the stop are counted up to their
    last sample."""

    def __init__(self, every_s: float = 0.1) -> None:
        self.every_s = every_s
        self._base: dict[int, float] = {}
        self._last: dict[int, float] = {}
        self._names: dict[int, str] = {}
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="bench-thread-cpu", daemon=True)

    def _sample(self) -> None:
        self._names.update({t.native_id: t.name for t in threading.enumerate() if t.native_id is not None})
        self._last.update(_thread_cpu_s())

    def _loop(self) -> None:
        while not self._done.wait(self.every_s):
            self._sample()

    def start(self) -> None:
        self._base = _thread_cpu_s()
        self._last = dict(self._base)
        self._thread.start()

    def stop(self) -> dict[str, float]:
        self._done.set()
        self._thread.join()
        self._sample()
        groups: dict[str, float] = {}
        for tid, cpu in self._last.items():
            name = self._names.get(tid, "")
            if name == "bench-thread-cpu":
                continue
            group = next((g for prefix, g in THREAD_GROUPS if name.startswith(prefix)), "other")
            groups[group] = groups.get(group, 0.0) + cpu - self._base.get(tid, 0.0)
        return groups


def live(seconds: float, fps: float, camera_source: str = "live", presegment: bool = True,
         perception: dict | None = None, load: int = 0, nice: int | None = None) -> dict:
    """One live row; ``load``: CPU-bound processes of another program beside it (:func:`busy`);
    ``nice``: this process's niceness during the row (:func:`set_niceness`; None: as started),
    theirs 0."""
    started = os.getpriority(os.PRIO_PROCESS, 0)
    if nice is not None:
        set_niceness(nice)
    try:
        with busy(load):
            return dict(_live(seconds, fps, camera_source, presegment, perception), load=load,
                        nice=os.getpriority(os.PRIO_PROCESS, 0))
    finally:
        if nice is not None:
            set_niceness(started)


def _live(seconds: float, fps: float, camera_source: str, presegment: bool, perception: dict | None) -> dict:
    from drivers.messages import LinkState
    from onboard.config.vehicle import Config
    from onboard.core.frames import FrameResult
    from onboard.core.wiring import build_pipeline
    from onboard.run.live_queue import live_sink
    from onboard.run.runtime import Runtime
    from onboard.simulation.drive import SimulatedDrive, build_scene

    cfg = Config().replace(sim={"env_length_m": 28.0, "camera_fps": fps}, camera={"fps": fps},
                           **(perception or {}))
    scene = build_scene(cfg, ycor_root=SHARED_DATA / "ycor" / "train")
    pipe = build_pipeline(cfg, scene.camera, scored=True)
    sink = live_sink()
    outs: list = []
    vehicle = SimulatedDrive(scene, cfg, sink, max_duration_s=seconds, camera_source=camera_source)
    prerender_s = 0.0
    if camera_source == "prerendered":
        start = time.perf_counter()
        vehicle.prerender()  # before the clock starts; not part of the measured loop
        prerender_s = time.perf_counter() - start
    runtime = Runtime(pipe, sink, progress=None, collect=outs, presegment=presegment,
                      presegment_worker=cfg.perception.presegment_worker)
    runtime.ready()  # a worker process has started before the clock does
    load_before = os.getloadavg()[0]
    cpu = ThreadCpu()
    faults_before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    cpu.start()
    with vehicle:
        t0 = time.monotonic()
        runtime.run(done=vehicle.done.is_set, late_s=0.0)  # as a live session ends
        wall = time.monotonic() - t0
        counters = {n: d.stats.snapshot() for n, d in vehicle.drivers.items()}
    cpu_s = cpu.stop()
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults_before
    frames = [o for o in outs if isinstance(o, FrameResult)]
    paused = [f.labelling_paused for f in frames]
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
        "stale_events": sum(s.state is LinkState.STALE for s in pipe.status_log),
        "labelling_pauses": sum(b and not a for a, b in zip([False, *paused], paused)),
        "falling_behind": runtime.lag.events,
        "reader_stalls": sum(c.get("reader_stalls", 0) for c in counters.values()),
        "driver_messages_per_s": {n: round(c["messages"] / wall, 1) for n, c in counters.items()},
        "cpu_per_s": {g: round(c / wall, 3) for g, c in sorted(cpu_s.items())},
        # the whole process's minor page faults per processed frame (docs/onboard.md, "Pages faulted in")
        "minor_faults_per_frame": round(faults / max(len(frames), 1), 1),
    }


# another program's CPU-bound work (a planner, a logger), at the default niceness whatever this one's
BUSY_PROGRAM = "import os\nos.setpriority(os.PRIO_PROCESS, 0, 0)\nwhile True: pass"


def set_niceness(nice: int) -> None:
    """Every thread of this process at niceness ``nice`` (Linux keeps one per thread; threads
    started later inherit their starter's), as systemd's ``Nice=`` starts the service. Below 0
    needs CAP_SYS_NICE (root)."""
    for tid in os.listdir("/proc/self/task"):
        with contextlib.suppress(ProcessLookupError):  # a thread that ended meanwhile
            os.setpriority(os.PRIO_PROCESS, int(tid), nice)


@contextlib.contextmanager
def busy(n: int):
    """``n`` CPU-bound processes of another program while the block runs, each at niceness 0,
    killed and reaped after."""
    procs = [subprocess.Popen([sys.executable, "-c", BUSY_PROGRAM]) for _ in range(n)]
    try:
        yield procs
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait(10)


def long_drive(sim_seconds: float) -> dict:
    from onboard.config.vehicle import Config
    from onboard.core.frames import FrameResult
    from onboard.core.wiring import build_pipeline
    from onboard.simulation.drive import build_scene, direct_drive

    cfg = Config().replace(sim={"env_length_m": 28.0, "camera_fps": 4.0}, camera={"fps": 4.0})
    scene = build_scene(cfg, ycor_root=SHARED_DATA / "ycor" / "train")
    pipe = build_pipeline(cfg, scene.camera, scored=True)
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


def load_table(rows: list[dict]) -> str:
    """The loop beside N busy processes: frames processed of those offered, latency, what the
    devices and the labelling went through, the process falling behind."""
    name = {0: "idle", 1: "one busy process"}
    return "\n## Beside CPU-bound processes of another program\n\n" + markdown_table(
        [
            "round",
            "camera",
            "perception",
            "condition",
            "processed / offered fps",
            "share of offered",
            "latency median ms",
            "latency p95 ms",
            "stale events",
            "labelling pauses",
            "falling behind",
            "reader stalls",
            "load avg (1 min)",
        ],
        [
            [
                r["round"],
                r["camera_source"],
                r["perception"],
                name.get(r["load"], f"{r['load']} busy processes")
                + (f", this process at nice {r['nice']}" if r.get("nice", 0) else ""),
                f"{r['processed_fps']:.1f} / {r['offered_fps']:.1f}",
                f"{r['processed_fps'] / max(r['offered_fps'], 1e-9):.0%}",
                _ms(r["latency_ms_median"]),
                _ms(r["latency_ms_p95"]),
                r["stale_events"],
                r["labelling_pauses"],
                r["falling_behind"],
                r["reader_stalls"],
                " -> ".join(f"{v:.2f}" for v in r["load_avg_1min"]),
            ]
            for r in rows
        ],
    )


def _median(values: list[float | None]) -> float | None:
    known = [v for v in values if v is not None]
    return float(np.median(known)) if known else None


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
    ap.add_argument("--variant", action="append", default=[], metavar="OVERRIDES",
                    help='another perception, interleaved: "section.key=value, ..." (e.g. "learner.memories_s=[5.0]")')
    ap.add_argument("--rounds", type=int, default=1, help="every row this many times, interleaved; medians printed")
    ap.add_argument("--load", type=int, nargs="+", default=[0], metavar="N",
                    help="CPU-bound processes of another program beside each live row, one row per N "
                         "(e.g. --load 0 1 3: idle, one busy, three busy)")
    ap.add_argument("--nice", type=int, nargs="+", default=[None], metavar="N",
                    help="this process's niceness during each live row, one row per N (default: as started), "
                         "the busy processes at 0 (e.g. --nice 0 -5: as started by hand, and as "
                         "deploy/inbc-onboard.service's "
                         "Nice=-5 starts the service; below 0 needs root)")
    ap.add_argument("--mmap-threshold", type=int, default=0,
                    help="bytes: blocks of this size and more mapped on their own (default 0: glibc's own "
                         "threshold, as python -m onboard leaves it)")
    ap.add_argument("--json", default=None, help="results name under bench/results (default loop, loop_load "
                                                 "with --load)")
    args = ap.parse_args(argv)
    if args.quick:
        args.live_s, args.fps, args.long_s = 20.0, [30.0], 120.0
    if args.rounds < 1:
        ap.error("--rounds must be at least 1")
    variants: list[tuple[str, dict[str, Any] | None]] = [("default", None)]
    variants += [("baseline", BASELINE_PERCEPTION)] if args.baseline else []
    variants += [("pu classifier", {"learner": {"classifier": "pu"}})] if args.pu else []
    variants += list(parse_variants(ap, args.variant).items())  # checked before the process is set up
    single_thread()
    keep_out()  # as python -m onboard: no pandas (onboard.service.lean_imports)
    limit_malloc_arenas()  # as python -m onboard, before the drivers' threads
    if args.mmap_threshold > 0:
        fix_mmap_threshold(args.mmap_threshold)
    if min(args.load) < 0:
        ap.error("--load must be at least 0")
    rows = [dict(live(args.live_s, f, source, not args.no_presegment, perception, load, nice), perception=name,
                 round=r + 1)
            for r in range(args.rounds) for f in args.fps for source in args.camera for name, perception in variants
            for nice in args.nice for load in args.load]
    json_name = args.json or ("loop" if args.load == [0] else "loop_load")
    results: dict[str, Any] = {"live": rows, "long": long_drive(args.long_s) if args.long_s > 0 else None}
    print("## Live loop, all drivers active, 640x480 (one torch thread)\n")
    print(markdown_table(
        ["round", "camera", "perception", "camera Hz", "offered fps", "processed fps", "dropped", "latency median ms",
         "latency p95 ms", "pipeline ms/frame", "CPU per s: pipeline / worker / sim / drivers / other",
         "load avg (1 min)"],
        [[r["round"], r["camera_source"], r["perception"], r["camera_fps"], r["offered_fps"], r["processed_fps"],
          r["frames_dropped"], _ms(r["latency_ms_median"]), _ms(r["latency_ms_p95"]), _ms(r["pipeline_ms_median"]),
          " / ".join(f"{r['cpu_per_s'].get(g, 0.0):.2f}" for g in CPU_GROUPS),
          " -> ".join(f"{v:.2f}" for v in r["load_avg_1min"])] for r in results["live"]]))
    if args.load != [0]:
        print(load_table(rows))
    if args.rounds > 1:
        by_key: dict[tuple, list[dict]] = {}
        for r in rows:  # the same row of every round, in the order of the first
            by_key.setdefault((r["camera_source"], r["perception"], r["camera_fps"], r["load"], r["nice"]),
                              []).append(r)
        results["medians"] = [{"camera_source": k[0], "perception": k[1], "camera_fps": k[2], "load": k[3],
                               "nice": k[4],
                               "latency_ms_median": _median([r["latency_ms_median"] for r in rs]),
                               "processed_fps_median": float(np.median([r["processed_fps"] for r in rs])),
                               "pipeline_ms_median": float(np.median([r["pipeline_ms_median"] for r in rs])),
                               "processed_fps_rounds": [r["processed_fps"] for r in rs]} for k, rs in by_key.items()]
        print(f"\n## Medians over {args.rounds} rounds\n")
        print(markdown_table(["camera", "perception", "camera Hz", "busy processes", "nice", "processed fps (median)",
                              "rounds", "latency median ms (median)", "pipeline ms/frame (median)"],
                             [[m["camera_source"], m["perception"], m["camera_fps"], m["load"], m["nice"],
                               f"{m['processed_fps_median']:.1f}",
                               ", ".join(f"{v:.1f}" for v in m["processed_fps_rounds"]),
                               _ms(m["latency_ms_median"]), f"{m['pipeline_ms_median']:.1f}"]
                              for m in results["medians"]]))
    write_json(json_name, results)
    if results["long"] is None:
        return 0
    lg = results["long"]
    print("\n## Long drive (fed directly), memory\n")
    print(markdown_table(["sim s", "wall s", "RSS first MB", "RSS max MB", "RSS last MB", "slope MB/min (2nd half)",
                          "held samples at end", "pipeline ms/frame"],
                         [[lg["sim_seconds"], lg["wall_s"], lg["rss_mb_first"], lg["rss_mb_max"], lg["rss_mb_last"],
                           lg["rss_slope_mb_per_min_second_half"], lg["held_last"], lg["pipeline_ms_median"]]]))
    write_json(json_name, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
