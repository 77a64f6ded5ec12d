"""Whether this machine's cores run two busy tasks at the speed of one: the same work alone and beside a twin.

    python -m bench.cores [--rounds 5] [--seconds 1.5]

The onboard loop splits its work over threads (the pipeline, the runtime's worker, the drivers)
and can put the worker or the drivers in processes of their own. That pays only if two busy
tasks each run at the speed one runs alone. Each kind of work below is timed on its own process's
CPU clock (``time.process_time``) for a fixed amount of work, first alone, then with a second
process doing the same work at the same time; the ratio is how much longer the same work takes
when both cores are busy:

- ``interpreter``: a pure-Python loop (what the pipeline's and the worker's Python-level code is);
- ``small numpy``: element-wise numpy on 2,000-element arrays (the learners' per-cluster updates);
- ``torch matrix``: a ``(340, 40) @ (40, 1500)`` float32 product and its square root, the kNN's
  distance pass, one torch thread.

Rounds alternate alone and paired; medians are printed (markdown) and written to
``bench/results/cores.json``.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

from bench._common import markdown_table, single_thread, write_json

KINDS = ("interpreter", "small numpy", "torch matrix")


def _work(kind: str, repeats: int) -> None:
    if kind == "interpreter":
        x = 0
        for i in range(repeats):
            x += i
    elif kind == "small numpy":
        a = np.random.default_rng(0).random(2000)
        for _ in range(repeats):
            a = a * 1.0000001 + 0.5
            a.sum()
    else:
        import torch

        q, r = torch.rand(340, 40), torch.rand(1500, 40)
        for _ in range(repeats):
            (q @ r.T).sqrt_()


def cpu_s(kind: str, repeats: int) -> float:
    """CPU seconds this process spends on ``repeats`` of ``kind``."""
    start = time.process_time()
    _work(kind, repeats)
    return time.process_time() - start


def repeats_for(kind: str, seconds: float) -> int:
    """How many repeats of ``kind`` take about ``seconds`` of CPU here, alone."""
    n = {"interpreter": 100_000, "small numpy": 1_000, "torch matrix": 20}[kind]
    while (took := cpu_s(kind, n)) < 0.2:
        n *= 4
    return max(1, int(n * seconds / took))


def _twin(kind: str, repeats: int) -> subprocess.Popen:
    """A second process doing the same work (one torch thread, as here)."""
    code = f"from bench.cores import cpu_s; print(cpu_s({kind!r}, {repeats}))"
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=env)


def measure(rounds: int, seconds: float) -> dict:
    out: dict = {}
    for kind in KINDS:
        repeats = repeats_for(kind, seconds)
        alone, paired = [], []
        for _ in range(rounds):
            alone.append(cpu_s(kind, repeats))
            twin = _twin(kind, repeats)
            time.sleep(0.3)  # the twin's interpreter and imports start before the clock does
            paired.append(cpu_s(kind, repeats))
            twin.communicate()
        out[kind] = {"repeats": repeats, "alone_s": alone, "paired_s": paired,
                     "ratio_median": float(np.median(np.divide(paired, alone)))}
        print(f"{kind}: alone {np.median(alone):.2f} s, beside its twin {np.median(paired):.2f} s", flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=1.5, help="CPU seconds of each timed run, alone")
    args = ap.parse_args(argv)
    if args.rounds < 1 or args.seconds <= 0:
        ap.error("--rounds must be >= 1 and --seconds > 0")
    single_thread()
    out = measure(args.rounds, args.seconds)
    rows = [[kind, f"{np.median(m['alone_s']):.2f}", f"{np.median(m['paired_s']):.2f}", f"{m['ratio_median']:.2f}"]
            for kind, m in out.items()]
    print(f"\nCPU seconds for the same work, medians of {args.rounds} rounds (load average {os.getloadavg()[0]:.1f})")
    print(markdown_table(["work", "alone", "beside its twin", "ratio"], rows))
    print("wrote", write_json("cores", {"rounds": args.rounds, "by_kind": out, "cpus": os.cpu_count(),
                                        "load_average": os.getloadavg()[0]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
