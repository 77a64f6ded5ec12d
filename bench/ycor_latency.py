"""Per-frame latency of the perception-and-learning loop on real YCOR frames, by stage.

    python -m bench.ycor_latency [--frames 60] [--backends slic seeds] [--quick]

For each resolution (640x480, resized from the native frames; and the native 1024x544) and each
superpixel backend, the loop runs frame after frame over the first ``--frames`` YCOR frames (in
block order; at least 50), one torch thread, and times each stage separately with
``time.perf_counter``:

1. superpixels: ``perception.superpixels.segment`` (size 30, ruler 10; SLIC with 10 and with 5
   iterations, SEEDS, and fast-slic where it is installed);
2. features: ``perception.features.superpixel_features`` (HSV + LBP histograms, default config);
3. projection: ``FeatureProjector.transform`` of the frame's training samples (fitted once on the
   first frame);
4. INBC update: ``INBC.partial_fit`` on the frame's footprint and emulated event samples (as in
   :mod:`bench.ycor_selfsupervised`) and ``remove`` of the samples older than 5 frames;
5. look-alike graph: ``perception.feature_spreading.look_alike_graph`` of the frame's colour and
   texture histograms and its ``spreading_solver`` (when ``Settings.spreading > 0``; the runtime
   builds both on its worker);
6. classification, for each learner of :mod:`bench.ycor_selfsupervised` (every superpixel of the
   frame, before that frame's update, as on the robot; then ``spread_scores`` over the look-alike
   graph when ``Settings.spreading > 0``, then the smoothing of the scores over the
   superpixel graph, ``perception.smoothing``, adjacency included, when ``Settings.smoothing > 0``):
   ``classification`` = ``BhattacharyyaKNN.from_inbc`` plus ``predict_proba``;
   ``classification_pu`` = ``PULogistic.predict_proba`` of the model fitted after the last frame;
7. PU update: ``PULogistic.fit`` on the held samples and the unlabelled near-field superpixels of
   the held frames (the PU learner's learning step, beside the INBC update).

Image decoding and resizing are not timed. Each stage is timed twice: wall time
(``time.perf_counter``) and the process's CPU time (``time.process_time``; with one torch thread
and no other thread working, the CPU the stage used, which is much less sensitive than wall time to
other jobs on the same 2 vCPUs). The table gives the median over frames (and the
90th percentile) in milliseconds; "sp+feat+cls" is superpixels + features + look-alike graph +
classification, the figure the issue's 33 ms budget is about (both learners' classification
included). The machine is shared: figures are inflated and noisy, so compare rows of one run.

Writes ``bench/results/ycor_latency.json``.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from bench._common import markdown_table, single_thread, write_json
from bench.ycor_clustering import (
    ITERATIONS,
    N_CLASSES,
    RULER,
    YCOR_ROOT,
    FrameSet,
    band_mask,
    frame_ids,
    trapezoid_mask,
)
from bench.ycor_learning import Settings, training_samples
from bench.ycor_scoring import NEAR_FIELD_ROW
from perception.descriptors import DESCRIPTORS

RESOLUTIONS = {"640x480": (640, 480), "1024x544 (native)": None}
BACKENDS: dict[str, dict[str, Any]] = {
    "slic": {"backend": "slic", "iterations": ITERATIONS},
    "slic-5it": {"backend": "slic", "iterations": 5},
    "seeds": {"backend": "seeds", "iterations": 4},
    "fast-slic": {"backend": "fast-slic", "iterations": ITERATIONS},  # only where fast_slic is installed
    # the onboard loop's presets: perception.superpixels.realtime_kwargs() + FeatureConfig.realtime()
    "realtime": {"preset": "realtime"},
}
STAGES = ("superpixels", "features", "look_alike_graph", "projection", "inbc_update", "pu_update", "classification",
          "classification_pu")
TARGET_MS = 33.0


def frame_set(feat, sp: np.ndarray, classes: np.ndarray, foot: np.ndarray, band: np.ndarray, f: int) -> FrameSet:
    """The one-frame FrameSet :func:`bench.ycor_learning.training_samples` reads."""
    S = feat.hist.shape[0]
    flat = sp.ravel().astype(np.int64)
    counts = np.bincount(flat * N_CLASSES + classes.ravel(), minlength=S * N_CLASSES).reshape(S, N_CLASSES)
    pixels = counts.sum(1)
    return FrameSet(
        size=30, resolution=(sp.shape[1], sp.shape[0]), frame=np.full(S, f), hist=feat.hist,
        block_slices=list(feat.block_slices.values()), gt=counts.argmax(1), class_counts=counts, pixels=pixels,
        centroid=feat.centroids, footprint=np.bincount(flat, weights=foot, minlength=S) / pixels,
        band=np.bincount(flat, weights=band, minlength=S) / pixels,
    )


def run_loop(frames: list[int], resolution, seg_params: Mapping[str, Any], st: Settings,
             descriptors: tuple[str, ...] = ()) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    # One function over 60 lines on purpose: the stages run and are timed inline, in the robot's
    # order; split into helpers, the timers would no longer sit next to what they time.
    from datasets import ycor
    from inbc import INBC, BhattacharyyaKNN, PULogistic, p_traversable
    from inbc.pu_classifier import hellinger_embedding
    from perception import superpixels
    from perception.descriptors import with_descriptors
    from perception.feature_spreading import look_alike_graph, spread_scores, spreading_solver
    from perception.features import FeatureConfig, superpixel_features
    from perception.position import with_position
    from perception.projection import FeatureProjector
    from perception.smoothing import smooth_probabilities, superpixel_adjacency

    if seg_params.get("preset") == "realtime":
        seg_params, feature_config = superpixels.realtime_kwargs(), FeatureConfig.realtime()
    else:
        feature_config = FeatureConfig()

    rng = np.random.default_rng(0)
    model = INBC(alpha=st.alpha, random_state=0)
    projector = None
    # frame -> (ids, hist, labels, unlabelled hist)
    held: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
    pu: PULogistic | None = None
    times: dict[str, list[float]] = {k: [] for k in STAGES + ("n_superpixels",)}
    cpu: dict[str, list[float]] = {k: [] for k in STAGES}
    masks = None
    for t, f in enumerate(frames):
        rgb, classes = ycor.load_frame(YCOR_ROOT, f, size=resolution)  # not timed
        if masks is None:
            H, W = classes.shape
            masks = (trapezoid_mask(H, W).ravel(), band_mask(H, W).ravel())
        t0, c0 = time.perf_counter(), time.process_time()
        sp = superpixels.segment(rgb, size=30, ruler=RULER, **seg_params)
        t1, c1 = time.perf_counter(), time.process_time()
        feat = superpixel_features(rgb, sp, feature_config)
        if descriptors:  # perception.descriptors blocks, timed with the features
            feat = with_descriptors(feat, rgb, sp, descriptors)
        if st.position_bins > 0:  # the learner's image-row block (bench.ycor_learning.learner_features)
            feat = with_position(feat, rgb.shape[0], st.position_bins)
        t2, c2 = time.perf_counter(), time.process_time()
        times["superpixels"].append(t1 - t0)
        times["features"].append(t2 - t1)
        cpu["superpixels"].append(c1 - c0)
        cpu["features"].append(c2 - c1)
        times["n_superpixels"].append(float(feat.hist.shape[0]))
        look_alikes = None
        if st.spreading > 0:
            t3, c3 = time.perf_counter(), time.process_time()
            graph = look_alike_graph(hellinger_embedding(feat.hist[:, : feature_config.dim],
                                                         feature_config.block_slices()), st.spreading_k)
            look_alikes = spreading_solver(graph, st.spreading)
            times["look_alike_graph"].append(time.perf_counter() - t3)
            cpu["look_alike_graph"].append(time.process_time() - c3)
        else:
            times["look_alike_graph"].append(0.0)
            cpu["look_alike_graph"].append(0.0)
        if held:
            ids = np.concatenate([h[0] for h in held.values()])
            hist = np.concatenate([h[1] for h in held.values()])
            lab = np.concatenate([h[2] for h in held.values()])
            t3, c3 = time.perf_counter(), time.process_time()
            clf = BhattacharyyaKNN.from_inbc(model, hist, lab, ids=ids, k=st.k, representation=st.representation,
                                             weights=st.weights, prior_weight=st.prior_weight,
                                             blocks=feat.block_slices)
            p = p_traversable(clf, feat.hist)
            if look_alikes is not None:  # then the smoothing, as bench.ycor_selfsupervised does
                p = spread_scores(p, look_alikes, st.spreading_weight)
            if st.smoothing > 0:  # over the superpixel graph, as bench.ycor_selfsupervised does
                smooth_probabilities(p, superpixel_adjacency(sp, p.size), st.smoothing)
            times["classification"].append(time.perf_counter() - t3)
            cpu["classification"].append(time.process_time() - c3)
            t3, c3 = time.perf_counter(), time.process_time()
            p = p_traversable(pu, feat.hist)
            if look_alikes is not None:
                p = spread_scores(p, look_alikes, st.spreading_weight)
            if st.smoothing > 0:
                smooth_probabilities(p, superpixel_adjacency(sp, p.size), st.smoothing)
            times["classification_pu"].append(time.perf_counter() - t3)
            cpu["classification_pu"].append(time.process_time() - c3)
        fs = frame_set(feat, sp, classes, *masks, f)
        rows, labels = training_samples(fs, np.arange(fs.gt.size), rng, st)
        if projector is None:
            projector = FeatureProjector(st.n_components).partial_fit(feat.hist)
        t4, c4 = time.perf_counter(), time.process_time()
        Z = projector.transform(feat.hist[rows]) if rows.size else None
        t5, c5 = time.perf_counter(), time.process_time()
        if rows.size:
            model.partial_fit(np.asarray(Z, dtype=np.float64))
            near = np.flatnonzero(np.asarray(feat.centroids)[:, 1] >= NEAR_FIELD_ROW * rgb.shape[0])
            held[f] = (np.asarray(model.last_ids_), feat.hist[rows], labels, feat.hist[np.setdiff1d(near, rows)])
        recent = set(frames[max(0, t + 1 - st.window) : t + 1])
        old = [g for g in held if g not in recent]
        if old:
            model.remove(np.concatenate([held.pop(g)[0] for g in old]))
        t6, c6 = time.perf_counter(), time.process_time()
        if held:
            unl = np.concatenate([h[3] for h in held.values()])
            pu = PULogistic(st.unlabelled_weight, st.pu_c, blocks=feat.block_slices).fit(
                np.concatenate([np.concatenate([h[1] for h in held.values()]), unl]),
                np.r_[np.concatenate([h[2] for h in held.values()]), np.full(len(unl), -1)])
        t7, c7 = time.perf_counter(), time.process_time()
        times["projection"].append(t5 - t4)
        times["inbc_update"].append(t6 - t5)
        times["pu_update"].append(t7 - t6)
        cpu["projection"].append(c5 - c4)
        cpu["inbc_update"].append(c6 - c5)
        cpu["pu_update"].append(c7 - c6)
    return times, cpu


def summarize(times: dict[str, list[float]]) -> dict:
    out: dict[str, Any] = {
        k: {"median_ms": float(np.median(v) * 1e3), "p90_ms": float(np.percentile(v, 90) * 1e3), "n": len(v)}
        for k, v in times.items() if k != "n_superpixels" and v}
    n = min(len(times["superpixels"]), len(times["features"]), len(times["classification"]))
    # per-frame sums over the frames that had every stage, then the median of the sums
    last = {k: np.array(times[k][-n:]) for k in STAGES}
    sums = {"sp+feat+cls": last["superpixels"] + last["features"] + last["look_alike_graph"] + last["classification"]
            + last["classification_pu"],
            "total": sum(last.values())}
    for k, v in sums.items():
        out[k] = {"median_ms": float(np.median(v) * 1e3), "p90_ms": float(np.percentile(v, 90) * 1e3), "n": n}
    out["superpixels_per_frame"] = float(np.median(times["n_superpixels"]))
    return out


def main(argv: list[str] | None = None) -> int:
    single_thread()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--backends", nargs="+", default=list(BACKENDS), choices=list(BACKENDS))
    ap.add_argument("--quick", action="store_true", help="50 frames, SLIC and the real-time presets only")
    ap.add_argument("--descriptors", nargs="+", default=[], choices=list(DESCRIPTORS),
                    help="also run each backend with these perception.descriptors blocks, side by side")
    ap.add_argument("--resolutions", nargs="+", default=list(RESOLUTIONS), choices=list(RESOLUTIONS))
    ap.add_argument("--json", default="ycor_latency")
    args = ap.parse_args(argv)
    if args.quick:
        args.frames, args.backends = 50, ["slic", "realtime"]
    from perception.superpixels import fast_slic_available

    if "fast-slic" in args.backends and not fast_slic_available():
        print("note: fast_slic is not installed; skipping the fast-slic backend", file=sys.stderr)
        args.backends = [b for b in args.backends if b != "fast-slic"]
    if args.frames < 50:
        print("note: fewer than 50 frames; the issue asks for medians over at least 50", file=sys.stderr)
    frames = frame_ids()[: args.frames]
    st = Settings()
    results: dict = {"frames": len(frames), "settings": {"size": 30, "ruler": RULER, **vars(st)}, "runs": {},
                     "load_average_before": os.getloadavg()}
    rows = []
    runs = [(b, ()) for b in args.backends] + [(b, tuple(args.descriptors)) for b in args.backends if args.descriptors]
    for res_name in args.resolutions:
        res = RESOLUTIONS[res_name]
        for b, descriptors in sorted(runs, key=lambda r: args.backends.index(r[0])):
            wall, cpu = run_loop(frames, res, BACKENDS[b], st, descriptors)
            b = b if not descriptors else f"{b} + {' + '.join(descriptors)}"
            s = summarize(wall)
            c = summarize({**cpu, "n_superpixels": wall["n_superpixels"]})
            results["runs"][f"{res_name} {b}"] = {"wall": s, "cpu": c}
            print(f"  {res_name} {b}: sp+feat+cls {s['sp+feat+cls']['median_ms']:.1f} ms wall, "
                  f"{c['sp+feat+cls']['median_ms']:.1f} ms CPU", file=sys.stderr)
            for kind, v in (("wall", s), ("CPU", c)):
                rows.append(
                    [res_name, b, kind, f"{v['superpixels_per_frame']:.0f}"]
                    + [f"{v[k]['median_ms']:.1f} ({v[k]['p90_ms']:.1f})" for k in STAGES + ("sp+feat+cls", "total")]
                    + ["met" if v["sp+feat+cls"]["median_ms"] <= TARGET_MS else "missed"]
                )
    headers = (
        ["resolution", "superpixels", "time", "S/frame"]
        + [f"{k} ms" for k in STAGES]
        + ["sp+feat+cls ms", "total ms", f"<= {TARGET_MS:.0f} ms"]
    )
    results["load_average_after"] = os.getloadavg()
    print(
        f"\n### Per-frame latency, median (p90) over {len(frames)} frames, 1 torch thread, s = 30 "
        f"(load average {results['load_average_before'][0]:.1f} before, {results['load_average_after'][0]:.1f} after, "
        f"{os.cpu_count()} CPUs)\n"
    )
    print(markdown_table(headers, rows))
    path = write_json(args.json, results)
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
