"""The onboard colour path's HSV conversion, 640x480, one thread: OpenCV, Kornia, and torch integers.

    python -m bench.hsv [--reps 50]

Rows, interleaved (each rep times all three on the same frame, so a busy machine slows them alike):

- ``opencv uint8``: ``cv2.cvtColor(RGB2HSV_FULL)`` on the uint8 frame (``features.color_backend =
  "opencv"``, the real-time preset);
- ``kornia float``: the frame to a ``[0, 1]`` float tensor and ``kornia.color.rgb_to_hsv``
  (``color_backend = "kornia"``);
- ``torch uint8``: :func:`perception.hsv.rgb_to_hsv_u8`, OpenCV's result exactly in torch integers.

Prints the median and p90 ms of each and writes ``bench/results/hsv.json``. One torch and one
OpenCV thread.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from bench._common import markdown_table, single_thread, write_json


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=50)
    args = ap.parse_args(argv)
    single_thread()
    import cv2
    import kornia
    import torch

    from perception.hsv import rgb_to_hsv_u8

    cv2.setNumThreads(1)
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    ways = {
        "opencv uint8": lambda: cv2.cvtColor(frame, cv2.COLOR_RGB2HSV_FULL),
        "kornia float": lambda: kornia.color.rgb_to_hsv(
            torch.from_numpy(frame).permute(2, 0, 1)[None].to(torch.float32).div_(255.0)),
        "torch uint8": lambda: rgb_to_hsv_u8(torch.from_numpy(frame).permute(2, 0, 1)),
    }
    times: dict[str, list[float]] = {name: [] for name in ways}
    load = os.getloadavg()[0]
    with torch.inference_mode():
        for fn in ways.values():
            fn()  # warm
        for _ in range(args.reps):
            for name, fn in ways.items():
                t0 = time.perf_counter()
                fn()
                times[name].append(1e3 * (time.perf_counter() - t0))
    rows = [{"way": name, "ms_median": float(np.median(t)), "ms_p90": float(np.percentile(t, 90))}
            for name, t in times.items()]
    print("## HSV of a 640x480 frame, one thread\n")
    print(markdown_table(["conversion", "median ms", "p90 ms"],
                         [[r["way"], f"{r['ms_median']:.2f}", f"{r['ms_p90']:.2f}"] for r in rows]))
    print(f"\nload average (1 min) {load:.2f} -> {os.getloadavg()[0]:.2f}")
    write_json(
        "hsv", {"reps": args.reps, "rows": rows, "load_avg_1min": [round(load, 2), round(os.getloadavg()[0], 2)]}
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
