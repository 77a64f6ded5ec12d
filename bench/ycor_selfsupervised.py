"""Fig. 6 of the paper on real off-road frames (YCOR): self-supervised traversability, per environment.

    python -m bench.ycor_selfsupervised [--quick] [--sizes 20 30 50 100 150] [--window 5]
                                        [--n-components 8] [--sweep]

Each YCOR block of 20 neighbouring frames is one "environment" the robot enters knowing nothing.
Frames are taken in id order; for frame t the model (trained on frames t-W..t-1) classifies every
superpixel of frame t, then learns from frame t's training samples. Frame 0 of a block is only
learned from. Frames are at their native 1024x544 (the features come from the cache of
:mod:`bench.ycor_clustering`: SLIC, ruler 10, 10 iterations; default HSV + LBP features).

Training samples: only what a robot could know.
- Footprint (traversable, whatever the ground truth says): the superpixels with at least half
  their pixels in the trapezoid at the bottom centre of the image where the vehicle drives next,
  above the hood (``bench.ycor_clustering.FOOTPRINT``: rows 0.72 H to 0.90 H, x from 0.40-0.60 W at
  the top to 0.32-0.68 W at the bottom), and not mostly void.
- Emulated bumper/slip events (non-traversable): of the superpixels with at least half their
  pixels in the band just ahead of the footprint (rows 0.55 H to 0.72 H, full width), those whose
  ground truth is obstacle, low vegetation or high vegetation, each kept with probability
  ``--event-rate`` (0.1; seeded), as if the robot had driven there and hit it or spun. This is the
  only place ground truth enters training, sparsely, and never for the frame being scored.
- The horizon rule (non-traversable; ``--horizon``, ``--horizon-samples``): superpixels whose
  centroid lies in the top 25 % of the image (above 0.25 H), not mostly void, of which 30 per frame
  are drawn (seeded). A robot knows this from geometry, not from looking: with the camera's
  extrinsics and the IMU's attitude the ground plane's horizon is a line in the image, and what
  lies above it is not ground the vehicle can reach. YCOR publishes no calibration, so the line is
  a fixed row; the YCOR camera's horizon sits at about 0.3-0.4 H in these frames and 0.25 H leaves
  a margin for pitch and slopes. 2.2 % of the superpixels centred there are traversable classes
  (their label is then wrong, as a footprint label on grass-covered rock is).

Learner: each superpixel's colour and texture histograms, plus (``--position-bins``, 2) the
image-row block of :mod:`perception.position` (a soft 2-bin histogram of the centroid's row, one
more block of the Bhattacharyya distance). The histograms of the samples are projected by ``perception.projection.FeatureProjector``
(``--n-components``, fitted on all superpixels of the environment's first frame, label-free, then
frozen so held points and new ones share the axes) and fed to ``inbc.INBC.partial_fit``; the
samples of frames older than ``--window`` frames are ``remove``d (the memory window). The
classifier is ``inbc.BhattacharyyaKNN.from_inbc`` on the raw histograms of the held samples and
scores ``p(traversable)`` for each superpixel of the next frame. Defaults (the best of the sweep,
see docs/ycor-benchmarks.md): ``representation="members"`` (every held sample is a reference
carrying its INBC cluster's eq. 22 label), ``k=10``, distance weights, pseudo-vote
``prior_weight=5`` (ties broken, unfamiliar terrain pulled to 0.5), per-block Bhattacharyya
distance. The sweep also runs the paper's plain vote over cluster means (``mean``, k=3, a=0) and
an ablation without clusters (``samples``: each sample votes its own label).

Scoring: ground truth of a superpixel = ``datasets.ycor.traversability_of`` its majority class
(smooth trail, grass, rough trail traversable; obstacle, vegetation and sky not; void and puddle
ignored). ROC AUC (``sklearn.metrics.roc_auc_score``, traversable = positive, one point per
superpixel) per block and pooled over all blocks, and the TPR at 8% FPR: the highest TPR of a
threshold whose FPR is at most 0.08 (``sklearn.metrics.roc_curve``). Also given without sky (sky
is an easy negative), and for the superpixels centred below 0.25 H only, where the horizon rule
gives no label: the figure the appearance learner earns on the ground itself.

Smoothing (``--smoothing``, 0.5): each frame's scores are smoothed over the superpixel adjacency
graph by :func:`perception.smoothing.smooth_probabilities` (3 steps of
``q <- (1 - w) p + w A q``): terrain is spatially coherent, the kNN scores each superpixel alone.
The adjacency of the cached superpixels comes from re-segmenting the frames once
(``bench.ycor_clustering.frame_adjacency``, cached).

``--overlays DIR`` writes, for each block, the last frame tinted green (traversable) to red
(``perception.overlay``), to look at.

``--sweep`` (at s = 30): the projection (none = the raw 50-bin histograms, 4, 8, 16 components),
``k`` and the cluster representation, and the window length. ``--quick``: s = 30, default settings
only (about a minute once the feature cache exists).

Prints markdown tables and writes ``bench/results/ycor_selfsupervised.json``.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from sklearn.metrics import roc_auc_score, roc_curve

from bench._common import markdown_table, single_thread, write_json
from bench.ycor_clustering import SIZES, VOID, FrameSet, block_frames, frame_adjacency, frame_features

SKY = 8
NON_TRAVERSABLE_EVENT_CLASSES = (5, 6, 7)  # obstacle, low vegetation, high vegetation
FPR_OPERATING_POINT = 0.08
# Targets of issue 3 (reported, never asserted).
TARGET_AUC = 0.90
TARGET_TPR = 0.91


@dataclass(frozen=True)
class Settings:
    """One configuration of the emulated robot and its learner."""

    window: int = 5  # frames held in memory
    n_components: int = 8  # 0 = no projection (INBC on the raw histograms)
    k: int = 10
    representation: str = "members"  # "mean" | "members" | "samples" (ablation: no clusters)
    weights: str = "distance"
    prior_weight: float = 5.0  # BhattacharyyaKNN's pseudo-vote; 0 = the paper's plain vote
    event_rate: float = 0.1
    min_cover: float = 0.5
    alpha: float = 1.0
    supervision: str = "self"  # "self" (footprint + events + horizon) | "oracle" (reference: every labelled superpixel)
    horizon: float = 0.25  # superpixels centred above this fraction of the height are not ground (0 = no rule)
    horizon_samples: int = 30  # of them, learned per frame (drawn, seeded)
    position_bins: int = 2  # the image-row block (perception.position); 0 = colour and texture only
    smoothing: float = 0.5  # neighbours' share in perception.smoothing (3 steps); 0 = each superpixel alone

    def tag(self) -> str:
        head = "ORACLE labels " if self.supervision == "oracle" else ""
        return (f"{head}W={self.window} nc={self.n_components or 'raw'} k={self.k} {self.representation}/{self.weights} "
                f"a={self.prior_weight:g} events={self.event_rate} horizon={self.horizon:g}x{self.horizon_samples} "
                f"pos={self.position_bins} smooth={self.smoothing:g}")


def learner_features(fs: FrameSet, st: Settings) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """``(N, D')`` histograms the learner sees and their blocks: the cached colour and texture
    blocks, then (``position_bins > 0``) the image-row block of :mod:`perception.position`."""
    if st.position_bins <= 0:
        return fs.hist, list(fs.block_slices)
    from perception.position import position_histograms

    pos = position_histograms(fs.centroid[:, 1], fs.resolution[1], st.position_bins)
    start = fs.hist.shape[1]
    return (np.ascontiguousarray(np.concatenate([fs.hist, pos], 1), dtype=np.float32),
            list(fs.block_slices) + [(start, start + st.position_bins)])


def tpr_at_fpr(y: np.ndarray, p: np.ndarray, fpr_max: float = FPR_OPERATING_POINT) -> float:
    """Highest true positive rate among thresholds whose false positive rate is <= ``fpr_max``."""
    fpr, tpr, _ = roc_curve(y, p)
    ok = fpr <= fpr_max + 1e-12
    return float(tpr[ok].max()) if ok.any() else 0.0


def training_samples(fs: FrameSet, rows: np.ndarray, rng: np.random.Generator, st: Settings) -> tuple[np.ndarray, np.ndarray]:
    """Rows of the frame's footprint (label 1) and emulated event (label 0) samples.

    With ``st.supervision == "oracle"`` (a reference, not a robot): every superpixel of the frame
    with its ground-truth traversability (ignored classes left out)."""
    gt = fs.gt[rows]
    if st.supervision == "oracle":
        from datasets.ycor import traversability_table

        y = traversability_table().astype(np.int64)[gt]
        return rows[y >= 0], y[y >= 0]
    foot = rows[(fs.footprint[rows] >= st.min_cover) & (gt != VOID)]
    hit = (fs.band[rows] >= st.min_cover) & np.isin(gt, NON_TRAVERSABLE_EVENT_CLASSES)
    hit &= rng.random(rows.size) < st.event_rate
    events = rows[hit & ~np.isin(rows, foot)]
    above = np.zeros(0, np.int64)
    if st.horizon > 0 and st.horizon_samples > 0:
        up = rows[(fs.centroid[rows, 1] < st.horizon * fs.resolution[1]) & (gt != VOID)]
        up = up[~np.isin(up, foot) & ~np.isin(up, events)]
        above = np.sort(rng.choice(up, min(st.horizon_samples, up.size), replace=False)) if up.size else above
    neg = np.r_[events, above]
    return np.r_[foot, neg], np.r_[np.ones(foot.size, np.int64), np.zeros(neg.size, np.int64)]


def run_environment(fs: FrameSet, frames: list[int], trav: np.ndarray, st: Settings, seed: int,
                    adjacency=None) -> dict:
    """Emulate one environment; returns the scored (p, y, class) of frames 1.. and timings.
    ``adjacency``: the ``(N, N)`` superpixel boundary lengths of ``fs`` (needed when
    ``st.smoothing > 0``; ``bench.ycor_clustering.frame_adjacency``)."""
    from inbc import INBC, BhattacharyyaKNN
    from perception.projection import FeatureProjector
    from perception.smoothing import smooth_probabilities

    if st.smoothing > 0 and adjacency is None:
        raise ValueError("Settings.smoothing > 0 needs the superpixel adjacency")

    rng = np.random.default_rng(seed)
    model = INBC(alpha=st.alpha, seed=seed)
    projector = None
    held_rows: dict[int, np.ndarray] = {}  # frame -> rows of fs that were fed to the model
    held_ids: dict[int, np.ndarray] = {}
    held_labels: dict[int, np.ndarray] = {}
    scores, truth, classes, heights = [], [], [], []
    last: tuple[int, np.ndarray] | None = None  # (frame, p of all its superpixels), for an overlay
    n_samples, n_events, n_clusters, t_update, t_classify = [], [], [], [], []
    hist, blocks = learner_features(fs, st)
    for t, f in enumerate(frames):
        rows = np.flatnonzero(fs.frame == f)
        if held_rows:
            ids = np.concatenate(list(held_ids.values()))
            rws = np.concatenate(list(held_rows.values()))
            lab = np.concatenate(list(held_labels.values()))
            t0 = time.perf_counter()
            params = dict(k=st.k, weights=st.weights, prior_weight=st.prior_weight, blocks=blocks)
            if st.representation == "samples":  # ablation: no clusters, each sample votes its own label
                clf = BhattacharyyaKNN(**params).fit(hist[rws], lab)
            else:
                clf = BhattacharyyaKNN.from_inbc(model, hist[rws], lab, ids=ids,
                                                 representation=st.representation, **params)
            p = clf.predict_proba(hist[rows])
            if st.smoothing > 0:
                p = smooth_probabilities(p, adjacency[rows][:, rows], st.smoothing)
            t_classify.append(time.perf_counter() - t0)
            last = (f, p)
            y = trav[fs.gt[rows]]
            keep = y >= 0
            scores.append(p[keep]), truth.append(y[keep]), classes.append(fs.gt[rows][keep])
            heights.append(fs.centroid[rows[keep], 1] / fs.resolution[1])
        sample_rows, sample_labels = training_samples(fs, rows, rng, st)
        if projector is None and st.n_components > 0:
            projector = FeatureProjector(st.n_components).partial_fit(hist[rows])  # warm-up, then frozen
        t0 = time.perf_counter()
        if sample_rows.size:
            Z = hist[sample_rows] if projector is None else projector.transform(hist[sample_rows])
            model.partial_fit(np.asarray(Z, dtype=np.float64))
            held_ids[f] = np.asarray(model.last_ids_, dtype=np.int64)
            held_rows[f], held_labels[f] = sample_rows, sample_labels
        recent = set(frames[max(0, t + 1 - st.window) : t + 1])  # the memory window: the last W frames
        old = [g for g in held_rows if g not in recent]
        if old:
            model.remove(np.concatenate([held_ids.pop(g) for g in old]))
            for g in old:
                held_rows.pop(g), held_labels.pop(g)
        t_update.append(time.perf_counter() - t0)
        n_samples.append(int(sample_rows.size))
        n_events.append(int((sample_labels == 0).sum()))
        n_clusters.append(int(model.n_clusters_) if held_rows else 0)
    return {
        "last": last,
        "p": np.concatenate(scores) if scores else np.zeros(0),
        "y": np.concatenate(truth) if truth else np.zeros(0, np.int64),
        "cls": np.concatenate(classes) if classes else np.zeros(0, np.int64),
        "row": np.concatenate(heights) if heights else np.zeros(0),
        "samples_per_frame": float(np.mean(n_samples)),
        "events_per_frame": float(np.mean(n_events)),
        "clusters_mean": float(np.mean(n_clusters)),
        "update_ms": float(np.median(t_update) * 1e3) if t_update else None,
        "classify_ms": float(np.median(t_classify) * 1e3) if t_classify else None,
    }


def metrics(p: np.ndarray, y: np.ndarray) -> dict:
    if y.size == 0 or np.unique(y).size < 2:
        return {"auc": None, "tpr_at_8fpr": None, "n": int(y.size)}
    return {"auc": float(roc_auc_score(y, p)), "tpr_at_8fpr": tpr_at_fpr(y, p), "n": int(y.size),
            "positives": int(y.sum())}


def save_overlay(frame: int, p: np.ndarray, fs: FrameSet, path) -> bool:
    """Green/red overlay (``perception.overlay``) of a frame's scores; False if the re-segmentation
    does not reproduce the cached superpixels (then nothing is written)."""
    from bench.ycor_clustering import ITERATIONS, RULER, YCOR_ROOT
    from perception import overlay, superpixels
    from datasets import ycor

    rgb, _ = ycor.load_frame(YCOR_ROOT, frame)
    sp = superpixels.segment(rgb, size=fs.size, ruler=RULER, iterations=ITERATIONS)
    if int(sp.max()) + 1 != p.size:
        return False
    overlay.save_png(path, overlay.overlay(rgb, overlay.probability_map(sp, p)))
    return True


def evaluate(fs: FrameSet, st: Settings, overlay_dir=None) -> dict:
    from datasets.ycor import traversability_table

    trav = traversability_table().astype(np.int64)
    out: dict = {"settings": asdict(st), "size": fs.size, "blocks": {}}
    all_p, all_y, all_c, all_r = [], [], [], []
    adjacency = frame_adjacency(fs) if st.smoothing > 0 else None
    for b, (name, frames) in enumerate(block_frames().items()):
        r = run_environment(fs, frames, trav, st, seed=b, adjacency=adjacency)
        no_sky = r["cls"] != SKY
        out["blocks"][name] = {
            **metrics(r["p"], r["y"]),
            "no_sky": metrics(r["p"][no_sky], r["y"][no_sky]),
            **{k: r[k] for k in ("samples_per_frame", "events_per_frame", "clusters_mean", "update_ms", "classify_ms")},
        }
        all_p.append(r["p"]), all_y.append(r["y"]), all_c.append(r["cls"]), all_r.append(r["row"])
        if overlay_dir is not None and r["last"] is not None:
            overlay_dir.mkdir(parents=True, exist_ok=True)
            f, p_last = r["last"]
            save_overlay(f, p_last, fs, overlay_dir / f"ycor_s{fs.size}_iid{f:06d}.png")
    p, y, c, row = np.concatenate(all_p), np.concatenate(all_y), np.concatenate(all_c), np.concatenate(all_r)
    out["all"] = metrics(p, y)
    # the superpixels the horizon rule says nothing about (centred below Settings().horizon), the
    # same set for every setting so that rows compare
    below = row >= Settings().horizon
    out["all"]["below_horizon"] = metrics(p[below], y[below])
    out["all"]["mean_p_per_class"] = {int(k): float(p[c == k].mean()) for k in np.unique(c)}
    out["all"]["no_sky"] = metrics(p[c != SKY], y[c != SKY])
    aucs = [v["auc"] for v in out["blocks"].values() if v["auc"] is not None]
    out["all"]["mean_block_auc"] = float(np.mean(aucs)) if aucs else None
    return out


def _f(v) -> str:
    return "-" if v is None else f"{v:.3f}"


def block_table(res: dict) -> str:
    headers = ["block", "AUC", "TPR@8%FPR", "AUC no sky", "TPR no sky", "samples/frame", "negatives/frame",
               "clusters", "scored"]
    rows = []
    for name, r in list(res["blocks"].items()) + [("all (pooled)", res["all"])]:
        rows.append([name, _f(r["auc"]), _f(r["tpr_at_8fpr"]), _f(r["no_sky"]["auc"]), _f(r["no_sky"]["tpr_at_8fpr"]),
                     f"{r['samples_per_frame']:.1f}" if "samples_per_frame" in r else "",
                     f"{r['events_per_frame']:.1f}" if "events_per_frame" in r else "",
                     f"{r['clusters_mean']:.1f}" if "clusters_mean" in r else "", r["n"]])
    return markdown_table(headers, rows)


def summary_row(res: dict) -> list:
    a = res["all"]
    return [res["size"], res["settings_tag"], _f(a["auc"]), _f(a["tpr_at_8fpr"]), _f(a["mean_block_auc"]),
            _f(a["no_sky"]["auc"]), _f(a["no_sky"]["tpr_at_8fpr"]),
            _f(a["below_horizon"]["auc"]), _f(a["below_horizon"]["tpr_at_8fpr"])]


SUMMARY_HEADERS = ["s", "settings", "AUC (pooled)", "TPR@8%FPR", "mean block AUC", "AUC no sky", "TPR no sky",
                   f"AUC below {Settings().horizon:g} H", f"TPR below {Settings().horizon:g} H"]


def sweep_settings(base: Settings) -> list[Settings]:
    out = [base]
    out += [replace(base, representation="mean", k=3, prior_weight=0.0)]  # the paper's plain vote on cluster means
    out += [replace(base, representation="mean", k=3)]
    out += [replace(base, representation="samples")]  # ablation: the samples vote their own labels
    out += [replace(base, prior_weight=0.0), replace(base, prior_weight=20.0), replace(base, weights="uniform")]
    out += [replace(base, n_components=n) for n in (0, 4, 16) if n != base.n_components]
    out += [replace(base, k=k) for k in (3, 20) if k != base.k]
    out += [replace(base, window=w) for w in (2, 10, 20) if w != base.window]
    out += [replace(base, event_rate=r) for r in (0.03, 0.3)]
    # the geometric prior and the position block, each off, both off (the first session's robot), varied
    out += [replace(base, horizon=0.0), replace(base, position_bins=0),
            replace(base, horizon=0.0, position_bins=0, smoothing=0.0)]  # the first two sessions' robot
    out += [replace(base, horizon=h) for h in (0.2, 0.3) if h != base.horizon]
    out += [replace(base, horizon_samples=n) for n in (10, 60) if n != base.horizon_samples]
    out += [replace(base, position_bins=n) for n in (4, 8) if n != base.position_bins]
    out += [replace(base, smoothing=w) for w in (0.0, 0.3, 0.7) if w != base.smoothing]
    # reference: the previous frame fully labelled by ground truth (what the features allow)
    out += [replace(base, supervision="oracle", representation="samples", window=1)]
    out += [replace(base, supervision="oracle", representation="samples", window=1, position_bins=0, smoothing=0.0)]
    return out


def main(argv: list[str] | None = None) -> int:
    single_thread()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    ap.add_argument("--window", type=int, default=Settings.window)
    ap.add_argument("--n-components", type=int, default=Settings.n_components)
    ap.add_argument("--k", type=int, default=Settings.k)
    ap.add_argument("--representation", choices=("mean", "members", "samples"), default=Settings.representation)
    ap.add_argument("--prior-weight", type=float, default=Settings.prior_weight)
    ap.add_argument("--weights", choices=("uniform", "distance"), default=Settings.weights)
    ap.add_argument("--event-rate", type=float, default=Settings.event_rate)
    ap.add_argument("--alpha", type=float, default=Settings.alpha)
    ap.add_argument("--horizon", type=float, default=Settings.horizon,
                    help="fraction of the height above which superpixels are not ground (0: no horizon rule)")
    ap.add_argument("--horizon-samples", type=int, default=Settings.horizon_samples)
    ap.add_argument("--position-bins", type=int, default=Settings.position_bins,
                    help="bins of the image-row block (0: colour and texture only)")
    ap.add_argument("--smoothing", type=float, default=Settings.smoothing,
                    help="neighbours' share when smoothing p over the superpixel graph (0: off)")
    ap.add_argument("--sweep", action="store_true", help="also vary projection, k, representation, window at s=30")
    ap.add_argument("--rebuild-cache", action="store_true", help="rebuild the cached per-frame features")
    ap.add_argument("--overlays", type=Path, default=None,
                    help="write a green/red overlay PNG of each block's last frame (default settings) here")
    ap.add_argument("--json", default="ycor_selfsupervised")
    args = ap.parse_args(argv)
    if args.quick:
        args.sizes = [30]
    base = Settings(window=args.window, n_components=args.n_components, k=args.k, representation=args.representation,
                    weights=args.weights, prior_weight=args.prior_weight, event_rate=args.event_rate, alpha=args.alpha,
                    horizon=args.horizon, horizon_samples=args.horizon_samples, position_bins=args.position_bins,
                    smoothing=args.smoothing)
    sets = frame_features(sorted(set(args.sizes) | ({30} if args.sweep else set())), rebuild=args.rebuild_cache)
    results = {"per_size": {}, "sweep": []}
    for s in args.sizes:
        t0 = time.perf_counter()
        res = evaluate(sets[s], base, overlay_dir=args.overlays)
        res["settings_tag"] = base.tag()
        res["seconds"] = time.perf_counter() - t0
        results["per_size"][s] = res
        print(f"  s={s}: pooled AUC {_f(res['all']['auc'])} ({res['seconds']:.0f} s)", file=sys.stderr)
    if args.sweep:
        for st in sweep_settings(base)[1:]:
            res = evaluate(sets[30], st)
            res["settings_tag"] = st.tag()
            results["sweep"].append(res)
            print(f"  sweep {st.tag()}: pooled AUC {_f(res['all']['auc'])}", file=sys.stderr)
    for s, res in results["per_size"].items():
        print(f"\n### s = {s}, {res['settings_tag']}\n")
        print(block_table(res))
    print("\n### Summary over sizes (pooled over the 8 environments)\n")
    print(markdown_table(SUMMARY_HEADERS, [summary_row(r) for r in results["per_size"].values()]))
    if results["sweep"]:
        print("\n### Sweep at s = 30\n")
        rows = [summary_row(results["per_size"][30])] if 30 in results["per_size"] else []
        print(markdown_table(SUMMARY_HEADERS, rows + [summary_row(r) for r in results["sweep"]]))
    robot = [r for r in list(results["per_size"].values()) + results["sweep"]
             if r["all"]["auc"] is not None and r["settings"]["supervision"] != "oracle"]
    best = max(robot,
               key=lambda r: r["all"]["auc"], default=None)
    if best is not None:
        a = best["all"]
        print(f"\nTargets (reported, not asserted), best configuration s={best['size']} {best['settings_tag']}: "
              f"AUC {_f(a['auc'])} vs {TARGET_AUC} -> {'met' if a['auc'] >= TARGET_AUC else 'missed'}; "
              f"TPR@8%FPR {_f(a['tpr_at_8fpr'])} vs {TARGET_TPR} -> {'met' if a['tpr_at_8fpr'] >= TARGET_TPR else 'missed'}")
    path = write_json(args.json, results)
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
