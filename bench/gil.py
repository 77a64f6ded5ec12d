"""Does the interpreter lock make the drivers late? A driver's wake-ups beside perception in a thread
of the same process, and beside the same perception in a process of its own.

    python -m bench.gil [--seconds 8] [--rounds 2]

A stand-in driver thread wakes at 100 Hz (the IMU's rate) and parses one VectorNav sentence per
wake-up with the real parser (``drivers.vectornav``); its lateness (wake-up time minus the time
it was due) is what a reader thread suffers. Beside it, three conditions, interleaved over
``--rounds``:

- ``alone``: nothing else in this process;
- ``perception thread``: the real pipeline (``onboard.core.pipeline.Pipeline.feed`` on a simulated
  drive's messages, frames included: superpixels, features, INBC, kNN) on a thread of this process,
  as the runtime runs it;
- ``perception process``: the same work in a forked process (a core's worth of CPU taken from
  the machine as before, but no lock shared with the driver).

The lock's share of the driver's lateness is the thread row less the process row. Prints a table
and writes ``bench/results/gil.json``. One torch thread.
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import threading
import time
from multiprocessing.process import BaseProcess
from typing import Any

import numpy as np

from bench._common import SHARED_DATA, markdown_table, single_thread, write_json

RATE_HZ = 100.0
PAYLOAD = "VNYMR,+010.071,-000.278,-000.160,+0.3309,+0.0216,+0.8900,-00.092,-00.015,-09.784,+0.000,-0.001,+0.001"


def _driver_lateness(seconds: float) -> np.ndarray:
    """Wake at RATE_HZ for ``seconds`` on this thread, parse a sentence each time; lateness in s."""
    from drivers.serial_port import nmea_sentence
    from drivers.vectornav import VectorNavConfig, VectorNavDriver

    driver = VectorNavDriver(VectorNavConfig(port="/dev/null"))  # never opened: feed() parses bytes
    line = nmea_sentence(PAYLOAD)
    late, period = [], 1.0 / RATE_HZ
    due = time.monotonic() + period
    end = due + seconds
    while due < end:
        time.sleep(max(0.0, due - time.monotonic()))
        late.append(time.monotonic() - due)
        driver.feed(line)
        due += period
    driver.sink.drain()
    return np.asarray(late)


def _messages(seconds: float) -> tuple[Any, Any, list[Any]]:
    from onboard.config.vehicle import Config
    from onboard.simulation.drive import build_scene, direct_drive

    cfg = Config().replace(sim={"env_length_m": 12.0, "camera_fps": 10.0}, camera={"fps": 10.0})
    scene = build_scene(cfg, ycor_root=SHARED_DATA / "ycor" / "train")
    return cfg, scene, list(direct_drive(scene, cfg, t_end=seconds))


def _perceive(cfg, scene, messages: list, stop, fed) -> None:
    """Feed the drive's messages to fresh pipelines until ``stop``; ``fed.value``: messages fed."""
    import torch

    from onboard.core.pipeline import Pipeline

    torch.set_num_threads(1)
    while not stop.is_set():
        pipe = Pipeline(cfg, scene.camera)
        for msg in messages:
            if stop.is_set():
                break
            pipe.feed(msg)
            fed.value += 1


def _condition(name: str, seconds: float, work: tuple) -> dict:
    stop, fed = (mp.Event(), mp.Value("q", 0)) if name == "perception process" else (threading.Event(), _Count())
    runner: threading.Thread | BaseProcess | None = None
    if name == "perception thread":
        runner = threading.Thread(target=_perceive, args=(*work, stop, fed), name="perception", daemon=True)
    elif name == "perception process":
        runner = mp.get_context("fork").Process(target=_perceive, args=(*work, stop, fed), daemon=True)
    if runner is not None:
        runner.start()
        time.sleep(1.0)  # the pipeline's first frames (the projector's warm-up) before the clock
    start_fed = fed.value
    load = os.getloadavg()[0]
    late = _driver_lateness(seconds) * 1e3
    rate = (fed.value - start_fed) / seconds
    stop.set()
    if runner is not None:
        runner.join(30)
        if isinstance(runner, mp.Process) and runner.is_alive():
            runner.kill()
    return {
        "condition": name,
        "lateness_ms_median": float(np.median(late)),
        "lateness_ms_p99": float(np.percentile(late, 99)),
        "lateness_ms_max": float(late.max()),
        "late_over_5ms_share": float(np.mean(late > 5.0)),
        "perception_messages_per_s": round(rate, 1),
        "load_avg_1min": round(load, 2),
    }


class _Count:
    value = 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=8.0, help="driver wake-ups measured per condition")
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args(argv)
    single_thread()
    work = _messages(20.0)
    rows = [dict(_condition(name, args.seconds, work), round=r + 1) for r in range(args.rounds)
            for name in ("alone", "perception thread", "perception process")]
    print("## A 100 Hz driver thread's lateness beside perception (one torch thread)\n")
    print(markdown_table(["round", "condition", "lateness median ms", "p99 ms", "max ms", "late > 5 ms",
                          "perception messages/s", "load avg (1 min)"],
                         [[r["round"], r["condition"], f"{r['lateness_ms_median']:.2f}", f"{r['lateness_ms_p99']:.1f}",
                           f"{r['lateness_ms_max']:.1f}", f"{r['late_over_5ms_share']:.1%}",
                           r["perception_messages_per_s"], r["load_avg_1min"]] for r in rows]))
    write_json("gil", {"rate_hz": RATE_HZ, "seconds": args.seconds, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
