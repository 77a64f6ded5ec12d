"""Perception across cameras: the YCOR frames through an emulated lower, narrower camera.

    python -m bench.ycor_camera [--views low-narrow lower-narrower] [--json ycor_camera]

Another robot's camera sees the ground from lower down and with a narrower lens. It is emulated
on the native 1024x544 frames by cutting a window of the frame (narrower: a part of the width;
lower: the lower part, as a camera pitched down towards the ground near it sees) and scaling it
to a smaller image (:data:`VIEWS`; labels by nearest neighbour). The emulated frames are
segmented and described afresh at their own size (SLIC, ruler 10, 10 iterations, superpixel size
30 px as on the native frames: the robot's configuration, not scaled).

What a camera model gives (the footprint, the event zones, the horizon rule, the near field
scored, the row block) is placed by the ground, not by the emulated image's rows: each emulated
superpixel's centroid is taken back to the native frame's coordinates, where
:mod:`bench.ycor_learning` draws them. So both cameras label and are scored on the same
ground; the emulated one sees less of it, at fewer pixels.

The native frames are the benchmarks' (their cached features). The learner is :mod:`bench.ycor_learning`'s
default (the PU learner, spreading, smoothing, window 3). The view is chosen on ``ycor/tune/``
(its first ``--tune-blocks`` blocks): the most demanding view (the last of ``--views``) whose
near-field AUC there is within :data:`TARGET_GAP` of the native frames' on the same ground (below),
else the first; it is then reported
on ``ycor/train/`` (the first ``--train-blocks`` of its eight benchmark blocks) beside the native
frames of the same blocks. Beside each view: the native frames scored only on the ground that view
sees (their superpixels centred inside its window), the comparison on the same ground.

Prints markdown tables and writes ``bench/results/<json>.json``.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass

import numpy as np

from bench._common import markdown_table, single_thread, write_json
from bench.ycor_clustering import (
    ITERATIONS,
    N_CLASSES,
    RULER,
    SPLITS,
    FrameSet,
    _block_pairs,
    _features_fn,
    band_mask,
    block_frames,
    trapezoid_mask,
)

TARGET_GAP = 0.03  # near-field AUC within this of native (reported, never asserted)
SIZE = 30  # superpixel size (px), native and emulated


@dataclass(frozen=True)
class View:
    """A window of the native frame (fractions: x from the left, y from the top) scaled to ``width`` px."""

    x0: float
    x1: float
    y0: float
    y1: float
    width: int

    def window(self, w: int, h: int) -> tuple[int, int, int, int]:
        return round(self.x0 * w), round(self.x1 * w), round(self.y0 * h), round(self.y1 * h)

    def describe(self) -> str:
        return (f"x {self.x0:.2f}-{self.x1:.2f}, y {self.y0:.2f}-{self.y1:.2f} of the frame, "
                f"scaled to {self.width} px wide")


VIEWS = {
    "low-narrow": View(0.2, 0.8, 0.3, 1.0, 480),  # 60 % of the width (a ~40 deg lens for YCOR's ~65), lower 70 %
    "lower-narrower": View(0.25, 0.75, 0.4, 1.0, 400),  # half the width, lower 60 %
}


def emulated_frames(split: str, view: View, blocks: int | None = None, verbose: bool = True):
    """``(FrameSet, adjacency, image size)`` of the frames of the split's first ``blocks`` blocks
    (None: all) through ``view`` (module docstring): features of the emulated image; centroids,
    footprint and band coverage in native terms."""
    import cv2
    import scipy.sparse as sp

    from datasets import ycor
    from perception import superpixels
    from perception.smoothing import superpixel_adjacency

    features = _features_fn()
    parts, adjacency, t0 = [], [], time.perf_counter()
    ids = [f for frames in list(block_frames(split).values())[:blocks] for f in frames]
    for n, f in enumerate(ids):
        rgb, classes = ycor.load_frame(SPLITS[split], f)
        H, W = classes.shape
        x0, x1, y0, y1 = view.window(W, H)
        scale = view.width / (x1 - x0)
        size = (view.width, round((y1 - y0) * scale))

        def cut(a, interpolation, x0=x0, x1=x1, y0=y0, y1=y1, size=size):
            return cv2.resize(np.ascontiguousarray(a[y0:y1, x0:x1]), size, interpolation=interpolation)
        img, cls = cut(rgb, cv2.INTER_AREA), cut(classes, cv2.INTER_NEAREST)
        foot = cut(trapezoid_mask(H, W).astype(np.float32), cv2.INTER_AREA).ravel()
        band = cut(band_mask(H, W).astype(np.float32), cv2.INTER_AREA).ravel()
        labels = superpixels.segment(img, size=SIZE, ruler=RULER, iterations=ITERATIONS)
        S = int(labels.max()) + 1
        feat = features(img, labels)
        flat = labels.ravel().astype(np.int64)
        counts = np.bincount(flat * N_CLASSES + cls.ravel().astype(np.int64), minlength=S * N_CLASSES).reshape(S, -1)
        pixels = counts.sum(1)
        centroid = np.asarray(feat.centroids, np.float32) / scale + np.array([x0, y0], np.float32)
        parts.append({
            "frame": np.full(S, f, np.int64), "hist": np.asarray(feat.hist, np.float32),
            "gt": np.asarray(ycor.superpixel_ground_truth(cls, labels, S)).astype(np.int64),
            "class_counts": counts.astype(np.int32), "pixels": pixels, "centroid": centroid,
            "footprint": (np.bincount(flat, weights=foot, minlength=S) / pixels).astype(np.float32),
            "band": (np.bincount(flat, weights=band, minlength=S) / pixels).astype(np.float32)})
        adjacency.append(superpixel_adjacency(labels, S))
        block_slices = _block_pairs(feat.block_slices)
        if verbose and (n + 1) % 40 == 0:
            print(
                f"  {split} {view.width} px: {n + 1}/{len(ids)} frames, {time.perf_counter() - t0:.0f} s",
                file=sys.stderr,
            )
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    fs = FrameSet(size=SIZE, resolution=(W, H), block_slices=block_slices, split=split, **cat)
    return fs, sp.block_diag(adjacency, format="csr"), size


def evaluate(fs: FrameSet, adjacency, blocks: int | None = None) -> dict:
    """The default learner on the first ``blocks`` blocks of ``fs`` (None: all): pooled
    near-field AUC and per-block AUCs."""
    from bench.ycor_learning import PU_LEARNER, run_environment
    from bench.ycor_scoring import block_summary, scoped_metrics
    from datasets.ycor import traversability_table

    trav = traversability_table().astype(np.int64)
    pooled: dict[str, list] = {k: [] for k in ("p", "y", "cls", "row", "idx")}
    per_block = {}
    for b, (name, frames) in enumerate(list(block_frames(fs.split).items())[:blocks]):
        r = run_environment(fs, frames, trav, PU_LEARNER, seed=b, adjacency=adjacency)
        per_block[name] = scoped_metrics(r["p"], r["y"], r["cls"], r["row"])
        for k in pooled:
            pooled[k].append(r[k])
    scored = {k: np.concatenate(v) for k, v in pooled.items()}
    out = scoped_metrics(scored["p"], scored["y"], scored["cls"], scored["row"])
    summary = block_summary(per_block)
    return {"near": out["near_field"], "mean_block_auc": summary["near_field"]["mean_block_auc"],
            "superpixels": int(len(fs.frame)), "blocks": {n: v["near_field"]["auc"] for n, v in per_block.items()},
            "scored": {**scored, "centroid": fs.centroid[scored["idx"]]}}  # not in the JSON


def on_ground_of(native_result: dict, view: View, resolution: tuple[int, int] = (1024, 544)) -> dict:
    """The native frames' near field scored only where ``view`` sees (centroids inside its window)."""
    from bench.ycor_scoring import scoped_metrics

    s = native_result["scored"]
    x0, x1, y0, y1 = view.window(*resolution)
    inside = (
        (s["centroid"][:, 0] >= x0)
        & (s["centroid"][:, 0] < x1)
        & (s["centroid"][:, 1] >= y0)
        & (s["centroid"][:, 1] < y1)
    )
    near = scoped_metrics(s["p"][inside], s["y"][inside], s["cls"][inside], s["row"][inside])["near_field"]
    return {"near": near, "mean_block_auc": None, "superpixels": int(inside.sum()), "image": list(resolution)}


def native(split: str, blocks: int | None = None) -> dict:
    """The native frames of the first ``blocks`` blocks (None: all): the benchmarks' cached
    features (``bench.ycor_clustering.frame_features``) and their superpixel adjacency (the
    cached one of the whole split when there is one, else the blocks' own, re-segmented)."""
    import hashlib

    import scipy.sparse as sp

    from bench.ycor_clustering import (
        CACHE,
        CACHE_VERSION,
        _settings_key,
        frame_adjacency,
        frame_features,
        resegmented_frames,
    )
    from perception.smoothing import superpixel_adjacency

    fs = frame_features([SIZE], split=split)[SIZE]
    ids = [f for frames in list(block_frames(split).values())[:blocks] for f in frames]
    keep = np.isin(fs.frame, ids)
    sub = fs.select(keep)
    key = hashlib.sha1(repr((CACHE_VERSION, fs.size, fs.resolution, fs.hist.shape, _settings_key(), fs.split)).encode())
    if blocks is None or (CACHE / f"ycor_adjacency_s{fs.size}_{key.hexdigest()[:12]}.npz").exists():
        rows = np.flatnonzero(keep)
        adjacency = frame_adjacency(fs)[rows][:, rows]
    else:
        adjacency = sp.block_diag([superpixel_adjacency(labels, r.size) for _, _, labels, r in resegmented_frames(sub)],
                                  format="csr")
    return {**evaluate(sub, adjacency, blocks), "image": [1024, 544]}


def emulated(split: str, view: View, blocks: int | None = None) -> dict:
    fs, adjacency, size = emulated_frames(split, view, blocks)
    return {**evaluate(fs, adjacency, blocks), "image": list(size)}


def run(view_names: list[str], tune_blocks: int | None, train_blocks: int | None) -> dict:
    out: dict = {"tune": {"native": native("tune", tune_blocks)}, "train": {}, "views": {},
                 "tune_blocks": tune_blocks, "train_blocks": train_blocks}
    for name in view_names:
        out["tune"][name] = emulated("tune", VIEWS[name], tune_blocks)
        out["views"][name] = VIEWS[name].describe()
    for name in view_names:
        out["tune"][f"native, where {name} sees"] = on_ground_of(out["tune"]["native"], VIEWS[name])
    within = [n for n in view_names if out["tune"][f"native, where {n} sees"]["near"]["auc"]
              - out["tune"][n]["near"]["auc"] <= TARGET_GAP]
    chosen = within[-1] if within else view_names[0]
    out["chosen"] = chosen
    out["train"] = {"native": native("train", train_blocks), chosen: emulated("train", VIEWS[chosen], train_blocks)}
    out["train"][f"native, where {chosen} sees"] = on_ground_of(out["train"]["native"], VIEWS[chosen])
    for split in ("tune", "train"):
        for r in out[split].values():
            r.pop("scored", None)
    return out


def report(results: dict) -> str:
    rows = []
    for split in ("tune", "train"):
        base = results[split]["native"]["near"]["auc"]
        for name, r in results[split].items():
            near, same = r["near"], results[split].get(f"native, where {name} sees")
            label = f"{name} (chosen)" if name == results["chosen"] else name
            rows.append(
                [
                    split,
                    label,
                    "x".join(map(str, r["image"])),
                    r["superpixels"],
                    near["auc"],
                    near["auc"] - base,
                    "-" if same is None else near["auc"] - same["near"]["auc"],
                    near["tpr_at_8fpr"],
                    "-" if r["mean_block_auc"] is None else r["mean_block_auc"],
                ]
            )
    views = "\n".join(f"- `{n}`: {d}" for n, d in results["views"].items())
    return ("### Near-field AUC, native and emulated cameras (default PU learner)\n\n" + views + "\n\n"
            + markdown_table(["split", "camera", "image", "superpixels", "near-field AUC", "vs native",
                              "vs native on the same ground", "TPR at 8 % FPR", "mean block AUC"], rows))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--views", nargs="+", choices=sorted(VIEWS), default=list(VIEWS),
                    help="the candidate views, least to most demanding")
    ap.add_argument("--tune-blocks", type=int, default=2,
                    help="choose the view on the first N blocks of ycor/tune/ (default 2; 0: all)")
    ap.add_argument("--train-blocks", type=int, default=0,
                    help="report on the first N blocks of ycor/train/ (default 0: all eight)")
    ap.add_argument("--json", default="ycor_camera")
    args = ap.parse_args(argv)
    single_thread()
    results = run(args.views, args.tune_blocks or None, args.train_blocks or None)
    print(report(results))
    print(f"\nwrote {write_json(args.json, results)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
