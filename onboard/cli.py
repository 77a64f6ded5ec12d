"""``inbc-onboard`` / ``python -m onboard``: run on a vehicle, on the simulated vehicle, or replay.

    python -m onboard                       # = sim: the simulated drive (T1, T2, T3 and back)
    python -m onboard sim [--duration S] [--camera-fps F] [--model M] [--out DIR] [--config TOML]
    python -m onboard run --config vehicle.toml [--model M] [--duration S]
    python -m onboard replay RECORDING [--out DIR]
    python -m onboard model merge A.safetensors B.safetensors ... -o fleet.safetensors

Every mode writes into the output directory (``out/`` by default): the overlay video, the MCAP
recording (live modes), the model (``model.safetensors``, loadable with ``--model`` at the next
start; ``--fleet-prior M`` keeps a model as a frozen fleet prior, docs/fleet-model.md) and, when ground truth is present (the simulation), the paper's Figs. 7 and 8, ROC curves
and ``summary.json``; the summary table is printed at the end.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from onboard.config import Config, config_from_dict, load_config, to_dict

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


def run_sim(cfg: Config, *, model: str | None = None, faults: bool | None = None) -> dict[str, Any]:
    """The simulated drive over the real drivers; returns the summary (also in ``summary.json``)."""
    import torch

    from drivers.base import MessageSink
    from onboard.outputs import RunOutputs
    from onboard.pipeline import Pipeline
    from onboard.recording import Recorder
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
    recorder = Recorder(out_dir / "drive.mcap", metadata={"config": json.dumps(to_dict(cfg)), "mode": "sim"}) \
        if cfg.output.record else None
    outputs = RunOutputs(out_dir, [lr.name for lr in pipeline.learners], video=cfg.output.video,
                         video_every=cfg.output.video_every, fps=cfg.sim.camera_fps)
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
        "recording": str(recorder.path) if recorder is not None else None,
    }
    return _finish(pipeline, outputs, out_dir, cfg, extra)


def replay(recording: str | Path, out_dir: str | Path | None = None, *, model: str | None = None,
           collect: list | None = None, fleet_prior: str | None = None) -> dict[str, Any]:
    """Feed a recording's inputs to a fresh pipeline (its recorded configuration); same outputs."""
    import torch

    from onboard.outputs import RunOutputs
    from onboard.pipeline import Pipeline
    from onboard.recording import read_inputs, read_metadata
    from onboard.runtime import process
    from onboard.sim import default_camera

    torch.set_num_threads(1)
    meta = read_metadata(recording)
    cfg = config_from_dict(json.loads(meta["config"])) if "config" in meta else Config()
    out = Path(out_dir) if out_dir is not None else Path(cfg.output.directory) / "replay"
    cfg = cfg.replace(output={"directory": str(out)}, **({"learner": {"fleet_prior": str(fleet_prior)}} if fleet_prior else {}))
    out.mkdir(parents=True, exist_ok=True)
    pipeline = Pipeline(cfg, default_camera(cfg))
    if model:
        pipeline.load_model(model)
    outputs = RunOutputs(out, [lr.name for lr in pipeline.learners], video=cfg.output.video,
                         video_every=cfg.output.video_every, fps=cfg.camera.fps if meta.get("mode") != "sim" else cfg.sim.camera_fps)
    start = time.monotonic()
    last_report = start
    for msg in read_inputs(recording):
        outs = process(pipeline, msg, None, outputs)
        if collect is not None:
            collect.extend(outs)
        if time.monotonic() - last_report > 5.0:
            last_report = time.monotonic()
            _log(f"replay: {outputs.frames} frames, {pipeline.stats.messages} messages")
    return _finish(pipeline, outputs, out, cfg, {"mode": "replay", "recording": str(recording),
                                                  "wall_s": round(time.monotonic() - start, 1)})


def run_vehicle(cfg: Config, *, model: str | None = None, duration: float | None = None) -> dict[str, Any]:
    """The loop on real hardware: the configured ports, CAN bus and camera, until Ctrl-C."""
    import torch

    from drivers.base import MessageSink
    from drivers.bumper import BumperConfig, BumperDriver
    from drivers.camera import CameraDriver, ImageFolderSource, VideoCaptureSource
    from drivers.can_wheels import CanWheelsConfig, CanWheelsDriver
    from drivers.gnss import GnssConfig, GnssDriver
    from drivers.vectornav import VectorNavConfig, VectorNavDriver
    from onboard.outputs import RunOutputs
    from onboard.pipeline import Pipeline
    from onboard.recording import Recorder
    from onboard.runtime import Runtime
    from onboard.sim import default_camera

    torch.set_num_threads(1)
    out_dir = Path(cfg.output.directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    camera = default_camera(cfg)
    pipeline = Pipeline(cfg, camera)
    if model:
        pipeline.load_model(model)
    sink = MessageSink(maxsize=200_000)
    c = cfg
    can_kw: dict[str, Any] = {"channel": c.can.channel, "interface": c.can.interface, "name": "wheels",
                              "ticks_per_rev": float(c.vehicle.ticks_per_rev), "wheel_radius_m": c.vehicle.wheel_radius_m,
                              "stale_timeout_s": c.can.stale_timeout_s}
    if c.can.dbc:
        can_kw["dbc"] = c.can.dbc
    drivers = [
        VectorNavDriver(VectorNavConfig(port=c.imu.port, baudrate=c.imu.baudrate, stale_timeout_s=c.imu.stale_timeout_s), sink=sink),
        BumperDriver(BumperConfig(port=c.bumper.port, baudrate=c.bumper.baudrate,
                                  stale_timeout_s=c.bumper.stale_timeout_s, emit_every_message=True), sink=sink),
        CanWheelsDriver(CanWheelsConfig(**can_kw), sink=sink),
    ]
    if c.gnss.enabled:
        drivers.append(GnssDriver(GnssConfig(port=c.gnss.port, baudrate=c.gnss.baudrate), sink=sink))
    src = c.camera.source
    source = (VideoCaptureSource(int(src), width=camera.width, height=camera.height, fps=c.camera.fps) if src.isdigit()
              else ImageFolderSource(src, fps=c.camera.fps) if Path(src).is_dir() else VideoCaptureSource(src, fps=c.camera.fps))
    drivers.append(CameraDriver(source, sink=sink))
    recorder = Recorder(out_dir / "drive.mcap", metadata={"config": json.dumps(to_dict(cfg)), "mode": "run"}) \
        if cfg.output.record else None
    outputs = RunOutputs(out_dir, [lr.name for lr in pipeline.learners], video=cfg.output.video,
                         video_every=cfg.output.video_every, fps=c.camera.fps)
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
    run = sub.add_parser("run", help="on a vehicle: drivers from the configuration")
    run.add_argument("--config", required=True, help="vehicle.toml (see onboard/vehicle.example.toml)")
    run.add_argument("--duration", type=float, help="stop after this many seconds (default: Ctrl-C)")
    rep = sub.add_parser("replay", help="feed a recording to a fresh pipeline: the same outputs")
    rep.add_argument("recording", help="an MCAP file written by sim or run")
    for p in (sim, run, rep):
        p.add_argument("--out", help="output directory (default: out/, replay: out/replay/)")
        p.add_argument("--model", help="start from a model saved by an earlier run (model.safetensors)")
        p.add_argument("--no-video", action="store_true", help="do not write the overlay video")
        p.add_argument("--fleet-prior", metavar="MODEL",
                       help="keep MODEL (e.g. fleet.safetensors) as a frozen fleet prior, the long-term memory "
                            "(learner.fleet_prior, docs/fleet-model.md)")
    for p in (sim, run):
        p.add_argument("--no-record", action="store_true", help="do not write the MCAP recording")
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
        if args.command == "model":
            from onboard.model_merge import merge_model_files

            summary = merge_model_files(args.models, args.out)
            for name, lr in summary["learners"].items():
                print(f"{name}: {lr['clusters_in']} clusters from {lr['files']} file(s) -> {lr['clusters_out']}, "
                      f"{lr['samples']} samples")
            print(f"projection {summary['projection']}; wrote {summary['model']}")
        elif args.command == "replay":
            replay(args.recording, args.out, model=args.model, fleet_prior=args.fleet_prior)
        elif args.command == "run":
            run_vehicle(_base_config(args), model=args.model, duration=args.duration)
        else:
            run_sim(_base_config(args), model=args.model, faults=not args.no_faults)
    except ValueError as exc:
        print(f"inbc-onboard: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
