"""The drivers beside the pipeline: threads of its process against a process of their own
(``[runtime] drivers``), measured on the real executable.

    python -m bench.drivers_process [--seconds 20] [--rounds 2] [--fps 10] [--load 0 1]

``python -m hil_mocks`` serves the IMU (100 Hz, VectorNav) and the bumper on pseudo-terminals and
the encoder ECU (50 Hz) on ``udp_multicast``, from a process of its own, so the emulators' timing
is not this measurement's; the camera is a folder of 640x480 YCOR frames at ``--fps`` (looped).
Each row runs ``python -m onboard run --config ... --duration --seconds`` against them, with
``runtime.drivers = "threads"`` or ``"process"``, interleaved over ``--rounds``, optionally beside
``--load`` CPU-bound processes (:func:`bench.loop.busy`). From the run's recording and summary:

- **wheel lateness**: each ``WheelSpeeds``'s host stamp less its ECU time, less the run's smallest
  such difference: how long after the frame was sent the driver's reader stamped it (median,
  p99, max). The ECU's clock is its own; over 20 s its drift is far below these figures.
- **IMU gaps**: the largest gaps between consecutive IMU samples' host stamps (p99, max; 10 ms
  is the device's period).
- the stale events the drivers counted, the frames processed per second, and the frame-to-map
  latency median.

Prints a table (medians over the rounds) and writes ``bench/results/drivers_process.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from bench._common import SHARED_DATA, markdown_table, write_json
from datasets.paths import PROJECT_ROOT

MODES = ("threads", "process")


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}


def camera_folder(root: Path, n: int = 60) -> Path:
    """``n`` YCOR frames at 640x480 (the default calibration's size) as PNG files."""
    import cv2

    from datasets import ycor

    out = root / "frames"
    out.mkdir()
    ycor_root = SHARED_DATA / "ycor" / "train"
    for i, f in enumerate(ycor.list_frames(ycor_root)[:n]):
        rgb, _ = ycor.load_frame(ycor_root, f, size=(640, 480))
        cv2.imwrite(str(out / f"{i:03d}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return out


def start_emulators(fragment: Path) -> subprocess.Popen[str]:
    """``python -m hil_mocks`` serving the devices, ready (its configuration fragment written)."""
    proc = subprocess.Popen([sys.executable, "-m", "hil_mocks", "--devices", "imu,bumper,wheels", "--imu-rate", "100",
                             "--can-rate", "50", "--print-config", str(fragment), "--duration", "3600"],
                            cwd=PROJECT_ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout or ()), daemon=True).start()
    deadline = time.monotonic() + 90
    while not any(ln.startswith("ready ") for ln in lines):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError("python -m hil_mocks did not become ready")
        time.sleep(0.1)
    return proc


def one_run(root: Path, fragment: Path, frames: Path, mode: str, seconds: float, fps: float, load: int) -> dict:
    from bench.loop import busy
    from drivers.messages import ImuSample, WheelSpeeds
    from onboard.recording.source import read_inputs

    out = Path(tempfile.mkdtemp(dir=root))
    config = out / "vehicle.toml"
    config.write_text(fragment.read_text() + f"""
[gnss]
enabled = false
[camera]
source = "{frames}"
fps = {fps}
loop = true
[output]
directory = "{out}"
video = false
[runtime]
drivers = "{mode}"
""")
    with busy(load):
        run = subprocess.run([sys.executable, "-m", "onboard", "run", "--config", str(config), "--duration",
                              str(seconds)], cwd=PROJECT_ROOT, env=_env(), capture_output=True, text=True,
                             timeout=seconds + 240)
    if run.returncode != 0:
        raise RuntimeError(f"onboard run ({mode}) exited {run.returncode}: {run.stderr[-2000:]}")
    summary = json.loads((out / "summary.json").read_text())
    inputs = list(read_inputs(out / "drive.mcap", images=False))
    wheels = np.array([m.t_host - m.t_device for m in inputs if isinstance(m, WheelSpeeds) and m.t_device is not None])
    late_ms = 1e3 * (wheels - wheels.min())
    imu_gaps_ms = 1e3 * np.diff([m.t_host for m in inputs if isinstance(m, ImuSample)])
    drivers = summary["drivers"]
    return {
        "mode": mode, "load": load,
        "wheel_late_ms": {"median": float(np.median(late_ms)), "p99": float(np.percentile(late_ms, 99)),
                          "max": float(late_ms.max())},
        "imu_gap_ms": {"p99": float(np.percentile(imu_gaps_ms, 99)), "max": float(imu_gaps_ms.max())},
        "stale_events": sum(int(d.get("stale_events", 0)) for d in drivers.values()),
        "fps": summary["fps"], "latency_ms_median": summary.get("latency_ms_median"),
        "wheel_messages": len(wheels), "imu_messages": int(len(imu_gaps_ms) + 1),
    }


#: the table's columns after the condition: (getter, format)
COLUMNS = (
    (lambda r: r["wheel_late_ms"]["median"], "{:.1f}"), (lambda r: r["wheel_late_ms"]["p99"], "{:.1f}"),
    (lambda r: r["wheel_late_ms"]["max"], "{:.1f}"), (lambda r: r["imu_gap_ms"]["p99"], "{:.1f}"),
    (lambda r: r["imu_gap_ms"]["max"], "{:.1f}"), (lambda r: r["stale_events"], "{:.0f}"),
    (lambda r: r["fps"], "{:.1f}"), (lambda r: r["latency_ms_median"] or float("nan"), "{:.0f}"),
)


def summary_cells(rows: list[dict]) -> list[str]:
    """The medians over ``rows`` (the rounds of one condition) of :data:`COLUMNS`."""
    return [fmt.format(float(np.median([get(r) for r in rows]))) for get, fmt in COLUMNS]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--fps", type=float, default=10.0, help="the camera folder's frame rate")
    ap.add_argument("--load", type=int, nargs="+", default=[0], metavar="N", help="busy processes beside each row")
    ap.add_argument("--json", default="drivers_process")
    args = ap.parse_args(argv)
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        frames, fragment = camera_folder(root), root / "hil.toml"
        emulators = start_emulators(fragment)
        try:
            for r in range(args.rounds):
                for load in args.load:
                    for mode in MODES if r % 2 == 0 else MODES[::-1]:
                        row = one_run(root, fragment, frames, mode, args.seconds, args.fps, load)
                        rows.append({**row, "round": r + 1})
                        print(f"round {r + 1}, load {load}, {mode}: wheels late {row['wheel_late_ms']['median']:.1f}"
                              f" / {row['wheel_late_ms']['p99']:.1f} / {row['wheel_late_ms']['max']:.1f} ms, "
                              f"IMU gap p99 {row['imu_gap_ms']['p99']:.1f} ms, {row['fps']} fps", flush=True)
        finally:
            emulators.terminate()
            emulators.wait(30)
    table = [[f"{load}", mode, *summary_cells([r for r in rows if r["mode"] == mode and r["load"] == load])]
             for load in args.load for mode in MODES]
    print(f"\nDrivers beside the pipeline, medians over {args.rounds} rounds ({args.seconds:g} s runs, camera "
          f"{args.fps:g} Hz)")
    print(markdown_table(["busy processes", "runtime.drivers", "wheel lateness median ms", "p99", "max",
                          "IMU gap p99 ms", "max", "stale events", "frames/s", "latency median ms"], table))
    path = write_json(args.json, {"seconds": args.seconds, "fps": args.fps, "rounds": rows,
                                  "load_average": os.getloadavg()[0]})
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
