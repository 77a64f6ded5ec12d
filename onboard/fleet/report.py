"""The fleet's numbers: the per-task results of fleet replay reduced per recording and pooled.

:func:`reduce` takes the results of ``onboard.fleet.ray_replay.replay_task`` in task order and returns a
JSON-ready dict:

- ``recordings``: per task (recording x configuration) its status and error, frames, CPU ms per
  frame, pooled near-field AUC per memory (the recording's ``all`` row), and its summary rows
  (per drive segment and memory: mean/median/pooled AUC, ``adapt_s`` = seconds from entering the
  segment until a 3-frame running mean of the AUC reaches 0.8; ``None``: never).
- ``pooled``: per configuration over its recordings that replayed: frames, CPU ms per frame,
  the near-field AUC pooled over every scored superpixel of every recording, and seconds to AUC
  0.8 after each environment change (every segment but a drive's first) as a median with how
  many changes reached 0.8, overall and per segment name (``T2 out``).
- ``failures``: the tasks that failed, with their error line; ``truncated``: the tasks whose
  recording ended early (no footer), replayed as far as it goes, with the amount recovered. Their
  numbers are in the pooled ones, as ``replay`` gives them for such a recording.

:func:`deterministic_numbers` drops what depends on the machine (times, memory, process ids,
paths of outputs): what must be equal bit for bit between a sequential and a Ray replay.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from onboard.core.scoring import finite_auc

__all__ = ["deterministic_numbers", "reduce", "report"]

# machine-dependent fields of a task result, and of the fleet
_TIMING = ("cpu_s", "wall_s", "import_s", "max_rss_mb", "pid", "frame_ms_median", "cpu_ms_per_frame", "out_dir")
_FLEET_TIMING = ("mode", "workers", "address", "wall_s")


def _median_reached(values: list[float | None]) -> dict[str, Any]:
    reached = [v for v in values if v is not None]
    return {"median_s": float(np.median(reached)) if reached else None, "reached": len(reached), "of": len(values)}


def _recording(r: dict[str, Any]) -> dict[str, Any]:
    rec = {k: v for k, v in r.items() if k not in ("y", "p")}
    rec["cpu_ms_per_frame"] = 1e3 * r["cpu_s"] / r["frames"] if r["frames"] else None
    rec["pooled_auc"] = {row["memory"]: row["pooled_auc"] for row in r["rows"] if row["segment"] == "all"}
    return rec


def _changes(r: dict[str, Any]) -> list[dict[str, Any]]:
    """Rows of the segments entered by an environment change (all but the drive's first)."""
    segments = list(dict.fromkeys(row["segment"] for row in r["rows"] if row["segment"] != "all"))
    return [row for row in r["rows"] if row["segment"] in segments[1:]]


def _pooled(variant: str, results: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in results if r["status"] != "failed"]  # ok or truncated: replayed
    memories = list(dict.fromkeys(m for r in ok for m in r["memories"]))
    frames = sum(r["frames"] for r in ok)
    cpu = sum(r["cpu_s"] for r in ok)
    y = np.concatenate([r["y"] for r in ok]) if ok else np.zeros(0, np.int8)
    auc = {}
    for m in memories:
        p = np.concatenate([r["p"][m] for r in ok]) if ok else np.zeros(0)
        auc[m] = finite_auc(y, p)
    changes = [row for r in ok for row in _changes(r)]
    by_segment = {}
    for seg in dict.fromkeys(row["segment"] for row in changes):
        by_segment[seg] = {m: _median_reached([row["adapt_s"] for row in changes
                                              if row["segment"] == seg and row["memory"] == m]) for m in memories}
    return {"variant": variant, "recordings": len(ok), "failed": len(results) - len(ok),
            "truncated": sum(r["status"] == "truncated" for r in ok), "frames": frames,
            "superpixels": int(y.size), "cpu_ms_per_frame": 1e3 * cpu / frames if frames else None,
            "pooled_auc": auc, "memories": memories,
            "adapt_s": {m: _median_reached([row["adapt_s"] for row in changes if row["memory"] == m])
                        for m in memories},
            "adapt_s_by_segment": by_segment}


def reduce(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Per recording, pooled per configuration, and the failures (see the module docstring)."""
    variants = list(dict.fromkeys(r["variant"] for r in results))
    return {
        "recordings": [_recording(r) for r in results],
        "pooled": [_pooled(v, [r for r in results if r["variant"] == v]) for v in variants],
        "failures": [_problem(r) for r in results if r["status"] == "failed"],
        "truncated": [_problem(r) for r in results if r["status"] == "truncated"],
    }


def _problem(r: dict[str, Any]) -> dict[str, Any]:
    return {"name": r["name"], "recording": r["recording"], "variant": r["variant"], "error": r["error"]}


def deterministic_numbers(fleet: dict[str, Any]) -> dict[str, Any]:
    """``fleet`` without its machine-dependent fields (see the module docstring)."""
    return {
        "recordings": [{k: v for k, v in r.items() if k not in _TIMING} for r in fleet["recordings"]],
        "pooled": [{k: v for k, v in p.items() if k not in _TIMING} for p in fleet["pooled"]],
        "failures": fleet["failures"],
        **{k: v for k, v in fleet.items() if k not in ("recordings", "pooled", "failures", *_FLEET_TIMING)},
    }


def _f(v: Any, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}" if isinstance(v, float) else str(v)


def report(fleet: dict[str, Any]) -> str:
    """Markdown tables: per recording, pooled per configuration, adaptation, failures."""
    from onboard.report.tables import markdown_table

    memories = list(dict.fromkeys(m for p in fleet["pooled"] for m in p["memories"]))
    per = markdown_table(
        ["recording", "variant", "status", "frames", "CPU ms/frame"] + [f"pooled AUC {m}" for m in memories]
        + [f"s to AUC 0.8, {m} (per change)" for m in memories],
        [[r["name"], r["variant"], r["status"], r["frames"], _f(r["cpu_ms_per_frame"], 1)]
         + [_f(r["pooled_auc"].get(m)) for m in memories]
         + [", ".join(f"{row['segment']} {_f(row['adapt_s'], 1)}" for row in _changes(r) if row["memory"] == m) or "-"
            for m in memories]
         for r in fleet["recordings"]])

    def reached(d: dict[str, Any]) -> str:
        return f"{_f(d['median_s'], 1)} ({d['reached']}/{d['of']})"

    pooled = markdown_table(
        ["variant", "recordings", "failed", "truncated", "frames", "CPU ms/frame"]
        + [f"pooled AUC {m}" for m in memories] + [f"median s to AUC 0.8, {m} (reached)" for m in memories],
        [[p["variant"], p["recordings"], p["failed"], p.get("truncated", 0), p["frames"], _f(p["cpu_ms_per_frame"], 1)]
         + [_f(p["pooled_auc"].get(m)) for m in memories]
         + [reached(p["adapt_s"][m]) if m in p["adapt_s"] else "-" for m in memories] for p in fleet["pooled"]])
    by_seg = markdown_table(
        ["variant", "segment"] + [f"median s to AUC 0.8, {m} (reached)" for m in memories],
        [[p["variant"], seg] + [reached(d[m]) if m in d else "-" for m in memories]
         for p in fleet["pooled"] for seg, d in p["adapt_s_by_segment"].items()])
    out = (f"### Per recording\n\n{per}\n\n### Pooled over the fleet\n\n{pooled}\n\n"
           f"### After each environment change, pooled\n\n{by_seg}")
    for title, key, column in (("Failures", "failures", "error"), ("Truncated", "truncated", "what was recovered")):
        if fleet.get(key):
            out += f"\n\n### {title}\n\n" + markdown_table(
                ["recording", "variant", column], [[f["recording"], f["variant"], f["error"]] for f in fleet[key]])
    return out
