"""What closing and fsyncing the recording's chunk at a period costs.

    python -m bench.recording_flush [--seconds 30] [--json recording_flush]

The same drive (the simulated vehicle's inputs from ``onboard.simulation.drive.direct_drive``: camera at
4 Hz, IMU 100 Hz, wheels, bumper, GNSS) is recorded once per flush period, the flush called at
each period of the drive's own clock (the recorder's flush thread, in a live run, flushes on
time for each input to be on the disk within ``output.record_flush_s`` of its arrival: in a
steady drive about every three quarters of it, so the default 1 s flushes every 0.75 s).
Reported per period: the file's size (and its overhead against no flush), its chunks, the
recorder's CPU time for the whole drive and the wall time spent in the flushes (``fsync``
included). Prints a markdown table, writes ``bench/results/<json>.json``.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from bench._common import SHARED_DATA, markdown_table, single_thread, write_json

PERIODS = (0.0, 2.0, 1.0, 0.75, 0.5, 0.25)


def record(messages: list, path: Path, period_s: float) -> dict:
    from onboard.recording.recorder import Recorder

    flush_wall = 0.0
    cpu = time.process_time()
    with Recorder(path, metadata={"mode": "sim"}, flush_s=0.0) as rec:
        next_flush = messages[0].t_host + period_s
        for msg in messages:
            rec.write_input(msg)
            if period_s and msg.t_host >= next_flush:
                next_flush += period_s
                t = time.perf_counter()
                with rec.sinks._lock:  # what the flush thread does (it was made with flush_s = 0: no thread)
                    rec.sinks.flusher.flush()
                flush_wall += time.perf_counter() - t
        flushes = rec.sinks.flusher.flushes
    cpu = time.process_time() - cpu
    from mcap.reader import make_reader

    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None  # a finished recording has its summary
        chunks = len(summary.chunk_indexes)
    return {"period_s": period_s, "bytes": path.stat().st_size, "chunks": chunks, "flushes": flushes,
            "cpu_s": round(cpu, 3), "flush_wall_s": round(flush_wall, 3)}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="of drive recorded per period")
    ap.add_argument("--json", default="recording_flush")
    args = ap.parse_args(argv)
    single_thread()
    from onboard.config.vehicle import Config
    from onboard.simulation.drive import build_scene, direct_drive

    config = Config()
    scene = build_scene(config, ycor_root=SHARED_DATA / "ycor" / "train")
    messages = list(direct_drive(scene, config, t_start=5.0, t_end=5.0 + args.seconds))
    rows = []
    with tempfile.TemporaryDirectory(prefix="recording_flush_") as tmp:
        for period in PERIODS:
            rows.append(record(messages, Path(tmp) / f"p{period}.mcap", period))
    base = rows[0]
    for r in rows:
        r["size_overhead_pct"] = round(100.0 * (r["bytes"] / base["bytes"] - 1.0), 2)
        r["cpu_overhead_pct"] = round(100.0 * (r["cpu_s"] / base["cpu_s"] - 1.0), 1)
    print(
        markdown_table(
            [
                "flush every (s)",
                "file (MB)",
                "size vs no flush",
                "chunks",
                "recorder CPU (s)",
                "CPU vs no flush",
                "in flushes (s, wall)",
            ],
            [
                [
                    "never (chunk size)" if not r["period_s"] else r["period_s"],
                    round(r["bytes"] / 1e6, 3),
                    f"{r['size_overhead_pct']:+.2f} %",
                    r["chunks"],
                    r["cpu_s"],
                    f"{r['cpu_overhead_pct']:+.1f} %",
                    r["flush_wall_s"],
                ]
                for r in rows
            ],
        )
    )
    path = write_json(args.json, {"seconds_of_drive": args.seconds, "messages": len(messages), "rows": rows,
                                  "note": "a shared 2-vCPU machine (7 engineers); CPU times are noisy"})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
