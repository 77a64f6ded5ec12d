"""The runtime worker's stages on real frames, the onboard defaults beside their peers, interleaved.

    python -m bench.worker_stages [--frames 50] [--rounds 3]

What the runtime's worker (``onboard.run.presegment.presegment``) computes for each kept frame,
on YCOR frames resized to 640x480, one torch thread, each stage timed on the thread's own CPU
clock (``time.thread_time``), every variant of a stage run on the same frame one after the other,
in an order that alternates between frames, so that the machine's drifts (this 2-vCPU machine's
speed varies by a third from one minute to the next) fall on both alike:

- superpixels (``perception.superpixels.segment``, s = 30 at half resolution): fast-slic with its
  10 iterations (the onboard default, ``perception.superpixel_backend``) against SEEDS with 4;
- features (``perception.features.superpixel_features``, ``FeatureConfig.realtime()``) on the
  fast-slic superpixels;
- the look-alike graph of the frame's superpixels (``perception.feature_spreading.look_alike_graph``,
  k = 10, its brute-force neighbours) against the same graph from scikit-learn's
  ``NearestNeighbors(algorithm="brute")``, then the spreading's factor (``spreading_solver``);
- the adjacency (``perception.smoothing.superpixel_adjacency``).

Prints the medians over frames and rounds and writes ``bench/results/worker_stages.json``.
"""
from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from bench._common import markdown_table, single_thread, write_json


def sklearn_graph(embedding: np.ndarray, k: int) -> Any:
    """The look-alike graph with scikit-learn's neighbours (the peer of ``look_alike_graph``'s own)."""
    import scipy.sparse as sp
    from sklearn.neighbors import NearestNeighbors

    n = embedding.shape[0]
    dist, idx = NearestNeighbors(n_neighbors=k + 1, algorithm="brute").fit(embedding).kneighbors(embedding)
    dist, idx = dist[:, 1:], idx[:, 1:]
    scale = float(np.median(dist))
    dense = np.zeros((n, n))
    dense[np.repeat(np.arange(n), k), idx.ravel()] = np.exp(-((dist / scale) ** 2)).ravel()
    return sp.csr_matrix(np.maximum(dense, dense.T))


def _timed(fn: Callable[..., Any], *args: Any) -> tuple[Any, float]:
    start = time.thread_time()
    out = fn(*args)
    return out, (time.thread_time() - start) * 1e3


def run(n_frames: int, rounds: int) -> dict:
    from bench.ycor_clustering import YCOR_ROOT, frame_ids
    from datasets.ycor import load_frame
    from inbc.pu_classifier import hellinger_embedding
    from perception.feature_spreading import look_alike_graph, spreading_solver
    from perception.features import FeatureConfig, superpixel_features
    from perception.smoothing import superpixel_adjacency
    from perception.superpixels import USUAL_ITERATIONS, segment

    config = FeatureConfig.realtime()
    images = [load_frame(YCOR_ROOT, fid, size=(640, 480))[0] for fid in frame_ids()[:n_frames]]
    ms: dict[str, list[float]] = {}
    for r in range(rounds):
        for i, image in enumerate(images):
            flip = (i + r) % 2 == 1
            order = ("seeds", "fast-slic") if flip else ("fast-slic", "seeds")
            labels = {}
            for backend in order:
                iterations = USUAL_ITERATIONS[backend]
                labels[backend], t = _timed(segment, image, 30, 10.0, iterations, backend, 0.5)
                ms.setdefault(f"superpixels, {backend}", []).append(t)
            feats, t = _timed(superpixel_features, image, labels["fast-slic"], config)
            ms.setdefault("features", []).append(t)
            z = hellinger_embedding(feats.hist, config.block_slices())
            graphs = {}
            for name in (("scikit-learn", "own") if flip else ("own", "scikit-learn")):
                graphs[name], t = _timed(look_alike_graph if name == "own" else sklearn_graph, z, 10)
                ms.setdefault(f"look-alike graph, {name} neighbours", []).append(t)
            _, t = _timed(spreading_solver, graphs["own"], 0.99)
            ms.setdefault("spreading factor", []).append(t)
            _, t = _timed(superpixel_adjacency, labels["fast-slic"], feats.n)
            ms.setdefault("adjacency", []).append(t)
    med = {k: float(np.median(v)) for k, v in ms.items()}
    rest = med["features"] + med["spreading factor"] + med["adjacency"]
    med["worker, defaults (fast-slic, own neighbours)"] = med["superpixels, fast-slic"] + rest + med[
        "look-alike graph, own neighbours"]
    med["worker, peers (SEEDS, scikit-learn neighbours)"] = med["superpixels, seeds"] + rest + med[
        "look-alike graph, scikit-learn neighbours"]
    return {"frames": len(images), "rounds": rounds, "median_cpu_ms": med,
            "p90_cpu_ms": {k: float(np.percentile(v, 90)) for k, v in ms.items()}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    single_thread()
    results = run(args.frames, args.rounds)
    print(f"## The worker's stages, 640x480, {results['frames']} YCOR frames x {results['rounds']} rounds, "
          "thread CPU ms\n")
    print(markdown_table(["stage", "median ms", "p90 ms"],
                         [[k, f"{v:.2f}", f"{results['p90_cpu_ms'][k]:.2f}" if k in results["p90_cpu_ms"] else "-"]
                          for k, v in results["median_cpu_ms"].items()]))
    write_json("worker_stages", results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
