"""A robot that starts with the fleet model against one that starts empty, on a simulated drive.

    python -m bench.fleet_model [--train-seeds 1 2] [--test-seed 0] [--env-length 20]
                                [--margins 0.1 0.05 0 inf] [--json fleet_model]

1. Drives of the ``--train-seeds`` (``sim.seed``: the world's layout, the YCOR patches the
   textures are drawn from, the sensor noise) are fed directly (``onboard.simulation.drive.direct_drive``) to
   fresh pipelines; each saves its model; ``onboard.fleet.merge.merge_model_files`` merges them
   into the fleet model.
2. The ``--test-seed`` drive is fed, one message at a time in turn, to two pipelines: one empty,
   one started from the fleet model (``onboard.core.persistence.load_model``). Both carry the fleet model as a
   frozen prior (``onboard.core.persistence.load_fleet_prior``). What the robot learns never depends on what it
   predicts, so every rule is scored from the same two runs: each learner's prior records, per
   frame, the window's kNN answer and nearest distance and the prior's
   (``FleetPrior.last_``), from which the bench rebuilds the map of each rule (``none``: the
   window only, what a pipeline without the prior outputs; ``margin m``: the prior where the
   window's nearest reference is farther than the prior's by more than m, or the window is empty;
   ``inf``: the prior only when the window is empty), smooths it as the pipeline does and scores
   it with the pipeline's evaluator.

Per drive segment (the environment changes) and memory: the near-field AUC averaged over the
first 10 s of the segment (a frame a column cannot answer, all p unknown, counts as 0.5), and
seconds to AUC 0.8 (3-frame running mean,
``onboard.report.outputs.RunOutputs.summary``); the mean AUC after the drive's first 30 s. The issue's
target, per memory: the merged start better on every environment change (higher first-10-s AUC,
AUC 0.8 reached no later) and no worse after 30 s (mean AUC at most 0.01 below the empty start's).
Prints markdown tables and writes ``bench/results/<json>.json``.
"""
from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench._common import SHARED_DATA, markdown_table, single_thread, write_json
from onboard.core.persistence import load_fleet_prior, load_model, save_model

FIRST_S, AFTER_S, TOLERANCE = 10.0, 30.0, 0.01


def _config(seed: int, env_length: float):
    from onboard.config.vehicle import Config

    return Config().replace(sim={"seed": seed, "env_length_m": env_length})


def train(seed: int, env_length: float, out: Path) -> dict[str, Any]:
    """One training drive fed to a fresh pipeline; its model saved to ``out``."""
    from onboard.core.pipeline import Pipeline
    from onboard.simulation.drive import build_scene, direct_drive

    cfg = _config(seed, env_length)
    scene = build_scene(cfg, ycor_root=SHARED_DATA / "ycor" / "train")
    pipe = Pipeline(cfg, scene.camera)
    t0 = time.process_time()
    for msg in direct_drive(scene, cfg, seed=seed):
        pipe.feed(msg)
    save_model(pipe, out)
    return {"seed": seed, "frames": pipe.stats.frames, "cpu_s": time.process_time() - t0,
            "held": {lr.name: len(lr.memory) for lr in pipe.learners}}


def _rule_maps(segments: np.ndarray, pipes: dict, margins: list[float], smoothing: float) -> dict[str, np.ndarray]:
    """Every (start, rule, learner) ``(S,)`` map of one frame (superpixels ``segments``), from
    each pipeline's priors' last query."""
    from perception.smoothing import smooth_probabilities, superpixel_adjacency

    adjacency = None
    out = {}
    for start, pipe in pipes.items():
        for lr in pipe.learners:
            p_win, d_win, p_pri, d_pri = lr.prior.last_
            rules = {"none": np.full(len(p_pri), np.nan) if p_win is None else p_win}
            for m in margins:
                use = np.ones(len(p_pri), bool) if p_win is None else d_win > d_pri + m
                rules[f"margin {m:g}"] = np.where(use, p_pri, np.nan if p_win is None else p_win)
            for rule, p in rules.items():
                if smoothing > 0 and np.isfinite(p).all():
                    if adjacency is None:
                        adjacency = superpixel_adjacency(segments, len(p))
                    p = smooth_probabilities(p, adjacency, smoothing)
                out[f"{start}|{rule}|{lr.name}"] = p
    return out


def measure_drive(seed: int, env_length: float, fleet: Path, margins: list[float]) -> dict[str, Any]:
    """The test drive fed to an empty and a merged start; every rule scored (module docstring)."""
    import dataclasses

    from drivers.messages import CameraFrame
    from onboard.core.frames import FrameResult, FrameTruth
    from onboard.core.pipeline import Pipeline
    from onboard.core.scoring import Evaluator
    from onboard.report.outputs import RunOutputs
    from onboard.simulation.drive import build_scene, direct_drive

    cfg = _config(seed, env_length)
    scene = build_scene(cfg, ycor_root=SHARED_DATA / "ycor" / "train")
    pipes = {"empty": Pipeline(cfg, scene.camera), "merged": Pipeline(cfg, scene.camera)}
    load_model(pipes["merged"], fleet)
    for pipe in pipes.values():
        load_fleet_prior(pipe, fleet, margin=margins[0])
    evaluator = Evaluator(scene.camera, cfg.perception.score_max_distance_m)
    names: list[str] = []
    outputs: RunOutputs | None = None
    cpu = dict.fromkeys(pipes, 0.0)
    frames = 0
    share: dict[str, list[float]] = {name: [] for name in pipes}
    for msg in direct_drive(scene, cfg, seed=seed):
        results: dict[str, FrameResult | None] = {}
        for name, pipe in pipes.items():
            t0 = time.process_time()
            results[name] = next((o for o in pipe.feed(msg) if isinstance(o, FrameResult)), None)
            cpu[name] += time.process_time() - t0
        if isinstance(msg, CameraFrame):
            frames += 1
            first = results["empty"]
            assert first is not None  # a camera frame gives a map
            for name, pipe in pipes.items():
                prior = pipe.learners[-1].prior
                assert prior is not None  # loaded above
                share[name].append(prior.last_share_)
            maps = _rule_maps(first.segments, pipes, margins, cfg.perception.smoothing)
            if outputs is None:
                names = list(maps)
                outputs = RunOutputs(tempfile.mkdtemp(prefix="fleet_model_"), names, video=False)
            evaluator.add(dataclasses.replace(first, p=maps))
        elif isinstance(msg, FrameTruth):
            metrics = evaluator.score(msg)
            if metrics is not None:
                assert outputs is not None  # a frame's truth follows the frame
                outputs.add(metrics)
    assert first is not None  # the drive had frames
    return {"frames": frames, "cpu_ms_per_frame": {k: v / max(frames, 1) * 1e3 for k, v in cpu.items()},
            "prior_query_ms": _query_ms(pipes["empty"], first), "superpixels_last_frame": int(first.segments.max()) + 1,
            "prior_share_long_memory": {k: float(np.mean(v)) for k, v in share.items()},
            "columns": names, **_scores(outputs, names)}


def _query_ms(pipe, result, repeats: int = 20) -> float:
    """Median CPU ms of one prior query (``knn_vote`` on the prior) for a frame's superpixels."""
    from onboard.core.fleet_prior import knn_vote

    hist = pipe.features(result.image, result.segments).hist
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        knn_vote(pipe.learners[0].prior.knn, hist)
        times.append(time.process_time() - t0)
    return float(np.median(times) * 1e3)


def _scores(outputs, names: list[str]) -> dict[str, Any]:
    """Per segment and column: first-10-s mean AUC, s to AUC 0.8; per column: mean AUC after 30 s."""
    summary = outputs.summary()
    adapt = {(r["segment"], r["memory"]): r["adapt_s"] for r in summary["rows"]}
    t0 = outputs.metrics[0].t
    segments = []
    for label, ms in outputs.segments():
        row = {"segment": label, "start_s": ms[0].t - t0, "columns": {}}
        scored = [m for m in ms if m.t - ms[0].t < FIRST_S and any(a is not None for a in m.auc.values())]
        for name in names:
            # a frame another column scores and this one does not (no answer: all NaN) counts as
            # chance, 0.5, so that an empty start is not averaged over the frames it could answer only
            first = [0.5 if m.auc.get(name) is None else m.auc[name] for m in scored]
            row["columns"][name] = {"auc_first_10s": float(np.mean(first)) if first else None,
                                    "s_to_auc_0.8": adapt[(label, name)]}
        segments.append(row)
    after = {}
    for name in names:
        a = [m.auc[name] for m in outputs.metrics if m.t - t0 >= AFTER_S and m.auc.get(name) is not None]
        after[name] = float(np.mean(a)) if a else None
    return {"segments": segments, "auc_after_30s": after}


def verdict(results: dict[str, Any], start: str, rule: str, memory: str) -> dict[str, Any]:
    """The issue's target for a start with the fleet model (``merged`` memory, or ``empty`` with
    the prior) under ``rule`` against the empty start without the prior."""
    m, e = f"{start}|{rule}|{memory}", f"empty|none|{memory}"
    per_change = []
    for seg in results["segments"]:
        cm, ce = seg["columns"][m], seg["columns"][e]
        inf = math.inf
        tm, te = cm["s_to_auc_0.8"], ce["s_to_auc_0.8"]
        better = ((cm["auc_first_10s"] or 0.0) > (ce["auc_first_10s"] or 0.0)
                  and (inf if tm is None else tm) <= (inf if te is None else te))
        per_change.append({"segment": seg["segment"], "better": bool(better)})
    am, ae = results["auc_after_30s"][m], results["auc_after_30s"][e]
    no_worse = am is not None and ae is not None and am >= ae - TOLERANCE
    return {
        "start": start,
        "rule": rule,
        "memory": memory,
        "per_change": per_change,
        "after_30s_no_worse": bool(no_worse),
        "met": bool(no_worse and all(c["better"] for c in per_change)),
    }


def _f(v: Any) -> str:
    return "never" if v is None else f"{v:.3f}" if isinstance(v, float) else str(v)


def report(results: dict[str, Any]) -> str:
    t = results["test"]
    cols = t["columns"]
    parts = []
    for memory in sorted({c.split("|")[2] for c in cols}, key=lambda s: float(s[:-1])):
        mine = [c for c in cols if c.endswith(f"|{memory}")]
        head = ["segment (start s)"] + [c.rsplit("|", 1)[0] for c in mine]
        auc = [[f"{s['segment']} ({s['start_s']:.0f})"] + [_f(s["columns"][c]["auc_first_10s"]) for c in mine]
               for s in t["segments"]]
        auc.append(["after 30 s (mean AUC)"] + [_f(t["auc_after_30s"][c]) for c in mine])
        adapt = [[f"{s['segment']} ({s['start_s']:.0f})"]
                 + [_f(s["columns"][c]["s_to_auc_0.8"]) for c in mine] for s in t["segments"]]
        parts += [f"### {memory} memory: near-field AUC over the first 10 s of each segment\n\n"
                  + markdown_table(head, auc),
                  f"### {memory} memory: seconds to AUC 0.8 (3-frame running mean) after each change\n\n"
                  + markdown_table(head, adapt)]
    rows = [[v["memory"], f"{v['start']}|{v['rule']}", " ".join(f"{c['segment']}:{'yes' if c['better'] else 'no'}"
                                              for c in v["per_change"]),
             "yes" if v["after_30s_no_worse"] else "no", "MET" if v["met"] else "not met"]
            for v in results["verdicts"]]
    parts.append("### Target: better than the empty start without the prior on every change, no worse after 30 s\n\n"
                 + markdown_table(["memory", "start|rule", "better on the change", "no worse after 30 s",
                                   "target"], rows))
    cost = [[k, v, t["prior_share_long_memory"][k]] for k, v in t["cpu_ms_per_frame"].items()]
    if "prior_query_ms" in t:
        parts.append(f"One prior query (kNN on {t['superpixels_last_frame']} superpixels): "
                     f"{t['prior_query_ms']:.2f} ms CPU, once per learner and frame.")
    parts.append(
        f"### Test drive: {t['frames']} frames; cost with the prior on (Pipeline.feed, CPU)\n\n"
        + markdown_table(
            ["start", "CPU ms per frame", f"share the prior answered (margin {results['margins'][0]:g}, long memory)"],
            cost,
        )
    )
    return "\n\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train-seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--test-seed", type=int, default=0)
    ap.add_argument("--env-length", type=float, default=20.0, help="sim.env_length_m of every drive")
    ap.add_argument("--margins", type=float, nargs="+", default=[0.1, 0.05, 0.0, math.inf])
    ap.add_argument("--json", default="fleet_model")
    args = ap.parse_args(argv)
    if args.test_seed in args.train_seeds:
        ap.error("--test-seed must not be one of --train-seeds (the fleet model comes from other drives)")
    single_thread()
    from onboard.fleet.merge import merge_model_files

    with tempfile.TemporaryDirectory(prefix="fleet_model_") as tmp:
        paths = [Path(tmp) / f"seed{s}.safetensors" for s in args.train_seeds]
        trained = [train(s, args.env_length, p) for s, p in zip(args.train_seeds, paths)]
        merged = merge_model_files(paths, Path(tmp) / "fleet.safetensors")
        merged.pop("model")
        test = measure_drive(args.test_seed, args.env_length, Path(tmp) / "fleet.safetensors", args.margins)
    results = {"env_length_m": args.env_length, "train_seeds": args.train_seeds, "test_seed": args.test_seed,
               "margins": args.margins, "training": trained, "merge": merged, "test": test}
    memories = sorted({c.split("|")[2] for c in test["columns"]}, key=lambda s: float(s[:-1]))
    rules = ["none"] + [f"margin {m:g}" for m in args.margins]
    results["verdicts"] = [verdict(test, start, rule, mem) for mem in memories for start in ("merged", "empty")
                           for rule in rules if (start, rule) != ("empty", "none")]
    print(report(results))
    print(f"\nwrote {write_json(args.json, results)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
