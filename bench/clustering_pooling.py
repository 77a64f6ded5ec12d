"""The fleet model's cost: time and file size of merging 10 and 100 INBC models.

    python -m bench.clustering_pooling [--models 10 100] [--points 400] [--dim 8]

Data: ``--models`` drives, drive i = ``--points`` points in ``--dim`` dimensions from 6 terrain
Gaussians (means from ``default_rng(0)``, N(0, 4^2 I); unit covariance) of which each drive sees
3, drawn with ``default_rng(i + 1)``: the onboard learner's size (8 projected dimensions, a few
hundred held samples per memory window). Each drive's model is ``INBC(random_state=i).fit``. Per merge
size M, ``inbc.pooling.merge_models`` of the first M models (wall and process CPU time, one torch
and BLAS thread), the clusters in and out, and the size of the merged model saved with
``inbc.model_file.save``. Prints a table and writes ``bench/results/clustering_pooling.json``.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from bench._common import markdown_table, single_thread, write_json

TERRAINS = 6


def drive(i: int, n: int, d: int) -> np.ndarray:
    centers = np.random.default_rng(0).normal(scale=4.0, size=(TERRAINS, d))
    rng = np.random.default_rng(i + 1)
    seen = rng.choice(TERRAINS, 3, replace=False)
    return centers[rng.choice(seen, n)] + rng.normal(size=(n, d))


def run(sizes: Sequence[int], n: int, d: int) -> list[dict]:
    from inbc import INBC
    from inbc.pooling import merge_models

    models = [INBC(random_state=i).fit(drive(i, n, d)) for i in range(max(sizes))]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for m in sizes:
            wall, cpu = time.perf_counter(), time.process_time()
            pooled = merge_models(models[:m])
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            path = pooled.model.save(Path(tmp) / f"fleet{m}.safetensors")
            rows.append({"models": m, "points": int(sum(len(x.point_ids_) for x in models[:m])),
                         "clusters_in": int(sum(x.n_clusters_ for x in models[:m])),
                         "clusters_out": pooled.model.n_clusters_, "wall_s": wall, "cpu_s": cpu,
                         "file_bytes": path.stat().st_size})
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.clustering_pooling", description=__doc__.split("\n\n")[0])
    p.add_argument("--models", type=int, nargs="+", default=[10, 100])
    p.add_argument("--points", type=int, default=400)
    p.add_argument("--dim", type=int, default=8)
    args = p.parse_args(argv)
    single_thread()
    rows = run(args.models, args.points, args.dim)
    print(f"# Merging INBC models ({args.points} points x d = {args.dim} each; 1 thread)\n")
    print(markdown_table(["models", "points", "clusters in", "clusters out", "wall s", "CPU s", "file MB"],
                         [[r["models"], r["points"], r["clusters_in"], r["clusters_out"], f"{r['wall_s']:.2f}",
                           f"{r['cpu_s']:.2f}", f"{r['file_bytes'] / 1e6:.2f}"] for r in rows]))
    path = write_json("clustering_pooling", {"points_per_model": args.points, "dim": args.dim, "rows": rows})
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
