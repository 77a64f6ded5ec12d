"""What the superpixel features allow on YCOR: the supervised bounds the robot is measured against.

    python -m bench.ycor_bounds [--size 30] [--split train|tune] [--richer] [--train-cap 20000]

A strong supervised classifier trained on every label of the other environments shows how far the
*features* let any learner go:

- the classifier is scikit-learn's ``HistGradientBoostingClassifier`` (200 iterations, seed 0),
  trained leave-one-block-out: each block (environment) is scored by a model fitted on the ground
  truth of the other blocks (at most ``--train-cap`` superpixels, drawn with seed 0);
- variants (:data:`BOUND_VARIANTS`): trained on the near-field labels only (centroid at or below
  0.5 H, sky left out) or on every label, each with and without the
  centroid's image row as a feature; out-of-fold predictions are cached next to the feature
  cache (:func:`bound_predictions`), so :mod:`bench.ycor_selfsupervised` reports them beside the
  robot in every run;
- traversability: ROC AUC and TPR at 8 % FPR in the scopes of :mod:`bench.ycor_scoring` (near
  field, no sky, all), pooled, on the superpixels the robot scores;
- terrain classes: the recall of each YCOR class by an 8-class model trained the same way. A
  class's purity in the Table 5 analog is the recall of a "majority class of the cluster"
  classifier, so a supervised recall far below a purity target says the features cannot reach it;
- in the same run, for reference: the robot (PU learner and kNN), the kNN with oracle labels of
  the previous frame and the image row, from :mod:`bench.ycor_selfsupervised`.

``--richer`` adds six more hand-crafted blocks computed here with OpenCV (:func:`richer_blocks`:
gradient magnitude and orientation histograms, riu2 LBP at 2x and 4x scale, a CIELAB a*b*
histogram, colour moments, and the boundary-weighted mean of the neighbours' histograms), trained
on the near field. They exist only to ask whether more hand-crafted cues would close the gap; the
perception code does not compute them.

Prints markdown tables and writes ``bench/results/ycor_bounds.json`` (``ycor_bounds_tune.json``).
"""
from __future__ import annotations

import argparse
import hashlib
import os
import sys
import time

import cv2
import numpy as np

from bench._common import markdown_table, single_thread, write_json
from bench.ycor_clustering import (
    CACHE,
    PAPER_PURITY,
    VOID,
    FrameSet,
    _settings_key,
    block_frames,
    frame_features,
    resegmented_frames,
)
from bench.ycor_learning import EARLIER_KNN, ORACLE, PU_LEARNER, evaluate, reference_row_baseline
from bench.ycor_scoring import NEAR_FIELD_ROW, SCOPE_TITLES, SCOPES, SKY, metrics, per_block_metrics, scope_masks
from perception.smoothing import superpixel_adjacency

CLASS_NAMES = {1: "smooth trail", 2: "grass", 3: "rough trail", 4: "puddle", 5: "obstacle",
               6: "low vegetation", 7: "high vegetation", 8: "sky"}
MAGNITUDE_EDGES = np.array([1, 2, 4, 8, 16, 32, 64], dtype=np.float32)  # |Sobel| / 4, grey levels


def _block_hist(flat: np.ndarray, bins: np.ndarray, n: int, n_bins: int, weights=None) -> np.ndarray:
    """(n, n_bins) per-superpixel normalised histogram; a superpixel with no mass gets a uniform row."""
    c = np.bincount(flat * n_bins + bins, weights=weights, minlength=n * n_bins).reshape(n, n_bins)
    s = c.sum(1, keepdims=True)
    return np.where(s > 0, c / np.maximum(s, 1e-12), 1.0 / n_bins).astype(np.float32)


def richer_blocks(rgb: np.ndarray, labels: np.ndarray, hist: np.ndarray) -> dict[str, np.ndarray]:
    """Six more hand-crafted blocks per superpixel (the bound's ``--richer`` set).

    Args:
        rgb: ``(H, W, 3)`` uint8; labels: ``(H, W)`` superpixel ids ``0..S-1``; hist: ``(S, D)``
            the superpixels' colour and texture histograms (for the neighbour context).

    Returns:
        name -> ``(S, b)`` float32: ``grad`` (8 log-spaced bins of the Sobel magnitude: contrast,
        which LBP ignores), ``orient`` (8 orientation bins mod 180 deg, magnitude-weighted),
        ``lbp2`` / ``lbp4`` (riu2 LBP of the grey image shrunk 2x / 4x: coarser texture),
        ``lab`` (6x6 CIELAB a*b*), ``moments`` (mean and std of R, G, B, grey in [0, 1]; not a
        histogram) and ``context`` (boundary-weighted mean of the neighbours' ``hist`` rows).
    """
    import torch

    from perception.features import lbp_codes

    n = int(labels.max()) + 1
    flat = labels.ravel().astype(np.int64)
    height, width = labels.shape
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3)
    magnitude = np.sqrt(gx * gx + gy * gy) / 4.0
    out = {"grad": _block_hist(flat, np.searchsorted(MAGNITUDE_EDGES, magnitude.ravel()), n, 8)}
    orientation = np.minimum(((np.arctan2(gy, gx) % np.pi) / np.pi * 8).astype(np.int64), 7)
    out["orient"] = _block_hist(flat, orientation.ravel(), n, 8, weights=magnitude.ravel().astype(np.float64))
    for name, k in (("lbp2", 2), ("lbp4", 4)):
        small = np.round(cv2.resize(gray, (width // k, height // k), interpolation=cv2.INTER_AREA))
        codes = lbp_codes(torch.from_numpy(small).view(1, 1, *small.shape), "riu2", "nearest")[0, 0].numpy()
        codes = cv2.resize(codes.astype(np.uint8), (width, height), interpolation=cv2.INTER_NEAREST)
        out[name] = _block_hist(flat, codes.ravel().astype(np.int64), n, 10)
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.int64)
    a_bin = np.clip((lab[..., 1] - 96) * 6 // 64, 0, 5)  # a*, b* of natural scenes sit in 96..160
    b_bin = np.clip((lab[..., 2] - 96) * 6 // 64, 0, 5)
    out["lab"] = _block_hist(flat, (a_bin * 6 + b_bin).ravel(), n, 36)
    px = np.concatenate([rgb.reshape(-1, 3), gray.reshape(-1, 1)], 1).astype(np.float64) / 255.0
    count = np.maximum(np.bincount(flat, minlength=n), 1).astype(np.float64)[:, None]
    mean = np.stack([np.bincount(flat, px[:, j], n) for j in range(4)], 1) / count
    sq = np.stack([np.bincount(flat, px[:, j] ** 2, n) for j in range(4)], 1) / count
    out["moments"] = np.concatenate([mean, np.sqrt(np.maximum(sq - mean * mean, 0.0))], 1).astype(np.float32)
    adjacency = superpixel_adjacency(labels, n)
    boundary = np.maximum(np.asarray(adjacency.sum(axis=1)), 1e-12)
    out["context"] = (adjacency @ hist.astype(np.float64) / boundary).astype(np.float32)
    return out


def richer_features(fs: FrameSet, verbose: bool = True) -> np.ndarray:
    """(N, B) the :func:`richer_blocks` of every cached superpixel of ``fs`` (re-segmented with the
    cache's SLIC settings, checked superpixel count by count), cached next to the feature cache."""
    key = hashlib.sha1(
        repr((fs.size, fs.resolution, fs.hist.shape, _settings_key(), MAGNITUDE_EDGES.tolist())).encode()
    )
    path = CACHE / f"ycor_richer_s{fs.size}_{key.hexdigest()[:12]}.npy"
    if path.exists():
        return np.load(path)
    parts, t0 = [], time.perf_counter()
    for i, (_, rgb, labels, rows) in enumerate(resegmented_frames(fs)):
        parts.append(np.concatenate(list(richer_blocks(rgb, labels, fs.hist[rows]).values()), 1))
        if verbose and (i + 1) % 40 == 0:
            print(f"  richer features: {i + 1} frames, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    out = np.concatenate(parts).astype(np.float32)
    CACHE.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npy")  # one per process: writers may race
    np.save(tmp, out)
    tmp.replace(path)
    return out


def leave_one_group_out(X: np.ndarray, y: np.ndarray, groups: np.ndarray, train_cap: int, seed: int = 0) -> np.ndarray:
    """Out-of-group predictions of a gradient-boosted classifier: row i is predicted by a model that
    never saw a row of its group. Returns ``(N,)`` p(class 1) for two classes, else ``(N,)``
    predicted labels. Rows with ``y < 0`` are neither trained on nor predicted (NaN / -1)."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    binary = np.unique(y[y >= 0]).size == 2
    out = np.full(y.shape, np.nan if binary else -1, dtype=np.float64 if binary else np.int64)
    rng = np.random.default_rng(seed)
    for g in np.unique(groups):
        train = np.flatnonzero((groups != g) & (y >= 0))
        if train.size > train_cap:
            train = np.sort(rng.choice(train, train_cap, replace=False))
        test = np.flatnonzero((groups == g) & (y >= 0))
        model = HistGradientBoostingClassifier(max_iter=200, random_state=seed).fit(X[train], y[train])
        out[test] = model.predict_proba(X[test])[:, 1] if binary else model.predict(X[test])
    return out


BOUND_VARIANTS = {  # name -> (with the row feature, trained on the near field only)
    "GBDT, near-field labels, hist + row": (True, True),
    "GBDT, near-field labels, hist": (False, True),
    "GBDT, all labels, hist + row": (True, False),
    "GBDT, all labels, hist": (False, False),
}


def block_groups(fs: FrameSet) -> np.ndarray:
    """``(N,)`` the index of each superpixel's block (environment) in ``block_frames(fs.split)``."""
    groups = np.full(fs.frame.size, -1, np.int64)
    for b, frames in enumerate(block_frames(fs.split).values()):
        groups[np.isin(fs.frame, frames)] = b
    return groups


def bound_predictions(fs: FrameSet, train_cap: int = 20000, verbose: bool = True) -> dict[str, np.ndarray]:
    """Leave-one-block-out GBDT p(traversable) of every superpixel of ``fs`` for each of
    ``BOUND_VARIANTS`` (NaN where not predicted: ignored classes, and outside the near field for the
    near-field variants), cached next to the feature cache."""
    from datasets.ycor import traversability_table

    key = hashlib.sha1(repr((fs.size, fs.resolution, fs.hist.shape, fs.split, _settings_key(), train_cap,
                             NEAR_FIELD_ROW, sorted(BOUND_VARIANTS.items()))).encode())
    path = CACHE / f"ycor_bounds_{fs.split}_s{fs.size}_{key.hexdigest()[:12]}.npz"
    if path.exists():
        z = np.load(path)
        return {name: z[f"v{i}"] for i, name in enumerate(BOUND_VARIANTS)}
    row = fs.centroid[:, 1] / fs.resolution[1]
    trav = traversability_table().astype(np.int64)[fs.gt]
    near = (row >= NEAR_FIELD_ROW) & (fs.gt != SKY)
    groups = block_groups(fs)
    out = {}
    for name, (with_row, near_only) in BOUND_VARIANTS.items():
        t0 = time.perf_counter()
        X = np.c_[fs.hist, row] if with_row else fs.hist
        y = np.where(near, trav, -1) if near_only else trav
        out[name] = leave_one_group_out(X, y, groups, train_cap)
        if verbose:
            print(f"  bound {fs.split} {name}: {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    CACHE.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")  # one per process: writers may race
    np.savez(tmp, **{f"v{i}": out[name] for i, name in enumerate(BOUND_VARIANTS)})  # type: ignore[arg-type]  # numpy: ** may fill allow_pickle
    tmp.replace(path)
    return out


def bound_metrics(fs: FrameSet, rows: np.ndarray | None = None, train_cap: int = 20000) -> dict[str, dict]:
    """Scoped metrics (:mod:`bench.ycor_scoring`) of each bound variant on the superpixels ``rows``
    of ``fs`` (default: every scored one), pooled with each scope's block mean and minimum, and per
    block (``"blocks"``); a scope a variant does not predict is None."""
    from datasets.ycor import traversability_table

    trav = traversability_table().astype(np.int64)[fs.gt]
    rows = np.flatnonzero(trav >= 0) if rows is None else np.asarray(rows)
    row = fs.centroid[rows, 1] / fs.resolution[1]
    masks = scope_masks(fs.gt[rows], row)
    groups, names = block_groups(fs)[rows], list(block_frames(fs.split))
    out = {}
    for name, p in bound_predictions(fs, train_cap).items():
        pr = p[rows]
        got = per_block_metrics(np.nan_to_num(pr), trav[rows], fs.gt[rows], row, groups, names)
        for scope, m in masks.items():  # a scope the variant does not predict (NaN) is None, pooled and per block
            if not np.isfinite(pr[m]).all():
                got[scope] = None
                for block in got["blocks"].values():
                    block[scope] = None
        out[name] = got
    return out


def run(size: int, richer: bool, train_cap: int, split: str = "train") -> dict:
    from datasets.ycor import traversability_table

    fs = frame_features([size], split=split)[size]
    row = fs.centroid[:, 1] / fs.resolution[1]
    groups = block_groups(fs)
    trav = traversability_table().astype(np.int64)[fs.gt]
    results: dict = {"size": size, "split": split, "train_cap": train_cap, "traversability": {}, "classes": {}}
    robot = evaluate(fs, PU_LEARNER)
    scored = robot["scored"]["idx"]
    results["traversability"]["image row (no learning)"] = reference_row_baseline(robot)
    for name, st in (("robot, PU learner (defaults)", PU_LEARNER),
                     ("robot, kNN (the earlier defaults)", EARLIER_KNN),
                     ("kNN, oracle labels of the previous frame", ORACLE)):
        results["traversability"][name] = (robot if name.startswith("robot, PU") else evaluate(fs, st))["all"]
    results["traversability"].update(bound_metrics(fs, scored, train_cap))
    if richer:
        near = (row >= NEAR_FIELD_ROW) & (fs.gt != SKY)
        X = np.c_[fs.hist, richer_features(fs), row]
        p = leave_one_group_out(X, np.where(near, trav, -1), groups, train_cap)[scored]
        m = scope_masks(fs.gt[scored], row[scored])["near_field"]
        results["traversability"]["GBDT, near-field labels, hist + richer + row"] = {
            "near_field": metrics(p[m], trav[scored][m]), "no_sky": None, "all": None}
    gt = np.where(fs.gt == VOID, -1, fs.gt)
    sets = {"hist": fs.hist, "hist + row": np.c_[fs.hist, row]}
    for name, X in sets.items():
        pred = leave_one_group_out(X, gt, groups, train_cap)
        results["classes"][name] = {CLASS_NAMES[c]: float((pred[gt == c] == c).mean()) for c in CLASS_NAMES}
    return results


def scope_cells(r: dict | None) -> list:
    """AUC / TPR cells of every scope (headline first) of one scoped-metrics dict."""
    cells = []
    for scope in SCOPES:
        m = None if r is None else r.get(scope)
        cells += ["-", "-"] if m is None or m.get("auc") is None else [f"{m['auc']:.3f}", f"{m['tpr_at_8fpr']:.3f}"]
    return cells


SCOPE_HEADERS = [f"{t} {SCOPE_TITLES[s]}" for s in SCOPES for t in ("AUC", "TPR@8%FPR")]


def report(results: dict) -> str:
    out = [f"### Traversability, {results['split']} blocks, s = {results['size']}, pooled; the superpixels the "
           "robot scores (frames 1.. of each block)\n"]
    rows = [[k] + scope_cells(v) for k, v in results["traversability"].items()]
    out.append(markdown_table(["learner"] + SCOPE_HEADERS, rows))
    out.append(f"\n### Recall of each class, 8-class GBDT, leave one block out (the Table 5 targets: {PAPER_PURITY})\n")
    names = [n for n in CLASS_NAMES.values()]
    rows = [[k] + [v[n] for n in names] for k, v in results["classes"].items()]
    rows.append(["paper's purity (target)"] + [PAPER_PURITY.get(n, "-") for n in names])
    out.append(markdown_table(["features"] + names, rows))
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    single_thread()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=30)
    ap.add_argument("--richer", action="store_true", help="also the six extra hand-crafted blocks")
    ap.add_argument("--train-cap", type=int, default=20000, help="most training superpixels per fold")
    ap.add_argument("--split", choices=("train", "tune"), default="train")
    ap.add_argument("--json", default=None, help="results name (default ycor_bounds, ycor_bounds_tune)")
    args = ap.parse_args(argv)
    results = run(args.size, args.richer, args.train_cap, args.split)
    args.json = args.json or ("ycor_bounds" if args.split == "train" else "ycor_bounds_tune")
    print(report(results))
    print(f"\nwrote {write_json(args.json, results)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
