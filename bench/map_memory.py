"""The map that remembers, on the simulated drive: map AUC against the world's truth.

    python -m bench.map_memory [--t-end 60] [--forgetting 0 0.5 0.8 0.95 1] [--reference-m 4 2]

The default pipeline (``onboard.core.pipeline.Pipeline``, default ``Config``) is fed the messages of
``onboard.simulation.drive.direct_drive``. Each frame's bird's-eye grid (the primary learner's, base frame) is
added to one :class:`perception.evidence_map.EvidenceMap` per forgetting rate and reference range,
placed in the world by the vehicle's true pose at the frame (the estimator's drift is not part of
this measure) and weighted by range and grazing angle (``--reference-m``: full weight up to this
ground range).
Forgetting 0 keeps only each cell's last view: the map of today's grid, which takes the last
frame's scores.

Scores (``onboard.core.scoring.roc_auc``, traversable positive, truth ``hil_mocks.terrain.TRAVERSABLE``
of the world's cell kinds):

- **map AUC**: every world cell the drive has seen, scored once at the end of the drive (and per
  environment T1/T2/T3 by the cell's x);
- **per-frame grid AUC**: each frame's own grid scored against the truth under its cells, the mean
  over frames (what a planner gets from one frame);
- **per-frame near-field AUC**: the pipeline's superpixel metrics (``onboard.core.frames.FrameMetrics.auc``), the mean
  over frames, the figure of ``make demo``.

Prints markdown tables and writes ``bench/results/map_memory.json``.
"""
from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from bench._common import SHARED_DATA, markdown_table, single_thread, write_json
from onboard.core.world_map import base_cell_centres

FORGETTING = (0.0, 0.5, 0.8, 0.95, 1.0)


def _auc(y: np.ndarray, p: np.ndarray) -> float | None:
    from onboard.core.scoring import finite_auc

    return finite_auc(np.asarray(y, np.int8), np.asarray(p, np.float64))


def run(t_end: float | None, forgetting=FORGETTING, reference_m=(4.0,), world_frame: str = "odom") -> dict:
    from hil_mocks.terrain import traversable_mask
    from onboard.config.vehicle import Config
    from onboard.core.frames import FrameMetrics, FrameResult
    from onboard.core.wiring import build_pipeline
    from onboard.simulation.drive import build_scene, direct_drive
    from perception.evidence_map import EvidenceMap
    from perception.geometry import base_to_world

    # "enu": the estimator anchored by GNSS fixes (5 Hz, as the simulated receiver sends them)
    config = Config().replace(estimator={"world_frame": world_frame})
    gnss_hz = 5.0 if world_frame == "enu" else 0.0
    scene = build_scene(config, ycor_root=SHARED_DATA / "ycor" / "train")
    world = scene.world
    pipe = build_pipeline(config, scene.camera, scored=True)
    shape = (world.kinds.shape[1], world.kinds.shape[0])  # (x cells, y cells)
    maps = {(r, a): EvidenceMap(0.0, 0.0, world.resolution_m, shape, forgetting=a)
            for r in reference_m for a in forgetting if a > 0 or r == reference_m[0]}  # the last view has no weight
    base_xy = base_cell_centres(config.grid)
    camera = scene.camera.position
    latest: dict = {}
    frame_grid_auc: list[float] = []
    near_auc: dict[str, Any] = {}
    t0 = time.perf_counter()

    def record(truth) -> bool:
        latest["pose"] = truth.pose
        return False

    for msg in direct_drive(scene, config, stop=record, t_end=t_end, gnss_hz=gnss_hz):
        for out in pipe.feed(msg):
            if isinstance(out, FrameResult):
                pose = latest["pose"]
                if out.pose is not None and "odom_origin" not in latest:  # the odometry frame in the world
                    latest["odom_origin"] = (out.pose, pose)
                for (r, _), m in maps.items():
                    m.observe_grid(out.grid, base_xy, pose, camera[:2], float(camera[2]), r)
                pts = base_to_world(base_xy.reshape(-1, 2), pose)
                seen = np.isfinite(out.grid.reshape(-1))
                truth = traversable_mask(world.kind_at(pts[seen]))
                auc = _auc(truth, out.grid.reshape(-1)[seen])
                if auc is not None:
                    frame_grid_auc.append(auc)
            elif isinstance(out, FrameMetrics):
                for name, auc in out.auc.items():
                    if auc is not None:
                        near_auc.setdefault(name, []).append(auc)
    centres = next(iter(maps.values())).cell_centres()
    truth = traversable_mask(world.kind_at(centres.reshape(-1, 2))).reshape(shape)
    env_of_x = np.array([world.environment_at(float(x)) for x in centres[:, 0, 0]])
    results: dict[str, Any] = {
               "frames": len(frame_grid_auc), "seconds": time.perf_counter() - t0, "reference_m": list(reference_m),
               "per_frame_grid_auc": float(np.mean(frame_grid_auc)) if frame_grid_auc else None,
               "per_frame_near_field_auc": {k: float(np.mean(v)) for k, v in near_auc.items()}, "maps": {}}
    results["world_frame"] = world_frame
    results["onboard_map"] = onboard_map_row(pipe, latest.get("odom_origin"), world)
    for (r, a), m in maps.items():
        p = m.probability()
        seen = np.isfinite(p)
        row = {"cells": int(seen.sum()), "auc": _auc(truth[seen], p[seen]), "mean_views": float(m.views[seen].mean())}
        for env in dict.fromkeys(env_of_x.tolist()):
            sel = seen & (env_of_x == env)[:, None]
            row[f"auc_{env}"] = _auc(truth[sel], p[sel]) if sel.any() else None
        results["maps"][f"forgetting {a:g}" + (f", full weight to {r:g} m" if a > 0 else "")] = row
    return results


def onboard_map_row(pipe: Any, origin: tuple | None, world: Any) -> dict | None:
    """The pipeline's own map (``onboard.core.world_map``: the estimator's poses, in its frame)
    scored against the world's truth. In the odometry frame each seen cell is placed in the world
    by the first frame's odometry and true poses (the drift since is the estimator's); in the
    ``enu`` frame by the frame's origin, the first GNSS fix, whose east and north are the world's
    x and y (``hil_mocks.sim_sensors.SensorModel.lat_lon``)."""
    from estimation.estimator import lla_to_local
    from hil_mocks.sim_sensors import SensorModel
    from hil_mocks.terrain import traversable_mask
    from onboard.core.world_map import WorldMap
    from perception.geometry import base_to_world, world_to_base

    onboard = next((o for o in pipe.observers if isinstance(o, WorldMap)), None)
    if onboard is None or origin is None:
        return None
    p = onboard.map.probability()
    seen = np.isfinite(p)
    cells = onboard.map.cell_centres()[seen]
    enu_origin = pipe.estimator.gnss_origin
    if pipe.config.estimator.world_frame == "enu" and enu_origin is not None:
        east, north = lla_to_local(*SensorModel().lat_lon(0.0, 0.0), *enu_origin)  # the world's origin in enu
        in_world = cells - np.array([east, north])
    else:
        odom_pose, true_pose = origin
        in_world = base_to_world(world_to_base(cells, odom_pose), true_pose)
    truth = traversable_mask(world.kind_at(in_world))
    return {"cells": int(seen.sum()), "auc": _auc(truth, p[seen]), "mean_views": float(onboard.map.views[seen].mean()),
            "forgetting": onboard.map.forgetting, "reference_m": onboard.reference_m}


def report(r: dict) -> str:
    envs = sorted({k[4:] for row in r["maps"].values() for k in row if k.startswith("auc_")})
    f = lambda v: "-" if v is None else f"{v:.3f}"
    rows = [[a + (" (the last view only: today's grid)" if a == "forgetting 0" else ""), row["cells"],
             f"{row['mean_views']:.1f}", f(row["auc"])] + [f(row.get(f"auc_{e}")) for e in envs]
            for a, row in r["maps"].items()]
    onboard = r.get("onboard_map")
    if onboard is not None:
        rows.append([f"the pipeline's own map (onboard.core.world_map: the estimator's poses, forgetting "
                     f"{onboard['forgetting']:g}, full weight to {onboard['reference_m']:g} m)", onboard["cells"],
                     f"{onboard['mean_views']:.1f}", f(onboard["auc"])] + ["-" for _ in envs])
    near = ", ".join(f"{k} {v:.3f}" for k, v in r["per_frame_near_field_auc"].items())
    return (markdown_table(["map", "cells seen", "views per cell", "map AUC"] + [f"map AUC {e}" for e in envs], rows)
            + f"\n\nPer-frame grid AUC (each frame's grid alone, mean over {r['frames']} frames): "
            + f"{f(r['per_frame_grid_auc'])}; per-frame near-field AUC (superpixels, mean): {near}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--t-end", type=float, default=None, help="stop the drive at this time (s); default: all of it")
    ap.add_argument("--forgetting", type=float, nargs="+", default=list(FORGETTING))
    ap.add_argument(
        "--reference-m", type=float, nargs="+", default=[4.0], help="ground ranges of full evidence weight (m)"
    )
    ap.add_argument("--world-frame", choices=("odom", "enu"), default="odom",
                    help="the estimator's frame: odometry (the default), or enu anchored by 5 Hz GNSS fixes")
    ap.add_argument("--json", default="map_memory")
    args = ap.parse_args(argv)
    single_thread()
    results = run(args.t_end, tuple(args.forgetting), tuple(args.reference_m), args.world_frame)
    print(report(results))
    print(f"\nwrote {write_json(args.json, results)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
