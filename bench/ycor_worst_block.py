"""The worst benchmark block (1160-1179, the muddy late-season trail): what tells grass from low vegetation.

    python -m bench.ycor_worst_block [--block 1160-1179] [--train-cap 20000]

On the superpixels of ``ycor/train/`` (s = 30, the feature cache of :mod:`bench.ycor_clustering`
and the blocks of :mod:`bench.ycor_descriptors`), grass (traversable) against low vegetation
(not), near field (centroid at or below 0.5 H), each feature family alone and together, by two
supervised bounds (scikit-learn's ``HistGradientBoostingClassifier``, 200 iterations, seed 0):

- **other blocks**: trained on the grass and low vegetation of the other seven train blocks and
  the eight tune blocks, scored on the block (what a model of other places can tell there);
- **within the block**: 5-fold cross-validation inside the block, folds by frame (what the block's
  own look allows: the most a learner of this environment could get from the feature).

Also the share of the block's near-field superpixels of each class. Prints a markdown table and
writes ``bench/results/ycor_worst_block.json``.
"""
from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from bench._common import markdown_table, single_thread, write_json
from bench.ycor_clustering import block_frames, frame_features
from bench.ycor_scoring import NEAR_FIELD_ROW
from perception.descriptors import DESCRIPTORS

GRASS, LOW_VEGETATION = 2, 6


def families(fs, table: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Feature family -> ``(N, b)``: today's HSV (colour) and LBP (texture) blocks, the image row,
    each descriptor block, and the unions."""
    (h0, h1), (l0, l1) = fs.block_slices[:2]
    row = (fs.centroid[:, 1] / fs.resolution[1])[:, None]
    out = {"HSV (today)": fs.hist[:, h0:h1], "LBP (today)": fs.hist[:, l0:l1], "image row": row}
    out.update({name: table[name] for name in DESCRIPTORS})
    out["today: HSV + LBP + row"] = np.c_[fs.hist, row]
    out["today + all seven"] = np.c_[fs.hist, row, *[table[n] for n in DESCRIPTORS]]
    return out


def _gbdt(X_train, y_train, X_test, seed: int = 0) -> np.ndarray:
    from sklearn.ensemble import HistGradientBoostingClassifier

    return (
        HistGradientBoostingClassifier(max_iter=200, random_state=seed)
        .fit(X_train, y_train)
        .predict_proba(X_test)[:, 1]
    )


def study(block: str, train_cap: int) -> dict:
    from sklearn.metrics import roc_auc_score

    from bench.ycor_descriptors import descriptor_table

    sets = {split: frame_features([30], split=split, verbose=False)[30] for split in ("train", "tune")}
    tables = {split: descriptor_table(fs) for split, fs in sets.items()}
    feats = {split: families(fs, tables[split]) for split, fs in sets.items()}
    frames = block_frames("train")[block]
    rng = np.random.default_rng(0)

    def pick(fs):
        near = fs.centroid[:, 1] >= NEAR_FIELD_ROW * fs.resolution[1]
        return near & np.isin(fs.gt, (GRASS, LOW_VEGETATION))

    train_fs, tune_fs = sets["train"], sets["tune"]
    in_block = pick(train_fs) & np.isin(train_fs.frame, frames)
    other = pick(train_fs) & ~np.isin(train_fs.frame, frames)
    tune_rows = pick(tune_fs)
    y_block = (train_fs.gt[in_block] == GRASS).astype(int)
    y_other = np.r_[(train_fs.gt[other] == GRASS), (tune_fs.gt[tune_rows] == GRASS)].astype(int)
    cap = np.sort(rng.choice(y_other.size, min(train_cap, y_other.size), replace=False))
    fold = np.searchsorted(np.unique(train_fs.frame[in_block]), train_fs.frame[in_block]) % 5
    out: dict[str, Any] = {"block": block, "grass": int(y_block.sum()), "low_vegetation": int((1 - y_block).sum()),
                           "families": {}}
    for name in feats["train"]:
        X_block = feats["train"][name][in_block]
        X_other = np.r_[feats["train"][name][other], feats["tune"][name][tune_rows]][cap]
        p_other = _gbdt(X_other, y_other[cap], X_block)
        p_within = np.zeros(y_block.size)
        for k in range(5):
            test = fold == k
            p_within[test] = _gbdt(X_block[~test], y_block[~test], X_block[test])
        out["families"][name] = {"other_blocks": float(roc_auc_score(y_block, p_other)),
                                 "within_block": float(roc_auc_score(y_block, p_within))}
    return out


def report(r: dict) -> str:
    rows = [[name, f"{v['other_blocks']:.3f}", f"{v['within_block']:.3f}"] for name, v in r["families"].items()]
    return (
        f"Block {r['block']}, near field: {r['grass']} grass and {r['low_vegetation']} low-vegetation superpixels\n\n"
        + markdown_table(
            [
                "features",
                "AUC grass vs low vegetation, trained on other blocks",
                "AUC within the block (5 folds by frame)",
            ],
            rows,
        )
    )


def main(argv: list[str] | None = None) -> int:
    single_thread()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--block", default="1160-1179")
    ap.add_argument("--train-cap", type=int, default=20000)
    ap.add_argument("--json", default="ycor_worst_block")
    args = ap.parse_args(argv)
    if args.block not in block_frames("train"):
        ap.error(f"--block must be one of {list(block_frames('train'))}")
    results = study(args.block, args.train_cap)
    print(report(results))
    print(f"\nwrote {write_json(args.json, results)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
