"""Soak benchmark: the simulated vehicle driven for a long time with faults injected throughout.

    python -m bench.soak [--minutes 30] [--lap-s 120] [--sample-s 5] [--arenas 2] [--mmap-threshold 0]
                         [--heap-trim-s 10] [--abba] [--no-record] [--quick]

One pipeline and one recorder live for the whole run, as on a vehicle; the simulated vehicle
(real drivers on pseudo-terminals and the virtual CAN bus, its emulators, the sim thread) drives
lap after lap of the route, each lap with one of each fault (IMU stall, bumper unplugged, CAN
garbage: ``SimFaults.default_for``), and its drivers and emulators are opened and closed each lap
(so a leaked file descriptor or thread shows up as a slope). A sampler thread records, every
``--sample-s`` seconds: the process's resident memory (``/proc/self/status`` VmRSS), open file
descriptors (``/proc/self/fd``), live threads, the shared queue's depth and drops, glibc's heap
(in use and free, :func:`onboard.service.malloc_tuning.heap_stats`) and the frame-to-map latency of the
frames processed since the previous sample.

Reported (the warm-up, ``--warmup-min`` or the first lap if longer, while the 100 s memory and
the caches fill, is left out of the fits): the slope of a least-squares line
through RSS (MB per hour, with a 95 % interval from a block bootstrap, and RSS medians over
5-minute windows), file descriptors and threads (per hour), the latency drift (ms per
hour of the per-sample medians), the queue depth's maximum, and per lap: frames, median latency
and the near-field AUC of the 5 s memory. Markdown on stdout, ``bench/results/soak.json``. One
torch thread. glibc's malloc arenas are capped at ``--arenas`` (2), as ``python -m onboard`` caps
them (:mod:`onboard.service.malloc_tuning`); ``--arenas 0`` leaves glibc's own limit (8 per core).
glibc's threshold for mapping a block on its own is its own, which rises as large blocks are
freed, as in ``python -m onboard``; ``--mmap-threshold`` fixes it (e.g. 1048576). The runtime gives the
heap's free pages back every ``--heap-trim-s`` seconds, as ``python -m onboard``'s does (0: never);
``--abba`` alternates laps trimmed and not (after a warm-up lap, in the order ABBA) and reports
the frames per lap of each, the trims' cost in frame rate.
``--no-record`` runs without the recorder. Per lap, the storage of the torch tensors Python holds
is summed too, and the heap's free memory is sorted by the size of its free chunks
(:func:`onboard.service.malloc_tuning.heap_free_by_size`). Targets (reported, never asserted): memory flat within noise.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from bench._common import markdown_table, rss_mb, single_thread, write_json
from onboard.service.lean_imports import keep_out
from onboard.service.malloc_tuning import (
    DEFAULT_ARENAS,
    DEFAULT_MMAP_THRESHOLD,
    HEAP_TRIM_S,
    fix_mmap_threshold,
    heap_free_by_size,
    heap_stats,
    limit_malloc_arenas,
)


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def torch_live_mb() -> float:
    """MB of the storages of the torch tensors Python holds (each storage once)."""
    import gc
    import warnings

    import torch

    seen: dict[int, int] = {}
    with warnings.catch_warnings():  # isinstance on torch's deprecated module aliases warns
        warnings.simplefilter("ignore")
        for obj in gc.get_objects():
            if isinstance(obj, torch.Tensor) and not obj.is_meta:
                storage = obj.untyped_storage()
                seen[storage.data_ptr()] = storage.nbytes()
    return sum(seen.values()) / 2**20


def slope_per_hour(t_s: np.ndarray, y: np.ndarray) -> float | None:
    """Least-squares slope of ``y`` against ``t_s`` (seconds), per hour; None under 3 points."""
    keep = np.isfinite(y)
    if keep.sum() < 3 or np.ptp(t_s[keep]) <= 0:
        return None
    return float(np.polyfit(t_s[keep], y[keep], 1)[0] * 3600.0)


def slope_interval_per_hour(t_s: np.ndarray, y: np.ndarray, blocks: int = 25, draws: int = 2000,
                            seed: int = 0) -> tuple[float, float] | None:
    """95 % interval of the least-squares slope of ``y`` against ``t_s``, per hour, by a block
    bootstrap: the samples cut into ``blocks`` consecutive blocks, drawn with replacement (blocks
    keep the samples' correlation in time); None under 3 points a block."""
    keep = np.isfinite(y)
    t_s, y = np.asarray(t_s, float)[keep], np.asarray(y, float)[keep]
    if len(t_s) < 3 * blocks:
        return None
    parts = np.array_split(np.arange(len(t_s)), blocks)
    rng = np.random.default_rng(seed)
    slopes = []
    for _ in range(draws):
        idx = np.concatenate([parts[i] for i in rng.integers(0, blocks, blocks)])
        if np.ptp(t_s[idx]) > 0:
            slopes.append(np.polyfit(t_s[idx], y[idx], 1)[0] * 3600.0)
    low, high = np.percentile(slopes, [2.5, 97.5])
    return float(low), float(high)


def window_medians(t_s: np.ndarray, y: np.ndarray, start_s: float, window_s: float = 300.0) -> list[float]:
    """Medians of ``y`` over consecutive windows of ``window_s`` from ``start_s`` (a last window
    shorter than half of ``window_s`` and empty windows left out)."""
    t_s, y = np.asarray(t_s, float), np.asarray(y, float)
    if not len(t_s):
        return []
    out = []
    for a in np.arange(start_s, t_s.max() - 0.5 * window_s, window_s):
        inside = (t_s >= a) & (t_s < a + window_s) & np.isfinite(y)
        if inside.any():
            out.append(float(np.median(y[inside])))
    return out


class Sampler:
    """Samples the process every ``period_s`` on a daemon thread until :meth:`stop`."""

    def __init__(self, sink, latencies: list[float], period_s: float) -> None:
        self.sink, self.latencies, self.period_s = sink, latencies, period_s
        self.rows: list[dict] = []
        self._stop = threading.Event()
        self._seen = 0
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._loop, name="soak-sampler", daemon=True)

    def start(self) -> Sampler:
        self._thread.start()
        return self

    def sample(self) -> None:
        new = self.latencies[self._seen:]
        self._seen += len(new)
        heap = heap_stats() or {}
        self.rows.append({"t_s": time.monotonic() - self._t0, "rss_mb": rss_mb(), "fds": open_fds(),
                          "heap_in_use_mb": heap.get("in_use", float("nan")),
                          "heap_free_mb": heap.get("free", float("nan")),
                          "threads": threading.active_count(), "queue": len(self.sink),
                          "drops": int(self.sink.stats.snapshot().get("drops", 0)),
                          "latency_ms": float(1e3 * np.median(new)) if new else float("nan")})

    def _loop(self) -> None:
        while not self._stop.wait(self.period_s):
            self.sample()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(self.period_s + 1.0)


class LapOutputs:
    """What the runtime hands on, kept small: the metrics and a count of the maps (holding every
    ``FrameResult``, with its image and superpixels, would itself grow by 2 MB a frame)."""

    def __init__(self) -> None:
        self.metrics: list = []
        self.frames = 0

    def extend(self, outs) -> None:
        from onboard.core.frames import FrameMetrics, FrameResult

        for out in outs:
            self.frames += isinstance(out, FrameResult)
            if isinstance(out, FrameMetrics):
                self.metrics.append(out)


def trim_period(lap: int, heap_trim_s: float, abba: bool) -> float:
    """The heap trim period of lap ``lap``: ``heap_trim_s`` every lap, or with ``abba`` the
    first lap (a warm-up) and then on, off, off, on, ... (ABBA: a drift of the machine's speed
    falls on both alike)."""
    if not abba or lap == 0:
        return heap_trim_s
    return heap_trim_s if (lap - 1) % 4 in (0, 3) else 0.0


def abba_frames(laps: list[dict]) -> dict[str, list[int]] | None:
    """Frames per lap with the heap trimmed and never, the warm-up lap left out (``--abba``)."""
    on = [lap["frames"] for lap in laps[1:] if lap["heap_trim_s"] > 0]
    off = [lap["frames"] for lap in laps[1:] if lap["heap_trim_s"] <= 0]
    return {"trimmed": on, "never": off} if on and off else None


def run(minutes: float, lap_s: float, sample_s: float, warmup_s: float, record: bool = True,
        heap_trim_s: float = HEAP_TRIM_S, abba: bool = False) -> dict:
    from drivers.base import MessageSink
    from onboard.config.vehicle import Config
    from onboard.core.wiring import build_pipeline
    from onboard.recording.recorder import Recorder
    from onboard.run.runtime import Runtime
    from onboard.simulation.drive import SimFaults, SimulatedDrive, build_scene

    cfg = Config()
    scene = build_scene(cfg)
    lap_s = min(lap_s, scene.route.length() / cfg.sim.speed_mps * 1.15 + 5)
    pipeline = build_pipeline(cfg, scene.camera, scored=True)
    sink = MessageSink(maxsize=200_000)
    latencies: list[float] = []
    laps: list[dict] = []
    deadline = time.monotonic() + 60.0 * minutes
    with tempfile.TemporaryDirectory(prefix="inbc-soak-") as tmp:
        recorder = Recorder(Path(tmp) / "soak.mcap", metadata={"mode": "soak"}) if record else None
        sampler = Sampler(sink, latencies, sample_s).start()
        try:
            while time.monotonic() < deadline:
                outs = LapOutputs()
                vehicle = SimulatedDrive(scene, cfg, sink, faults=SimFaults.default_for(lap_s),
                                           max_duration_s=lap_s, seed=len(laps))
                runtime = Runtime(pipeline, sink, recorder=recorder, progress=None, collect=outs,
                                  heap_trim_s=trim_period(len(laps), heap_trim_s, abba),
                                  presegment_worker=cfg.perception.presegment_worker)
                runtime.stats.latency_s = latencies  # one list for the sampler across laps
                try:
                    vehicle.start()
                    runtime.run(done=vehicle.done.is_set)
                finally:
                    vehicle.stop()
                frames = outs.frames
                aucs = [a for a in (m.auc.get("5s") for m in outs.metrics) if a is not None]
                lap_lat = latencies[-frames:] if frames else []
                laps.append({"lap": len(laps), "frames": frames, "frames_dropped": runtime.stats.frames_dropped,
                             "latency_ms_median": float(1e3 * np.median(lap_lat)) if lap_lat else None,
                             "auc_5s_mean": float(np.mean(aucs)) if aucs else None,
                             "faults": dict(vehicle.injected), "heap_trim_s": runtime.heap.period_s,
                             "heap_trims": runtime.heap.trims,
                             "heap_trim_ms": 1e3 * runtime.heap.trim_s, "rss_mb": rss_mb(), "fds": open_fds(),
                             "torch_mb": torch_live_mb(), "heap_free_by_size_mb": heap_free_by_size()})
                print(f"lap {len(laps)}: {frames} frames, RSS {rss_mb():.0f} MB, fds {open_fds()}, "
                      f"{max(0.0, deadline - time.monotonic()) / 60:.1f} min left", flush=True)
        finally:
            sampler.stop()
            if recorder is not None:
                recorder.close()
        size_mb = (Path(tmp) / "soak.mcap").stat().st_size / 1e6 if record else 0.0
    return summarise(sampler.rows, laps, lap_s, size_mb, max(warmup_s, lap_s), scene.renderer.nbytes / 2**20)


def summarise(rows: list[dict], laps: list[dict], lap_s: float, recording_mb: float, warmup_s: float,
              sim_world_mb: float) -> dict:
    """The run's figures; ``sim_world_mb``: what the simulated world holds in this process (its
    renderer's arrays, :attr:`hil_mocks.render.FrameRenderer.nbytes`), which a vehicle does not
    have: the onboard loop's own resident memory is the process's less that."""
    t = np.array([r["t_s"] for r in rows])
    after = t >= warmup_s
    fit = {key: slope_per_hour(t[after], np.array([r[key] for r in rows], dtype=float)[after])
           for key in ("rss_mb", "heap_in_use_mb", "heap_free_mb", "fds", "threads", "latency_ms")}
    rss = np.array([r["rss_mb"] for r in rows], dtype=float)
    rss_median = float(np.median(rss[after])) if after.any() else None
    return {"rss_median_after_warmup_mb": rss_median, "sim_world_mb": sim_world_mb,
            "loop_rss_median_after_warmup_mb": None if rss_median is None else rss_median - sim_world_mb,
            "samples": rows, "laps": laps, "lap_s": lap_s, "recording_mb": recording_mb, "warmup_s": warmup_s,
            "duration_min": float(t[-1] / 60) if len(t) else 0.0, "slopes_per_hour": fit,
            "rss_slope_interval_per_hour": slope_interval_per_hour(t[after], rss[after]),
            "rss_window_medians_mb": window_medians(t, rss, warmup_s),
            "queue_max": max((r["queue"] for r in rows), default=0),
            "rss_first_mb": rows[0]["rss_mb"] if rows else None, "rss_last_mb": rows[-1]["rss_mb"] if rows else None}


def _first_last(result: dict, key: str) -> str:
    rows = result["samples"]
    if not rows or not np.isfinite(rows[0].get(key, np.nan)):
        return "-"
    return f"{rows[0][key]:.0f} -> {rows[-1][key]:.0f} MB"


def _mb(value: float | None) -> str:
    return "-" if value is None else f"{value:.0f} MB"


def report(result: dict) -> str:
    s = result["slopes_per_hour"]

    def fmt(v: float | None, unit: str) -> str:
        return "-" if v is None else f"{v:+.2f} {unit}"

    interval = result.get("rss_slope_interval_per_hour")
    windows = " / ".join(f"{v:.0f}" for v in result.get("rss_window_medians_mb", []))
    rows = [["resident memory", f"{result['rss_first_mb']:.0f} -> {result['rss_last_mb']:.0f} MB",
             fmt(s["rss_mb"], "MB/h") + ("" if interval is None else
                                        f" (95 % interval {interval[0]:+.1f} to {interval[1]:+.1f})")],
            ["resident memory, 5-min medians after the warm-up", f"{windows} MB" if windows else "-", ""],
            ["resident memory, median after the warm-up", _mb(result.get("rss_median_after_warmup_mb")), ""],
            ["of it the simulated world (its renderer's arrays)", _mb(result.get("sim_world_mb")), ""],
            ["the onboard loop's: the median less the simulated world",
             _mb(result.get("loop_rss_median_after_warmup_mb")), ""],
            ["heap in use (glibc)", _first_last(result, "heap_in_use_mb"), fmt(s.get("heap_in_use_mb"), "MB/h")],
            ["heap free, held by the arenas", _first_last(result, "heap_free_mb"), fmt(s.get("heap_free_mb"), "MB/h")],
            ["open file descriptors", f"{result['samples'][0]['fds']} -> {result['samples'][-1]['fds']}",
             fmt(s["fds"], "/h")],
            ["threads", f"{result['samples'][0]['threads']} -> {result['samples'][-1]['threads']}",
             fmt(s["threads"], "/h")],
            ["frame-to-map latency (median per sample)", "", fmt(s["latency_ms"], "ms/h")],
            ["queue depth (max)", str(result["queue_max"]), ""]]
    out = [f"Soak: {result['duration_min']:.1f} min, {len(result['laps'])} laps of {result['lap_s']:.0f} s, "
           f"recording {result['recording_mb']:.0f} MB "
           f"(the first {result['warmup_s'] / 60:.1f} min left out of the slopes)",
           markdown_table(["quantity", "first -> last", "slope"], rows), "",
           markdown_table(["lap", "frames", "dropped", "latency ms (median)", "AUC 5 s (mean)", "RSS MB", "fds",
                           "heap trims (ms)"],
                          [[lap["lap"], lap["frames"], lap["frames_dropped"], lap["latency_ms_median"],
                            lap["auc_5s_mean"] if lap["auc_5s_mean"] is not None else "-", lap["rss_mb"], lap["fds"],
                            f"{lap.get('heap_trims', 0)} ({lap.get('heap_trim_ms', 0.0):.1f})"]
                           for lap in result["laps"]])]
    if result.get("abba_frames"):
        ab = result["abba_frames"]
        out += ["", markdown_table(["heap (ABBA laps after the warm-up)", "frames per lap", "median"],
                                   [[name, ", ".join(map(str, ab[key])), float(np.median(ab[key]))]
                                    for name, key in (("trimmed", "trimmed"), ("never trimmed", "never"))])]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=30.0, help="how long to drive (default 30)")
    ap.add_argument("--lap-s", type=float, default=120.0, help="longest lap, seconds (default: the route)")
    ap.add_argument("--sample-s", type=float, default=5.0, help="sampling period, seconds")
    ap.add_argument("--warmup-min", type=float, default=5.0, help="left out of the slopes (default 5)")
    ap.add_argument("--no-record", action="store_true", help="no recorder (its memory told from the pipeline's)")
    ap.add_argument("--json", default=None, help="results name under bench/results (default soak, soak_quick)")
    ap.add_argument("--quick", action="store_true", help="4 minutes, 40 s laps, 1 min warm-up (a smoke run)")
    ap.add_argument("--arenas", type=int, default=DEFAULT_ARENAS,
                    help=f"glibc malloc arenas, as python -m onboard caps them "
                         f"(default {DEFAULT_ARENAS}; 0: glibc's own)")
    ap.add_argument("--mmap-threshold", type=int, default=0,
                    help=f"bytes: blocks of this size and more mapped on their own, e.g. {DEFAULT_MMAP_THRESHOLD} "
                         f"(default 0: glibc's own, which rises as large blocks are freed, "
                         f"as python -m onboard leaves it)")
    ap.add_argument("--heap-trim-s", type=float, default=HEAP_TRIM_S,
                    help=f"seconds between two trims of the heap's free pages, as python -m onboard's runtime "
                         f"(default {HEAP_TRIM_S:g}; 0: never)")
    ap.add_argument("--abba", action="store_true",
                    help="after a warm-up lap, laps trimmed and not in the order ABBA; frames per lap of each")
    args = ap.parse_args(argv)
    if args.quick:
        args.minutes, args.lap_s, args.sample_s, args.warmup_min = 4.0, 40.0, 2.0, 1.0
    single_thread()
    keep_out()  # as python -m onboard does: no pandas (onboard.service.lean_imports)
    arenas = limit_malloc_arenas(args.arenas) if args.arenas > 0 else None
    threshold = fix_mmap_threshold(args.mmap_threshold) if args.mmap_threshold > 0 else None
    result = run(args.minutes, args.lap_s, args.sample_s, 60.0 * args.warmup_min, not args.no_record,
                 args.heap_trim_s, args.abba)
    result["malloc_arenas"], result["mmap_threshold"], result["recorder"] = arenas, threshold, not args.no_record
    result["heap_trim_s"], result["abba_frames"] = args.heap_trim_s, abba_frames(result["laps"]) if args.abba else None
    print(report(result))
    path = write_json(args.json or "soak" + ("_quick" if args.quick else ""), result)
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
