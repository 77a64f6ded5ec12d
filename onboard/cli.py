"""``inbc-onboard`` / ``python -m onboard``: run on a vehicle, on the simulated vehicle, or replay.

    python -m onboard                       # = sim: the simulated drive (T1, T2, T3 and back)
    python -m onboard sim [--duration S] [--camera-fps F] [--model M] [--out DIR] [--config TOML]
                          [--seed N] [--route T1,T2,T3|shuffle] [--env-length M] [--direct]
                          [--robot car|small-diff]
    python -m onboard run --config vehicle.toml [--model M] [--duration S] [--allow-missing]
    python -m onboard replay RECORDING [PART ...] [--out DIR] [--no-video] [--live [HOST:PORT]]
    python -m onboard replay BAG --topics FILE.toml [--config C]   # a rosbag2 (see docs/recording.md)
    python -m onboard export-ros2 RECORDING OUT [--ros-version jazzy|humble]   # a rosbag2 (MCAP, CDR)
    python -m onboard recover RECORDING OUT            # a complete, indexed MCAP from a damaged one
    python -m onboard export-calibration-logs RECORDING OUT  # ticks.csv, imu.csv, gnss.csv for calibration
    python -m onboard fleet RECORDINGS... [--variant K=V,...] [--workers N] [--address A] [--sequential]
    python -m onboard model merge A.safetensors B.safetensors ... -o fleet.safetensors

``--live [HOST:PORT]`` (sim, run, replay; default 127.0.0.1:8765) serves the run to Foxglove
(WebSocket) while it is recorded. Exit codes: see :func:`main`.

Every mode writes into the output directory (``out/`` by default): the overlay video, the MCAP
recording (live modes), the model (``model.safetensors``, loadable with ``--model`` at the next
start; live modes also checkpoint it every ``output.checkpoint_s``; ``--fleet-prior M`` keeps a
model as a frozen fleet prior, docs/fleet-model.md), ``summary.json`` and, when
ground truth is present (the simulation), the paper's Figs. 7 and 8 and ROC curves; the summary
is printed at the end. SIGINT and SIGTERM finish the session the same way (exit 130 / 143); the
exit codes are listed in :func:`main`.
"""
from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path
from typing import Any

from onboard.config.vehicle import Config, load_config
from onboard.run.session import LiveDevices, log, model_path, run_live
from onboard.service.malloc_tuning import limit_malloc_arenas
from onboard.service.systemd import EXIT_DEVICE_MISSING, EXIT_TRUNCATED, EXIT_USAGE, StopSignals

__all__ = ["main", "run_sim"]


def _log(msg: str) -> None:
    log(msg)


def _base_config(args: argparse.Namespace) -> Config:
    cfg = load_config(args.config) if getattr(args, "config", None) else Config()
    if getattr(args, "robot", None):
        from onboard.simulation.robots import robot_config

        cfg = robot_config(cfg, args.robot)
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


def run_sim(cfg: Config, *, model: str | None = None, faults: bool | None = None,
            live: tuple[str, int] | None = None, stop: threading.Event | None = None,
            resumed: bool = False) -> dict[str, Any]:
    """The simulated drive over the real drivers; returns the summary (also in ``summary.json``)."""
    import torch

    from onboard.core.wiring import required_devices
    from onboard.run.live_queue import live_sink
    from onboard.simulation.drive import SimFaults, SimulatedDrive, build_scene

    torch.set_num_threads(1)
    stop = stop if stop is not None else threading.Event()
    start = time.monotonic()
    if cfg.runtime.drivers == "process":  # the emulators reach the drivers over python-can's in-process bus
        _log("runtime.drivers = 'process' is for run; the simulated drive's drivers are threads of this process")
    _log("building the simulated world (YCOR textures, cached after the first run) ...")
    scene = build_scene(cfg)
    if stop.is_set():
        _log("stopped before the drive started: nothing written")
        return {"mode": "sim", "exit_code": 0}
    drive_s = min(cfg.sim.max_duration_s, scene.route.length() / cfg.sim.speed_mps * 1.15 + 5)
    _log(f"world ready in {time.monotonic() - start:.1f} s; drive of about {drive_s:.0f} s "
         f"(route {scene.route.length():.0f} m at {cfg.sim.speed_mps} m/s), camera {cfg.sim.camera_fps:g} Hz")
    pipeline = _pipeline(cfg, scene.camera, model, resumed, scored=True)  # the world's truth scores it
    if model:
        _log(f"model loaded from {model}")
    sink = live_sink()
    use_faults = cfg.sim.faults if faults is None else faults
    vehicle = SimulatedDrive(scene, cfg, sink, faults=SimFaults.default_for(drive_s) if use_faults else None,
                               max_duration_s=drive_s, seed=cfg.sim.seed)
    names = ["imu", *(["bumper"] if vehicle.has_bumper else []), "wheels",
             *(["gnss"] if cfg.sim.gnss and cfg.gnss is not None else []), "camera"]
    devices = LiveDevices(
        names=names, required=[d for d in required_devices(cfg) if d in names],
        start=vehicle.start, stop=vehicle.stop, done=vehicle.done.is_set,
        counters=lambda: {n: d.stats.snapshot() for n, d in vehicle.drivers.items()},
        extra=lambda: {"wall_s": round(time.monotonic() - start, 1), "drive_s": round(vehicle.t_sim, 1),
                       "frames_rendered": vehicle.frames_rendered, "faults": vehicle.injected},
        fps=cfg.sim.camera_fps, duration_s=drive_s)
    return run_live(cfg, pipeline, sink, devices, mode="sim", stop=stop, camera=scene.camera, live=live)

def run_vehicle(cfg: Config, *, model: str | None = None, duration: float | None = None,
                live: tuple[str, int] | None = None, allow_missing: bool = False, startup_timeout_s: float = 5.0,
                stop: threading.Event | None = None, resumed: bool = False) -> dict[str, Any]:
    """The loop on real hardware: the configured ports, CAN bus and camera, until ``duration``
    or a stop signal. Every device is opened once first; a required one that cannot open ends
    the run before it starts (``exit_code`` 4) unless ``allow_missing``."""
    import torch

    from onboard.core.wiring import build_drivers, device_targets, required_devices, vehicle_camera
    from onboard.run.driver_process import RunDrivers
    from onboard.run.live_queue import live_sink
    from onboard.service.preflight import check_devices, silence_hint

    torch.set_num_threads(1)
    stop = stop if stop is not None else threading.Event()
    camera = vehicle_camera(cfg)
    pipeline = _pipeline(cfg, camera, model, resumed, scored=False)
    sink = live_sink()
    drivers = build_drivers(cfg, sink, camera=camera)
    targets = device_targets(cfg)
    required = [d for d in required_devices(cfg) if d in drivers]
    problems = check_devices(drivers, targets, cfg)
    for name, problem in problems.items():
        _log(("" if name in required else "(optional) ") + problem.line())
    missing = [n for n in problems if n in required]
    if missing and not allow_missing:
        _log(f"stopping: {', '.join(missing)} cannot open (exit {EXIT_DEVICE_MISSING}; "
             "--allow-missing runs without them)")
        cannot_open = {n: vars(p) for n, p in problems.items()}
        return {"mode": "run", "exit_code": EXIT_DEVICE_MISSING, "cannot_open": cannot_open}
    _log("devices open: " + ", ".join(f"{n} {t.where}" for n, t in targets.items() if n not in problems))
    try:
        run_drivers = RunDrivers.for_config(cfg, drivers, sink)
    except RuntimeError as exc:
        _log(f"stopping: {exc} (exit {EXIT_DEVICE_MISSING})")
        return {"mode": "run", "exit_code": EXIT_DEVICE_MISSING, "drivers_process": str(exc)}
    if run_drivers.process is not None:
        _log(f"drivers in their own process (pid {run_drivers.process.pid}): {', '.join(run_drivers.process.names)}")
    t0: list[float] = []

    def start() -> None:
        t0.append(time.monotonic())
        run_drivers.start()

    devices = LiveDevices(
        names=list(drivers), required=required, start=start, stop=run_drivers.stop,
        done=lambda: duration is not None and bool(t0) and time.monotonic() - t0[0] >= duration,
        counters=run_drivers.counters,
        extra=lambda: {"cannot_open": {n: vars(p) for n, p in problems.items()}} if problems else {},
        hint=lambda device: silence_hint(targets[device], cfg), fps=cfg.camera.fps, duration_s=duration)
    return run_live(cfg, pipeline, sink, devices, mode="run", stop=stop, allow_missing=allow_missing,
                    startup_timeout_s=startup_timeout_s, camera=camera, live=live)

def _file_commands(sub: Any) -> None:
    """The commands on a recording file: ``export-ros2``, ``recover``, ``export-calibration-logs``."""
    exp = sub.add_parser("export-ros2", help="write a recording as a rosbag2 (MCAP storage, CDR)")
    exp.add_argument("recording", help="an MCAP file written by sim or run")
    exp.add_argument("bag", help="the rosbag2 folder to create")
    exp.add_argument("--ros-version", choices=("jazzy", "humble"), default="jazzy",
                     help="rosbag2 metadata: jazzy (version 9, the default) or humble (version 8)")
    rec = sub.add_parser("recover", help="write what a damaged MCAP file holds as a complete, indexed one")
    rec.add_argument("recording", help="an MCAP file (cut by a kill, a power cut or a full disk, or corrupt)")
    rec.add_argument("out", help="the MCAP file to create (never overwritten)")
    cal = sub.add_parser("export-calibration-logs",
                         help="ticks.csv, imu.csv, gnss.csv from a recording, for python -m calibration")
    cal.add_argument("recording", help="an MCAP file written by run or sim")
    cal.add_argument("out", help="the folder to write the logs into")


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
    sim.add_argument("--robot", choices=("car", "small-diff"),
                     help="the simulated robot: car (default) or small-diff (no bumper, a velocity command)")
    sim.add_argument("--direct", action="store_true",
                     help="no drivers, no real-time pacing: the drive recorded straight from the truth to "
                          "OUT/drive.mcap (deterministic, as fast as the CPU allows; no faults), then replayed")
    run = sub.add_parser("run", help="on a vehicle: drivers from the configuration")
    run.add_argument("--config", required=True, help="vehicle.toml (see onboard/vehicle.example.toml)")
    run.add_argument("--duration", type=float, help="stop after this many seconds (default: SIGINT/SIGTERM)")
    run.add_argument("--allow-missing", action="store_true",
                     help="keep going when a required device cannot open or never delivers (default: exit 4 / 5)")
    run.add_argument("--startup-timeout", type=float, default=5.0, metavar="S",
                     help="a required device silent this long after the start never delivered (default 5)")
    rep = sub.add_parser("replay", help="feed a recording to a fresh pipeline: the same outputs")
    rep.add_argument("recording", nargs="+", help="an MCAP file written by sim or run (or its parts, in order), "
                     "or a rosbag2 folder with --topics")
    rep.add_argument("--topics", help="TOML mapping a rosbag2's topics to the inputs (docs/recording.md)")
    rep.add_argument("--config", help="TOML configuration (default: a recording's own, a rosbag2's the defaults)")
    _file_commands(sub)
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
        p.add_argument("--resume", action="store_true",
                       help="start from the model at output.model when there is one (the last checkpoint)")
    from onboard.fleet.ray_replay import add_arguments as fleet_arguments

    fleet_arguments(sub.add_parser("fleet", help="replay many recordings (x variants) on Ray: one table, one JSON"))
    mdl = sub.add_parser("model", help="model files: merge the models of several drives (the fleet model)")
    merge = mdl.add_subparsers(dest="model_command", required=True).add_parser(
        "merge", help="pool the INBC clusters of model files and run the merge test across them")
    merge.add_argument("models", nargs="+", help="model files written by sim, run or replay")
    merge.add_argument("-o", "--out", required=True, help="the merged model file")
    return ap


def _pipeline(cfg: Config, camera, model: str | None, resumed: bool, *, scored: bool):
    """The pipeline, from ``model`` when given. A resumed checkpoint that does not load is moved
    aside to ``NAME.bad`` (and said so) and the run starts afresh, so a service is not stuck
    restarting on a damaged file; a ``--model`` that does not load stops the run."""
    import os

    from onboard.core.wiring import build_pipeline

    try:
        return build_pipeline(cfg, camera, model, scored=scored)
    except Exception as exc:
        if not (resumed and model):
            raise
        bad = Path(model).with_name(Path(model).name + ".bad")
        os.replace(model, bad)
        _log(f"{model} does not load ({str(exc).splitlines()[0][:120]}): moved to {bad.name}, starting afresh")
        return build_pipeline(cfg, camera, None, scored=scored)


def _export_calibration_logs(args: argparse.Namespace) -> int:
    from onboard.recording.calibration_logs import export_calibration_logs

    done = export_calibration_logs(args.recording, args.out)
    for name, rows in done["files"].items():
        print(f"wrote {Path(args.out) / name}: {rows} rows")
    if done["modulus"] is not None:
        print(f"the tick counters wrap at {done['modulus']}: python -m calibration wheel-radius --modulus "
              f"{done['modulus']}")
    return 0


def _model_merge(args: argparse.Namespace) -> None:
    from onboard.fleet.merge import merge_model_files

    summary = merge_model_files(args.models, args.out)
    for name, lr in summary["learners"].items():
        print(f"{name}: {lr['clusters_in']} clusters from {lr['files']} file(s) -> {lr['clusters_out']}, "
              f"{lr['samples']} samples")
    print(f"projection {summary['projection']}; wrote {summary['model']}")


def _resumed(cfg: Config, args: argparse.Namespace) -> str | None:
    """``--model``, or with ``--resume`` the model at ``output.model`` when it exists."""
    if args.model or not args.resume:
        return args.model
    path = model_path(cfg, Path(cfg.output.directory))
    if path.is_file():
        _log(f"resuming from {path}")
        return str(path)
    _log(f"--resume: no model at {path} yet, starting afresh")
    return None


def main(argv: list[str] | None = None) -> int:
    """Exit codes: 0 the session finished (its duration, the route, the recording's end);
    2 a bad configuration, argument or input file, or data that is not there (the shared YCOR
    frames the simulated world is cut from), one line; ``fleet``: nothing replayed; 3 ``replay``,
    ``export-ros2`` or ``recover`` of a recording cut short, read as far as it goes, ``fleet``
    with some recordings truncated or failed; 4 a required device cannot open at start-up; 5 a
    required device opened but never delivered (4 and 5: ``run``, not with ``--allow-missing``);
    130 / 143 / 129 (128 + the signal) finished early by SIGINT / SIGTERM / SIGHUP.
    ``summary.json`` records the code returned."""
    limit_malloc_arenas()  # before any driver thread starts (onboard.service.malloc_tuning)
    args = _parser().parse_args(argv)
    if args.command is None:  # the embedded default
        args = _parser().parse_args(["sim", *(argv or [])])
    summary_json: str | None = None  # sim, run, replay: summary.json gets the exit code the process returns
    with StopSignals(say=_log) as signals:
        try:
            live = _checked_options(args)
            if args.command == "model":
                _model_merge(args)
                code = 0
            elif args.command == "export-calibration-logs":
                code = _export_calibration_logs(args)
            elif args.command in ("export-ros2", "recover"):
                from onboard.run.file_commands import export_ros2_command, recover_command

                code = (export_ros2_command(args.recording, args.bag, args.ros_version)
                        if args.command == "export-ros2" else recover_command(args.recording, args.out))
            elif args.command == "replay":
                from onboard.run.replay import replay

                fleet_prior = getattr(args, "fleet_prior", None)
                summary = replay(args.recording, args.out, model=args.model, video=False if args.no_video else None,
                                 topics=args.topics, live=live, stop=signals.stopping,
                                 config=load_config(args.config) if args.config else None,
                                 overrides={"learner": {"fleet_prior": fleet_prior}} if fleet_prior else None)
                code = EXIT_TRUNCATED if summary["truncated"] else 0
                summary_json = summary.get("summary_json")
            elif args.command == "fleet":
                from onboard.fleet.ray_replay import main as fleet_main

                code = fleet_main(args)
            elif args.command == "run":
                cfg = _base_config(args)
                summary = run_vehicle(cfg, model=_resumed(cfg, args), duration=args.duration, live=live,
                                      allow_missing=args.allow_missing, startup_timeout_s=args.startup_timeout,
                                      stop=signals.stopping, resumed=args.resume and not args.model)
                code, summary_json = summary["exit_code"], summary.get("summary_json")
            elif args.direct:
                from onboard.fleet.drives import run_direct

                run_direct(_base_config(args), model=args.model)
                code = 0
            else:
                cfg = _base_config(args)
                summary = run_sim(cfg, model=_resumed(cfg, args), faults=not args.no_faults, live=live,
                                  stop=signals.stopping, resumed=args.resume and not args.model)
                code, summary_json = summary["exit_code"], summary.get("summary_json")
        except (ValueError, FileNotFoundError) as exc:  # bad input, or data that is not there: one line
            print(f"inbc-onboard: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
    return _returned(signals.exit_code if signals.exit_code is not None else code, summary_json)


def _checked_options(args: argparse.Namespace) -> tuple[str, int] | None:
    """``--live`` parsed and ``--out`` (sim, run, replay) checked, before anything starts."""
    if args.command in ("sim", "run", "replay") and getattr(args, "out", None):
        from onboard.run.output_dir import check_output_dir

        check_output_dir(args.out)
    if getattr(args, "live", None) is None:
        return None
    from onboard.recording.sinks import parse_live

    return parse_live(args.live)


def _returned(code: int, summary_json: str | None) -> int:
    """``code``, recorded first in the session's ``summary.json`` when there is one."""
    if summary_json is not None:
        from onboard.run.session import record_exit_code

        record_exit_code(summary_json, code)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
