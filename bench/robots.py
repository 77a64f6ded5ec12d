"""The simulated robots side by side on the whole drive: near-field AUC and seconds to AUC 0.8.

    python -m bench.robots [--robot car --robot small-diff] [--t-end 60] [--variant K=V,...] [--json robots]

Each robot (``onboard.simulation.robots``: the car, and the small differential-drive robot with its camera
at 0.5 m, no bumper and a velocity command) drives the same world and route (``sim.seed``),
fed directly (``onboard.simulation.drive.direct_drive``: deterministic, no drivers, no pacing) to its own
``onboard.core.pipeline.Pipeline``. Per drive segment and memory: the mean near-field AUC and the
seconds from entering the segment until a 3-frame running mean of the AUC reaches 0.8
(``onboard.report.outputs.RunOutputs.summary``); the events each robot learned from, by kind. The AUCs
do not depend on the machine's load. ``--variant`` (``section.key=value, ...``, as ``bench.drive_ab``'s)
overrides the configuration of every robot (``perception.position_block=row``: the image-row
position block the drive used before the ground-distance one).

Prints markdown tables and writes ``bench/results/<json>.json``.
"""
from __future__ import annotations

import argparse
import tempfile
from collections import Counter
from typing import Any

from bench._common import SHARED_DATA, markdown_table, parse_variants, single_thread, write_json


def drive(robot: str, t_end: float | None, overrides: dict[str, dict[str, Any]] | None = None) -> dict:
    from estimation.state import TerrainEvent
    from onboard.config.vehicle import Config
    from onboard.core.frames import FrameMetrics
    from onboard.core.wiring import build_pipeline
    from onboard.report.outputs import RunOutputs
    from onboard.simulation.drive import build_scene, direct_drive
    from onboard.simulation.robots import robot_config

    cfg = robot_config(Config().replace(**overrides) if overrides else Config(), robot)
    scene = build_scene(cfg, ycor_root=SHARED_DATA / "ycor" / "train")
    pipe = build_pipeline(cfg, scene.camera, scored=True)
    outputs = RunOutputs(tempfile.mkdtemp(prefix=f"robots_{robot}_"), [lr.name for lr in pipe.learners], video=False)
    events: Counter = Counter()
    for msg in direct_drive(scene, cfg, t_end=t_end):
        for out in pipe.feed(msg):
            if isinstance(out, FrameMetrics):
                outputs.add(out)
            elif isinstance(out, TerrainEvent):
                events[out.kind.value] += 1
    s = pipe.stats
    return {"summary": outputs.summary(), "events": dict(events), "required_inputs": list(pipe.required_inputs),
            "samples": {"traversable": s.samples_traversable, "non_traversable": s.samples_non_traversable},
            "camera_height_m": float(scene.camera.extrinsics.height_m)}


def report(results: dict) -> str:
    robots = list(results["robots"])
    first = results["robots"][robots[0]]["summary"]["rows"]
    by_key = {n: {(r["segment"], r["memory"]): r for r in v["summary"]["rows"]} for n, v in results["robots"].items()}
    empty = {"mean_auc": None, "adapt_s": None, "segment": ""}
    rows = []
    for r0 in first:
        cells = [r0["segment"], r0["memory"]]
        for name in robots:
            r = by_key[name].get((r0["segment"], r0["memory"]), empty)
            auc = "-" if r["mean_auc"] is None else f"{r['mean_auc']:.3f}"
            adapt = "-" if r["adapt_s"] is None else f"{r['adapt_s']:.2f}"
            cells += [auc, adapt if r0["segment"] != "all" else ""]
        rows.append(cells)
    headers = ["segment", "memory"] + [h for n in robots for h in (f"{n}: mean AUC", f"{n}: s to AUC 0.8")]
    facts = markdown_table(["robot", "camera height (m)", "labelling waits for", "events", "samples +/-"], [
        [n, f"{v['camera_height_m']:.2f}", ", ".join(v["required_inputs"]),
         ", ".join(f"{k} {c}" for k, c in sorted(v["events"].items())),
         f"{v['samples']['traversable']} / {v['samples']['non_traversable']}"] for n, v in results["robots"].items()])
    return (
        "### Near-field AUC per segment\n\n"
        + markdown_table(headers, rows)
        + "\n\n### What each robot learned from\n\n"
        + facts
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", action="append", choices=("car", "small-diff"),
                    help="a robot to drive (repeatable); default: both")
    ap.add_argument("--t-end", type=float, default=None, help="stop the drive at this time (s); default: all of it")
    ap.add_argument("--variant", default="", help="section.key=value overrides of every robot's configuration")
    ap.add_argument("--json", default="robots")
    args = ap.parse_args(argv)
    overrides = parse_variants(ap, [args.variant])[args.variant] if args.variant else {}
    single_thread()
    results: dict[str, Any] = {"variant": overrides, "robots": {
        robot: drive(robot, args.t_end, overrides) for robot in args.robot or ["car", "small-diff"]}}
    print(report(results))
    print(f"\nwrote {write_json(args.json, results)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
