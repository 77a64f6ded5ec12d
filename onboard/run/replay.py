"""``python -m onboard replay``: feed a recording's inputs to a fresh pipeline; the same outputs.

Exit codes (``onboard.cli.main``):

====  ===========================================================================================
0     the recording (every part of it) was replayed whole
2     refused, nothing replayed: not found, not MCAP, a CRC failure or a garbled record, an MCAP
      file of another program, a rosbag2 without a usable ``--topics`` mapping, a bad option
3     a truncated recording (no footer: a killed run, a full disk): everything recoverable was
      replayed and the outputs written; stderr says how much
====  ===========================================================================================

Sources: MCAP recordings of this program (format 1 or 2, one file or the parts of a split
recording, in order) or, with ``--topics FILE.toml``, a rosbag2 folder (:mod:`onboard.recording.bag_import`):
its camera from its ``CameraInfo`` and ``/tf_static`` when the configuration gives no
``calibration.camera_info``, labelling waiting for the inputs its roles give
(:mod:`onboard.core.labelling_inputs`), and what it cannot learn said before the replay starts.
Labelling pausing and resuming is said on the console with the inputs it waits for.
"""
from __future__ import annotations

import json
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from onboard.config.vehicle import Config, config_from_dict

__all__ = ["replay", "EXIT_OK", "EXIT_REFUSED", "EXIT_TRUNCATED"]

EXIT_OK, EXIT_REFUSED, EXIT_TRUNCATED = 0, 2, 3


def _log(msg: str) -> None:
    print(f"[onboard] {msg}", file=sys.stderr, flush=True)


def _mcap_source(paths: Sequence[Path]) -> tuple[dict[str, str], Iterator[Any], list[str]]:
    """The first part's metadata, the inputs of every part in order, and the truncation notes."""
    from onboard.recording.source import check_recording, read_inputs

    infos = sorted((check_recording(p) for p in paths), key=lambda i: int(i.metadata.get("part", 0)))
    notes = [i.truncation() for i in infos if not i.complete]
    for i in infos:
        _log(f"{i.path}: format {i.format}, {i.describe()}{'' if i.complete else ', TRUNCATED'}")

    def inputs() -> Iterator[Any]:
        for i in infos:
            yield from read_inputs(i.path, i.format)
    return infos[0].metadata, inputs(), notes


def _bag_setup(cfg: Config, source: Any) -> Any:
    """The camera of a bag's replay: the bag's own when the configuration gives none; the bag's
    notes and what its inputs cannot learn said."""
    from onboard.core.camera_setup import camera_model
    from onboard.core.labelling_inputs import unlabelled_reasons
    from perception.geometry import CameraModel

    camera = camera_model(cfg)
    for note in source.notes:
        _log(note)
    if source.camera_info is not None and cfg.calibration.camera_info is None:
        camera = CameraModel(source.camera_info, source.extrinsics or camera.extrinsics)
    for reason in unlabelled_reasons(source.inputs):
        _log(f"{source.path}: {reason}")
    return camera


def _say_pauses(outs: list, paused: list[bool]) -> None:
    """Say when labelling pauses (with the inputs it waits for) and resumes."""
    from onboard.core.frames import FrameResult

    for o in outs:
        if isinstance(o, FrameResult) and o.labelling_paused != paused[0]:
            paused[0] = o.labelling_paused
            _log(f"labelling paused at {o.t:.1f} s: {o.pause_reason or 'inputs stale'}"
                 if paused[0] else f"labelling resumed at {o.t:.1f} s")


def _feed(inputs: Iterator[Any], pipeline: Any, outputs: Any, viewer: Any, collect: list | None,
          stop: Any = None) -> None:
    """Every input to the pipeline (and the live view), as a live run would; progress every 5 s;
    ends early when ``stop`` (a ``threading.Event``: SIGINT/SIGTERM) is set."""
    from onboard.run.runtime import process

    paused = [False]
    last_report = time.monotonic()
    for msg in inputs:
        if stop is not None and stop.is_set():
            _log(f"replay stopped by a signal after {pipeline.stats.messages} messages")
            break
        outs = process(pipeline, msg, None, outputs)
        _say_pauses(outs, paused)
        if viewer is not None:
            viewer.write_input(msg)
            viewer.write_outputs(outs, pipeline.config.grid)
        if collect is not None:
            collect.extend(outs)
        if time.monotonic() - last_report > 5.0:
            last_report = time.monotonic()
            _log(f"replay: {outputs.frames} frames, {pipeline.stats.messages} messages")


def _source(paths: Sequence[Path], topics: str | Path | None, config: Config | None,
            out_dir: str | Path | None) -> tuple:
    """``(metadata, inputs, truncation notes, configuration, BagSource or None)`` of what is
    replayed: ``config`` when given, else the recorded one (a file it names that moved: the
    recording's attached copy; a bag ``export-ros2`` wrote keeps it too), else ``Config()``."""
    if topics is not None:
        from onboard.recording.bag_import import bag_config, open_bag

        if len(paths) != 1:
            raise ValueError("replay --topics: give one rosbag2 folder")
        source = open_bag(paths[0], topics)
        recorded = bag_config(paths[0]) if config is None else None
        cfg = config_from_dict(recorded, legacy=True) if recorded is not None else config or Config()
        return {}, source.messages(), [], cfg, source
    meta, inputs, notes = _mcap_source(paths)
    if config is not None or "config" not in meta:
        return meta, inputs, notes, config or Config(), None
    from onboard.recording.attachments import restore_moved_files

    recorded = json.loads(meta["config"])
    out = Path(out_dir) if out_dir is not None else Path(recorded.get("output", {}).get("directory", "out")) / "replay"
    return meta, inputs, notes, config_from_dict(restore_moved_files(recorded, paths[0], out, _log), legacy=True), None


def replay(recordings: str | Path | Sequence[str | Path], out_dir: str | Path | None = None, *,
           model: str | None = None, collect: list | None = None, video: bool | None = None,
           topics: str | Path | None = None, live: tuple[str, int] | None = None,
           config: Config | None = None, overrides: dict[str, dict[str, Any]] | None = None,
           stop: Any = None) -> dict[str, Any]:
    """Replay ``recordings`` (one MCAP file, the parts of one, or a rosbag2 folder with ``topics``).

    The pipeline runs on ``config`` when given, else the recorded configuration (a rosbag2: the
    one ``export-ros2`` kept in the bag, else ``Config()``), with ``overrides`` on top
    (``{"perception": {"smoothing": 0.0}}``, as ``python -m onboard fleet --variant`` gives them);
    ``video=False`` writes no overlay video;
    ``live`` also shows the replay in Foxglove; ``stop`` (an event set by SIGINT/SIGTERM) ends it
    early, the session finished. Returns the summary (also in ``summary.json``);
    ``summary["truncated"]`` lists the parts that ended early (exit code 3). Raises ``ValueError``
    (exit code 2) for what it refuses.
    """
    import torch

    from onboard.core.camera_setup import camera_model
    from onboard.core.persistence import load_model
    from onboard.core.pipeline import Pipeline
    from onboard.core.wiring import feed_observers
    from onboard.recording.recorder import Recorder
    from onboard.report.outputs import GridExtent, RunOutputs
    from onboard.run.session import finish_session as _finish

    torch.set_num_threads(1)
    paths = [Path(recordings)] if isinstance(recordings, (str, Path)) else [Path(p) for p in recordings]
    if not paths:
        raise ValueError("replay: no recording given")
    meta, inputs, notes, cfg, source = _source(paths, topics, config, out_dir)
    out = Path(out_dir) if out_dir is not None else Path(cfg.output.directory) / "replay"
    output: dict[str, Any] = {**(overrides or {}).get("output", {}), "directory": str(out)}
    if video is not None:
        output["video"] = bool(video)
    cfg = cfg.replace(**{**(overrides or {}), "output": output})
    out.mkdir(parents=True, exist_ok=True)
    camera = camera_model(cfg) if source is None else _bag_setup(cfg, source)
    # scored where the recording holds truth (a simulated drive's); a team bag has none
    scored = source is None
    pipeline = Pipeline(cfg, camera, inputs=None if source is None else source.inputs,
                        observers=feed_observers(cfg, camera, scored=scored))
    _log(f"labelling waits for {', '.join(pipeline.required_inputs) or 'nothing'}")
    if model:
        load_model(pipeline, model)
    fps = cfg.sim.camera_fps if meta.get("mode") == "sim" else cfg.camera.fps
    outputs = RunOutputs(out, [lr.name for lr in pipeline.learners], video=cfg.output.video,
                         video_every=cfg.output.video_every, fps=fps, grid=GridExtent.of(cfg.grid))
    viewer = Recorder(None, live=live, camera=camera, footprint=cfg.footprint) if live is not None else None
    if viewer is not None:
        from onboard.recording.live_view import announce

        announce(viewer.sinks)
    start = time.monotonic()
    try:
        _feed(inputs, pipeline, outputs, viewer, collect, stop)
    finally:
        if viewer is not None:
            viewer.close()
    for note in notes:
        _log(note)
    return _finish(pipeline, outputs, out, cfg, {
        "mode": "replay", "recording": [str(p) for p in paths], "truncated": notes,
        "wall_s": round(time.monotonic() - start, 1)})
