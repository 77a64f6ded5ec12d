"""The paper's clustering benchmark: INBC against the methods people use instead.

    python -m bench.clustering [--quick] [--csv PATH ...] [--orders 20] [--variants] [--json NAME]

For every data set (see :mod:`bench.datasets`) INBC is fitted on ``--orders`` random presentation
orders (order r: a permutation drawn with seed r, and ``INBC(random_state=r)``); the table gives the
adjusted Rand index (ARI, mean and population std over orders), the number of clusters found (mean)
and the median wall time of one ``fit_predict`` over all points. The peers of :mod:`bench.peers`
run in the same process on the same data: the streaming one (DBSTREAM) on every presentation order,
the batch ones on the first ``--peer-runs`` orders (seed r), the deterministic one (AP) once.

``--quick`` (the README's demo, well under a minute): seed1's S1-S3 and iris, INBC and DBSTREAM
over 3 orders, KMeans, GMM and BGMM once.

Prints markdown tables (ARI, clusters found, median seconds, targets) and writes
``bench/results/<--json>.json``.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np
from sklearn.metrics import adjusted_rand_score

from bench._common import RESULTS, markdown_table, single_thread, write_json
from bench.datasets import SYNTHETIC_SEEDS, Dataset, load_csv, real_sets, synthetic_sets
from bench.peers import DBSTREAM_GRID, PEERS, Peer, dbstream, dbstream_threshold

QUICK_PEERS = ("KMeans", "GMM", "BGMM", "DBSTREAM")
VARIANTS: dict[str, dict] = {
    "online/local": {"prior": "online", "realloc": "local"},
    "online/full": {"prior": "online", "realloc": "full"},
    "frozen/local": {"prior": "frozen", "realloc": "local"},
    "frozen/full": {"prior": "frozen", "realloc": "full"},
    # the paper's component model and the defaults before covariance_type / consolidate existed
    "full-cov (paper)": {"covariance_type": "full", "consolidate": 0.0, "prior_scale": 3.0},
    "full-cov + consolidate": {"covariance_type": "full", "prior_scale": 3.0},
}
# The clustering targets (checked and reported, never asserted).
TARGET_MEAN_ARI_SYNTH = 0.80
TARGET_SECONDS_1000X10 = 0.3


@dataclass
class Score:
    """Results of one method on one data set over several runs."""

    method: str
    dataset: str
    aris: list[float] = field(default_factory=list)
    n_clusters: list[int] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)
    cpu_seconds: list[float] = field(default_factory=list)  # process CPU time: less inflated by a shared machine
    error: str | None = None
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.error is None and bool(self.aris)

    @property
    def ari_mean(self) -> float:
        return float(np.mean(self.aris)) if self.aris else float("nan")

    @property
    def ari_std(self) -> float:
        return float(np.std(self.aris)) if self.aris else float("nan")

    @property
    def k_mean(self) -> float:
        return float(np.mean(self.n_clusters)) if self.n_clusters else float("nan")

    @property
    def seconds_median(self) -> float:
        return float(statistics.median(self.seconds)) if self.seconds else float("nan")

    @property
    def cpu_seconds_median(self) -> float:
        return float(statistics.median(self.cpu_seconds)) if self.cpu_seconds else float("nan")

    def as_dict(self) -> dict:
        return {
            "method": self.method,
            "dataset": self.dataset,
            "runs": len(self.aris),
            "ari_mean": self.ari_mean,
            "ari_std": self.ari_std,
            "n_clusters_mean": self.k_mean,
            "seconds_median": self.seconds_median,
            "cpu_seconds_median": self.cpu_seconds_median,
            "aris": self.aris,
            "n_clusters": self.n_clusters,
            "seconds": self.seconds,
            "cpu_seconds": self.cpu_seconds,
            "error": self.error,
            **self.extra,
        }


def presentation_order(n: int, r: int) -> np.ndarray:
    """Order r of n points: the same permutation for every method."""
    return np.random.default_rng(r).permutation(n)


def run_method(
    name: str, ds: Dataset, fit_predict: Callable[[np.ndarray, int], np.ndarray], orders: Sequence[int]
) -> Score:
    """Fit ``fit_predict(X_in_order, r)`` on each order r; score the labels against the truth.

    An exception is recorded in the score (and printed to stderr) rather than ending the benchmark.
    """
    score = Score(name, ds.name)
    for r in orders:
        perm = presentation_order(ds.n, r)
        try:
            c0, t0 = time.process_time(), time.perf_counter()
            labels_in_order = np.asarray(fit_predict(ds.X[perm], r))
            elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
        except Exception as exc:
            score.error = f"{type(exc).__name__}: {exc}"
            print(f"[{name} on {ds.name}, order {r}] {score.error}", file=sys.stderr)
            traceback.print_exc(file=sys.stderr)
            break
        labels = np.empty(ds.n, dtype=np.int64)
        labels[perm] = labels_in_order
        score.aris.append(float(adjusted_rand_score(ds.y, labels)))
        score.n_clusters.append(int(np.unique(labels).size))
        score.seconds.append(elapsed)
        score.cpu_seconds.append(cpu)
    return score


def inbc_factory(**kwargs) -> tuple[Callable[[np.ndarray, int], np.ndarray] | None, str | None]:
    """``fit_predict`` for ``inbc.INBC(random_state=r, **kwargs)``, or (None, why) when it is not usable."""
    try:
        from inbc import INBC
    except Exception as exc:
        return None, f"inbc.INBC not importable ({type(exc).__name__}: {exc})"
    try:
        INBC(random_state=0, **kwargs)._validate_params()
    except (TypeError, ValueError) as exc:
        return None, f"INBC({', '.join(f'{k}={v!r}' for k, v in kwargs.items())}) not available: {exc}"

    def fit_predict(X: np.ndarray, r: int) -> np.ndarray:
        return INBC(random_state=r, **kwargs).fit_predict(X)

    return fit_predict, None


def inbc_defaults() -> dict | None:
    """INBC's constructor defaults (to tell which variant the plain ``INBC()`` is), or None."""
    import inspect

    try:
        from inbc import INBC
    except Exception:
        return None
    return {k: p.default for k, p in inspect.signature(INBC.__init__).parameters.items() if p.default is not p.empty}


def run_peer(peer: Peer, ds: Dataset, orders: Sequence[int], peer_runs: int) -> Score:
    if peer.deterministic:
        runs = orders[:1]
    elif peer.streaming:
        runs = orders
    else:
        runs = orders[:peer_runs]
    return run_method(peer.name, ds, lambda X, r: peer.fit_predict(X, ds.k, r), runs)


def _dbstream_at(X: np.ndarray, r: int, *, k: int, threshold: float) -> np.ndarray:
    return dbstream(X, k, r, threshold=threshold)


def run_dbstream_grid(ds: Dataset, orders: Sequence[int]) -> dict:
    """DBSTREAM at multiples of the rule's threshold; the best is chosen on the labels (an upper bound)."""
    r0 = dbstream_threshold(ds.X)
    grid = {}
    for mult in DBSTREAM_GRID:
        s = run_method("DBSTREAM", ds, partial(_dbstream_at, k=ds.k, threshold=r0 * mult), orders)
        grid[f"{mult:g}"] = {"threshold": r0 * mult, "ari_mean": s.ari_mean, "n_clusters_mean": s.k_mean}
    best = max(grid, key=lambda m: grid[m]["ari_mean"])
    return {"rule_threshold": r0, "grid": grid, "best_multiple": best, "best_ari_mean": grid[best]["ari_mean"]}


def fmt_ari(s: Score | None) -> str:
    if s is None:
        return "-"
    if not s.ok:
        return "error"
    return f"{s.ari_mean:.3f} ± {s.ari_std:.3f}" if len(s.aris) > 1 else f"{s.ari_mean:.3f}"


def fmt_time(s: Score | None) -> str:
    if s is None or not s.ok:
        return "-"
    return f"{s.seconds_median:.3f} / {s.cpu_seconds_median:.3f}"


def fmt_num(x: float, digits: int = 3) -> str:
    return "-" if x != x else f"{x:.{digits}f}"


def mean_row(label: str, names: Sequence[str], scores: dict[str, dict[str, Score]], methods: Sequence[str]) -> dict:
    """Mean over data sets ``names`` of each method's mean ARI, clusters found and median seconds."""
    row = {}
    for m in methods:
        ss = [scores[m][n] for n in names if n in scores.get(m, {}) and scores[m][n].ok]
        if len(ss) == len(names) and ss:
            row[m] = {
                "ari_mean": float(np.mean([s.ari_mean for s in ss])),
                "n_clusters_mean": float(np.mean([s.k_mean for s in ss])),
                "seconds_median": float(np.mean([s.seconds_median for s in ss])),
                "cpu_seconds_median": float(np.mean([s.cpu_seconds_median for s in ss])),
            }
    return {"label": label, "datasets": list(names), "methods": row}


def tables(
    datasets: Sequence[Dataset], scores: dict[str, dict[str, Score]], methods: Sequence[str], means: list[dict]
) -> str:
    head = ["data set", "n x d", "k"]
    ari_rows, k_rows, t_rows = [], [], []
    for ds in datasets:
        base = [ds.name, f"{ds.n}x{ds.d}", ds.k]
        ari_rows.append(base + [fmt_ari(scores[m].get(ds.name)) for m in methods])
        k_rows.append(base + [fmt_num(scores[m][ds.name].k_mean, 1) if ds.name in scores[m] else "-" for m in methods])
        t_rows.append(base + [fmt_time(scores[m].get(ds.name)) for m in methods])
    for mr in means:
        base = [f"**{mr['label']}**", "", ""]
        ari_rows.append(
            base + [f"**{mr['methods'][m]['ari_mean']:.3f}**" if m in mr["methods"] else "-" for m in methods]
        )
        k_rows.append(
            base + [fmt_num(mr["methods"][m]["n_clusters_mean"], 1) if m in mr["methods"] else "-" for m in methods]
        )
        t_rows.append(
            base
            + [
                f"{mr['methods'][m]['seconds_median']:.3f} / {mr['methods'][m]['cpu_seconds_median']:.3f}"
                if m in mr["methods"]
                else "-"
                for m in methods
            ]
        )
    return "\n\n".join(
        [
            "ARI (mean ± std over runs)\n\n" + markdown_table(head + list(methods), ari_rows),
            "Clusters found (mean over runs)\n\n" + markdown_table(head + list(methods), k_rows),
            "Time of one fit over all points, seconds, wall / process CPU (median over runs)\n\n"
            + markdown_table(head + list(methods), t_rows),
        ]
    )


def check_targets(
    datasets: Sequence[Dataset], scores: dict[str, dict[str, Score]], inbc: str, means: list[dict]
) -> list[dict]:
    """The clustering targets: each with the measured value and pass/fail (None: not measured)."""
    targets = []
    own = scores.get(inbc, {})
    synth = [d for d in datasets if d.family == "synthetic"]
    real = [d for d in datasets if d.family == "real"]

    def beats(ds: Dataset, peer: str) -> bool | None:
        a, b = own.get(ds.name), scores.get(peer, {}).get(ds.name)
        if a is None or b is None or not a.ok or not b.ok:
            return None
        return a.ari_mean > b.ari_mean

    synth_mean = next((m for m in means if m["label"] == "mean over S1-S3"), None)
    if synth:
        value = synth_mean["methods"].get(inbc, {}).get("ari_mean") if synth_mean else None
        targets.append(
            {
                "target": f"mean ARI over S1-S3 >= {TARGET_MEAN_ARI_SYNTH}",
                "measured": "-" if value is None else f"{value:.3f}",
                "pass": None if value is None else value >= TARGET_MEAN_ARI_SYNTH,
            }
        )
        wins = [beats(d, "BGMM") for d in synth]
        known = [w for w in wins if w is not None]
        losers = [d.name for d, w in zip(synth, wins) if w is False]
        targets.append(
            {
                "target": "above BGMM on every synthetic set",
                "measured": f"{sum(known)}/{len(synth)} sets" + (f" (not: {', '.join(losers)})" if losers else ""),
                "pass": None if len(known) < len(synth) else all(known),
            }
        )
        sized = [d for d in synth if d.n == 1000 and d.d == 10 and d.name in own and own[d.name].ok]
        secs = [t for d in sized for t in own[d.name].seconds]
        cpus = [t for d in sized for t in own[d.name].cpu_seconds]
        bg = [t for d in synth if d.name in scores.get("BGMM", {}) for t in scores["BGMM"][d.name].seconds]
        med = statistics.median(secs) if secs else None
        measured = "-"
        if med is not None:
            measured = f"{med:.3f} s wall, {statistics.median(cpus):.3f} s CPU"
            if bg:
                measured += f" (BGMM {statistics.median(bg):.3f} s wall)"
        targets.append(
            {
                "target": f"1000x10 in < {TARGET_SECONDS_1000X10} s (median wall time of fit_predict over S1-S3 runs)",
                "measured": measured,
                "pass": None if med is None else med < TARGET_SECONDS_1000X10,
            }
        )
    for peer in ("BGMM", "DBSTREAM"):
        if real:
            wins = [beats(d, peer) for d in real]
            known = [w for w in wins if w is not None]
            losers = [d.name for d, w in zip(real, wins) if w is False]
            targets.append(
                {
                    "target": f"above {peer} on each real set",
                    "measured": f"{sum(known)}/{len(real)} sets" + (f" (not: {', '.join(losers)})" if losers else ""),
                    "pass": None if len(known) < len(real) else all(known),
                }
            )
    targets += scaling_targets()
    return targets


def scaling_targets() -> list[dict]:
    """The speed targets are measured by their own run (``python -m bench.clustering_scaling``,
    ``bench/results/clustering_scaling.json``); a committed verdict is never read into this
    run's table."""
    return [{"target": "scaling targets", "measured": "not in this run: python -m bench.clustering_scaling",
             "pass": None}]


def targets_table(targets: list[dict]) -> str:
    mark = {True: "PASS", False: "FAIL", None: "not measured"}
    return "Targets (checked, not asserted)\n\n" + markdown_table(
        ["target", "measured", "result"], [[t["target"], t["measured"], mark[t["pass"]]] for t in targets]
    )


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m bench.clustering", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--quick",
        action="store_true",
        help="seed1 S1-S3 + iris, 3 orders, 4 peers, batch peers once (well under a minute)",
    )
    p.add_argument(
        "--csv", nargs="+", default=[], metavar="PATH", help="extra CSV data sets (numeric features + 'label')"
    )
    p.add_argument("--orders", type=int, default=None, help="random presentation orders for INBC (default 20; quick 3)")
    p.add_argument(
        "--peer-runs", type=int, default=None, help="seeds for the batch peers (default 5; quick 1; at most --orders)"
    )
    p.add_argument(
        "--sets", nargs="+", choices=("synthetic", "real"), default=None, help="which bundled groups (default both)"
    )
    p.add_argument("--peers", nargs="+", choices=list(PEERS), default=None, help="which peers (default all; quick 4)")
    p.add_argument(
        "--inbc",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="extra INBC constructor arguments, e.g. alpha=0.5 kappa0=0.05",
    )
    p.add_argument("--variants", action="store_true", help="also run INBC prior=online|frozen x realloc=local|full")
    p.add_argument("--variant-orders", type=int, default=5, help="orders for each non-default variant (default 5)")
    p.add_argument(
        "--dbstream-grid", action="store_true", help="also report DBSTREAM over a threshold grid (label-tuned)"
    )
    p.add_argument("--no-bhc", action="store_true", help="skip the BHC peer")
    p.add_argument("--json", default=None, help="results name: bench/results/<NAME>.json (default clustering[_quick])")
    args = p.parse_args(argv)
    if args.orders is None:
        args.orders = 3 if args.quick else 20
    if args.peer_runs is None:
        args.peer_runs = 1 if args.quick else 5
    if args.orders < 1 or args.peer_runs < 1:
        p.error("--orders and --peer-runs must be at least 1")
    if args.json is None:
        args.json = "clustering_quick" if args.quick else "clustering"
    try:
        args.inbc_kwargs = parse_kwargs(args.inbc)
    except ValueError as exc:
        p.error(str(exc))
    return args


def parse_kwargs(items: Sequence[str]) -> dict:
    """``["alpha=0.5", "prior='frozen'", "realloc=full"]`` -> kwargs (Python literals, else strings)."""
    import ast

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.isidentifier():
            raise ValueError(f"--inbc expects KEY=VALUE, got {item!r}")
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key] = value
    return out


def load_datasets(args: argparse.Namespace) -> list[Dataset]:
    groups = args.sets or ["synthetic", "real"]
    out: list[Dataset] = []
    if "synthetic" in groups:
        out += synthetic_sets(seeds=(1,) if args.quick else SYNTHETIC_SEEDS)
    if "real" in groups:
        out += real_sets(("iris",) if args.quick else ("iris", "wine", "breast_cancer", "digits"))
    for path in args.csv:
        ds = load_csv(path)
        if any(d.name == ds.name for d in out):  # e.g. a second S1.csv: name it by its folder too
            ds = load_csv(path, name=f"{Path(path).resolve().parent.name}/{Path(path).stem}")
        out.append(ds)
    return out


def peer_list(args: argparse.Namespace) -> list[Peer]:
    names = args.peers or (list(QUICK_PEERS) if args.quick else list(PEERS))
    peers = [PEERS[n] for n in names]
    if not args.quick and not args.no_bhc and args.peers is None:
        try:
            from bench.peers_bhc import BHC_PEER
        except ImportError:
            pass
        else:
            peers.append(BHC_PEER)
    return peers


def main(argv: Sequence[str] | None = None) -> dict:
    args = parse_args(argv)
    single_thread()
    return _run(args)


def _run(args: argparse.Namespace) -> dict:
    t_start = time.perf_counter()
    datasets = load_datasets(args)
    peers = peer_list(args)
    orders = list(range(args.orders))

    inbc_methods: dict[str, dict] = {"INBC": dict(args.inbc_kwargs)}
    if args.variants:
        inbc_methods.update({f"INBC {v}": {**args.inbc_kwargs, **kw} for v, kw in VARIANTS.items()})
    defaults = inbc_defaults()
    fit_fns, unavailable, aliases = {}, {}, {}
    for name, kw in inbc_methods.items():
        if (
            name != "INBC"
            and defaults is not None
            and all({**defaults, **args.inbc_kwargs}.get(k) == v for k, v in kw.items())
        ):
            aliases[name] = "INBC"  # the defaults: same runs as the "INBC" column, not run twice
            continue
        fn, why = inbc_factory(**kw)
        if fn is None:
            unavailable[name] = why
            print(f"[{name}] {why}", file=sys.stderr)
        else:
            fit_fns[name] = fn

    methods = [m for m in inbc_methods if m in fit_fns or aliases.get(m) in fit_fns] + [p.name for p in peers]
    scores: dict[str, dict[str, Score]] = {m: {} for m in methods}
    for alias, target in aliases.items():
        if alias in scores:
            scores[alias] = scores[target]
    dbstream_grid: dict[str, dict] = {}
    for ds in datasets:
        t_ds = time.perf_counter()
        for name, fn in fit_fns.items():
            scores[name][ds.name] = run_method(
                name, ds, fn, orders if name == "INBC" else orders[: args.variant_orders]
            )
        for peer in peers:
            scores[peer.name][ds.name] = run_peer(peer, ds, orders, min(args.peer_runs, args.orders))
        if any(p.name == "DBSTREAM" for p in peers):
            scores["DBSTREAM"][ds.name].extra["threshold"] = dbstream_threshold(ds.X)
        if args.dbstream_grid:
            dbstream_grid[ds.name] = run_dbstream_grid(ds, orders[: min(5, len(orders))])
        print(f"[{ds.name}] done in {time.perf_counter() - t_ds:.1f} s", file=sys.stderr)

    synth_names = [d.name for d in datasets if d.family == "synthetic"]
    real_names = [d.name for d in datasets if d.family == "real"]
    means = []
    if synth_names:
        means.append(mean_row("mean over S1-S3", synth_names, scores, methods))
        seeds = sorted({d.meta["seed"] for d in datasets if d.family == "synthetic"})
        if len(seeds) > 1:
            for s in seeds:
                names = [d.name for d in datasets if d.family == "synthetic" and d.meta["seed"] == s]
                means.append(mean_row(f"mean S1-S3 seed{s}", names, scores, methods))
    if len(real_names) > 1:
        means.append(mean_row("mean over real sets", real_names, scores, methods))

    targets = check_targets(datasets, scores, "INBC", means) if "INBC" in fit_fns else [
        {"target": "all clustering targets", "measured": unavailable.get("INBC", "INBC missing"), "pass": None}
    ] + scaling_targets()

    mode = "quick" if args.quick else "full"
    variant_note = f", other INBC variants over {min(args.variant_orders, args.orders)}" if len(fit_fns) > 1 else ""
    header = (
        f"# Clustering benchmark ({mode}: {len(datasets)} data sets, INBC over {args.orders} presentation orders"
        f"{variant_note}, batch peers over {min(args.peer_runs, args.orders)} seed(s); 1 thread for torch and BLAS)"
    )
    if args.inbc_kwargs:
        header += "\n\nINBC arguments: " + ", ".join(f"{k}={v!r}" for k, v in args.inbc_kwargs.items())
    out = [header, tables(datasets, scores, methods, means), targets_table(targets)]
    if args.quick:
        out.append("Quick mode: the targets above are on seed1 and iris only; the full run is the reference.")
    if aliases:
        out.append("Same runs as INBC (its defaults): " + ", ".join(aliases))
    if unavailable:
        out.append("Not run:\n\n" + "\n".join(f"- {k}: {v}" for k, v in unavailable.items()))
    if "DBSTREAM" in methods:
        out.append(
            "DBSTREAM clustering_threshold (rule: median distance to the (2d)-th nearest neighbour): "
            + ", ".join(f"{d.name} {scores['DBSTREAM'][d.name].extra['threshold']:.2f}" for d in datasets)
        )
    if dbstream_grid:
        rows = [
            [n, f"{g['rule_threshold']:.2f}"]
            + [f"{g['grid'][f'{m:g}']['ari_mean']:.3f}" for m in DBSTREAM_GRID]
            + [g["best_multiple"]]
            for n, g in dbstream_grid.items()
        ]
        out.append(
            "DBSTREAM over a threshold grid (multiples of the rule; best chosen on the labels, an upper bound, "
            f"first {min(5, len(orders))} orders)\n\n"
            + markdown_table(["data set", "rule r"] + [f"{m:g} r" for m in DBSTREAM_GRID] + ["best"], rows)
        )
    out.append("Peers: " + "; ".join(f"{p.name}: {p.settings}" for p in peers))
    print("\n\n".join(out))

    payload = {
        "mode": mode,
        "orders": args.orders,
        "peer_runs": min(args.peer_runs, args.orders),
        "datasets": [
            {"name": d.name, "family": d.family, "n": d.n, "d": d.d, "k": d.k, "note": d.note, **d.meta}
            for d in datasets
        ],
        "peers": {p.name: {"settings": p.settings, **p.params} for p in peers},
        "inbc_kwargs": args.inbc_kwargs,
        "inbc_variants": {k: v for k, v in inbc_methods.items() if k in fit_fns or k in aliases},
        "inbc_defaults": {k: v for k, v in (defaults or {}).items() if isinstance(v, (int, float, str, type(None)))},
        "inbc_variant_aliases": aliases,
        "unavailable": unavailable,
        "results": [s.as_dict() for m in methods if m not in aliases for s in scores[m].values()],
        "means": means,
        "targets": targets,
        "dbstream_grid": dbstream_grid,
        "total_seconds": time.perf_counter() - t_start,
    }
    path = write_json(args.json, payload)
    print(f"\nwrote {path.relative_to(RESULTS.parents[1])} ({payload['total_seconds']:.1f} s in all)")
    return payload


if __name__ == "__main__":
    main()
