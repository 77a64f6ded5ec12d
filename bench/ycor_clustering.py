"""Tables 5 and 6 of the paper on real off-road frames (YCOR): purity, cluster count, ARI, time.

    python -m bench.ycor_clustering [--quick] [--sizes 20 30 50 100 150] [--draws 30]
                                    [--n-points 3000] [--n-components 8] [--peers ...]

Data: the 160 YCOR frames of ``../shared/data/ycor/train`` at their **native 1024x544** (no
resize: 640x480 would change the aspect ratio), cut into SLIC superpixels of size ``s`` by
``perception.superpixels.segment`` and described by ``perception.features.superpixel_features``
(concatenated per-block-normalized HSV and LBP histograms). A superpixel's class is the majority
class of its pixels (``datasets.ycor.superpixel_ground_truth``); superpixels whose class is void
(the ATV hood) are left out, every other class (puddle and obstacle included) is kept.

Per size ``s``, ``--draws`` draws (seed = draw index) of ``--n-points`` random superpixels from all
160 frames. Each draw is projected by ``perception.projection.FeatureProjector(n_components)``
fitted on that draw alone (label-free), then clustered in a random order by INBC and by the peers of
:mod:`bench.peers` (k-means with the true k, Dirichlet-process ``BayesianGaussianMixture``,
affinity propagation, river ``DBSTREAM``) on the same projected points.

``--scope block`` draws each sample from one environment (draw d from block d mod 8, up to
``--n-points`` of its superpixels), closer to the paper, whose data sets are each one scene.

Definitions:
- purity of class c: of the draw's superpixels of class c, the fraction that fall in a cluster
  whose majority class is c (0 when c is the majority of no cluster);
- cluster purity of class c (also printed): of the points in the clusters whose majority is c,
  the fraction that are of class c (the textbook purity, per class);
- classes present: distinct classes in the draw; "major classes": those with >= 1% of the draw;
- ARI: ``sklearn.metrics.adjusted_rand_score`` against the superpixel classes;
- time: wall time of one fit on the draw (projection excluded), median over draws.

INBC runs on every draw; the peers on the first ``--peer-draws`` (5) draws and affinity
propagation (quadratic memory and time in the 3000 points) on the first ``--ap-draws`` (2), to
keep the full run to about an hour on the shared 2-vCPU machine.

``--quick``: s = 30 only, 3 draws, peers KMeans and BGMM (a couple of minutes once the feature
cache exists; the first run builds it, about 0.5 s per frame per size).

Per-frame features are cached in ``bench/results/cache/`` (gitignored), named by the size,
resolution, feature configuration, SLIC settings and footprint geometry; the hash of the perception
source that built a file is stored in it and a mismatch is reported (``--rebuild-cache`` rebuilds).
The cache helpers (:func:`frame_features`) are shared with the other YCOR benchmarks.

Prints markdown tables and writes ``bench/results/ycor_clustering.json``.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.metrics import adjusted_rand_score

from bench._common import RESULTS, SHARED_DATA, markdown_table, single_thread, write_json
from bench.ycor_scoring import NEAR_FIELD_ROW, SCOPE_TITLES, SCOPES, scope_masks

YCOR_ROOT = SHARED_DATA / "ycor" / "train"
# The benchmark blocks (train) and the blocks for choosing settings (tune; data README).
SPLITS = {"train": YCOR_ROOT, "tune": SHARED_DATA / "ycor" / "tune"}
BLOCK_GAP = 10  # ids further apart than this start a new block
CACHE = RESULTS / "cache"
SIZES = (20, 30, 50, 100, 150)
RULER = 10.0
ITERATIONS = 10
VOID = 0
# The six terrain kinds of the paper's Table 5 and the YCOR index of each.
TERRAIN = {"smooth trail": 1, "rough trail": 3, "grass": 2, "low vegetation": 6, "high vegetation": 7, "sky": 8}
# Paper Table 5 purity for the nearest matching kinds (targets to report, never asserted).
PAPER_PURITY = {"smooth trail": 0.986, "rough trail": 0.914, "grass": 0.852, "low vegetation": 0.838}
PAPER_NOTE = (
    "paper: paved 0.986 (smooth trail), dirt 0.914 (rough trail), grass 0.852-0.920, tall grass 0.838 (low veg.)"
)
N_CLASSES = 9

# Footprint and event-band geometry, in fractions of the image (x from the left, y from the top).
# The hood (void) starts near y = 0.90 in YCOR. Defined here so the cache can store the coverage.
FOOTPRINT: dict[str, Any] = {"y_top": 0.72, "y_bottom": 0.90, "top": (0.40, 0.60), "bottom": (0.32, 0.68)}
EVENT_BAND = {"y_top": 0.55, "y_bottom": 0.72}


@dataclass
class FrameSet:
    """All superpixels of the YCOR frames at one size, concatenated.

    Attributes:
        size: SLIC size s; resolution: (W, H).
        frame: (N,) frame id of each superpixel.
        hist: (N, B) float32 histograms; block_slices: [(start, stop)] of each block.
        gt: (N,) majority YCOR class; class_counts: (N, 9) pixel count of each class.
        pixels: (N,) pixel count; centroid: (N, 2) (x, y) in pixels.
        footprint: (N,) fraction of the superpixel inside the footprint trapezoid.
        band: (N,) fraction of the superpixel inside the event band.
    """

    size: int
    resolution: tuple[int, int]
    frame: np.ndarray
    hist: np.ndarray
    block_slices: list[tuple[int, int]]
    gt: np.ndarray
    class_counts: np.ndarray
    pixels: np.ndarray
    centroid: np.ndarray
    footprint: np.ndarray
    band: np.ndarray
    split: str = "train"

    @property
    def root(self) -> Path:
        return SPLITS[self.split]

    def select(self, mask: np.ndarray) -> FrameSet:
        f = {k: getattr(self, k) for k in self.__dataclass_fields__}
        for k in ("frame", "hist", "gt", "class_counts", "pixels", "centroid", "footprint", "band"):
            f[k] = f[k][mask]
        return FrameSet(**f)


def trapezoid_mask(height: int, width: int) -> np.ndarray:
    """(H, W) bool: the footprint trapezoid (bottom centre, where the vehicle drives next)."""
    y = (np.arange(height)[:, None] + 0.5) / height
    x = (np.arange(width)[None, :] + 0.5) / width
    g = FOOTPRINT
    t = np.clip((y - g["y_top"]) / (g["y_bottom"] - g["y_top"]), 0.0, 1.0)  # 0 at top, 1 at bottom
    left = g["top"][0] + t * (g["bottom"][0] - g["top"][0])
    right = g["top"][1] + t * (g["bottom"][1] - g["top"][1])
    return (y >= g["y_top"]) & (y < g["y_bottom"]) & (x >= left) & (x < right)


def band_mask(height: int, width: int) -> np.ndarray:
    """(H, W) bool: the image band just beyond the footprint, full width (where events are emulated)."""
    y = (np.arange(height)[:, None] + 0.5) / height
    return np.broadcast_to((y >= EVENT_BAND["y_top"]) & (y < EVENT_BAND["y_bottom"]), (height, width))


def _features_fn():
    """The onboard descriptor, ``perception.features.superpixel_features(rgb, superpixels)`` with
    the default config (imported when a benchmark needs it)."""
    from perception.features import superpixel_features

    return superpixel_features


def _block_pairs(block_slices: Sequence) -> list[tuple[int, int]]:
    out = []
    if isinstance(block_slices, dict):
        block_slices = list(block_slices.values())
    for b in block_slices:
        if isinstance(b, slice):
            out.append((int(b.start or 0), int(b.stop)))
        else:
            out.append((int(b[0]), int(b[1])))
    return out


CACHE_VERSION = 1  # bump when the cached arrays change meaning


def _settings_key() -> str:
    """Hash of the settings that make the cached arrays (names the cache file)."""
    from perception.features import FeatureConfig

    h = hashlib.sha1(repr((CACHE_VERSION, FeatureConfig(), FOOTPRINT, EVENT_BAND, RULER, ITERATIONS)).encode())
    return h.hexdigest()[:12]


def _source_key() -> str:
    """Hash of the perception code that makes the cached arrays (stored in the cache, checked on
    load: a mismatch only warns, since the code changes often while the arrays rarely do; pass
    ``--rebuild-cache`` to rebuild)."""
    import datasets.ycor
    import perception.features
    import perception.superpixels

    h = hashlib.sha1()
    for mod in (perception.superpixels, perception.features, datasets.ycor):
        assert mod.__file__ is not None  # plain modules, not namespace packages
        h.update(Path(mod.__file__).read_bytes())
    return h.hexdigest()[:12]


def block_frames(split: str = "train") -> dict[str, list[int]]:
    """The split's blocks of neighbouring frames, ``"first-last"`` -> frame ids: runs of ids no more
    than ``BLOCK_GAP`` apart (``train``: the README's 8 blocks of 20; ``tune``: 8 blocks of up to 20)."""
    from datasets import ycor

    ids = ycor.list_frames(SPLITS[split])
    runs: list[list[int]] = []
    for i in ids:
        if runs and i - runs[-1][-1] <= BLOCK_GAP:
            runs[-1].append(int(i))
        else:
            runs.append([int(i)])
    return {f"{r[0]}-{r[-1]}": r for r in runs}


def frame_ids(split: str = "train") -> list[int]:
    return [i for ids in block_frames(split).values() for i in ids]


def frame_features(
    sizes: Sequence[int], resolution: tuple[int, int] | None = None, frames: Sequence[int] | None = None,
    verbose: bool = True, rebuild: bool = False, split: str = "train",
) -> dict[int, FrameSet]:
    """Superpixel features of the YCOR frames for each size, from the cache or built (and cached).

    Args:
        sizes: SLIC sizes.
        resolution: (W, H) to resize to, None for the native 1024x544.
        frames: frame ids (default: all 160).
        rebuild: ignore the cache and rebuild it.
        split: ``"train"`` (the benchmark blocks) or ``"tune"`` (the blocks for choosing settings).
    """
    from datasets import ycor
    from perception import superpixels

    frames = list(frame_ids(split) if frames is None else frames)
    res_tag = "native" if resolution is None else f"{resolution[0]}x{resolution[1]}"
    key, source = _settings_key(), _source_key()
    fid = hashlib.sha1(repr(frames).encode()).hexdigest()[:8]
    paths = {s: CACHE / f"ycor_{res_tag}_s{s}_{key}_{fid}.npz" for s in sizes}
    out: dict[int, FrameSet] = {}
    todo = []
    for s, p in paths.items():
        if p.exists() and not rebuild:
            z = np.load(p)
            if str(z["source"]) != source and verbose:
                print(f"  note: {p.name} was built by other perception code ({z['source']} != {source}); "
                      "use --rebuild-cache to rebuild", file=sys.stderr)
            out[s] = FrameSet(
                size=s, resolution=(int(z["resolution"][0]), int(z["resolution"][1])), frame=z["frame"],
                hist=z["hist"], block_slices=[(int(a), int(b)) for a, b in z["block_slices"]], gt=z["gt"],
                class_counts=z["class_counts"], pixels=z["pixels"], centroid=z["centroid"],
                footprint=z["footprint"], band=z["band"], split=split,
            )
        else:
            todo.append(s)
    if not todo:
        return out
    features = _features_fn()
    parts: dict[int, list[dict]] = {s: [] for s in todo}
    blocks: dict[int, list[tuple[int, int]]] = {}
    t0 = time.perf_counter()
    for n, f in enumerate(frames):
        rgb, classes = ycor.load_frame(SPLITS[split], f, size=resolution)
        H, W = classes.shape
        foot, band = trapezoid_mask(H, W).ravel(), band_mask(H, W).ravel()
        for s in todo:
            sp = superpixels.segment(rgb, size=s, ruler=RULER, iterations=ITERATIONS)
            S = int(sp.max()) + 1
            feat = features(rgb, sp)
            flat = sp.ravel().astype(np.int64)
            counts = np.bincount(flat * N_CLASSES + classes.ravel().astype(np.int64), minlength=S * N_CLASSES)
            counts = counts.reshape(S, N_CLASSES)
            pixels = counts.sum(1)
            gt = np.asarray(ycor.superpixel_ground_truth(classes, sp, S)).astype(np.int64)
            hist = feat.hist.detach().cpu().numpy() if hasattr(feat.hist, "detach") else np.asarray(feat.hist)
            cen = (
                feat.centroids.detach().cpu().numpy()
                if hasattr(feat.centroids, "detach")
                else np.asarray(feat.centroids)
            )
            parts[s].append({
                "frame": np.full(S, f, np.int64), "hist": hist.astype(np.float32), "gt": gt,
                "class_counts": counts.astype(np.int32), "pixels": pixels, "centroid": cen.astype(np.float32),
                "footprint": (np.bincount(flat, weights=foot, minlength=S) / pixels).astype(np.float32),
                "band": (np.bincount(flat, weights=band, minlength=S) / pixels).astype(np.float32),
            })
            blocks[s] = _block_pairs(feat.block_slices)
        if verbose and (n + 1) % 20 == 0:
            print(f"  features: {n + 1}/{len(frames)} frames, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    CACHE.mkdir(parents=True, exist_ok=True)
    for s in todo:
        cat = {k: np.concatenate([p[k] for p in parts[s]]) for k in parts[s][0]}
        res = (W, H)
        tmp = paths[s].with_suffix(f".{os.getpid()}.tmp.npz")  # one per process: writers may race
        np.savez(tmp, resolution=np.array(res), block_slices=np.array(blocks[s]), source=np.array(source),
                 **cat)  # type: ignore[arg-type]  # numpy: ** may fill allow_pickle
        tmp.replace(paths[s])
        out[s] = FrameSet(size=s, resolution=res, block_slices=blocks[s], split=split, **cat)
    return out


def resegmented_frames(fs: FrameSet):
    """Yield ``(frame id, rgb, superpixel labels, rows of fs)`` for each frame of ``fs``,
    re-segmented with the cache's SLIC settings (deterministic) and checked against the cached
    superpixel count, for what the cache does not keep (the label maps)."""
    from datasets import ycor
    from perception import superpixels

    for f in dict.fromkeys(fs.frame.tolist()):
        rgb, _ = ycor.load_frame(fs.root, f, size=fs.resolution)
        labels = superpixels.segment(rgb, size=fs.size, ruler=RULER, iterations=ITERATIONS)
        rows = np.flatnonzero(fs.frame == f)
        if int(labels.max()) + 1 != rows.size:
            raise RuntimeError(f"frame {f}: re-segmentation gave {int(labels.max()) + 1} superpixels, the cache "
                               f"{rows.size}; rebuild the feature cache (--rebuild-cache)")
        yield f, rgb, labels, rows


def frame_adjacency(fs: FrameSet, verbose: bool = True):
    """``(N, N)`` CSR boundary lengths between the superpixels of ``fs`` (block diagonal: one frame
    per block; ``perception.smoothing.superpixel_adjacency``), cached next to the feature cache."""
    import scipy.sparse as sp

    from perception.smoothing import superpixel_adjacency

    key = hashlib.sha1(repr((CACHE_VERSION, fs.size, fs.resolution, fs.hist.shape, _settings_key(), fs.split)).encode())
    path = CACHE / f"ycor_adjacency_s{fs.size}_{key.hexdigest()[:12]}.npz"
    if path.exists():
        return sp.load_npz(path).tocsr()
    blocks, t0 = [], time.perf_counter()
    for i, (_, _, labels, rows) in enumerate(resegmented_frames(fs)):
        blocks.append(superpixel_adjacency(labels, rows.size))
        if verbose and (i + 1) % 40 == 0:
            print(f"  adjacency s={fs.size}: {i + 1} frames, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    adjacency = sp.block_diag(blocks, format="csr")
    CACHE.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")  # one per process: writers may race
    sp.save_npz(tmp, adjacency)
    tmp.replace(path)
    return adjacency


# ------------------------------------------------------------------------- scores


def purity_per_class(gt: np.ndarray, clusters: np.ndarray) -> tuple[dict[int, float], dict[int, float]]:
    """Two per-class purities of a clustering.

    Returns:
        ``(purity, cluster_purity)``: for each class c present, ``purity[c]`` is the share of its
        points that fall in clusters whose majority class is c (the definition of these tables; 0
        when c is the majority of no cluster), and ``cluster_purity[c]`` the share of class c among
        the points of the clusters whose majority is c (the textbook cluster purity, restricted to
        c's clusters; absent when c is the majority of no cluster).
    """
    _, cl = np.unique(clusters, return_inverse=True)
    table = np.zeros((cl.max() + 1, N_CLASSES), np.int64)
    np.add.at(table, (cl, gt), 1)
    majority = table.argmax(1)
    purity, cluster_purity = {}, {}
    for c in np.unique(gt):
        mine = majority == c
        purity[int(c)] = float(table[mine, c].sum() / (gt == c).sum())
        if mine.any():
            cluster_purity[int(c)] = float(table[mine, c].sum() / table[mine].sum())
    return purity, cluster_purity


def project(X: np.ndarray, n_components: int, seed: int) -> np.ndarray:
    """Fit ``perception.projection.FeatureProjector`` on X (label-free) and transform it.

    ``n_components = 0`` means no projection: the raw histograms.
    """
    if n_components <= 0:
        return X.astype(np.float64)
    from perception.projection import FeatureProjector

    proj = FeatureProjector(n_components)
    proj.partial_fit(X)
    Z = proj.transform(X)
    Z = Z.detach().cpu().numpy() if hasattr(Z, "detach") else np.asarray(Z)
    return Z.astype(np.float64)


def inbc_fit_predict(Z: np.ndarray, seed: int, **params) -> tuple[np.ndarray, int]:
    from inbc import INBC

    model = INBC(random_state=seed, **params)
    labels = np.asarray(model.fit_predict(Z))
    return labels, int(model.n_clusters_)


def run(args: argparse.Namespace) -> dict:
    # Over 60 lines: one draw loop scores every method on the same projected points and scopes;
    # splitting it would pass a dozen accumulators around.
    from bench.peers import PEERS

    sets = frame_features(args.sizes, rebuild=args.rebuild_cache)
    results: dict = {"settings": vars(args).copy(), "sizes": {}}
    inbc_params = {"alpha": args.alpha}
    for s in args.sizes:
        fs = sets[s]
        keep = np.flatnonzero(fs.gt != VOID)
        envs = list(block_frames().values())
        per_method: dict[str, dict[str, Any]] = {}
        purities: list[dict[int, float]] = []
        cluster_purities: list[dict[int, float]] = []
        n_classes, n_major = [], []
        near_purities: list[dict[int, float]] = []
        for draw in range(args.draws):
            rng = np.random.default_rng(draw)
            pool = keep
            if args.scope == "block":  # draw d from environment d mod 8 only
                pool = keep[np.isin(fs.frame[keep], envs[draw % len(envs)])]
            idx = rng.choice(pool, size=min(args.n_points, pool.size), replace=False)
            gt = fs.gt[idx]
            scopes = scope_masks(gt, fs.centroid[idx, 1] / fs.resolution[1])
            Z = project(fs.hist[idx], args.n_components, draw)
            counts = np.bincount(gt, minlength=N_CLASSES)
            k_true = int((counts > 0).sum())
            n_classes.append(k_true)
            n_major.append(int((counts >= 0.01 * len(gt)).sum()))
            methods = [("INBC", lambda Z, k, seed: inbc_fit_predict(Z, seed, **inbc_params)[0])]
            limit = {name: (args.ap_draws if name == "AP" else args.peer_draws) for name in args.peers}
            methods += [(name, PEERS[name].fit_predict) for name in args.peers if draw < limit[name]]
            for name, fn in methods:
                rec = per_method.setdefault(name, {"ari": [], "seconds": [], "clusters": [], "errors": [],
                                                   "ari_scopes": {sc: [] for sc in SCOPES}})
                t0 = time.perf_counter()
                try:
                    labels = np.asarray(fn(Z, k_true, draw))
                except Exception as exc:  # a peer failing must not hide the others' figures
                    rec["errors"].append(f"{type(exc).__name__}: {exc}")
                    continue
                rec["seconds"].append(time.perf_counter() - t0)
                rec["ari"].append(float(adjusted_rand_score(gt, labels)))
                rec["clusters"].append(int(np.unique(labels).size))
                for sc, m in scopes.items():  # the same clustering, scored on each scope's points
                    rec["ari_scopes"][sc].append(float(adjusted_rand_score(gt[m], labels[m])))
                if name == "INBC":
                    pur, cpur = purity_per_class(gt, labels)
                    purities.append(pur)
                    cluster_purities.append(cpur)
                    near_purities.append(purity_per_class(gt[scopes["near_field"]], labels[scopes["near_field"]])[0])
            ran = [name for name, _ in methods]
            print(
                f"  s={s} draw {draw + 1}/{args.draws}: "
                + ", ".join(f"{m} ARI {per_method[m]['ari'][-1]:.3f}" for m in ran if per_method[m]["ari"]),
                file=sys.stderr,
            )
        purity: dict[str, dict[str, Any]] = {}
        cluster_purity: dict[str, dict[str, Any]] = {}
        near_purity: dict[str, dict[str, Any]] = {}
        for name, c in list(TERRAIN.items()) + [("puddle", 4), ("obstacle", 5)]:
            for src, dst in ((purities, purity), (cluster_purities, cluster_purity), (near_purities, near_purity)):
                vals = [p[c] for p in src if c in p]
                dst[name] = {"mean": float(np.mean(vals)) if vals else None,
                             "std": float(np.std(vals)) if vals else None, "draws": len(vals)}
        results["sizes"][s] = {
            "n_superpixels_total": int(fs.gt.size),
            "n_non_void": int(keep.size),
            "purity": purity,
            "cluster_purity": cluster_purity,
            "near_field_purity": near_purity,
            "classes_present_mean": float(np.mean(n_classes)),
            "major_classes_mean": float(np.mean(n_major)),
            "methods": per_method,
        }
    return results


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"


def report(results: dict) -> str:
    # Over 60 lines: one markdown section per table, in the order the docs quote them.
    sizes = results["sizes"]
    out = []
    kinds = list(TERRAIN) + ["puddle", "obstacle"]
    headers = ["s"] + kinds + ["INBC clusters", "classes present (>=1%)"]
    rows = []
    for s, r in sizes.items():
        inbc_rec = r["methods"]["INBC"]
        cl = inbc_rec["clusters"]
        rows.append([s] + [f"{_fmt(r['purity'][k]['mean'])} ± {_fmt(r['purity'][k]['std'])}" for k in kinds]
                    + [f"{np.mean(cl):.1f} ± {np.std(cl):.1f}" if cl else "-",
                       f"{r['classes_present_mean']:.1f} ({r['major_classes_mean']:.1f})"])
    scope = results["settings"].get("scope", "pooled")
    out.append(f"### Table 5 analog ({scope} draws): INBC purity per terrain class (mean ± std over draws)\n")
    out.append(markdown_table(headers, rows))
    out.append(f"\n{PAPER_NOTE}\n")
    rows = [[s] + [_fmt(r["near_field_purity"][k]["mean"]) for k in kinds if k != "sky"] for s, r in sizes.items()]
    out.append("Near field (the same clusterings scored on the draw's superpixels centred at or below "
               f"{NEAR_FIELD_ROW:g} H, sky left out): INBC purity per class (mean over draws)\n")
    out.append(markdown_table(["s"] + [k for k in kinds if k != "sky"], rows) + "\n")
    rows = [[s] + [f"{_fmt(r['cluster_purity'][k]['mean'])} ({r['cluster_purity'][k]['draws']})" for k in kinds]
            for s, r in sizes.items()]
    out.append("Cluster purity (share of class c in the clusters whose majority is c; in brackets the draws "
               "in which c was the majority of at least one cluster)\n")
    out.append(markdown_table(["s"] + kinds, rows) + "\n")
    methods = list(next(iter(sizes.values()))["methods"])
    headers = ["s"] + [f"{m} ARI" for m in methods] + [f"{m} s" for m in methods] + [f"{m} K" for m in methods]
    rows = []
    for s, r in sizes.items():
        row: list = [s]
        for m in methods:
            a = r["methods"][m]["ari"]
            row.append(f"{np.mean(a):.3f} ± {np.std(a):.3f} ({len(a)})" if a else "failed")
        for m in methods:
            t = r["methods"][m]["seconds"]
            row.append(f"{statistics.median(t):.2f}" if t else "-")
        for m in methods:
            k = r["methods"][m]["clusters"]
            row.append(f"{np.mean(k):.1f}" if k else "-")
        rows.append(row)
    out.append("### Table 6 analog: ARI against superpixel classes (mean ± std (draws)), median fit seconds, "
               "clusters found\n")
    out.append(markdown_table(headers, rows))
    headers = ["s", "method"] + [f"ARI {SCOPE_TITLES[sc]}" for sc in SCOPES]
    rows = [[s, m] + [_fmt(float(np.mean(v))) if (v := r["methods"][m]["ari_scopes"][sc]) else "-" for sc in SCOPES]
            for s, r in sizes.items() for m in methods]
    out.append("\nARI of the same clusterings per scoring scope (near field first; mean over draws)\n")
    out.append(markdown_table(headers, rows))
    if 30 in sizes or "30" in sizes:
        r = sizes.get(30, sizes.get("30"))
        lines = ["\nTargets at s = 30 (reported, not asserted):"]
        for k, target in PAPER_PURITY.items():
            v = r["purity"][k]["mean"]
            ok = v is not None and v >= target
            lines.append(f"- {k}: {_fmt(v)} vs paper {target} -> {'met' if ok else 'missed'}")
        cl = r["methods"]["INBC"]["clusters"]
        if cl:
            kc = np.mean(cl)
            for label, nc in (
                ("classes present", r["classes_present_mean"]),
                ("major classes", r["major_classes_mean"]),
            ):
                ok = abs(kc - nc) <= 0.5 * nc
                lines.append(f"- cluster count {kc:.1f} vs {label} {nc:.1f}: {'within' if ok else 'outside'} 50%")
        out.append("\n".join(lines))
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    single_thread()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    p.add_argument("--draws", type=int, default=30)
    p.add_argument("--n-points", type=int, default=3000)
    p.add_argument("--n-components", type=int, default=8, help="projection dims for INBC and peers; 0 = none")
    p.add_argument("--alpha", type=float, default=1.0, help="INBC's DP concentration")
    p.add_argument("--peers", nargs="*", default=["KMeans", "BGMM", "AP", "DBSTREAM"])
    p.add_argument("--peer-draws", type=int, default=5, help="peers run on the first N draws (INBC on all)")
    p.add_argument("--ap-draws", type=int, default=2, help="affinity propagation (O(n^2) per iteration) on the first N")
    p.add_argument("--scope", choices=("pooled", "block"), default="pooled",
                   help="draw from all 160 frames (pooled) or draw d from YCOR block d mod 8 only")
    p.add_argument("--rebuild-cache", action="store_true", help="rebuild the cached per-frame features")
    p.add_argument("--json", default="ycor_clustering")
    args = p.parse_args(argv)
    if args.quick:
        args.sizes, args.draws, args.peers = [30], 3, [m for m in args.peers if m in ("KMeans", "BGMM")]
    results = run(args)
    print(report(results))
    path = write_json(args.json, results)
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
