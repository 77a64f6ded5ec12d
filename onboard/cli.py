"""``inbc-onboard`` / ``python -m onboard``: run on a vehicle, on the simulated vehicle, or replay.

    python -m onboard                       # = sim: the simulated drive (T1, T2, T3 and back)
    python -m onboard sim [--duration S] [--camera-fps F] [--model M] [--out DIR] [--config TOML]
                          [--seed N] [--route T1,T2,T3|shuffle] [--env-length M] [--direct]
    python -m onboard run --config vehicle.toml [--model M] [--duration S]
    python -m onboard replay RECORDING [PART ...] [--out DIR] [--no-video] [--live [HOST:PORT]]
    python -m onboard replay BAG --topics FILE.toml   # a rosbag2 (see docs/recording.md)
    python -m onboard export-ros2 RECORDING OUT        # a recording as a rosbag2 (MCAP, CDR)
    python -m onboard fleet RECORDINGS... [--variant K=V,...] [--workers N] [--address A] [--sequential]
    python -m onboard model merge A.safetensors B.safetensors ... -o fleet.safetensors

``--live [HOST:PORT]`` (sim, run, replay; default 127.0.0.1:8765) serves the run to Foxglove
(WebSocket) while it is recorded. Exit codes: 0 done, 2 refused (one line on stderr), 3 a
truncated recording replayed as far as it goes (``onboard.replay``).

Every mode writes into the output directory (``out/`` by default): the overlay video, the MCAP
recording (live modes), the model (``model.safetensors``, loadable with ``--model`` at the next
start; ``--fleet-prior M`` keeps a model as a frozen fleet prior, docs/fleet-model.md) and, when ground truth is present (the simulation), the paper's Figs. 7 and 8, ROC curves
and ``summary.json``; the summary table is printed at the end.

Exit status 2: a configuration (``--config``, ``onboard/vehicle.example.toml``) or recording that
cannot be used, printed as one line ``inbc-onboard: error: <file>: <key>: <problem>``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from onboard.config import Config, load_config

__all__ = ["main", "replay", "run_sim"]


def _log(msg: str) -> None:
    print(f"[onboard] {msg}", file=sys.stderr, flush=True)


def _base_config(args: argparse.Namespace) -> Config:
    cfg = load_config(args.config) if getattr(args, "config", None) else Config()
    overrides: dict[str, Any] = {}
    if getattr(args, "camera_fps", None) is not None:
        overrides.setdefault("sim", {})["camera_fps"] = args.camera_fps
        overrides.setdefault("camera", {})["fps"] = args.camera_fps
    if getattr(args, "env_length", None) is not None:
        overrides.setdefault("sim", {})["env_length_m"] = args.env_length
    if getattr(args, "duration", None) is not None:
        overrides.setdefault("sim", {})["max_duration_s"] = args.duration
    for key in ("seed", "route"):
        if getattr(args, key, None) is not None:
            overrides.setdefault("sim", {})[key] = getattr(args, key)
    if getattr(args, "out", None):
        overrides.setdefault("output", {})["directory"] = args.out
    if getattr(args, "no_video", False):
        overrides.setdefault("output", {})["video"] = False
    if getattr(args, "no_record", False):
        overrides.setdefault("output", {})["record"] = False
    if getattr(args, "fleet_prior", None):
        overrides.setdefault("learner", {})["fleet_prior"] = args.fleet_prior
    return cfg.replace(**overrides) if overrides else cfg


def _finish(pipeline, outputs, out_dir: Path, cfg: Config, extra: dict[str, Any]) -> dict[str, Any]:
    summary = outputs.finish()
    summary.update(extra)
    model_path = Path(cfg.output.model)
    model_path = model_path if model_path.is_absolute() else out_dir / model_path
    try:
        summary["model"] = str(pipeline.save_model(model_path))
    except ValueError as exc:  # nothing learned (e.g. a drive too short to fit the projector)
        summary["model"] = f"not saved: {exc}"
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    print(outputs.table(summary))
    s = pipeline.stats
    print(f"\nframes processed {summary['frames']}, labelling paused on {summary['paused_frames']}; "
          f"samples +{s.samples_traversable} traversable / -{s.samples_non_traversable} non-traversable, "
          f"{s.samples_discarded_stale} discarded while inputs were stale; events {s.events}")
    if summary.get("frame_ms_median") is not None:
        print(f"pipeline per frame: median {summary['frame_ms_median']:.0f} ms, p95 {summary['frame_ms_p95']:.0f} ms")
    for key in ("fps", "latency_ms_median", "frames_dropped", "wall_s", "drivers", "faults"):
        if key in summary:
            print(f"{key}: {summary[key]}")
    print("outputs: " + ", ".join(summary["files"] + [summary["model"]]))
    return summary


def run_sim(cfg: Config, *, model: str | None = None, faults: bool | None = None,
            live: tuple[str, int] | None = None) -> dict[str, Any]:
    """The simulated drive over the real drivers; returns the summary (also in ``summary.json``)."""
    import torch

    from drivers.base import MessageSink
    from onboard.outputs import GridExtent, RunOutputs
    from onboard.pipeline import Pipeline
    from onboard.recording import recorder_for
    from onboard.runtime import Runtime
    from onboard.sim import SimFaults, SimulatedVehicle, build_scene

    torch.set_num_threads(1)
    start = time.monotonic()
    out_dir = Path(cfg.output.directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    _log("building the simulated world (YCOR textures, cached after the first run) ...")
    scene = build_scene(cfg)
    drive_s = min(cfg.sim.max_duration_s, scene.route.length() / cfg.sim.speed_mps * 1.15 + 5)
    _log(f"world ready in {time.monotonic() - start:.1f} s; drive of about {drive_s:.0f} s "
         f"(route {scene.route.length():.0f} m at {cfg.sim.speed_mps} m/s), camera {cfg.sim.camera_fps:g} Hz")
    pipeline = Pipeline(cfg, scene.camera)
    if model:
        pipeline.load_model(model)
        _log(f"model loaded from {model}")
    sink = MessageSink(maxsize=200_000)
    recorder = recorder_for(cfg, out_dir, "sim", scene.camera, live)
    outputs = RunOutputs(out_dir, [lr.name for lr in pipeline.learners], video=cfg.output.video,
                         video_every=cfg.output.video_every, fps=cfg.sim.camera_fps, grid=GridExtent.of(cfg.grid))
    use_faults = cfg.sim.faults if faults is None else faults
    vehicle = SimulatedVehicle(scene, cfg, sink, faults=SimFaults.default_for(drive_s) if use_faults else None,
                               max_duration_s=drive_s, seed=cfg.sim.seed)
    runtime = Runtime(pipeline, sink, recorder=recorder, outputs=outputs, status=vehicle.status)
    t_drive = time.monotonic()
    try:
        vehicle.start()
        runtime.run(done=vehicle.done.is_set)
    finally:
        vehicle.stop()
        if recorder is not None:
            recorder.close()
    wall = time.monotonic() - t_drive
    lat = sorted(runtime.stats.latency_s)
    extra = {
        "mode": "sim", "wall_s": round(time.monotonic() - start, 1), "drive_s": round(vehicle.t_sim, 1),
        "fps": round(runtime.stats.frames / max(wall, 1e-9), 2), "frames_rendered": vehicle.frames_rendered,
        "frames_dropped": runtime.stats.frames_dropped,
        "latency_ms_median": round(1e3 * lat[len(lat) // 2], 1) if lat else None,
        "drivers": {n: d.stats.snapshot() for n, d in vehicle.drivers.items()},
        "faults": vehicle.injected,
        "recording": [str(p) for p in recorder.paths] if recorder is not None else None,
    }
    return _finish(pipeline, outputs, out_dir, cfg, extra)


def replay(recording, out_dir: str | Path | None = None, **kw: Any) -> dict[str, Any]:
    """:func:`onboard.replay.replay` (a recording's inputs fed to a fresh pipeline)."""
    from onboard.replay import replay as _replay

    return _replay(recording, out_dir, **kw)


def run_vehicle(cfg: Config, *, model: str | None = None, duration: float | None = None,
                live: tuple[str, int] | None = None) -> dict[str, Any]:
    """The loop on real hardware: the configured ports, CAN bus and camera, until Ctrl-C."""
    import torch

    from drivers.base import MessageSink
    from onboard.camera_setup import camera_model, frame_size_of
    from onboard.config_drivers import make_drivers
    from onboard.outputs import GridExtent, RunOutputs
    from onboard.pipeline import Pipeline
    from onboard.recording import recorder_for
    from onboard.runtime import Runtime

    torch.set_num_threads(1)
    out_dir = Path(cfg.output.directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    camera = camera_model(cfg, frame_size_of(cfg.camera.source))
    pipeline = Pipeline(cfg, camera)
    if model:
        pipeline.load_model(model)
    sink = MessageSink(maxsize=200_000)
    c = cfg
    drivers = list(make_drivers(cfg, sink, camera_size=(camera.width, camera.height)).values())
    recorder = recorder_for(cfg, out_dir, "run", camera, live)
    outputs = RunOutputs(out_dir, [lr.name for lr in pipeline.learners], video=cfg.output.video,
                         video_every=cfg.output.video_every, fps=c.camera.fps, grid=GridExtent.of(cfg.grid))
    runtime = Runtime(pipeline, sink, recorder=recorder, outputs=outputs)
    end = None if duration is None else time.monotonic() + duration
    try:
        for d in drivers:
            d.start()
        runtime.run(done=lambda: end is not None and time.monotonic() >= end)
    except KeyboardInterrupt:
        _log("stopping (Ctrl-C)")
    finally:
        for d in drivers:
            d.stop()
        if recorder is not None:
            recorder.close()
    return _finish(pipeline, outputs, out_dir, cfg, {"mode": "run", "drivers": {d.name: d.stats.snapshot() for d in drivers}})


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="inbc-onboard", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command")
    sim = sub.add_parser("sim", help="the simulated drive over the real drivers (the default)")
    sim.add_argument("--config", help="TOML configuration (defaults: the simulated vehicle)")
    sim.add_argument("--duration", type=float, help="stop the drive after this many seconds")
    sim.add_argument("--camera-fps", type=float, help="camera frame rate of the simulated camera")
    sim.add_argument("--env-length", type=float, help="length of each environment T1, T2, T3 (m)")
    sim.add_argument("--no-faults", action="store_true", help="no IMU stall, bumper unplug, CAN garbage")
    sim.add_argument("--seed", type=int, help="draws the world's layout, the textures' YCOR patches, the noise")
    sim.add_argument("--route", help="the environments' order, e.g. T2,T3,T1, or shuffle (drawn from the seed)")
    sim.add_argument("--direct", action="store_true",
                     help="no drivers, no real-time pacing: the drive recorded straight from the truth to "
                          "OUT/drive.mcap (deterministic, as fast as the CPU allows; no faults), then replayed")
    run = sub.add_parser("run", help="on a vehicle: drivers from the configuration")
    run.add_argument("--config", required=True, help="vehicle.toml (see onboard/vehicle.example.toml)")
    run.add_argument("--duration", type=float, help="stop after this many seconds (default: Ctrl-C)")
    rep = sub.add_parser("replay", help="feed a recording to a fresh pipeline: the same outputs")
    rep.add_argument("recording", nargs="+", help="an MCAP file written by sim or run (or its parts, in order), "
                     "or a rosbag2 folder with --topics")
    rep.add_argument("--topics", help="TOML mapping a rosbag2's topics to the inputs (docs/recording.md)")
    exp = sub.add_parser("export-ros2", help="write a recording as a rosbag2 (MCAP storage, CDR)")
    exp.add_argument("recording", help="an MCAP file written by sim or run")
    exp.add_argument("bag", help="the rosbag2 folder to create")
    for p in (sim, run, rep):
        p.add_argument("--out", help="output directory (default: out/, replay: out/replay/)")
        p.add_argument("--model", help="start from a model saved by an earlier run (model.safetensors)")
        p.add_argument("--no-video", action="store_true", help="do not write the overlay video")
        p.add_argument("--fleet-prior", metavar="MODEL",
                       help="keep MODEL (e.g. fleet.safetensors) as a frozen fleet prior, the long-term memory "
                            "(learner.fleet_prior, docs/fleet-model.md)")
        p.add_argument("--live", nargs="?", const="", metavar="HOST:PORT",
                       help="serve the run to Foxglove over WebSocket (default 127.0.0.1:8765)")
    for p in (sim, run):
        p.add_argument("--no-record", action="store_true", help="do not write the MCAP recording")
    from onboard.fleet import add_arguments as fleet_arguments

    fleet_arguments(sub.add_parser("fleet", help="replay many recordings (x variants) on Ray: one table, one JSON"))
    mdl = sub.add_parser("model", help="model files: merge the models of several drives (the fleet model)")
    merge = mdl.add_subparsers(dest="model_command", required=True).add_parser(
        "merge", help="pool the INBC clusters of model files and run the merge test across them")
    merge.add_argument("models", nargs="+", help="model files written by sim, run or replay")
    merge.add_argument("-o", "--out", required=True, help="the merged model file")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command is None:  # the embedded default
        args = _parser().parse_args(["sim", *(argv or [])])
    try:
        live = None
        if getattr(args, "live", None) is not None:
            from onboard.sinks import parse_live

            live = parse_live(args.live)
        if args.command == "model":
            from onboard.model_merge import merge_model_files

            summary = merge_model_files(args.models, args.out)
            for name, lr in summary["learners"].items():
                print(f"{name}: {lr['clusters_in']} clusters from {lr['files']} file(s) -> {lr['clusters_out']}, "
                      f"{lr['samples']} samples")
            print(f"projection {summary['projection']}; wrote {summary['model']}")
        elif args.command == "replay":
            summary = replay(args.recording, args.out, model=args.model, video=False if args.no_video else None,
                             topics=args.topics, live=live,
                             overrides={"learner": {"fleet_prior": args.fleet_prior}} if args.fleet_prior else None)
            return 3 if summary["truncated"] else 0
        elif args.command == "export-ros2":
            from onboard.ros2 import export_ros2

            export_ros2(args.recording, args.bag)
        elif args.command == "run":
            run_vehicle(_base_config(args), model=args.model, duration=args.duration, live=live)
        elif args.command == "fleet":
            from onboard.fleet import main as fleet_main

            fleet_main(args)
        elif args.direct:
            from onboard.fleet_data import run_direct

            run_direct(_base_config(args), model=args.model)
        else:
            run_sim(_base_config(args), model=args.model, faults=not args.no_faults, live=live)
    except ValueError as exc:
        print(f"inbc-onboard: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
