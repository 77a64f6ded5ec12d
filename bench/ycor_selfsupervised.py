"""Fig. 6 of the paper on real off-road frames (YCOR): self-supervised traversability, per environment.

    python -m bench.ycor_selfsupervised [--quick] [--splits tune train] [--sizes 20 50 ...] [--sweep]

The learners of :mod:`bench.ycor_learning` side by side on the same superpixels, beside the
image-row baseline, the oracle kNN and the supervised bounds (:mod:`bench.ycor_bounds`), the near
field by class (:mod:`bench.ycor_by_class`) and the PU learner with a fleet prior
(:mod:`bench.ycor_fleet`). ``--quick``: the learners without the supervised bounds.
``--overlays DIR`` writes, for each block, the last frame tinted green (traversable) to red.

Prints markdown tables and writes ``bench/results/ycor_selfsupervised.json``.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

from bench._common import markdown_table, single_thread, write_json
from bench.ycor_clustering import FrameSet, frame_features
from bench.ycor_learning import (
    COMPARED,
    DEFAULT_NAME,
    EARLIER_KNN,
    FLEET,
    FLEET_NAME,
    KNN_NAME,
    ORACLE,
    PU_LEARNER,
    PU_NAME,
    TARGET_AUC,
    TARGET_LOWEST_BLOCK_AUC,
    TARGET_NEAR_AUC,
    TARGET_NEAR_TPR,
    Settings,
    evaluate,
    reference_row_baseline,
)
from bench.ycor_scoring import (
    NEAR_FIELD_ROW,
    SCOPE_TITLES,
    SCOPES,
)


def _f(v) -> str:
    return "-" if v is None else f"{v:.3f}"


def scope_cells(r: dict) -> list:
    return [c for s in SCOPES for c in (_f(r[s]["auc"]), _f(r[s]["tpr_at_8fpr"]))]


SCOPE_HEADERS = [f"{t} {SCOPE_TITLES[s]}" for s in SCOPES for t in ("AUC", "TPR@8%FPR")]


def block_table(res: dict) -> str:
    headers = ["block"] + SCOPE_HEADERS + ["samples/frame", "negatives/frame", "clusters", "scored"]
    rows = []
    for name, r in list(res["blocks"].items()) + [("all (pooled)", res["all"])]:
        rows.append([name] + scope_cells(r) + [
            f"{r['samples_per_frame']:.1f}" if "samples_per_frame" in r else "",
            f"{r['negatives_per_frame']:.1f}" if "negatives_per_frame" in r else "",
            f"{r['clusters_mean']:.1f}" if "clusters_mean" in r else "", r["all"]["n"]])
    return markdown_table(headers, rows)


def label_table(res: dict) -> str:
    rows = [[name, v["n"], _f(v["right"])] for name, v in res["labels"].items() if v["n"] or name != "driven through"]
    return markdown_table(["label source", "samples (ground truth known)", "right"], rows)


def comparison(fs: FrameSet, bounds: bool = True, train_cap: int = 20000, fleet_fs: FrameSet | None = None) -> dict:
    """Every learner of ``COMPARED``, the oracle kNN, the image row and (``bounds``) the supervised
    bounds of :mod:`bench.ycor_bounds`, all scored on the superpixels the default learner scores.
    ``fleet_fs``: another split, whose robot labels make the fleet prior of the ``FLEET`` row."""
    out: dict = {"split": fs.split, "size": fs.size, "rows": {}}
    from bench.ycor_by_class import by_class

    prior = None
    if fleet_fs is not None:
        from bench.ycor_fleet import fleet_prior

        prior = fleet_prior(fleet_fs, FLEET)
    for name, st in COMPARED.items():
        if st.fleet_prior_weight > 0 and prior is None:
            continue
        t0 = time.perf_counter()
        res = evaluate(fs, st, prior=prior if st.fleet_prior_weight > 0 else None)
        res["all"]["by_class"] = by_class(res["scored"])
        res["settings_tag"], res["seconds"] = st.tag(), time.perf_counter() - t0
        out["rows"][name] = res
        print(f"  {fs.split} {name}: near-field AUC {_f(res['all']['near_field']['auc'])} ({res['seconds']:.0f} s)",
              file=sys.stderr)
    default = next(iter(out["rows"].values()))
    out["rows"]["kNN, oracle labels of the previous frame"] = oracle = evaluate(fs, ORACLE)
    oracle["all"]["by_class"] = by_class(oracle["scored"])
    out["references"] = {"image row (no learning; lower = more traversable)": reference_row_baseline(default)}
    if bounds:
        from bench.ycor_bounds import bound_metrics

        out["references"].update(bound_metrics(fs, default["scored"]["idx"], train_cap))
    return out


def comparison_table(cmp: dict) -> str:
    rows = [[name] + scope_cells(r["all"]) + [_f(r["all"]["near_field"]["min_block_auc"])]
            for name, r in cmp["rows"].items()]
    for name, r in cmp["references"].items():
        rows.append([name] + [c for s in SCOPES for c in
                              ((_f(r[s]["auc"]), _f(r[s]["tpr_at_8fpr"])) if r.get(s) else ("-", "-"))]
                    + [_f(r["near_field"].get("min_block_auc"))])
    return markdown_table([f"learner (s = {cmp['size']:d}, {cmp['split']} blocks)"] + SCOPE_HEADERS
                          + ["lowest block AUC near field"], rows)


BLOCK_COLUMNS = (DEFAULT_NAME, KNN_NAME, PU_NAME, "PU learner, no spreading over look-alikes", FLEET_NAME,
                 "kNN, the earlier defaults", "kNN, oracle labels of the previous frame",
                 "image row (no learning; lower = more traversable)", "GBDT, near-field labels, hist + row")


def block_comparison_table(cmp: dict) -> str:
    """Near-field AUC block by block: the default learner beside the references on the same
    superpixels (``BLOCK_COLUMNS`` that ran), so a block's shortfall reads against what every
    label, or the row alone, reaches there."""
    runs = {**cmp["rows"], **cmp["references"]}
    cols = [c for c in BLOCK_COLUMNS if runs.get(c)]
    names = list(next(iter(cmp["rows"].values()))["blocks"])
    auc = {c: [(runs[c]["blocks"][b].get("near_field") or {}).get("auc") for b in names] for c in cols}
    rows = [[b] + [_f(auc[c][i]) for c in cols] for i, b in enumerate(names)]
    rows.append(["lowest"] + [_f(min((a for a in auc[c] if a is not None), default=None)) for c in cols])
    return markdown_table(["block (near-field AUC)"] + cols, rows)


def by_class_table(cmp: dict) -> str:
    """The near field with grass, and grass and low vegetation, left out (:mod:`bench.ycor_by_class`)."""
    from bench.ycor_by_class import LEFT_OUT

    rows = []
    for name, r in cmp["rows"].items():
        got = r["all"]["by_class"]
        rows.append([name] + [c for scope in LEFT_OUT for c in (_f(got[scope]["auc"]), _f(got[scope]["tpr_at_8fpr"]))])
    return markdown_table(["learner"] + [f"{t} {scope}" for scope in LEFT_OUT for t in ("AUC", "TPR@8%FPR")], rows)


def targets_line(res: dict) -> str:
    a = res["all"]
    near, whole = a["near_field"], a["all"]
    checks = [("near-field AUC", near["auc"], TARGET_NEAR_AUC),
              ("near-field TPR@8%FPR", near["tpr_at_8fpr"], TARGET_NEAR_TPR),
              ("whole-frame AUC", whole["auc"], TARGET_AUC),
              ("lowest block near-field AUC", near["min_block_auc"], TARGET_LOWEST_BLOCK_AUC)]
    return "; ".join(f"{n} {_f(v)} vs {t} -> {'met' if v is not None and v >= t else 'missed'}" for n, v, t in checks)


def _jsonable(res: dict) -> dict:
    return {k: v for k, v in res.items() if k not in ("scored", "last")}


def sweep_settings(base: Settings) -> list[Settings]:
    out = [replace(base, pu_c=c) for c in (0.01, 0.1, 1.0)] + [replace(base, unlabelled_weight=u) for u in (0.2, 1.0)]
    out += [replace(base, horizon_prior=1.0), replace(base, smoothing=0.0)]
    out += [replace(base, window=w) for w in (1, 2, 5, 10)]
    out += [replace(base, event_rate=r) for r in (0.0, 0.3)]
    out += [replace(base, driven=True)]
    out += [replace(base, spreading=a) for a in (0.9, 0.999)] + [replace(base, spreading_k=k) for k in (5, 20)]
    out += [replace(base, spreading_weight=w) for w in (0.25, 0.75)]
    out += [replace(base, learner="density", n_components=c) for c in (16, 0)]
    out += [replace(base, learner="density", window=5)]
    knn = EARLIER_KNN
    out += [replace(knn, representation="samples"), replace(knn, window=2), replace(knn, horizon_prior=0.01)]
    return out


def main(argv: list[str] | None = None) -> int:
    single_thread()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="no supervised bounds, no other sizes")
    ap.add_argument("--splits", nargs="+", choices=("tune", "train"), default=["tune", "train"])
    ap.add_argument("--sizes", type=int, nargs="*", default=[],
                    help="also run the default learner at these superpixel sizes (benchmark blocks)")
    ap.add_argument("--sweep", action="store_true", help="also vary the learners' settings at s=30")
    ap.add_argument("--rebuild-cache", action="store_true", help="rebuild the cached per-frame features")
    ap.add_argument("--overlays", type=Path, default=None,
                    help="write a green/red overlay PNG of each block's last frame (default settings) here")
    ap.add_argument("--json", default="ycor_selfsupervised")
    args = ap.parse_args(argv)
    results: dict = {"comparison": {}, "per_size": {}, "sweep": {}}
    for split in args.splits:
        fs = frame_features([30], split=split, rebuild=args.rebuild_cache)[30]
        other = frame_features([30], split="train" if split == "tune" else "tune", verbose=False)[30]
        cmp = comparison(fs, bounds=not args.quick, fleet_fs=other)
        default = next(iter(cmp["rows"].values()))
        print(f"\n### Side by side, {split} blocks, s = 30 (pooled over the blocks; near field = centroid at or "
              f"below {NEAR_FIELD_ROW:g} H, sky ignored)\n")
        print(comparison_table(cmp))
        print(f"\n### Default learner per block, {split} blocks: {default['settings_tag']}\n")
        print(block_table(default))
        print(f"\n### Near field block by block, {split} blocks: the learners beside the references\n")
        print(block_comparison_table(cmp))
        print(f"\n### How often each label source is right ({split} blocks, default learner's run)\n")
        print(label_table(default))
        print(
            f"\n### The near field by class ({split} blocks): trail against the rest, without grass or low vegetation\n"
        )
        print(by_class_table(cmp))
        from bench.ycor_by_class import footprint_classes

        foot = footprint_classes(fs, Settings())
        results.setdefault("footprint_classes", {})[split] = foot
        print("\nFootprint samples by ground-truth class: " + ", ".join(f"{k} {v:.1%}" for k, v in foot.items()))
        print(f"\nTargets ({split} blocks; reported, not asserted): {targets_line(default)}")
        results["comparison"][split] = {"rows": {k: _jsonable(v) for k, v in cmp["rows"].items()},
                                        "references": cmp["references"]}
        if args.sweep:
            sweep = {st.tag(): evaluate(fs, st) for st in sweep_settings(PU_LEARNER)}
            print(f"\n### Sweep, {split} blocks, s = 30\n")
            print(markdown_table(["settings"] + SCOPE_HEADERS, [[k] + scope_cells(v["all"]) for k, v in sweep.items()]))
            results["sweep"][split] = {k: _jsonable(v) for k, v in sweep.items()}
    if args.sizes:
        sets = frame_features(args.sizes, rebuild=args.rebuild_cache)
        for s in args.sizes:
            results["per_size"][s] = _jsonable(evaluate(sets[s], Settings(), overlay_dir=args.overlays))
        print("\n### Default learner per superpixel size (benchmark blocks)\n")
        print(
            markdown_table(["s"] + SCOPE_HEADERS, [[s] + scope_cells(r["all"]) for s, r in results["per_size"].items()])
        )
    print(f"\nwrote {write_json(args.json, results)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
