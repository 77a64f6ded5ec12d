"""The kNN on INBC's clusters and the PU learner in log-odds, on the YCOR benchmark.

    python -m bench.ycor_blend [--splits tune train] [--knn-weights 0 0.1 0.25 0.5 0.9 1] [--gains 3]

``Settings(learner="knn_pu", knn_weight=w, knn_weight_gain=0)`` of :mod:`bench.ycor_learning` (the onboard
``learner.classifier = "knn_pu"``): each superpixel's log-odds are ``w`` the kNN's and ``1 - w``
the PU learner's, then the defaults' spreading, horizon prior and smoothing. ``w = 0`` is the PU
learner through the blend's clip, ``w = 1`` the kNN. Each ``--gains g`` adds the adaptive weight
(``Settings(knn_weight_gain=g)``, the onboard ``learner.knn_weight_gain``): ``w`` is ``g`` times the
share of the unlabelled near field that looks like the footprint, in [0.05, 0.95]. Per split and
weight: near-field AUC and TPR at 8 % FPR, the lowest block's near-field AUC, the whole frame's AUC. Markdown on stdout,
``bench/results/ycor_blend.json``.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence

from bench._common import markdown_table, single_thread, write_json


def run(splits: list[str], weights: list[float], gains: Sequence[float] = ()) -> dict:
    from bench.ycor_clustering import frame_features
    from bench.ycor_learning import Settings, evaluate

    out: dict = {}
    for split in splits:
        fs = frame_features([30], split=split)[30]
        runs = [(f"{w:g}", Settings(learner="knn_pu", knn_weight=w, knn_weight_gain=0.0)) for w in weights]
        runs += [(f"adaptive x{g:g}", Settings(learner="knn_pu", knn_weight_gain=g)) for g in gains]
        for name, settings in runs:
            r = evaluate(fs, settings)
            near = r["all"]["near_field"]
            out.setdefault(split, {})[name] = {
                "near_field_auc": near["auc"], "near_field_tpr_at_8fpr": near["tpr_at_8fpr"],
                "lowest_block_auc": near["min_block_auc"], "all_auc": r["all"]["all"]["auc"]}
            print(f"{split} knn_weight {name}: near field {near['auc']:.4f}", flush=True)
    return out


def report(out: dict) -> str:
    rows = [[split, w, f"{m['near_field_auc']:.3f} / {m['near_field_tpr_at_8fpr']:.3f}",
             f"{m['lowest_block_auc']:.3f}", f"{m['all_auc']:.3f}"]
            for split, by_w in out.items() for w, m in by_w.items()]
    return markdown_table(["split", "knn_weight", "near field AUC / TPR at 8 % FPR", "lowest block", "all"], rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--splits", nargs="+", choices=("tune", "train"), default=["tune", "train"])
    ap.add_argument("--knn-weights", type=float, nargs="+", default=[0.0, 0.1, 0.25, 0.5, 0.9, 1.0])
    ap.add_argument("--gains", type=float, nargs="*", default=[],
                    help="adaptive kNN weights: the look-alike share's gain (e.g. 3)")
    ap.add_argument("--json", default="ycor_blend")
    args = ap.parse_args(argv)
    single_thread()
    out = run(args.splits, args.knn_weights, args.gains)
    print(report(out))
    print("wrote", write_json(args.json, {"by_split": out}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
