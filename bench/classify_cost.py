"""Cost of the per-frame classification pieces, side by side, one thread.

    python -m bench.classify_cost [--repeats 30] [--json classify_cost]

- Bhattacharyya distances of the superpixels of a frame against a learner's references
  (``inbc.bhattacharyya_distance``): numpy input (float64 throughout) against tensor input (float64
  preparation, float32 matrix passes: what ``BhattacharyyaKNN`` queries use), 300 queries against
  500 and 1,500 references in the onboard block layout (40 colour, 10 texture, 2 row bins), plus the
  largest difference between the two away from identical rows.
- The superpixel graph of a real 640x480 YCOR frame segmented with the real-time presets
  (``perception.smoothing.superpixel_adjacency``) and 3 smoothing steps (``smooth_probabilities``).

Median wall milliseconds over ``--repeats``; prints a markdown table, writes
``bench/results/<json>.json``.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from bench._common import SHARED_DATA, markdown_table, single_thread, write_json

BLOCKS = [40, 10, 2]


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def _histograms(rng: np.random.Generator, n: int) -> np.ndarray:
    parts = []
    for size in BLOCKS:
        h = rng.random((n, size)) ** 2
        parts.append(h / h.sum(1, keepdims=True))
    return np.concatenate(parts, 1).astype(np.float32)


def run(repeats: int) -> list[dict]:
    import torch

    from datasets import ycor
    from inbc.classifier import bhattacharyya_distance
    from perception import superpixels
    from perception.smoothing import smooth_probabilities, superpixel_adjacency

    rng = np.random.default_rng(0)
    rows = []
    queries = _histograms(rng, 300)
    for n_refs in (500, 1500):
        refs = _histograms(rng, n_refs)
        q64, r64 = queries.astype(np.float64), refs.astype(np.float64)
        q32, r32 = torch.from_numpy(queries), torch.from_numpy(refs)
        d64 = bhattacharyya_distance(q64, r64, BLOCKS)
        d32 = np.asarray(bhattacharyya_distance(q32, r32, BLOCKS))  # a tensor for tensor input
        far = d64 > 1e-3
        rows.append({"piece": f"distances 300 x {n_refs}, float64 (numpy input)",
                     "ms": _median_ms(lambda q=q64, r=r64: bhattacharyya_distance(q, r, BLOCKS), repeats)})
        rows.append({"piece": f"distances 300 x {n_refs}, float32 passes (tensor input)",
                     "ms": _median_ms(lambda q=q32, r=r32: bhattacharyya_distance(q, r, BLOCKS), repeats),
                     "max_abs_diff": float(np.abs(d32 - d64)[far].max())})
    rgb, _ = ycor.load_frame(SHARED_DATA / "ycor" / "train", 0, size=(640, 480))
    labels = superpixels.segment(rgb, size=30, **superpixels.realtime_kwargs())
    n = int(labels.max()) + 1
    adjacency = superpixel_adjacency(labels, n)
    p = rng.random(n)
    rows.append({"piece": f"superpixel adjacency, 640x480, {n} superpixels",
                 "ms": _median_ms(lambda: superpixel_adjacency(labels, n), repeats)})
    rows.append({"piece": "smoothing, 3 steps, one learner",
                 "ms": _median_ms(lambda: smooth_probabilities(p, adjacency, 0.5), repeats)})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--json", default="classify_cost")
    args = ap.parse_args(argv)
    single_thread()
    rows = run(args.repeats)
    print(
        markdown_table(
            ["piece", "median ms", "max |float32 - float64| (d > 1e-3)"],
            [[r["piece"], r["ms"], f"{r['max_abs_diff']:.1e}" if "max_abs_diff" in r else ""] for r in rows],
        )
    )
    print(f"\nwrote {write_json(args.json, {'rows': rows})}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
