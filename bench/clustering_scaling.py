"""The paper's Fig. 5: time per update as the number of points seen grows (d = 32).

    python -m bench.clustering_scaling [--n 50000] [--chunk 500] [--budget 150] [--no-variants]

Data (:func:`mixture`): 50,000 points in 32 dimensions from 8 Gaussian components of equal weight,
means drawn from N(0, 3^2 I), covariances ``A A^T / d + 0.25 I`` with A standard normal (d x d),
all from ``numpy.random.default_rng(0)``, rows shuffled.

INBC (the default and each ``prior`` x ``realloc`` variant the model accepts) takes the points in
order through ``partial_fit`` in chunks of ``--chunk``; the time of each chunk divided by its size is
the time per point at N = points seen after it. A variant stops when it has spent ``--budget``
seconds (the paper's full reallocation is O(N) per point, so it ends early; the table says where).
Then 200 single-point ``partial_fit`` calls with fresh points of the same mixture give the
per-sample latency (median) an onboard loop sees at N = 50,000. The batch peers have no update:
a new point means re-running them on all N points, so their
time per update is one fit on N points, measured at a few N (KMeans given the true k with one
k-means++ initialisation; BGMM with the settings of :mod:`bench.peers`).

Reported: points/s at d = 32 (all points over all chunk time) and the ratio of the time per point at
N = 50,000 (median of the last 3 chunks) to that at N = 1,000 (median of the chunks ending at
1,000-2,000). Prints a table, writes ``bench/results/clustering_scaling.json`` and ``.png``.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from sklearn.metrics import adjusted_rand_score

from bench._common import RESULTS, markdown_table, single_thread, write_json
from bench.clustering import VARIANTS, inbc_defaults, inbc_factory
from bench.peers import BGMM_MAX_COMPONENTS, BGMM_MAX_ITER

D = 32
K_TRUE = 8
PEER_SIZES = (1_000, 2_000, 5_000, 10_000, 20_000, 50_000)
TARGET_POINTS_PER_S = 10_000
TARGET_GROWTH = 1.5
SINGLE_CALLS = 200


def mixture(n: int = 50_000, d: int = D, k: int = K_TRUE, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(X (n, d), y (n,))``: k Gaussians, means ~ N(0, 9 I), covariances A A^T / d + 0.25 I, shuffled."""
    rng = np.random.default_rng(seed)
    means = rng.normal(0.0, 3.0, size=(k, d))
    y = rng.integers(0, k, size=n)
    X = np.empty((n, d))
    for j in range(k):
        A = rng.normal(size=(d, d))
        cov = A @ A.T / d + 0.25 * np.eye(d)
        idx = np.flatnonzero(y == j)
        X[idx] = rng.multivariate_normal(means[j], cov, size=idx.size)
    return X, y.astype(np.int64)


def window_median(curve: list[dict], lo: int, hi: int) -> float | None:
    vals = [c["seconds_per_point"] for c in curve if lo <= c["n_seen"] <= hi]
    return statistics.median(vals) if vals else None


def run_inbc(
    name: str, kwargs: dict, X: np.ndarray, y: np.ndarray, extra: np.ndarray, chunk: int, budget: float
) -> dict:
    """Stream ``X`` in chunks (per-point time curve), then ``extra`` one point per call (latency)."""
    from inbc import INBC

    model = INBC(random_state=0, **kwargs)
    curve: list[dict] = []
    ids_to_row: dict[int, int] = {}
    spent = cpu_spent = 0.0
    n = X.shape[0]
    for start in range(0, n, chunk):
        batch = X[start : start + chunk]
        c0, t0 = time.process_time(), time.perf_counter()
        model.partial_fit(batch)
        dt = time.perf_counter() - t0
        spent += dt
        cpu_spent += time.process_time() - c0
        ids_to_row.update(zip(np.asarray(model.last_ids_).tolist(), range(start, start + len(batch))))
        curve.append(
            {"n_seen": start + len(batch), "seconds_per_point": dt / len(batch), "n_clusters": int(model.n_clusters_)}
        )
        if spent > budget and start + len(batch) < n:
            print(
                f"[{name}] stopped at N={start + len(batch)} after {spent:.1f} s (budget {budget:g} s)", file=sys.stderr
            )
            break
    n_seen = curve[-1]["n_seen"]
    # per-sample latency, as an onboard loop calls it: one point per call
    singles = []
    for x in extra:
        t0 = time.perf_counter()
        model.partial_fit(x)
        singles.append(time.perf_counter() - t0)
    rows = np.array([ids_to_row.get(int(i), -1) for i in np.asarray(model.point_ids_)])
    held = rows >= 0
    ari = float(adjusted_rand_score(y[rows[held]], np.asarray(model.labels_)[held]))
    at_1k = window_median(curve, 1_000, 2_000)
    at_end = window_median(curve, n_seen - 2 * chunk, n_seen)
    return {
        "variant": name,
        "kwargs": kwargs,
        "n_seen": n_seen,
        "completed": n_seen == n,
        "chunk_seconds_total": spent,
        "points_per_s": n_seen / spent,
        "points_per_cpu_s": n_seen / cpu_spent if cpu_spent > 0 else None,
        "seconds_per_point_at_1k": at_1k,
        "seconds_per_point_at_end": at_end,
        "growth_end_vs_1k": (at_end / at_1k) if at_1k and at_end else None,
        "single_point_latency_median_s": statistics.median(singles),
        "n_clusters": int(model.n_clusters_),
        "ari_vs_truth": ari,
        "curve": curve,
    }


def time_batch_peer(name: str, X: np.ndarray, sizes: Sequence[int], budget: float) -> list[dict]:
    from sklearn.cluster import KMeans
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import BayesianGaussianMixture

    out = []
    for n in sizes:
        if n > X.shape[0]:
            break
        if name == "KMeans":
            model = KMeans(n_clusters=K_TRUE, n_init=1, random_state=0)
        else:
            model = BayesianGaussianMixture(
                n_components=BGMM_MAX_COMPONENTS,
                weight_concentration_prior_type="dirichlet_process",
                weight_concentration_prior=1.0,
                max_iter=BGMM_MAX_ITER,
                random_state=0,
            )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            t0 = time.perf_counter()
            model.fit(X[:n])
            dt = time.perf_counter() - t0
        out.append({"n_seen": n, "seconds_per_update": dt})
        print(f"[{name}] refit on N={n}: {dt:.2f} s", file=sys.stderr)
        if dt > budget:
            break
    return out


def plot(inbc_runs: list[dict], peers: dict[str, list[dict]], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4.5))
    for run in inbc_runs:
        xs = [c["n_seen"] for c in run["curve"]]
        ys = [c["seconds_per_point"] for c in run["curve"]]
        ax.plot(xs, ys, lw=1, label=f"INBC {run['variant']} (per point, chunks)")
    for name, pts in peers.items():
        ax.plot(
            [p["n_seen"] for p in pts], [p["seconds_per_update"] for p in pts], "o--", label=f"{name} re-run on all N"
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("points seen N")
    ax.set_ylabel("seconds per update")
    ax.set_title(f"Time per update, d = {D} (1 thread for torch and BLAS, shared 2-vCPU machine)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m bench.clustering_scaling", description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=50_000, help="points in the stream (default 50,000)")
    p.add_argument("--chunk", type=int, default=500, help="points per partial_fit call (default 500)")
    p.add_argument("--budget", type=float, default=150.0, help="seconds of chunk time per INBC variant before it stops")
    p.add_argument("--peer-budget", type=float, default=60.0, help="a batch peer stops growing N after a fit this long")
    p.add_argument("--no-variants", action="store_true", help="only INBC's defaults")
    p.add_argument(
        "--peer-sizes", type=int, nargs="+", default=list(PEER_SIZES), help="N at which the batch peers re-run"
    )
    p.add_argument("--json", default="clustering_scaling", help="results name (default clustering_scaling)")
    args = p.parse_args(argv)
    if args.n < 2 * args.chunk or args.chunk < 1:
        p.error("need --chunk >= 1 and --n >= 2 * --chunk")
    return args


def main(argv: Sequence[str] | None = None) -> dict:
    args = parse_args(argv)
    single_thread()
    return _run(args)


def _run(args: argparse.Namespace) -> dict:
    X_all, y = mixture(args.n + SINGLE_CALLS)
    X, extra = X_all[: args.n], X_all[args.n :]  # fresh points of the same mixture for the 1-point calls
    variants: dict[str, dict] = {"default": {}}  # INBC() as constructed by users
    if not args.no_variants:
        variants.update(VARIANTS)
    inbc_runs, unavailable = [], {}
    defaults = inbc_defaults() or {}
    for name, kw in variants.items():
        if name != "default" and kw and all(defaults.get(k) == v for k, v in kw.items()):
            print(f"[INBC {name}] = the defaults, measured as 'default'", file=sys.stderr)
            continue
        fn, why = inbc_factory(**kw)
        if fn is None:
            unavailable[name] = why
            print(f"[INBC {name}] {why}", file=sys.stderr)
            continue
        try:
            inbc_runs.append(run_inbc(name, kw, X, y, extra, args.chunk, args.budget))
        except Exception as exc:
            unavailable[name] = f"{type(exc).__name__}: {exc}"
            print(f"[INBC {name}] failed: {unavailable[name]}", file=sys.stderr)
    peers = {name: time_batch_peer(name, X, args.peer_sizes, args.peer_budget) for name in ("KMeans", "BGMM")}

    def f(v, scale=1.0, digits=1):
        return "-" if v is None else f"{v * scale:.{digits}f}"

    rows = [
        [
            f"INBC {r['variant']}",
            r["n_seen"] if r["completed"] else f"{r['n_seen']} (budget)",
            f(r["points_per_s"], digits=0),
            f(r["points_per_cpu_s"], digits=0),
            f(r["seconds_per_point_at_1k"], 1e6),
            f(r["seconds_per_point_at_end"], 1e6),
            f(r["growth_end_vs_1k"], digits=2),
            f(r["single_point_latency_median_s"], 1e6),
            r["n_clusters"],
            f"{r['ari_vs_truth']:.3f}",
        ]
        for r in inbc_runs
    ]
    table = markdown_table(
        [
            "method",
            "N reached",
            "points/s (wall)",
            "points/CPU-s",
            "us/point at N=1k",
            "us/point at end",
            "end / 1k",
            "1-point call us",
            "clusters",
            "ARI",
        ],
        rows,
    )
    sizes = sorted({p["n_seen"] for pts in peers.values() for p in pts})
    peer_rows = [
        [name] + [next((f"{p['seconds_per_update']:.3f}" for p in pts if p["n_seen"] == n), "-") for n in sizes]
        for name, pts in peers.items()
    ]
    peer_table = markdown_table(["batch peer (s per update = refit on N)"] + [f"N={n}" for n in sizes], peer_rows)

    default = next((r for r in inbc_runs if r["variant"] == "default"), None)
    targets: list[dict[str, Any]] = [
        {
            "target": f">= {TARGET_POINTS_PER_S:,} points/s at d={D}",
            "measured": "-"
            if default is None
            else f"{default['points_per_s']:.0f} points/s wall ({default['points_per_cpu_s']:.0f} per CPU-s)",
            "pass": None if default is None else default["points_per_s"] >= TARGET_POINTS_PER_S,
        },
        {
            "target": f"time per point at N={args.n:,} within {TARGET_GROWTH}x of N=1,000",
            "measured": "-"
            if default is None or default["growth_end_vs_1k"] is None
            else f"{default['growth_end_vs_1k']:.2f}x",
            "pass": None
            if default is None or default["growth_end_vs_1k"] is None or not default["completed"]
            else default["growth_end_vs_1k"] <= TARGET_GROWTH,
        },
    ]
    mark = {True: "PASS", False: "FAIL", None: "not measured"}
    target_table = markdown_table(
        ["target", "measured", "result"], [[t["target"], t["measured"], mark[t["pass"]]] for t in targets]
    )
    RESULTS.mkdir(parents=True, exist_ok=True)
    png = RESULTS / f"{args.json}.png"
    plot(inbc_runs, peers, png)
    print(
        f"# Time per update, d={D}, {args.n} points from {K_TRUE} Gaussians, chunks of {args.chunk} "
        f"(1 thread for torch and BLAS)\n\n"
        f"{table}\n\n{peer_table}\n\nTargets (default INBC; checked, not asserted)\n\n{target_table}"
    )
    if unavailable:
        print("\nNot run:\n" + "\n".join(f"- INBC {k}: {v}" for k, v in unavailable.items()))
    payload = {
        "d": D,
        "n": args.n,
        "k_true": K_TRUE,
        "chunk": args.chunk,
        "budget_s": args.budget,
        "peer_budget_s": args.peer_budget,
        "data": "8 Gaussians, means ~ N(0, 9 I), cov A A^T/d + 0.25 I, rng seed 0",
        "inbc": inbc_runs,
        "batch_peers": peers,
        "unavailable": unavailable,
        "targets": targets,
        "plot": png.name,
    }
    path = write_json(args.json, payload)
    print(f"\nwrote {path.relative_to(RESULTS.parents[1])} and {png.relative_to(RESULTS.parents[1])}")
    return payload


if __name__ == "__main__":
    main()
