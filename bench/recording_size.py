"""Size of a recording per minute of drive, per topic: a recording as it is, and its inputs
recorded again by today's writer (with the outputs a live run writes: grid, overlay, /tf, ...).

    python -m bench.recording_size RECORDING [--json recording_size]

The same inputs go through a fresh pipeline (``onboard.run.runtime.process``, as a live run records
them), so both files hold the same frames: the figures compare formats, not drives. Prints a
markdown table (MB per minute of log time, per topic) and writes ``bench/results/<json>.json``.
"""
from __future__ import annotations

import argparse
import json
import tempfile
from collections import defaultdict
from pathlib import Path
from typing import Any

from bench._common import markdown_table, single_thread, write_json


def topic_bytes(path: Path) -> tuple[dict[str, int], float]:
    """Message bytes per topic and the log-time span (s) of a recording."""
    from onboard.recording.source import iter_messages

    sizes: dict[str, int] = defaultdict(int)
    t = []
    for topic, _schema, msg in iter_messages(path):
        sizes[topic] += len(msg.data)
        t.append(msg.log_time)
    return dict(sizes), (max(t) - min(t)) / 1e9


def rerecord(src: Path, dst: Path) -> None:
    from onboard.config.vehicle import Config, config_from_dict
    from onboard.core.camera_setup import camera_model
    from onboard.core.pipeline import Pipeline
    from onboard.recording.recorder import Recorder
    from onboard.recording.source import check_recording, read_inputs
    from onboard.report.outputs import RunOutputs
    from onboard.run.runtime import process

    info = check_recording(src)
    cfg = config_from_dict(json.loads(info.metadata["config"]), legacy=True) if "config" in info.metadata else Config()
    camera = camera_model(cfg)
    pipe = Pipeline(cfg, camera)
    outputs = RunOutputs(dst.parent / "outputs", [lr.name for lr in pipe.learners], video=False)
    with Recorder(dst, metadata={**info.metadata}, camera=camera) as rec:
        for msg in read_inputs(src, info.format):
            process(pipe, msg, rec, outputs)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("recording")
    ap.add_argument("--json", default="recording_size")
    args = ap.parse_args(argv)
    single_thread()
    src = Path(args.recording)
    with tempfile.TemporaryDirectory() as tmp:
        dst = Path(tmp) / "again.mcap"
        rerecord(src, dst)
        files = {"as recorded": (src.stat().st_size, *topic_bytes(src)),
                 "today's writer": (dst.stat().st_size, *topic_bytes(dst))}
    rows = [[name, f"{size / 1e6:.1f}", f"{span:.1f}", f"{size / 1e6 / (span / 60):.1f}"]
            for name, (size, _t, span) in files.items()]
    print(markdown_table(["file", "MB", "log span (s)", "MB per minute"], rows))
    topics = sorted({t for _s, sizes, _span in files.values() for t in sizes})
    print()
    print(markdown_table(["topic", *[f"{n} (MB/min)" for n in files]],
                         [[t, *[f"{sizes.get(t, 0) / 1e6 / (span / 60):.2f}" for _s, sizes, span in files.values()]]
                          for t in topics]))
    result = {name: {"bytes": size, "span_s": span, "mb_per_min": size / 1e6 / (span / 60), "topic_bytes": sizes}
              for name, (size, sizes, span) in files.items()}
    write_json(args.json, {"recording": str(src), "files": result})
    return result


if __name__ == "__main__":
    main()
