"""Which descriptors of :mod:`perception.descriptors` to add, chosen on ``ycor/tune/`` (YCOR).

    python -m bench.ycor_descriptors [--splits tune train] [--sets ...] [--train-cap 20000] [--no-bound]

For each descriptor set (today's HSV + LBP, today's plus one block, today's plus several), on the
same superpixels (those the default learner scores: frames 1.. of each block, s = 30, native
1024x544, SLIC 10 iterations as in :mod:`bench.ycor_clustering`):

- **the supervised bound**: the near-field GBDT of :mod:`bench.ycor_bounds` (every near-field label
  of the other blocks, leave one block out, histograms + blocks + image row), which says what the
  features allow;
- **the learner**: the default PU learner of :mod:`bench.ycor_selfsupervised` (robot labels only,
  spreading and smoothing as by default) on the same features, which says what the robot gets.

The gain of a set in the bound is the features' part; the rest of the learner's gain (or loss) is
the learner's. Blocks are computed once per cached superpixel by re-segmenting the frames
(deterministic) and cached next to the feature cache.

Prints markdown tables and writes ``bench/results/ycor_descriptors.json``.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import sys
import time

import numpy as np

from bench._common import markdown_table, single_thread, write_json
from bench.ycor_clustering import CACHE, FrameSet, _settings_key, block_frames, frame_features, resegmented_frames
from bench.ycor_scoring import NEAR_FIELD_ROW, SKY, per_block_metrics
from perception.descriptors import DESCRIPTORS, descriptor_widths, superpixel_descriptors

# Candidate sets: today's, today's plus one block, and combinations (names of perception.descriptors).
CANDIDATES: dict[str, tuple[str, ...]] = {
    "today (HSV + LBP)": (),
    **{f"+ {name}": (name,) for name in DESCRIPTORS},
    "+ lbp2 + orient2 + contrast": ("lbp2", "orient2", "contrast"),
    "+ opponent + lbp2 + orient2 + contrast": ("opponent", "lbp2", "orient2", "contrast"),
    "+ all seven": DESCRIPTORS,
}


def descriptor_table(fs: FrameSet, verbose: bool = True) -> dict[str, np.ndarray]:
    """name -> ``(N, b)`` block of every cached superpixel of ``fs``, for each of ``DESCRIPTORS``."""
    widths = descriptor_widths()
    key = hashlib.sha1(repr((fs.size, fs.resolution, fs.hist.shape, fs.split, _settings_key(), widths)).encode())
    path = CACHE / f"ycor_descriptors_{fs.split}_s{fs.size}_{key.hexdigest()[:12]}.npz"
    if path.exists():
        z = np.load(path)
        return {name: z[name] for name in DESCRIPTORS}
    parts: dict[str, list] = {name: [] for name in DESCRIPTORS}
    t0 = time.perf_counter()
    for i, (_, rgb, labels, rows) in enumerate(resegmented_frames(fs)):
        for name, block in superpixel_descriptors(rgb, labels, DESCRIPTORS, n=rows.size).items():
            parts[name].append(block)
        if verbose and (i + 1) % 40 == 0:
            print(f"  descriptors {fs.split}: {i + 1} frames, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    out = {name: np.concatenate(v).astype(np.float32) for name, v in parts.items()}
    CACHE.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")  # one per process: writers may race
    np.savez(tmp, **out)  # type: ignore[arg-type]  # numpy: ** may fill allow_pickle
    tmp.replace(path)
    return out


def with_descriptors(fs: FrameSet, table: dict[str, np.ndarray], names) -> FrameSet:
    """``fs`` with the blocks ``names`` appended to its histograms (one more block each)."""
    hist, slices = [fs.hist], list(fs.block_slices)
    start = fs.hist.shape[1]
    for name in names:
        hist.append(table[name])
        slices.append((start, start + table[name].shape[1]))
        start += table[name].shape[1]
    fields = {k: getattr(fs, k) for k in fs.__dataclass_fields__}
    fields.update(hist=np.ascontiguousarray(np.concatenate(hist, 1), dtype=np.float32), block_slices=slices)
    return FrameSet(**fields)


def near_field_bound(fs: FrameSet, rows: np.ndarray, train_cap: int) -> dict:
    """Near-field metrics (pooled, per block) of the leave-one-block-out GBDT on ``fs.hist`` + row,
    trained on every near-field label, scored on ``rows``."""
    from bench.ycor_bounds import block_groups, leave_one_group_out
    from datasets.ycor import traversability_table

    row = fs.centroid[:, 1] / fs.resolution[1]
    trav = traversability_table().astype(np.int64)[fs.gt]
    near = (row >= NEAR_FIELD_ROW) & (fs.gt != SKY)
    groups = block_groups(fs)
    p = leave_one_group_out(np.c_[fs.hist, row], np.where(near, trav, -1), groups, train_cap)
    rows = rows[near[rows]]
    got = per_block_metrics(np.nan_to_num(p[rows]), trav[rows], fs.gt[rows], row[rows], groups[rows],
                            list(block_frames(fs.split)))
    return {"near_field": got["near_field"], "blocks": {b: v["near_field"] for b, v in got["blocks"].items()}}


def learner_metrics(res: dict) -> dict:
    a = res["all"]
    return {"near_field": a["near_field"], "all": a["all"],
            "blocks": {b: v["near_field"] for b, v in res["blocks"].items()}}


def run_split(split: str, sets: dict[str, tuple[str, ...]], bound: bool, train_cap: int) -> dict:
    from bench.ycor_clustering import frame_adjacency
    from bench.ycor_learning import PU_LEARNER, evaluate

    fs = frame_features([30], split=split)[30]
    table = descriptor_table(fs)
    adjacency = frame_adjacency(fs)  # the same superpixels whatever the features (its cache is keyed by them)
    out: dict = {}
    scored = None
    for name, names in sets.items():
        t0 = time.perf_counter()
        fs_n = with_descriptors(fs, table, names)
        res = evaluate(fs_n, PU_LEARNER, adjacency=adjacency)
        scored = res["scored"]["idx"] if scored is None else scored
        out[name] = {"blocks_added": list(names), "learner": learner_metrics(res)}
        if bound:
            out[name]["bound"] = near_field_bound(fs_n, scored, train_cap)
        print(f"  {split} {name}: learner {out[name]['learner']['near_field']['auc']:.3f}"
              + (f", bound {out[name]['bound']['near_field']['auc']:.3f}" if bound else "")
              + f" ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return out


def _f(v) -> str:
    return "-" if v is None else f"{v:.3f}"


def split_table(rows: dict) -> str:
    headers = ["descriptors", "bound AUC near", "bound TPR@8%FPR near", "bound lowest block", "learner AUC near",
               "learner TPR@8%FPR near", "learner lowest block", "learner AUC all"]
    body = []
    for name, r in rows.items():
        b, lr = r.get("bound"), r["learner"]
        cells = ["-"] * 3 if b is None else [_f(b["near_field"]["auc"]), _f(b["near_field"]["tpr_at_8fpr"]),
                                            _f(b["near_field"]["min_block_auc"])]
        body.append([name] + cells + [_f(lr["near_field"]["auc"]), _f(lr["near_field"]["tpr_at_8fpr"]),
                                      _f(lr["near_field"]["min_block_auc"]), _f(lr["all"]["auc"])])
    return markdown_table(headers, body)


def main(argv: list[str] | None = None) -> int:
    single_thread()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--splits", nargs="+", choices=("tune", "train"), default=["tune", "train"])
    ap.add_argument("--sets", nargs="*", default=None, help=f"names of CANDIDATES (default all): {list(CANDIDATES)}")
    ap.add_argument("--train-cap", type=int, default=20000, help="most training superpixels per GBDT fold")
    ap.add_argument("--no-bound", action="store_true", help="the learner only (no GBDT)")
    ap.add_argument("--json", default="ycor_descriptors")
    args = ap.parse_args(argv)
    unknown = [s for s in args.sets or [] if s not in CANDIDATES]
    if unknown:
        ap.error(f"unknown --sets {unknown}; known: {list(CANDIDATES)}")
    sets = {k: CANDIDATES[k] for k in (args.sets or CANDIDATES)}
    results = {}
    for split in args.splits:
        results[split] = run_split(split, sets, not args.no_bound, args.train_cap)
        print(f"\n### Descriptors, {split} blocks, s = 30 (near field = centroid at or below {NEAR_FIELD_ROW:g} H, "
              "sky ignored)\n")
        print(split_table(results[split]))
    print(f"\nwrote {write_json(args.json, results)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
