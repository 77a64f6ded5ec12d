"""The fleet model on a new drive: a robot that starts with a model merged from other drives
against one that starts empty.

    python -m bench.fleet_merged_start [--drives 8] [--env-length 6] [--duration 20] [--target-s 60]
                                       [--json fleet_merged_start]

``--drives`` short simulated drives (``onboard.fleet.drives.simulate_fleet``, seeds 1..N, routes
shuffled) are replayed one after the other (``onboard.fleet.ray_replay.run_sequential``); each leaves its
``model.safetensors``, and ``onboard.fleet.merge.merge_model_files`` merges them into one fleet
model (time and file size reported). A new drive (seed N+1, its own route, ``--target-s``
seconds) is then replayed twice with ``onboard.run.replay.replay``: from the fleet model and from
nothing. Per drive segment (each environment entered) and memory: the mean per-frame near-field
AUC over the first 10 s of the segment and the seconds to AUC 0.8 (``adapt_s``); over the
drive: the mean AUC after its first 30 s. The issue's target: the merged start better on every
environment change, no worse after 30 s.

Prints markdown tables and writes ``bench/results/<json>.json``.
"""
from __future__ import annotations

import argparse
import contextlib
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench._common import markdown_table, single_thread, write_json


def _replay(recording: Path, out: Path, model: Path | None) -> tuple[dict[str, Any], list]:
    from onboard.fleet.ray_replay import MetricsOnly, one_thread
    from onboard.run.replay import replay

    metrics = MetricsOnly()
    out.mkdir(parents=True, exist_ok=True)
    with (out / "replay.log").open("w") as log, contextlib.redirect_stdout(log), contextlib.redirect_stderr(log), \
            one_thread():
        summary = replay(recording, out, model=None if model is None else str(model),
                         overrides={"output": {"video": False}}, collect=metrics)
    return summary, list(metrics)


def _segments(metrics: list) -> list[tuple[str, float, list]]:
    """``(label, start t, metrics)`` per environment entered, labelled as ``RunOutputs`` does."""
    out: list[tuple[str, float, list]] = []
    seen: dict[str, int] = {}
    for m in metrics:
        if not out or out[-1][2][-1].environment != m.environment:
            seen[m.environment] = seen.get(m.environment, 0) + 1
            out.append((f"{m.environment} {'out' if seen[m.environment] == 1 else 'back'}", m.t, []))
        out[-1][2].append(m)
    return out


def _mean_auc(ms: list, memory: str) -> float | None:
    aucs = [m.auc.get(memory) for m in ms if m.auc.get(memory) is not None]
    return float(np.mean(aucs)) if aucs else None


def compare(empty: tuple[dict, list], merged: tuple[dict, list], first_s: float = 10.0,
            settle_s: float = 30.0) -> dict[str, Any]:
    """Per segment and memory: first-``first_s`` mean AUC and ``adapt_s`` of both starts; the mean
    AUC after ``settle_s`` of drive; whether the merged start meets the issue's target."""
    rows, memories = [], list(dict.fromkeys(r["memory"] for r in empty[0]["rows"]))
    adapt = {start: {(r["segment"], r["memory"]): r["adapt_s"] for r in res[0]["rows"]}
             for start, res in (("empty", empty), ("merged", merged))}
    segs = {start: _segments(res[1]) for start, res in (("empty", empty), ("merged", merged))}
    for (label, t0, ms_e), (_, t0_m, ms_m) in zip(segs["empty"], segs["merged"]):
        for mem in memories:
            rows.append({"segment": label, "memory": mem,
                         "empty_first_auc": _mean_auc([m for m in ms_e if m.t - t0 < first_s], mem),
                         "merged_first_auc": _mean_auc([m for m in ms_m if m.t - t0_m < first_s], mem),
                         "empty_adapt_s": adapt["empty"].get((label, mem)),
                         "merged_adapt_s": adapt["merged"].get((label, mem))})
    start = empty[1][0].t if empty[1] else 0.0
    after = {mem: {s: _mean_auc([m for m in res[1] if m.t - start >= settle_s], mem)
                   for s, res in (("empty", empty), ("merged", merged))} for mem in memories}
    better = all(r["merged_first_auc"] is not None and r["empty_first_auc"] is not None
                 and r["merged_first_auc"] > r["empty_first_auc"] for r in rows)
    no_worse = all(v["merged"] is not None and v["empty"] is not None and v["merged"] >= v["empty"]
                   for v in after.values())
    return {"rows": rows, "after_settle": after, "better_on_every_change": better, "no_worse_after_settle": no_worse}


def measure(drives: int, env_length: float, duration: float, target_s: float, directory: Path) -> dict[str, Any]:
    from onboard.config.vehicle import Config
    from onboard.fleet.drives import record_direct, simulate_fleet
    from onboard.fleet.merge import merge_model_files
    from onboard.fleet.ray_replay import make_tasks, run_sequential

    cfg = Config().replace(sim={"env_length_m": env_length, "max_duration_s": duration})
    recordings = simulate_fleet(directory / "drives", drives, cfg, first_seed=1)
    results = run_sequential(make_tasks(recordings, directory / "models"), lambda *_: None)
    models = [Path(r["out_dir"]) / "model.safetensors" for r in results if r["status"] == "ok"]
    t0 = time.perf_counter()
    merge = merge_model_files(models, directory / "fleet.safetensors")
    merge_s = time.perf_counter() - t0
    target_cfg = cfg.replace(sim={"seed": drives + 1, "route": "shuffle", "max_duration_s": target_s})
    target = record_direct(target_cfg, directory / "target.mcap")
    empty = _replay(directory / "target.mcap", directory / "empty", None)
    merged = _replay(directory / "target.mcap", directory / "merged", directory / "fleet.safetensors")
    return {"drives": drives, "models_merged": len(models), "merge_s": merge_s,
            "fleet_model_mb": (directory / "fleet.safetensors").stat().st_size / 2**20,
            "merge": {k: v for k, v in merge.items() if k != "model"}, "target": target,
            "empty_frames": empty[0]["frames"], "merged_frames": merged[0]["frames"],
            **compare(empty, merged)}


def report(res: dict[str, Any]) -> str:
    def f(v: Any) -> Any:
        return "-" if v is None else v

    table = markdown_table(
        ["segment", "memory", "first 10 s AUC, empty", "first 10 s AUC, merged", "s to AUC 0.8, empty",
         "s to AUC 0.8, merged"],
        [[r["segment"], r["memory"], f(r["empty_first_auc"]), f(r["merged_first_auc"]), f(r["empty_adapt_s"]),
          f(r["merged_adapt_s"])] for r in res["rows"]])
    after = markdown_table(["memory", "mean AUC after 30 s, empty", "merged"],
                           [[m, f(v["empty"]), f(v["merged"])] for m, v in res["after_settle"].items()])
    clusters = ", ".join(f"{n} {lr['clusters_in']} -> {lr['clusters_out']} clusters"
                         for n, lr in res["merge"]["learners"].items())
    t = res["target"]
    return (f"### New drive (seed {res['drives'] + 1}, route {t['route']}, {t['frames']} frames): "
            f"fleet model from {res['models_merged']} drives vs empty start\n\n{table}\n\n{after}\n\n"
            f"merge: {res['merge_s']:.2f} s, {res['fleet_model_mb']:.1f} MB, projection {res['merge']['projection']}, "
            f"{clusters}\n\nmerged start better on every environment change: {res['better_on_every_change']}; "
            f"no worse after 30 s: {res['no_worse_after_settle']}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--drives", type=int, default=8)
    ap.add_argument("--env-length", type=float, default=6.0)
    ap.add_argument("--duration", type=float, default=20.0, help="seconds per fleet drive")
    ap.add_argument("--target-s", type=float, default=60.0, help="seconds of the new drive")
    ap.add_argument("--json", default="fleet_merged_start")
    args = ap.parse_args(argv)
    single_thread()
    with tempfile.TemporaryDirectory(prefix="bench_fleet_merged_") as tmp:
        res = measure(args.drives, args.env_length, args.duration, args.target_s, Path(tmp))
    print(report(res))
    print(f"\nwrote {write_json(args.json, res)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
