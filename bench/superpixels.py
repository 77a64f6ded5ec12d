"""Superpixel backends and per-superpixel features on real YCOR frames: speed and accuracy.

    .venv/bin/python -m bench.superpixels            # 40 frames (5 per block)
    .venv/bin/python -m bench.superpixels --quick    # 8 frames
    .venv/bin/python -m bench.superpixels --frames 160 --size 30

For each resolution (640x480, and YCOR's native 1024x544) and each backend configuration:
median milliseconds per frame, superpixel count, achievable segmentation accuracy (ASA: fraction
of pixels whose YCOR class equals their superpixel's majority class) and boundary recall (fraction
of YCOR class-boundary pixels within 2 px of a superpixel boundary). Then the feature stages
(HSV + LBP histograms) per frame on the default SLIC superpixels. Configurations are interleaved
frame by frame so that they share the machine's load; 1 torch thread. Writes
``bench/results/superpixels.json``. YCOR: CC BY 4.0, Maturana et al., FSR 2018.
"""
from __future__ import annotations

import argparse
import statistics
import time
from collections import defaultdict
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from bench._common import SHARED_DATA, markdown_table, single_thread, write_json

RESOLUTIONS = {"640x480": (640, 480), "1024x544": (1024, 544)}


@dataclass(frozen=True)
class Config:
    backend: str
    iterations: int
    scale: float

    @property
    def name(self) -> str:
        return f"{self.backend} it={self.iterations} scale={self.scale:g}"


def configs(with_fast_slic: bool) -> list[Config]:
    out = [
        Config("slic", 10, 1.0),
        Config("slic", 5, 1.0),
        Config("slic", 10, 0.5),
        Config("slic", 5, 0.5),
        Config("seeds", 4, 1.0),
        Config("seeds", 4, 0.5),
    ]
    if with_fast_slic:
        out += [Config("fast-slic", 10, 1.0), Config("fast-slic", 10, 0.5)]
    return out


def boundaries(labels: np.ndarray) -> np.ndarray:
    """Pixels whose right or lower neighbour has another label."""
    edge = np.zeros(labels.shape, bool)
    edge[:, :-1] |= labels[:, :-1] != labels[:, 1:]
    edge[:-1, :] |= labels[:-1, :] != labels[1:, :]
    return edge


def boundary_recall(classes: np.ndarray, sp: np.ndarray, tolerance: int = 2) -> float:
    gt = boundaries(classes)
    if not gt.any():
        return float("nan")
    kernel = np.ones((2 * tolerance + 1, 2 * tolerance + 1), np.uint8)
    near = cv2.dilate(boundaries(sp).astype(np.uint8), kernel).astype(bool)
    return float((gt & near).sum() / gt.sum())


def timed(fn, *args, **kwargs):
    """``(result, (wall ms, CPU ms))``. CPU time of this single-threaded process is what the call
    would take on an idle core; wall time is what it took here, with other jobs sharing the
    2 vCPUs."""
    c0, t0 = time.process_time(), time.perf_counter()
    out = fn(*args, **kwargs)
    return out, ((time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3)


def pick_frames(root, n: int) -> list[int]:
    from datasets import ycor

    blocks = ycor.blocks(root)
    per_block = max(1, n // len(blocks))
    picked = []
    for members in blocks.values():
        idx = np.linspace(0, len(members) - 1, per_block).round().astype(int)
        picked += [members[i] for i in sorted(set(idx))]
    return picked[:n] if n >= len(blocks) else picked[:: max(1, len(picked) // n)][:n]


def feature_stages(rgb: np.ndarray, sp: np.ndarray) -> dict[str, tuple[float, float]]:
    """(wall, CPU) milliseconds of each feature stage on one frame."""
    import kornia

    from perception.features import (
        FeatureConfig,
        hsv_histograms,
        lbp_codes,
        lbp_histograms,
        rgb_to_tensor,
        superpixel_features,
        to_gray_levels,
    )

    n = int(sp.max()) + 1
    out: dict[str, tuple[float, float]] = {}
    image_t, out["to tensor"] = timed(rgb_to_tensor, rgb)
    _, out["kornia rgb_to_hsv"] = timed(kornia.color.rgb_to_hsv, image_t)
    _, out["HSV histograms, kornia (incl. rgb_to_hsv)"] = timed(hsv_histograms, image_t, sp, n)
    _, out["HSV histograms, opencv HSV"] = timed(hsv_histograms, image_t, sp, n, backend="opencv")
    gray, out["grey levels"] = timed(to_gray_levels, image_t)
    _, out["LBP codes bilinear (skimage-exact)"] = timed(lbp_codes, gray, "riu2", "bilinear")
    _, out["LBP codes nearest (3x3)"] = timed(lbp_codes, gray, "riu2", "nearest")
    _, out["LBP histograms bilinear (incl. codes)"] = timed(lbp_histograms, gray, sp, n, "riu2", "bilinear")
    _, out["superpixel_features, LBP bilinear"] = timed(superpixel_features, rgb, sp, FeatureConfig())
    _, out["superpixel_features, LBP nearest"] = timed(
        superpixel_features, rgb, sp, FeatureConfig(lbp_interpolation="nearest")
    )
    _, out["superpixel_features, FeatureConfig.realtime() (opencv HSV + grey, LBP nearest)"] = timed(
        superpixel_features, rgb, sp, FeatureConfig.realtime()
    )

    from perception.superpixels import realtime_kwargs, segment

    def realtime_pipeline() -> None:
        superpixel_features(rgb, segment(rgb, size=30, **realtime_kwargs()), FeatureConfig.realtime())

    def default_pipeline() -> None:
        superpixel_features(rgb, segment(rgb, size=30), FeatureConfig())

    _, out["pipeline: segment(**realtime_kwargs()) + realtime features"] = timed(realtime_pipeline)
    _, out["pipeline: segment() defaults + FeatureConfig() defaults"] = timed(default_pipeline)
    return out


FEATURE_VARIANTS: dict[str, dict] = {
    "default: HxS 8x4 + V 8, LBP riu2": dict(hsv_bins=(8, 4, 8), hsv_layout="hs+v", lbp_mapping="riu2"),
    "default, HSV block only": dict(hsv_bins=(8, 4, 8), hsv_layout="hs+v", lbp_mapping="riu2", columns=slice(0, 40)),
    "default, LBP block only": dict(hsv_bins=(8, 4, 8), hsv_layout="hs+v", lbp_mapping="riu2", columns=slice(40, 50)),
    "marginal H16 + S8 + V8, LBP riu2": dict(hsv_bins=(16, 8, 8), hsv_layout="h+s+v", lbp_mapping="riu2"),
    "joint HSV 8x4x4, LBP riu2": dict(hsv_bins=(8, 4, 4), hsv_layout="hsv", lbp_mapping="riu2"),
    "HxS 8x4 + V 8, LBP uniform (u2)": dict(hsv_bins=(8, 4, 8), hsv_layout="hs+v", lbp_mapping="uniform"),
    "HxS 8x4 + V 8, LBP riu2 nearest": dict(hsv_bins=(8, 4, 8), hsv_layout="hs+v", lbp_interpolation="nearest"),
    "HxS 8x4 + V 8, LBP riu2, opencv HSV + grey": dict(hsv_bins=(8, 4, 8), hsv_layout="hs+v", color_backend="opencv"),
}


def feature_study(root, frames: list[int], size: int, k: int = 15) -> list[dict]:
    """How informative each feature variant is: leave-one-block-out kNN on the Bhattacharyya
    geometry (Euclidean distance between sqrt-histograms is monotone in the summed Bhattacharyya
    coefficient, so these are the Bhattacharyya nearest neighbours), scored by traversability ROC
    AUC and 6-terrain balanced accuracy. Harder than the robot's task (other environments only),
    so it ranks variants rather than predicting the self-supervised AUC."""
    from sklearn.metrics import balanced_accuracy_score, roc_auc_score
    from sklearn.neighbors import KNeighborsClassifier

    from datasets import ycor
    from inbc import p_traversable
    from perception.features import FeatureConfig, superpixel_features
    from perception.superpixels import segment

    block_of = {i: name for name, ids in ycor.blocks(root).items() for i in ids}
    data: dict[str, list] = {name: [] for name in FEATURE_VARIANTS}
    gts: list[np.ndarray] = []
    group_list: list[str] = []
    for frame_id in frames:
        rgb, classes = ycor.load_frame(root, frame_id, size=(640, 480))
        sp = segment(rgb, size=size, iterations=5, scale=0.5)
        n = int(sp.max()) + 1
        gts.append(ycor.superpixel_ground_truth(classes, sp, n))
        group_list += [block_of[frame_id]] * n
        for name, kwargs in FEATURE_VARIANTS.items():
            kwargs = dict(kwargs)
            columns = kwargs.pop("columns", slice(None))
            data[name].append(superpixel_features(rgb, sp, FeatureConfig(**kwargs)).hist[:, columns])
    gt = np.concatenate(gts)
    groups = np.array(group_list)
    trav = ycor.traversability_of(gt)
    terrain = np.array([g in ycor.TERRAIN_KINDS for g in gt])
    def evaluate(name: str, dim: int, features_for) -> dict:
        """``features_for(train_mask) -> X`` (all superpixels), so a projection sees only the
        training blocks."""
        scores, truth, pred_terrain, true_terrain = [], [], [], []
        for block in np.unique(groups):
            test, train = groups == block, groups != block
            m_tr, m_te = train & (trav >= 0), test & (trav >= 0)
            if m_te.sum() == 0 or len(np.unique(trav[m_te])) < 2:
                continue
            X = features_for(train)
            knn = KNeighborsClassifier(k).fit(X[m_tr], trav[m_tr])
            scores.append(p_traversable(knn, X[m_te]))
            truth.append(trav[m_te])
            t_tr, t_te = train & terrain, test & terrain
            knn_t = KNeighborsClassifier(k).fit(X[t_tr], gt[t_tr])
            pred_terrain.append(knn_t.predict(X[t_te]))
            true_terrain.append(gt[t_te])
        return {
            "features": name,
            "dim": dim,
            "traversability_auc": float(roc_auc_score(np.concatenate(truth), np.concatenate(scores))),
            "terrain_balanced_accuracy": float(
                balanced_accuracy_score(np.concatenate(true_terrain), np.concatenate(pred_terrain))
            ),
        }

    out = []
    for name, hists in data.items():
        X = np.sqrt(np.concatenate(hists).astype(np.float64))
        out.append(evaluate(name, int(X.shape[1]), lambda train, X=X: X))
    # What the projection INBC clusters costs: the same kNN on FeatureProjector(k) outputs, the
    # projector fitted on the training blocks only (Hellinger PCA, so Euclidean kNN stays close to
    # the Bhattacharyya geometry).
    from perception.projection import FeatureProjector

    H = np.concatenate(data[next(iter(FEATURE_VARIANTS))])
    for n_components in (4, 8, 16):
        def projected(train, n_components=n_components):
            return FeatureProjector(n_components).fit(H[train]).transform(H).astype(np.float64)

        out.append(evaluate(f"default, FeatureProjector({n_components})", n_components, projected))
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=40, help="number of YCOR frames (spread over the 8 blocks)")
    parser.add_argument("--quick", action="store_true", help="8 frames")
    parser.add_argument("--size", type=int, default=30, help="superpixel size s in full-resolution pixels")
    parser.add_argument("--ruler", type=float, default=10.0)
    parser.add_argument("--no-feature-study", action="store_true", help="skip the kNN feature comparison")
    args = parser.parse_args(argv)
    single_thread()

    from datasets import ycor
    from perception.superpixels import fast_slic_available, segment

    root = SHARED_DATA / "ycor" / "train"
    frames = pick_frames(root, 8 if args.quick else args.frames)
    cfgs = configs(fast_slic_available())
    ms: dict[tuple[str, str], list[float]] = defaultdict(list)
    cpu: dict[tuple[str, str], list[float]] = defaultdict(list)
    count: dict[tuple[str, str], list[int]] = defaultdict(list)
    asa: dict[tuple[str, str], list[float]] = defaultdict(list)
    recall: dict[tuple[str, str], list[float]] = defaultdict(list)
    stages: dict[str, dict[str, list[float]]] = {r: defaultdict(list) for r in RESOLUTIONS}
    stages_cpu: dict[str, dict[str, list[float]]] = {r: defaultdict(list) for r in RESOLUTIONS}

    for frame_id in frames:
        for res_name, size in RESOLUTIONS.items():
            rgb, classes = ycor.load_frame(root, frame_id, size=size)
            default_sp = None
            for cfg in cfgs:
                sp, dt = timed(
                    segment, rgb, size=args.size, ruler=args.ruler, iterations=cfg.iterations,
                    backend=cfg.backend, scale=cfg.scale,
                )
                key = (res_name, cfg.name)
                n = int(sp.max()) + 1
                ms[key].append(dt[0])
                cpu[key].append(dt[1])
                count[key].append(n)
                asa[key].append(ycor.achievable_accuracy(classes, sp, n))
                recall[key].append(boundary_recall(classes, sp))
                if cfg == Config("slic", 10, 1.0):
                    default_sp = sp
            assert default_sp is not None  # configs() always holds Config("slic", 10, 1.0)
            for stage, dt in feature_stages(rgb, default_sp).items():
                stages[res_name][stage].append(dt[0])
                stages_cpu[res_name][stage].append(dt[1])

    rows, records = [], []
    for res_name in RESOLUTIONS:
        for cfg in cfgs:
            key = (res_name, cfg.name)
            rec: dict[str, Any] = {
                "resolution": res_name,
                "backend": cfg.backend,
                "iterations": cfg.iterations,
                "scale": cfg.scale,
                "median_ms": statistics.median(ms[key]),
                "median_cpu_ms": statistics.median(cpu[key]),
                "mean_superpixels": float(np.mean(count[key])),
                "asa": float(np.mean(asa[key])),
                "boundary_recall_2px": float(np.nanmean(recall[key])),
            }
            records.append(rec)
            rows.append([res_name, cfg.name, rec["median_cpu_ms"], rec["median_ms"], round(rec["mean_superpixels"]),
                         rec["asa"], rec["boundary_recall_2px"]])
    print(f"## Superpixels, s = {args.size}, ruler = {args.ruler:g}, {len(frames)} YCOR frames, 1 torch thread\n")
    headers = ["resolution", "backend", "CPU ms", "wall ms", "superpixels", "ASA", "boundary recall (2 px)"]
    print(markdown_table(headers, rows))

    stage_rows, stage_records = [], {}
    for res_name in RESOLUTIONS:
        stage_records[res_name] = {
            k: {"median_ms": statistics.median(v), "median_cpu_ms": statistics.median(stages_cpu[res_name][k])}
            for k, v in stages[res_name].items()
        }
        for stage, value in stage_records[res_name].items():
            stage_rows.append([res_name, stage, value["median_cpu_ms"], value["median_ms"]])
    print("\n## Feature stages on SLIC (it=10, scale=1) superpixels, and whole segment + features, median per frame\n")
    print(markdown_table(["resolution", "stage", "CPU ms", "wall ms"], stage_rows))

    study = []
    if not args.no_feature_study:
        study = feature_study(root, pick_frames(root, 16 if args.quick else 32), args.size)
        print("\n## Feature variants: leave-one-block-out Bhattacharyya kNN (k=15), 640x480, SLIC it=5 scale=0.5\n")
        print(markdown_table(
            ["features", "D", "traversability AUC", "terrain balanced accuracy"],
            [[r["features"], r["dim"], r["traversability_auc"], r["terrain_balanced_accuracy"]] for r in study],
        ))

    path = write_json(
        "superpixels",
        {
            "frames": frames,
            "size": args.size,
            "ruler": args.ruler,
            "superpixels": records,
            "feature_stages_ms": stage_records,
            "feature_study": study,
            "note": "median over frames; CPU ms = process time of the 1-thread process (what an idle core "
            "would take), wall ms = elapsed on the shared 2-vCPU machine; configurations interleaved per frame; "
            "1 torch thread; "
            "ASA and boundary recall against YCOR labels (CC BY 4.0, Maturana et al. FSR 2018)",
        },
    )
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
