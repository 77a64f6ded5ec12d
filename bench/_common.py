"""Helpers shared by the benchmarks: paths, single-threaded torch, table and JSON output."""
from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

# SHARED_DATA and markdown_table are re-exported for the benchmarks ("X as X" marks a re-export)
from datasets.paths import PROJECT_ROOT as ROOT
from datasets.paths import SHARED_DATA as SHARED_DATA
from onboard.report.tables import markdown_table as markdown_table

RESULTS = ROOT / "bench" / "results"


def single_thread() -> None:
    """1 torch thread (on these 2-vCPU machines 2 threads ran 10 to 40 times slower), and the
    BLAS/OpenMP pools that numpy, scipy and scikit-learn peers use on one thread too, so every
    method measured gets the same single core."""
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    threadpool_limits(limits=1)  # process-wide from here on (not used as a context manager)



def parse_variants(ap, texts: list[str]) -> dict[str, dict]:
    """``--variant`` texts (``"section.key=value, ..."``) -> their overrides by text, each checked
    against the configuration; a bad one ends the command line with ``ap.error`` naming the field."""
    from onboard.config.variants import check_variant, parse_variant

    out = {}
    for text in texts:
        try:
            out[text] = parse_variant(text)
            check_variant(out[text], "--variant")
        except ValueError as exc:
            ap.error(str(exc))
    return out


def rss_mb() -> float:
    """The process's resident memory in MB (``/proc/self/status`` VmRSS); NaN off Linux."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")  # pragma: no cover - not Linux


def write_json(name: str, payload: dict) -> Path:
    """Write ``bench/results/<name>.json`` atomically, with the machine it was measured on."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    payload = {
        "measured_at": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "torch_threads": 1},
        **payload,
    }
    path = RESULTS / f"{name}.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(payload, indent=2, default=float))
    os.replace(tmp, path)
    return path
