"""Simulated fleet data: drives recorded to MCAP straight from the truth, as fast as the CPU allows.

:func:`record_direct` writes the messages of :func:`onboard.simulation.drive.direct_drive` (no drivers, no
ptys, no real-time pacing; sim time is ``t_host``) into a recording with the same layout and
metadata as ``python -m onboard sim`` writes, so ``replay`` and ``fleet`` read it like any other.
The drive is a deterministic function of the configuration: ``sim.seed`` draws the world's
layout, the textures' YCOR patches and the sensor noise, ``sim.route`` orders T1/T2/T3 and
``sim.env_length_m`` / ``sim.max_duration_s`` make it short.

:func:`run_direct` (``python -m onboard sim --direct``) records such a drive into the output
directory and replays it there: the outputs of ``sim``, without drivers, faults or pacing.
:func:`simulate_fleet` records ``n`` such drives, one per seed, for fleet tests and benchmarks.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from onboard.config.vehicle import Config, to_dict

__all__ = ["record_direct", "run_direct", "simulate_fleet"]


def record_direct(config: Config, path: str | Path, *, scene=None) -> dict:
    """Record the drive of ``config.sim`` to ``path`` (MCAP); returns what was written.

    ``scene``: an :class:`onboard.simulation.drive.Scene` already built for ``config`` (default: built here).
    """
    from drivers.messages import CameraFrame
    from hil_mocks.world import route_order
    from onboard.recording.attachments import run_attachments
    from onboard.recording.recorder import Recorder
    from onboard.simulation.drive import build_scene, direct_drive

    scene = scene if scene is not None else build_scene(config)
    frames = messages = 0
    last_t = 0.0
    meta = {"config": json.dumps(to_dict(config)), "mode": "sim", "feed": "direct"}
    # sim time starts at 0: its log times are wall-clock from now (not from this machine's boot)
    with Recorder(path, metadata=meta, clock_offset_ns=time.time_ns()) as rec:
        for attachment in run_attachments(config):
            rec.sinks.attach(*attachment)
        for msg in direct_drive(scene, config, t_end=config.sim.max_duration_s, seed=config.sim.seed):
            rec.write_input(msg)
            messages += 1
            frames += isinstance(msg, CameraFrame)
            last_t = msg.t_host
    return {"path": str(path), "frames": frames, "messages": messages, "drive_s": round(last_t, 2),
            "route": ",".join(route_order(config.sim.route, config.sim.seed))}


def simulate_fleet(directory: str | Path, n: int, config: Config | None = None, *, first_seed: int = 1,
                   route: str = "shuffle") -> list[Path]:
    """Record ``n`` drives ``directory/drive-<seed>.mcap`` with seeds ``first_seed ..``, each with
    ``sim.route = route`` (``"shuffle"``: an order of T1/T2/T3 drawn from the seed)."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    base = config or Config()
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for seed in range(first_seed, first_seed + n):
        cfg = base.replace(sim={"seed": seed, "route": route})
        path = out / f"drive-{seed}.mcap"
        record_direct(cfg, path)
        paths.append(path)
    return paths


def run_direct(config: Config, *, model: str | None = None) -> dict:
    """``sim --direct``: record the drive to ``<output.directory>/drive.mcap``, then replay it into
    the same directory (figures, summary, model); returns the replay's summary."""
    from onboard.recording.live_view import recording_line
    from onboard.run.replay import replay

    out = Path(config.output.directory)
    out.mkdir(parents=True, exist_ok=True)
    info = record_direct(config, out / "drive.mcap")
    print(f"[onboard] recorded {info['frames']} frames, {info['drive_s']:.0f} s of drive (route {info['route']}, "
          f"seed {config.sim.seed}) to {info['path']}; replaying it", file=sys.stderr, flush=True)
    print(f"[onboard] {recording_line(Path(info['path']))}", file=sys.stderr, flush=True)
    return replay(info["path"], out, model=model)
