"""Does replaying an exported rosbag2 give the recording's maps, and what does that take?

A 5-s simulated drive as a faulty run delivers it (:func:`with_faults`) is recorded with its
outputs, exported with ``export-ros2`` and replayed three ways beside the recording's own replay:
the bag as exported; without ``/camera/frame_index`` (the importer numbers the images itself);
with the header stamps read as host times (``inbc.host_time`` removed from ``custom_data``).
Prints, per way, the frames whose map differs and the samples; writes
``bench/results/ros2_bag_exactness.json``.

    python -m bench.ros2_bag_exactness
"""
from __future__ import annotations

import dataclasses
import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from bench._common import SHARED_DATA, markdown_table, single_thread, write_json
from drivers.messages import BumperState, CameraFrame, DeviceStatus, GnssFix, ImuSample, LinkState

__all__ = ["with_faults", "CONFIG_OVERRIDES", "main"]

CONFIG_OVERRIDES = {"sim": {"env_length_m": 12.0, "camera_fps": 2.0}, "camera": {"fps": 2.0},
                    "vehicle": {"length_m": 1.2, "width_m": 0.7}}


def with_faults(messages: list) -> list:
    """The drive as a faulty run delivers it: two camera frames dropped (their indices missing),
    the IMU arriving three samples to a read (host times repeat), the IMU stale from 10.0 to 11.5 s
    (labelling paused), a bumper press at 10.0 s, a GNSS fix and a GNSS link change."""
    from onboard.core.frames import FrameTruth

    frames = [m for m in messages if isinstance(m, CameraFrame)]
    dropped = {frames[3].frame_id, frames[4].frame_id}
    out: list[Any] = []
    burst: list[Any] = []
    for m in messages:
        if isinstance(m, (CameraFrame, FrameTruth)) and m.frame_id in dropped:
            continue
        if isinstance(m, ImuSample):
            burst.append(m)
            if len(burst) == 3:
                out += [dataclasses.replace(s, t_host=burst[-1].t_host) for s in burst]
                burst = []
            continue
        if isinstance(m, BumperState) and 10.0 <= m.t_host < 10.3:
            m = dataclasses.replace(m, mask=1)
        out.append(m)
    for extra in (DeviceStatus(t_host=11.5, device="imu", state=LinkState.OK),
                  DeviceStatus(t_host=10.0, device="imu", state=LinkState.STALE, detail="no message for 0.3 s"),
                  GnssFix(t_host=9.0, lat=40.44, lon=-79.94, alt=280.0, fix_quality=1, num_sats=9, hdop=0.9,
                          valid=True),
                  DeviceStatus(t_host=9.5, device="gnss", state=LinkState.STALE)):
        out.insert(next(i for i, m in enumerate(out) if m.t_host >= extra.t_host), extra)
    return out


def record(root: Path) -> Path:
    """The faulty drive recorded (with its outputs) to ``root/drive.mcap``."""
    from onboard.config.vehicle import Config, to_dict
    from onboard.core.pipeline import Pipeline
    from onboard.recording.recorder import Recorder
    from onboard.report.outputs import RunOutputs
    from onboard.run.runtime import process
    from onboard.simulation.drive import build_scene, direct_drive

    config = Config().replace(**CONFIG_OVERRIDES)
    scene = build_scene(config, ycor_root=SHARED_DATA / "ycor" / "train")
    pipe = Pipeline(config, scene.camera)
    outputs = RunOutputs(root / "live", [lr.name for lr in pipe.learners], video=False)
    path = root / "drive.mcap"
    with Recorder(path, metadata={"config": json.dumps(to_dict(config)), "mode": "sim"}, camera=scene.camera) as rec:
        for msg in with_faults(list(direct_drive(scene, config, t_start=8.0, t_end=13.0))):
            process(pipe, msg, rec, outputs)
    return path


def _frames(outs: list) -> list:
    from onboard.core.frames import FrameResult

    return [o for o in outs if isinstance(o, FrameResult)]


def main(argv: list[str] | None = None) -> dict[str, Any]:
    import yaml

    from onboard.recording.ros2 import export_ros2
    from onboard.run.replay import replay

    single_thread()
    root = Path(tempfile.mkdtemp(prefix="ros2_exact_"))
    try:
        path = record(root)
        reference: list = []
        ref = replay(path, root / "mcap", collect=reference, video=False)
        bag = export_ros2(path, root / "bag")
        no_index = root / "no_index.toml"
        no_index.write_text((bag / "topics.toml").read_text().replace('frame_index = "/camera/frame_index"\n', ""))
        headers = root / "bag_headers"
        shutil.copytree(bag, headers)
        meta = yaml.safe_load((headers / "metadata.yaml").read_text())
        del meta["rosbag2_bagfile_information"]["custom_data"]["inbc.host_time"]
        (headers / "metadata.yaml").write_text(yaml.safe_dump(meta))
        rows = []
        for way, folder, topics in (("as exported", bag, bag / "topics.toml"),
                                    ("without /camera/frame_index", bag, no_index),
                                    ("header stamps as host times", headers, headers / "topics.toml")):
            got: list = []
            summary = replay(folder, root / way.replace(" ", "_").replace("/", ""), collect=got, video=False,
                             topics=topics)
            differ = sum(not np.array_equal(a.grid, b.grid, equal_nan=True)
                         for a, b in zip(_frames(reference), _frames(got)))
            rows.append({"replay": way, "frames": len(_frames(got)), "maps_differing": differ,
                         "samples_same": summary["samples"] == ref["samples"]})
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(markdown_table(["replay", "frames", "maps differing", "samples the same"],
                         [[r["replay"], r["frames"], r["maps_differing"], r["samples_same"]] for r in rows]))
    result = {"rows": rows, "reference_frames": len(_frames(reference))}
    write_json("ros2_bag_exactness", result)
    return result


if __name__ == "__main__":
    main()
