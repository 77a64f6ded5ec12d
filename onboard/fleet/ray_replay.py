"""Fleet replay: every recording replayed as its own task, on Ray or in this process, reduced into
one table and one JSON.

    python -m onboard fleet RECORDINGS... [--address ADDR] [--variant K=V[,K=V...] ...] [--out DIR]
                                          [--workers N] [--sequential] [--model M] [--fleet-prior M]

A task is one (recording, configuration) pair: :func:`replay_task` runs ``onboard.run.replay.replay``
on it, one pipeline on one thread (torch, BLAS and OpenCV pools at one thread), into its own output
directory ``OUT/<recording>[/<variant>]`` (figures, summary, model, ``replay.log`` with what the
replay printed), and returns its numbers. The configurations are the recording's own
(``default``) and one per ``--variant`` (``onboard.config.variants`` syntax, applied on top of it);
with ``--model`` every task starts from that model (``replay --model``) instead of empty, with
``--fleet-prior`` every task keeps that model as its frozen fleet prior (``learner.fleet_prior``).

On Ray (``ray``, the ``fleet`` extra) each task is a remote function with ``num_cpus=1`` and no
retries; local Ray (``--workers`` CPUs) by default, an existing cluster with ``--address`` (the
recordings' paths must then be readable on every node, and the outputs are written on the node
that ran the task; the numbers come back to this process either way). On a cluster the project's
own packages travel with the job (Ray's ``runtime_env``, :mod:`onboard.fleet.runtime_env`), so a node
needs only the third-party packages. At most ``--workers``
tasks are in flight, so "running" in the progress lines is what the workers hold. A task that
fails (a missing or corrupt recording, a worker that died) is reported with its error line and
never stops the others; a truncated recording replays as far as it goes and is reported
``truncated``, not ``ok``. ``--sequential`` runs the same tasks one after the other in this process
without Ray: the same numbers bit for bit (each task's pipeline is a deterministic function of its
recording and configuration; :func:`deterministic_numbers` is what is compared).

The reduction (:mod:`onboard.fleet.report`) gives per recording and pooled over the fleet the
near-field AUC per memory, seconds to AUC 0.8 after each environment change, frames, CPU per
frame and the failures; it is written to ``OUT/fleet.json`` and ``OUT/fleet.md`` and printed.
:func:`exit_code` is what the command exits with: 0 every task ``ok``, 3 some truncated or failed
(the others replayed), 2 nothing replayed (or no recording found: one line, nothing run).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import resource
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["FleetTask", "MetricsOnly", "add_arguments", "exit_code", "expand_recordings", "main", "make_tasks",
           "one_thread", "replay_task", "run_fleet", "run_ray", "run_sequential"]

EXIT_OK, EXIT_NOTHING_REPLAYED, EXIT_PARTIAL = 0, 2, 3


@dataclass(frozen=True)
class FleetTask:
    """One replay: ``recording`` with ``overrides`` on top of its recorded configuration."""

    index: int
    recording: str
    name: str  # the recording's name in tables (its file stem, made unique)
    variant: str  # "default" or the variant's text
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    out_dir: str = ""
    model: str | None = None  # start from this model (None: empty)


def expand_recordings(paths: Sequence[str | Path]) -> list[str]:
    """The recordings named: files as given, folders as the ``*.mcap`` under them (sorted)."""
    out: list[str] = []
    for path in map(Path, paths):
        out += sorted(str(p) for p in path.rglob("*.mcap")) if path.is_dir() else [str(path)]
    return out


def make_tasks(recordings: Sequence[str | Path], out: str | Path, variants: dict[str, dict] | None = None,
               model: str | Path | None = None, fleet_prior: str | Path | None = None) -> list[FleetTask]:
    """Tasks for every recording x configuration (``default`` first), in that order; ``fleet_prior``
    is every configuration's ``learner.fleet_prior`` unless the variant sets its own."""
    variants = {"default": {}, **(variants or {})}
    if fleet_prior is not None:
        variants = {name: {**over, "learner": {"fleet_prior": str(fleet_prior), **over.get("learner", {})}}
                    for name, over in variants.items()}
    names = _names(recordings)
    tasks: list[FleetTask] = []
    for rec, name in zip(recordings, names):
        for j, (variant, over) in enumerate(variants.items()):
            sub = Path(out) / name if len(variants) == 1 else Path(out) / name / _slug(variant, j)
            # video off: a fleet wants numbers; a variant may turn it back on
            over = {**over, "output": {"video": False, **over.get("output", {})}}
            tasks.append(FleetTask(len(tasks), str(rec), name, variant, over, str(sub),
                                   None if model is None else str(model)))
    return tasks


def _names(recordings: Sequence[str | Path]) -> list[str]:
    """Each recording's name in tables and output folders: its file stem, with its folder's name
    in front where stems repeat (``fleet/3/drive.mcap`` -> ``3-drive``), its index where that repeats too."""
    stems = [Path(r).stem for r in recordings]
    names: list[str] = []
    for rec, stem in zip(recordings, stems):
        name = stem if stems.count(stem) == 1 else f"{Path(rec).parent.name}-{stem}"
        names.append(name if name not in names else f"{name}-{len(names)}")
    return names


def _slug(variant: str, j: int) -> str:
    return "default" if j == 0 else f"v{j}-" + re.sub(r"[^A-Za-z0-9_.=-]+", "_", variant)[:60]


@contextlib.contextmanager
def one_thread() -> Iterator[None]:
    """torch, the BLAS/OpenMP pools and OpenCV on one thread for the task, restored after it (so
    the sequential path and a Ray worker compute alike)."""
    import cv2
    import torch
    from threadpoolctl import threadpool_limits

    torch_threads, cv_threads = torch.get_num_threads(), cv2.getNumThreads()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    try:
        with threadpool_limits(limits=1):
            yield
    finally:
        torch.set_num_threads(torch_threads)
        cv2.setNumThreads(cv_threads)


class MetricsOnly(list):
    """The ``collect`` list given to ``replay``: keeps the frames' metrics, drops the images."""

    def extend(self, outs) -> None:
        from onboard.core.frames import FrameMetrics

        super().extend(o for o in outs if isinstance(o, FrameMetrics))


def _import_replay_modules() -> None:
    """Import what a replay uses before its clocks start, so that a fresh Ray worker's first task
    does not count seconds of imports as CPU per frame (the sequential path imports once)."""
    import matplotlib

    matplotlib.use("Agg")  # what onboard.report.outputs draws with
    import matplotlib.pyplot
    import sklearn.metrics  # noqa: F401 - imported for its import time only

    import onboard.core.pipeline
    import onboard.core.scoring
    import onboard.recording.recorder
    import onboard.report.outputs
    import onboard.run.replay
    import onboard.run.runtime
    import onboard.simulation.drive  # noqa: F401 - these too: imported for their import time only


def replay_task(task: FleetTask) -> dict[str, Any]:
    """Replay one task (in a Ray worker or in this process); never raises.

    Returns the task's fields, ``status`` ("ok" / "failed"), ``error`` (one line), ``frames``,
    ``cpu_s`` (this thread's CPU time for the whole replay: reading and decoding, the pipeline,
    the figures), ``wall_s``, ``import_s`` (the imports before it: seconds in a fresh worker,
    nothing after its first task), ``max_rss_mb`` (the process's high-water mark), the summary ``rows``
    (``onboard.report.outputs.RunOutputs.summary``) and, for pooling, the near-field truth ``y`` and
    ``p`` per memory of every scored superpixel, concatenated in frame order.
    """
    t_import = time.monotonic()
    import numpy as np

    from onboard.run.replay import replay

    _import_replay_modules()
    import_s = time.monotonic() - t_import
    out = Path(task.out_dir)
    result: dict[str, Any] = {**asdict(task), "status": "failed", "error": None, "frames": 0,
                              "cpu_s": 0.0, "wall_s": 0.0, "import_s": import_s, "rows": [], "pid": os.getpid()}
    metrics = MetricsOnly()
    t0, c0 = time.monotonic(), time.thread_time()
    try:
        out.mkdir(parents=True, exist_ok=True)
        with (out / "replay.log").open("w") as log, contextlib.redirect_stdout(log), \
                contextlib.redirect_stderr(log), one_thread():
            summary = replay(task.recording, out, model=task.model, overrides=task.overrides, collect=metrics)
        truncated = summary.get("truncated", [])
        result.update(status="truncated" if truncated else "ok", error=truncated[0] if truncated else None,
                      frames=summary["frames"], rows=summary["rows"], truncated=truncated,
                      frame_ms_median=summary.get("frame_ms_median"),
                      environment_changes=summary.get("environment_changes", []))
    except Exception as exc:
        result["error"] = f"{type(exc).__name__}: {exc}".splitlines()[0]
    result["cpu_s"] = time.thread_time() - c0
    result["wall_s"] = time.monotonic() - t0
    result["max_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    memories = list(metrics[0].p) if metrics else []
    result["memories"] = memories
    result["y"] = np.concatenate([m.y for m in metrics]) if metrics else np.zeros(0, np.int8)
    result["p"] = {k: np.concatenate([m.p[k] for m in metrics]) for k in memories}
    return result


Progress = Callable[[int, int, int, int, dict[str, Any] | None], None]


def print_progress(done: int, running: int, failed: int, total: int, last: dict[str, Any] | None) -> None:
    """``[fleet] 3/8 done, 2 running, 1 failed`` on stderr, with the task just finished."""
    tail = ""
    if last is not None:
        what = f"{last['name']} ({last['variant']})"
        tail = f"; {what} failed: {last['error']}" if last["status"] == "failed" else \
            f"; {what}: {last['frames']} frames in {last['wall_s']:.1f} s" + \
            (" (truncated)" if last["status"] == "truncated" else "")
    print(f"[fleet] {done}/{total} done, {running} running, {failed} failed{tail}", file=sys.stderr, flush=True)


def run_sequential(tasks: list[FleetTask], progress: Progress = print_progress) -> list[dict[str, Any]]:
    """Every task in this process, one after the other (no Ray)."""
    results: list[dict[str, Any]] = []
    failed = 0
    for task in tasks:
        progress(len(results), 1, failed, len(tasks), None)
        results.append(replay_task(task))
        failed += results[-1]["status"] == "failed"
        progress(len(results), 0, failed, len(tasks), results[-1])
    return results


def _lost(task: FleetTask, exc: BaseException) -> dict[str, Any]:
    """The result of a task Ray could not run to its end (worker died, out of memory, ...)."""
    import numpy as np

    return {**asdict(task), "status": "failed", "error": f"{type(exc).__name__}: {exc}".splitlines()[0],
            "frames": 0, "cpu_s": 0.0, "wall_s": 0.0, "rows": [], "memories": [], "y": np.zeros(0, np.int8), "p": {}}


def run_ray(tasks: list[FleetTask], *, workers: int = 2, address: str | None = None,
            ship_project: bool | None = None, progress: Progress = print_progress) -> list[dict[str, Any]]:
    """Every task as a Ray task (``num_cpus=1``), at most ``workers`` in flight; results in task
    order. Starts local Ray with ``workers`` CPUs (or joins ``address``) unless Ray is already
    initialised, and shuts down what it started. ``ship_project`` (default: when joining
    ``address``) sends the project's packages to the workers with the job's ``runtime_env``
    (:func:`onboard.fleet.runtime_env.project_runtime_env`)."""
    try:
        import ray
    except ImportError:
        raise ValueError("fleet replay on Ray needs the ray package: pip install 'inbc-traversability[fleet]' "
                         "(or --sequential)") from None
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    started = not ray.is_initialized()
    if started:
        from onboard.fleet.runtime_env import project_runtime_env

        kw: dict[str, Any] = {"address": address} if address else {"num_cpus": workers}
        if ship_project if ship_project is not None else address is not None:
            kw["runtime_env"] = project_runtime_env()
        ray.init(include_dashboard=False, log_to_driver=False, **kw)
    remote = ray.remote(num_cpus=1, max_retries=0)(replay_task)
    try:
        queue, failed = list(tasks), 0
        pending: dict[Any, FleetTask] = {}  # Ray object ref -> its task
        results: dict[int, dict[str, Any]] = {}
        while queue or pending:
            while queue and len(pending) < workers:
                task = queue.pop(0)
                pending[remote.remote(task)] = task
            progress(len(results), len(pending), failed, len(tasks), None)
            ready, _ = ray.wait(list(pending), num_returns=1)
            task = pending.pop(ready[0])
            try:
                res = ray.get(ready[0])
            except ray.exceptions.RayError as exc:
                res = _lost(task, exc)
            results[task.index] = res
            failed += res["status"] == "failed"
            progress(len(results), len(pending), failed, len(tasks), res)
        return [results[t.index] for t in tasks]
    finally:
        if started:
            ray.shutdown()


def run_fleet(recordings: Sequence[str | Path], out: str | Path, *, variants: dict[str, dict] | None = None,
              workers: int = 2, address: str | None = None, sequential: bool = False,
              model: str | Path | None = None, fleet_prior: str | Path | None = None,
              ship_project: bool | None = None, progress: Progress = print_progress) -> dict[str, Any]:
    """Replay ``recordings`` (x ``variants``), reduce, write ``out/fleet.json`` and ``out/fleet.md``.
    Raises ``ValueError`` (exit 2, nothing run) for a bad option or when no recording exists."""
    from onboard.config.variants import check_variant
    from onboard.fleet.report import reduce, report

    recordings = expand_recordings(recordings)
    if not recordings:
        raise ValueError("no recordings given (a folder given holds no .mcap)")
    if not any(Path(r).is_file() for r in recordings):
        shown = ", ".join(recordings[:3]) + (f" and {len(recordings) - 3} more" if len(recordings) > 3 else "")
        raise ValueError(f"no recording found: {shown}")
    try:
        import threadpoolctl  # noqa: F401 - every replay, sequential too, runs its BLAS on one thread
    except ImportError:
        raise ValueError("fleet replay needs threadpoolctl: pip install 'inbc-traversability[fleet]'") from None
    for name, over in (variants or {}).items():
        check_variant(over, f"--variant {name!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if model is not None and not Path(model).is_file():
        raise ValueError(f"--model: file not found: {model}")
    if fleet_prior is not None and not Path(fleet_prior).is_file():
        raise ValueError(f"--fleet-prior: file not found: {fleet_prior}")
    tasks = make_tasks(recordings, out, variants, model, fleet_prior)
    t0 = time.monotonic()
    results = run_sequential(tasks, progress) if sequential else \
        run_ray(tasks, workers=workers, address=address, ship_project=ship_project, progress=progress)
    fleet = reduce(results)
    fleet.update(mode="sequential" if sequential else "ray", workers=1 if sequential else workers,
                 address=address, wall_s=time.monotonic() - t0)
    text = report(fleet)
    (out / "fleet.md").write_text(text + "\n")
    tmp = out / "fleet.json.tmp"
    tmp.write_text(json.dumps(fleet, indent=2, default=float))
    os.replace(tmp, out / "fleet.json")
    print(text)
    print(f"\nwrote {out / 'fleet.json'}, {out / 'fleet.md'}")
    return fleet


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``fleet`` subcommand's arguments (``onboard.cli`` adds the subparser)."""
    p.add_argument("recordings", nargs="+", help="MCAP recordings written by sim or run, or folders of them")
    p.add_argument("--address", help="an existing Ray cluster (default: local Ray on this machine)")
    p.add_argument("--variant", action="append", default=[],
                   help='comma-separated section.key=value overrides, e.g. "perception.smoothing=0"; '
                        "repeat for a sweep (the recorded configuration always runs, as default)")
    p.add_argument("--out", default="out/fleet", help="output directory (default: out/fleet)")
    p.add_argument("--workers", type=int, default=2, help="tasks in flight (local Ray: its CPUs); default 2")
    p.add_argument("--sequential", action="store_true", help="no Ray: one task after the other here")
    p.add_argument("--model", help="every replay starts from this model (model.safetensors) instead of empty")
    p.add_argument("--fleet-prior", metavar="MODEL",
                   help="every replay keeps MODEL as its frozen fleet prior (learner.fleet_prior, docs/fleet-model.md)")
    p.add_argument("--ship-project", action=argparse.BooleanOptionalAction, default=None,
                   help="send the project's packages to the Ray workers (runtime_env); default: with --address")


def exit_code(fleet: dict[str, Any]) -> int:
    """0: every task ok; 3: some truncated or failed, the others replayed; 2: none replayed."""
    statuses = [r["status"] for r in fleet["recordings"]]
    if all(s == "ok" for s in statuses):
        return EXIT_OK
    return EXIT_PARTIAL if any(s != "failed" for s in statuses) else EXIT_NOTHING_REPLAYED


def main(args: argparse.Namespace) -> int:
    """Run the ``fleet`` subcommand; returns its exit code (:func:`exit_code`)."""
    from onboard.config.variants import parse_variant

    variants = {}
    for text in args.variant:
        variants[text] = parse_variant(text)
    fleet = run_fleet(args.recordings, args.out, variants=variants, workers=args.workers, address=args.address,
                      sequential=args.sequential, model=args.model, fleet_prior=args.fleet_prior,
                      ship_project=args.ship_project)
    return exit_code(fleet)
