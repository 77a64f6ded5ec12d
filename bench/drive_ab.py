"""Configurations side by side on the whole simulated drive, fed directly (deterministic).

    python -m bench.drive_ab [--variant "perception.smoothing=0" ...] [--t-end 60] [--json drive_ab]
                             [--drive "sim.bumper_brushes_per_min=6"]

Each ``--variant`` is a comma-separated list of ``section.key=value`` overrides of the default
``onboard.config.vehicle.Config`` (values are Python literals); the defaults always run first, as
``default``. Every configuration gets its own ``onboard.core.pipeline.Pipeline`` and all of them are fed
the same messages of ``onboard.simulation.drive.direct_drive`` one message at a time, in turn, so the machine's
load falls on all of them alike. For each: the mean near-field AUC per drive segment and memory
(``onboard.report.outputs.RunOutputs``, the table ``make demo`` prints) and the process CPU time spent in
``Pipeline.feed`` per camera frame (all messages included: learning happens on the state
messages). No drivers, no threads, no real-time pacing: this measures the pipeline, not the loop
(``bench.loop`` does that). ``--drive``: overrides of the drive itself (the ``[sim]`` section, for
every configuration), e.g. the harder drive's spurious bumper closures.

Prints markdown tables and writes ``bench/results/<json>.json``.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from typing import Any

from bench._common import markdown_table, parse_variants, single_thread, write_json

# re-exported ("X as X"): the variant syntax is the product's
from onboard.config.variants import parse_variant as parse_variant


def run(variants: dict[str, dict[str, dict[str, Any]]], t_end: float | None,
        drive: dict[str, dict[str, Any]] | None = None) -> dict:
    from drivers.messages import CameraFrame
    from onboard.config.vehicle import Config
    from onboard.core.frames import FrameMetrics
    from onboard.core.wiring import build_pipeline
    from onboard.report.outputs import RunOutputs
    from onboard.simulation.drive import build_scene, direct_drive

    base = Config().replace(**drive) if drive else Config()
    scene = build_scene(base)  # textures from sim.textures (ycor/train unless --drive says otherwise)
    configs = {name: base.replace(**over) if over else base for name, over in variants.items()}
    pipes = {name: build_pipeline(cfg, scene.camera, scored=True) for name, cfg in configs.items()}
    outputs = {name: RunOutputs(tempfile.mkdtemp(prefix="drive_ab_"), [lr.name for lr in p.learners], video=False)
               for name, p in pipes.items()}
    cpu = dict.fromkeys(pipes, 0.0)
    frames = 0
    for msg in direct_drive(scene, base, t_end=t_end):
        frames += isinstance(msg, CameraFrame)
        for name, pipe in pipes.items():
            t0 = time.process_time()
            out = pipe.feed(msg)
            cpu[name] += time.process_time() - t0
            for o in out:
                if isinstance(o, FrameMetrics):
                    outputs[name].add(o)
    return {"frames": frames, "drive": drive or {}, "variants": {
        name: {"overrides": variants[name], "cpu_ms_per_frame": cpu[name] / max(frames, 1) * 1e3,
               "summary": outputs[name].summary()} for name in pipes}}


def report(results: dict) -> str:
    names = list(results["variants"])
    first = results["variants"][names[0]]["summary"]["rows"]
    keys = [(r["segment"], r["memory"]) for r in first]
    headers = ["segment", "memory"] + [f"{n}: mean AUC (full frame)" for n in names]
    rows = []
    for i, (segment, memory) in enumerate(keys):
        cells = []
        for n in names:
            r = results["variants"][n]["summary"]["rows"][i]
            mean, full = r["mean_auc"], r["mean_auc_full_frame"]
            cells.append("-" if mean is None else f"{mean:.3f} ({full:.3f})" if full is not None else f"{mean:.3f}")
        rows.append([segment, memory] + cells)
    cost = markdown_table(["variant", "overrides", "CPU ms per camera frame"],
                          [[n, v["overrides"] or "-", v["cpu_ms_per_frame"]] for n, v in results["variants"].items()])
    return (f"### Near-field AUC per segment, {results['frames']} camera frames\n\n" + markdown_table(headers, rows)
            + "\n\n### Cost (Pipeline.feed, process CPU time)\n\n" + cost)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variant", action="append", default=[],
                    help='comma-separated section.key=value overrides, e.g. "perception.smoothing=0"')
    ap.add_argument("--t-end", type=float, default=None, help="stop the drive at this time (s); default: all of it")
    ap.add_argument("--drive", default="", help='overrides of the drive, e.g. "sim.bumper_brushes_per_min=6"')
    ap.add_argument("--json", default="drive_ab")
    args = ap.parse_args(argv)
    single_thread()
    variants = {"default": {}, **parse_variants(ap, args.variant)}
    drive = next(iter(parse_variants(ap, [args.drive]).values())) if args.drive else None
    results = run(variants, args.t_end, drive)
    print(report(results))
    print(f"\nwrote {write_json(args.json, results)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
