"""The pipeline thread's CPU per frame, with the worker's part done ahead as the runtime does it.

    python -m bench.pipeline_thread [--seconds 40] [--fps 10] [--rounds 3] [--variant "learner.knn_refit_s=0" ...]
                                    [--profile 30] [--json pipeline_thread]

``bench.loop`` measures the whole loop in real time, and its rate moves with whatever else the
shared machine runs. This measures the part that limits it: the work left on the pipeline thread
once the runtime's worker has computed a frame's superpixels, features and adjacency
(:func:`onboard.run.runtime.presegment`). The simulated drive's messages (``direct_drive``, every
sensor, the camera at ``--fps``) are made first, every frame with its worker's part; then a fresh
pipeline is fed them in order and the CPU time of the process (``time.process_time``: one thread
runs) is divided by the frames it processed, the first 10 s (the warm-up) left out. Variants run
interleaved, ``--rounds`` times each; medians reported:

- ``worker ahead``: what the runtime feeds (``SegmentedFrame`` with features and adjacency).
- ``adjacency on the pipeline thread``: the same frames without the adjacency, which the pipeline
  then computes itself.
- each ``--variant`` (``section.key=value`` overrides, as ``bench.drive_ab`` takes them): the
  worker-ahead frames fed to a pipeline with that configuration.

The per-frame figure includes the sensor messages between frames (learning, the estimator, the
footprint), as on the vehicle. Markdown on stdout, ``bench/results/pipeline_thread.json``. One
torch thread.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import time
from pathlib import Path

import numpy as np

from bench._common import markdown_table, parse_variants, single_thread, write_json

VARIANTS = ("worker ahead", "adjacency on the pipeline thread")
WARMUP_S = 10.0


def drive_messages(seconds: float, fps: float):
    from drivers.messages import CameraFrame
    from onboard.config.vehicle import Config
    from onboard.core.pipeline import Pipeline
    from onboard.run.runtime import presegment
    from onboard.simulation.drive import build_scene, direct_drive

    cfg = Config().replace(sim={"camera_fps": fps}, camera={"fps": fps})
    scene = build_scene(cfg)
    worker = Pipeline(cfg, scene.camera)  # its segment / features / adjacency are pure functions
    msgs = [presegment(worker, m, None).segmented if isinstance(m, CameraFrame) else m
            for m in direct_drive(scene, cfg, t_end=seconds)]
    return cfg, scene, msgs


def cpu_ms_per_frame(cfg, scene, msgs: list, variant: str, overrides: dict | None = None) -> tuple[float, int]:
    from onboard.core.frames import FrameResult, SegmentedFrame
    from onboard.core.pipeline import Pipeline

    if overrides:
        cfg = cfg.replace(**overrides)
    if variant == "adjacency on the pipeline thread":
        msgs = [dataclasses.replace(m, adjacency=None) if isinstance(m, SegmentedFrame) else m for m in msgs]
    pipe = Pipeline(cfg, scene.camera)
    start = next(i for i, m in enumerate(msgs) if m.t_host >= WARMUP_S)
    for m in msgs[:start]:
        pipe.feed(m)
    frames, c0 = 0, time.process_time()
    for m in msgs[start:]:
        frames += sum(isinstance(o, FrameResult) for o in pipe.feed(m))
    return 1e3 * (time.process_time() - c0) / max(frames, 1), frames


def profile(cfg, scene, msgs: list, top: int) -> None:
    """``cProfile`` of a default pipeline fed the drive after the warm-up: the ``top`` functions by
    cumulative time, per processed frame."""
    import cProfile
    import pstats

    from onboard.core.frames import FrameResult
    from onboard.core.pipeline import Pipeline

    pipe = Pipeline(cfg, scene.camera)
    start = next(i for i, m in enumerate(msgs) if m.t_host >= WARMUP_S)
    for m in msgs[:start]:
        pipe.feed(m)
    frames, prof = 0, cProfile.Profile()
    prof.enable()
    for m in msgs[start:]:
        frames += sum(isinstance(o, FrameResult) for o in pipe.feed(m))
    prof.disable()
    stats = pstats.Stats(prof).sort_stats("cumulative")
    print(f"\ncProfile, {frames} frames: function, calls, cumulative ms per frame")
    ranked = sorted(stats.stats.items(), key=lambda kv: -kv[1][3])[:top]  # type: ignore[attr-defined]
    for (path, line, name), (_, calls, _, cum, _) in ranked:
        print(f"{cum * 1e3 / max(frames, 1):8.2f}  {calls:7d}  {Path(path).name}:{line}({name})")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=40.0, help="drive length, s (the first 10 s are warm-up)")
    ap.add_argument("--fps", type=float, default=10.0, help="camera rate of the drive (default 10)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", default="pipeline_thread", help="bench/results/<name>.json")
    ap.add_argument("--profile", type=int, default=0, metavar="N",
                    help="also profile one default pipeline over the drive (cProfile) and print its N largest")
    ap.add_argument("--variant", action="append", default=[], metavar="OVERRIDES",
                    help='another configuration, worker ahead: "section.key=value, ..."')
    args = ap.parse_args(argv)
    if args.seconds <= WARMUP_S + 1:
        ap.error(f"--seconds must exceed the {WARMUP_S:g} s warm-up")
    variants: dict[str, tuple[str, dict | None]] = {v: (v, None) for v in VARIANTS}
    variants.update({text: ("worker ahead", over) for text, over in parse_variants(ap, args.variant).items()})
    single_thread()
    cfg, scene, msgs = drive_messages(args.seconds, args.fps)
    runs: dict[str, list[float]] = {v: [] for v in variants}
    frames = 0
    for r in range(args.rounds):
        for v, (feed, overrides) in variants.items():
            ms, frames = cpu_ms_per_frame(cfg, scene, msgs, feed, overrides)
            runs[v].append(ms)
            print(f"round {r + 1}: {v}: {ms:.1f} ms/frame", flush=True)
    if args.profile:
        profile(cfg, scene, msgs, args.profile)
    rows = [[v, f"{np.median(runs[v]):.1f}", ", ".join(f"{x:.1f}" for x in runs[v])] for v in variants]
    print(f"\nPipeline thread, CPU ms per frame ({frames} frames at {args.fps:g} Hz after a {WARMUP_S:g} s warm-up, "
          f"load average {os.getloadavg()[0]:.1f})")
    print(markdown_table(["variant", "median", "rounds"], rows))
    path = write_json(args.json, {"seconds": args.seconds, "fps": args.fps, "frames": frames,
                                          "cpu_ms_per_frame": runs, "load_average": os.getloadavg()[0]})
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
