"""What a SIGKILL loses of a recording: drives killed at random moments, then replayed.

    python -m bench.kill_recovery [--kills 20] [--duration 8] [--flush-s 1.0] [--seed 0] [--json kill_recovery]

Each kill runs ``python -m onboard sim`` (the simulated vehicle over the real drivers, recording
``drive.mcap`` with ``output.record_flush_s`` = ``--flush-s``), sends SIGKILL at a moment drawn
uniformly from the drive (after the world is built), and replays the file. The data lost
(``lost_s``) is the wall-clock time from the last input in the recording (what replay feeds the
pipeline) to the kill (log times are wall-clock, ``onboard.recording.recorder``): what the
replay does not hold of the seconds before the kill, which ``record_flush_s`` bounds. It is two
parts: ``unwritten_s``, from the file's last write (its modification time: a flush, or a chunk
the writer filled) to the kill; and ``behind_s``, from the newest input in the file to that
write: how old that input was when it reached the file, its wait in the live queue before the
runtime took (and recorded) it, at most what the pipeline spends on one frame, and in the
recorder until the flush, which the recorder schedules from each input's arrival
(``onboard.recording.chunk_flush``). ``lost_any_s`` counts from the last message of any topic.
Prints a markdown table (every kill, then median and maximum against the bound, ``--flush-s``)
and writes ``bench/results/<json>.json`` with the load average before and after.
"""
from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from bench._common import ROOT, markdown_table, write_json

#: how long a drive may take to build its world and open its recording (a shared 2-vCPU machine)
START_TIMEOUT_S = 240.0


def _wait_for_line(proc: subprocess.Popen, words: str, timeout_s: float) -> bool:
    """Read ``proc``'s stderr until a line holds ``words`` (true) or it ends / times out (false);
    the rest of stderr is drained in the background so the process never blocks on it."""
    found = threading.Event()

    def read() -> None:
        assert proc.stderr is not None  # started with stderr=PIPE
        for line in proc.stderr:
            if words in line:
                found.set()
    threading.Thread(target=read, daemon=True).start()
    return found.wait(timeout_s)


def last_log_time_s(recording: Path, topics: frozenset[str] | None = None) -> float | None:
    """The latest log time (wall-clock seconds) of the messages on ``topics`` (``None``: all) a
    recording holds, however it ends."""
    from onboard.recording.source import iter_messages

    last = None
    for topic, _schema, msg in iter_messages(recording):
        if topics is None or topic in topics:
            last = msg.log_time if last is None else max(last, msg.log_time)
    return None if last is None else last / 1e9


def kill_one(out: Path, after_s: float, *, duration_s: float, flush_s: float, seed: int = 0) -> dict[str, Any]:
    """One drive into ``out``, SIGKILLed ``after_s`` seconds after its world is ready, then replayed;
    returns the replay's exit code, what it said, and the seconds lost before the kill."""
    config = out / "kill.toml"
    out.mkdir(parents=True, exist_ok=True)
    config.write_text(f"[output]\nrecord_flush_s = {flush_s!r}\nvideo = false\n")
    argv = [sys.executable, "-m", "onboard", "sim", "--config", str(config), "--duration", str(duration_s),
            "--env-length", "12", "--seed", str(seed), "--out", str(out / "run")]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        if not _wait_for_line(proc, "world ready", START_TIMEOUT_S):
            raise RuntimeError(f"the drive did not start within {START_TIMEOUT_S:.0f} s")
        deadline = time.monotonic() + 60.0
        while not (out / "run" / "drive.mcap").exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)  # the recording opens as the devices start
        time.sleep(after_s)
        killed_at = time.time()
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(timeout=30)
    recording = out / "run" / "drive.mcap"
    replay = subprocess.run([sys.executable, "-m", "onboard", "replay", str(recording), "--no-video",
                             "--out", str(out / "replay")], cwd=ROOT, capture_output=True, text=True, timeout=600)
    said = [ln for ln in replay.stderr.splitlines() if "truncated" in ln or "error" in ln]
    from onboard.recording.source import INPUT_TOPICS

    readable = replay.returncode in (0, 3)
    last_input = last_log_time_s(recording, INPUT_TOPICS) if readable else None
    last_any = last_log_time_s(recording) if readable else None
    written = recording.stat().st_mtime_ns / 1e9  # the last write to the file (a flush or a chunk)

    def gap(a: float | None, b: float | None) -> float | None:
        return None if a is None or b is None else round(a - b, 3)
    return {"after_s": round(after_s, 2), "exit": replay.returncode, "bytes": recording.stat().st_size,
            "lost_s": gap(killed_at, last_input), "lost_any_s": gap(killed_at, last_any),
            "unwritten_s": gap(killed_at, written), "behind_s": gap(written, last_input),
            "said": said[-1] if said else ""}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--duration", type=float, default=8.0, help="each drive's length (s); the kill lands inside it")
    ap.add_argument("--flush-s", type=float, default=1.0, help="output.record_flush_s of the drives (the bound)")
    ap.add_argument("--seed", type=int, default=0, help="draws the kill moments")
    ap.add_argument("--json", default="kill_recovery")
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    load_before = os.getloadavg()
    rows = []
    with tempfile.TemporaryDirectory(prefix="kill_recovery_") as tmp:
        for i in range(args.kills):
            after = rng.uniform(1.0, args.duration - 1.0)
            rows.append(kill_one(Path(tmp) / f"k{i:02d}", after, duration_s=args.duration, flush_s=args.flush_s))
            print(f"kill {i + 1}/{args.kills}: {rows[-1]}", file=sys.stderr, flush=True)
    replayed = sum(r["exit"] in (0, 3) for r in rows)
    summary = {"kills": len(rows), "replayed": replayed, "bound_s": args.flush_s}
    for key in ("lost_s", "unwritten_s", "behind_s"):
        values = sorted(r[key] for r in rows if r[key] is not None)
        summary[key] = {"median": values[len(values) // 2] if values else None, "max": values[-1] if values else None,
                        "n": len(values), "within_bound": sum(v <= args.flush_s for v in values)}
    print(
        markdown_table(
            ["kill", "after (s)", "replay exit", "file (bytes)", "lost (s)", "unwritten (s)", "behind (s)"],
            [
                [i + 1, r["after_s"], r["exit"], r["bytes"], r["lost_s"], r["unwritten_s"], r["behind_s"]]
                for i, r in enumerate(rows)
            ],
        )
    )
    print(f"\n{replayed}/{len(rows)} recordings replayed (output.record_flush_s = {args.flush_s} s)")
    print(markdown_table(["seconds before the kill", "median", "max", f"<= {args.flush_s} s"],
                         [[k, v["median"], v["max"], f"{v['within_bound']}/{v['n']}"]
                          for k, v in summary.items() if isinstance(v, dict)]))
    path = write_json(args.json, {"command": "python -m bench.kill_recovery " + " ".join(argv or sys.argv[1:]),
                                  "duration_s": args.duration, "summary": summary, "kills": rows,
                                  "load_avg_1_5_15": {"before": [round(v, 2) for v in load_before],
                                                      "after": [round(v, 2) for v in os.getloadavg()]},
                                  "note": "a shared 2-vCPU machine (7 engineers); timings are noisy"})
    print(f"wrote {path}")


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    main()
