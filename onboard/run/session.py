"""A session from start to finish: shared by the vehicle (``run``), the simulation (``sim``) and replay.

:func:`run_live` runs the loop of a live session: it opens the recording and the outputs,
cleans what an interrupted save left, starts the devices, runs the
:class:`~onboard.run.runtime.Runtime` with a :class:`~onboard.service.supervisor.Supervisor` until the
devices are done, the duration is up, a stop signal arrives or a required device stays silent,
then stops the devices and closes the recording (its footer written) whatever happened.
:func:`finish_session` then writes the model and ``summary.json`` and prints the summary: the
metrics table, the devices' events and the drivers' counters as tables.
"""
from __future__ import annotations

import json
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from calibration.files import atomic_write_text
from inbc.model_file import clean_orphans
from onboard.config.vehicle import Config
from onboard.service.health import DeviceMonitor, counters_table
from onboard.service.systemd import Checkpointer, Watchdog

__all__ = ["LiveDevices", "fault_line", "finish_session", "log", "model_path", "record_exit_code", "run_live"]


def log(msg: str) -> None:
    print(f"[onboard] {msg}", file=sys.stderr, flush=True)


def model_path(cfg: Config, out_dir: Path) -> Path:
    p = Path(cfg.output.model)
    return p if p.is_absolute() else out_dir / p


@dataclass
class LiveDevices:
    """The devices of a live session, however they are made (real drivers, the simulated vehicle).

    ``names``: every device; ``required``: those the run cannot do without; ``start``/``stop``:
    start and stop them all; ``done``: true when they have nothing more to deliver (the simulated
    route driven); ``counters``: the drivers' counters by device; ``extra``: summary entries;
    ``hint(device)``: what to check for a device that never delivered; ``status``: a short text
    for the watchdog's status line.
    """

    names: list[str]
    required: list[str]
    start: Callable[[], object]  # what it returns is not used
    stop: Callable[[], None]
    counters: Callable[[], dict[str, dict[str, int]]]
    done: Callable[[], bool] = lambda: False
    extra: Callable[[], dict[str, Any]] = dict
    hint: Callable[[str], str] = lambda device: ""
    fps: float = 5.0
    duration_s: float | None = None


def run_live(cfg: Config, pipeline, sink, devices: LiveDevices, *, mode: str, stop: threading.Event,
             allow_missing: bool = False, startup_timeout_s: float = 5.0, watchdog: Watchdog | None = None,
             camera: Any = None, live: tuple[str, int] | None = None) -> dict:
    """Run a live session to its end and finish it; returns the summary (``exit_code`` in it)."""
    from onboard.core.persistence import save_model
    from onboard.recording.recorder import recorder_for
    from onboard.report.outputs import GridExtent, RunOutputs
    from onboard.run.runtime import Runtime
    from onboard.service.supervisor import Supervisor

    out_dir = Path(cfg.output.directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    model = model_path(cfg, out_dir)
    for orphan in clean_orphans(model.parent):
        log(f"removed {orphan.name}, left by an interrupted save")
    recorder = recorder_for(cfg, out_dir, mode, camera, live)
    outputs = RunOutputs(out_dir, [lr.name for lr in pipeline.learners], video=cfg.output.video,
                         video_every=cfg.output.video_every, fps=devices.fps, grid=GridExtent.of(cfg.grid))
    monitor = DeviceMonitor(devices.names, devices.required, require_fresh=pipeline.required_inputs,
                            stale_after_s=pipeline.stale_after_s, startup_timeout_s=startup_timeout_s, say=log)
    watchdog = watchdog or Watchdog()
    checkpointer = Checkpointer(partial(save_model, pipeline), model, cfg.output.checkpoint_s)
    supervisor = Supervisor(monitor, recorder=recorder, watchdog=watchdog, stop=stop, allow_missing=allow_missing,
                            checkpointer=checkpointer, hint=devices.hint, say=log)
    runtime = Runtime(pipeline, sink, recorder=recorder, outputs=outputs, supervisor=supervisor,
                      duration_s=devices.duration_s, presegment_worker=cfg.perception.presegment_worker)
    runtime.ready()  # a worker process has started before the devices do
    t_start = time.monotonic()
    try:
        devices.start()
        monitor.started = time.monotonic()
        watchdog.ready(f"{mode}: running")
        runtime.run(done=devices.done, late_s=0.0)  # the duration exact, however far behind the pipeline is
    finally:
        watchdog.stopping()
        devices.stop()
        if recorder is not None:
            recorder.close()
    wall = time.monotonic() - t_start
    lat = sorted(runtime.stats.latency_s)
    extra = {"mode": mode, "fps": round(runtime.stats.frames / max(wall, 1e-9), 2),
             "frames_dropped": runtime.stats.frames_dropped, "falling_behind": runtime.lag.events,
             "latency_ms_median": round(1e3 * lat[len(lat) // 2], 1) if lat else None,
             "drivers": devices.counters(), **monitor.summary(), "health_records": supervisor.health_records,
             "checkpoints": checkpointer.saved,
             "recording": [str(p) for p in recorder.paths] if recorder is not None else None, **devices.extra()}
    extra["stopped_by_signal"] = stop.is_set()
    extra["exit_code"] = supervisor.exit_code or 0
    return finish_session(pipeline, outputs, out_dir, cfg, extra)


def record_exit_code(summary_json: str | Path, code: int) -> None:
    """Set ``exit_code`` in a session's ``summary.json`` to what the process returns (a stop
    signal's 128 + N, replay's 3); a file that cannot be rewritten is left as it is, said once."""
    path = Path(summary_json)
    try:
        summary = json.loads(path.read_text())
        if summary.get("exit_code") != code:
            summary["exit_code"] = code
            atomic_write_text(path, json.dumps(summary, indent=2, default=float))
    except (OSError, ValueError) as exc:
        log(f"{path}: exit code {code} not recorded ({exc})")


def fault_line(faults: dict[str, int]) -> str:
    """``faults injected: imu stall 1, bumper unplug 1, can garbage frames 60``."""
    return "faults injected: " + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in faults.items())


def finish_session(pipeline, outputs, out_dir: Path, cfg: Config, extra: dict[str, Any]) -> dict[str, Any]:
    """Close the video, save the model and ``summary.json``, print the summary; returns it."""
    from onboard.core.persistence import save_model
    from onboard.core.world_map import WorldMap

    summary = outputs.finish()
    summary.update(extra)
    st = pipeline.stats
    summary["samples"] = {"traversable": st.samples_traversable, "non_traversable": st.samples_non_traversable,
                          "discarded_stale": st.samples_discarded_stale}
    summary["events"] = st.events
    try:
        summary["model"] = str(save_model(pipeline, model_path(cfg, out_dir)))
    except (ValueError, OSError) as exc:  # nothing learned (a drive too short to fit the projector), a full disk
        summary["model"] = f"not saved: {exc}"
        log(f"model not saved: {exc}")
    world = next((o for o in pipeline.observers if isinstance(o, WorldMap)), None)
    if world is not None and world.frames:  # the map that remembers, with its picture
        try:
            written = world.save(out_dir)
            summary["world_map"] = {"path": str(written[0]), "frames": world.frames, "cells_seen": world.cells_seen()}
            summary["files"] = [*summary["files"], *map(str, written)]
        except OSError as exc:  # a full disk: said, the rest of the session still written
            log(f"world map not written to {out_dir}: {exc.strerror or exc}")
    summary["summary_json"] = str(out_dir / "summary.json")
    try:
        atomic_write_text(out_dir / "summary.json", json.dumps(summary, indent=2, default=float))
    except OSError as exc:
        log(f"summary.json not written to {out_dir}: {exc.strerror or exc} (the summary is printed below)")
        summary["summary_json"] = None
    if outputs.metrics:  # ground truth (the simulation, its replays): the AUC table
        print(outputs.table(summary))
    s = pipeline.stats
    print(f"\nframes processed {summary['frames']}, labelling paused on {summary['paused_frames']} "
          f"({summary.get('labelling_pauses', 0)} pauses); samples +{s.samples_traversable} traversable / "
          f"-{s.samples_non_traversable} non-traversable, {s.samples_discarded_stale} discarded while inputs "
          f"were stale; events {s.events}")
    if summary.get("frame_ms_median") is not None:
        print(f"pipeline per frame: median {summary['frame_ms_median']:.0f} ms, p95 {summary['frame_ms_p95']:.0f} ms")
    for key in ("fps", "latency_ms_median", "frames_dropped", "wall_s", "checkpoints"):
        if key in summary:
            print(f"{key}: {summary[key]}")
    if summary.get("faults"):
        print(fault_line(summary["faults"]))
    if summary.get("devices"):
        print("\ndevices (as the loop saw them)\n" + counters_table(
            {n: {k: v for k, v in d.items() if k != "first_message_s"} for n, d in summary["devices"].items()}))
    if summary.get("drivers"):
        print("\ndriver counters\n" + counters_table(summary["drivers"]))
    if summary.get("never_delivered"):
        print("never delivered: " + ", ".join(summary["never_delivered"]))
    # a replay's recording is its input unless it lies in the output directory (sim --direct wrote it there)
    recorded = [p for p in summary.get("recording") or [] if Path(p).resolve().parent == out_dir.resolve()]
    print("outputs: " + ", ".join([*recorded, *summary["files"], str(out_dir / "summary.json"), summary["model"]]))
    return summary
