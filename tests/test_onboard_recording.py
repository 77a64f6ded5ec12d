"""Recordings: standard schemas, wall-clock times, REP-105 frames; old recordings still replay;
split parts and a full disk; the live view speaks the Foxglove WebSocket protocol."""
from __future__ import annotations

import asyncio
import json
import struct
import time

import jsonschema
import numpy as np
import pytest
from legacy_recording import LegacyRecorder
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

from drivers.messages import CameraFrame
from onboard.config.vehicle import Config, to_dict
from onboard.core.frames import FrameResult
from onboard.core.wiring import build_pipeline
from onboard.recording.recorder import Recorder
from onboard.recording.sinks import parse_live
from onboard.recording.source import check_recording, read_inputs
from onboard.report.outputs import RunOutputs
from onboard.run.replay import replay
from onboard.run.runtime import process
from onboard.simulation.drive import build_scene, direct_drive


@pytest.fixture(scope="module")
def config() -> Config:
    return Config().replace(sim={"env_length_m": 12.0, "camera_fps": 2.0}, camera={"fps": 2.0})


@pytest.fixture(scope="module")
def drive(config, shared_data):
    """A short drive's messages (6 s, 12 frames) and its scene."""
    scene = build_scene(config, ycor_root=shared_data / "ycor" / "train")
    return scene, list(direct_drive(scene, config, t_start=8.0, t_end=14.0))


def _record(config, scene, messages, path, recorder_cls=Recorder, **kw):
    """Run the pipeline on ``messages`` while recording; returns the live outputs."""
    pipe = build_pipeline(config, scene.camera, scored=True)
    outputs = RunOutputs(path.parent / f"{path.stem}-live", [lr.name for lr in pipe.learners], video=False)
    meta = {"config": json.dumps(to_dict(config)), "mode": "sim"}
    rec = recorder_cls(path, metadata=meta, **kw)
    live: list = []
    with rec:
        for msg in messages:
            live += process(pipe, msg, rec, outputs)
    return live


@pytest.fixture(scope="module")
def recorded(config, drive, tmp_path_factory):
    scene, messages = drive
    path = tmp_path_factory.mktemp("rec") / "drive.mcap"
    live = _record(config, scene, messages, path, camera=scene.camera, footprint=config.footprint)
    return path, live


def _maps(outs):
    return [o for o in outs if isinstance(o, FrameResult)]


def _same_maps(a, b):
    a, b = _maps(a), _maps(b)
    assert len(a) == len(b) > 5
    for x, y in zip(a, b):
        assert x.t == y.t
        for name in x.p:
            np.testing.assert_array_equal(x.p[name], y.p[name])


def _summary(path):
    with path.open("rb") as f:
        return make_reader(f).get_summary()


def test_every_channel_has_a_foxglove_schema_or_an_embedded_project_schema(recorded):
    path, _ = recorded
    summary = _summary(path)
    topics = {}
    for ch in summary.channels.values():
        s = summary.schemas[ch.schema_id]
        topics[ch.topic] = s.name
        if s.name.startswith("foxglove."):
            assert (s.encoding, ch.message_encoding) == ("protobuf", "protobuf"), ch.topic
            assert s.data  # the FileDescriptorSet travels with the file
        else:
            assert s.name.startswith("inbc.") and s.encoding == "jsonschema" and ch.message_encoding == "json"
            jsonschema.Draft202012Validator.check_schema(json.loads(s.data))
    assert topics["/camera"] == topics["/overlay"] == "foxglove.CompressedImage"
    assert topics["/traversability/grid"] == "foxglove.Grid"
    assert topics["/camera/calibration"] == "foxglove.CameraCalibration"
    assert topics["/tf"] == "foxglove.FrameTransforms" and topics["/pose"] == "foxglove.PoseInFrame"
    assert topics["/imu"] == "inbc.ImuSample" and topics["/metrics"] == "inbc.FrameMetrics"
    # every JSON message is valid against the schema embedded with its channel
    with path.open("rb") as f:
        for schema, _channel, message in make_reader(f).iter_messages():
            if schema.encoding == "jsonschema":
                jsonschema.validate(json.loads(message.data), json.loads(schema.data))


def test_log_times_are_wall_clock_and_tf_holds_the_rep105_frames(recorded):
    path, _ = recorded
    info = check_recording(path)
    offset = int(info.metadata["clock_offset_ns"])
    # wall clock, not seconds since boot: the host's monotonic clock + its offset to the wall clock
    # (direct_drive's t_host is drive time, so the log times lie shortly after boot, in this year)
    assert abs(offset / 1e9 - (time.time() - time.monotonic())) < 60
    assert time.gmtime(info.t_first / 1e9).tm_year >= 2025
    decoders = DecoderFactory()
    pairs, checked = set(), 0
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.topic == "/imu":  # the monotonic stamp kept as a field
                assert json.loads(message.data)["t_host"] == pytest.approx((message.log_time - offset) / 1e9, abs=1e-9)
                checked += 1
            if channel.topic == "/tf":
                tfs = decoders.decoder_for("protobuf", schema)(message.data)
                pairs |= {(t.parent_frame_id, t.child_frame_id) for t in tfs.transforms}
                cam = next(t for t in tfs.transforms if t.child_frame_id == "camera")
                assert cam.translation.z > 0.3  # the camera sits above the ground
    assert pairs == {("odom", "base_link"), ("base_link", "camera")}
    assert checked > 100


def test_grid_carries_the_probability_and_rgba_in_odom(recorded):
    path, live = recorded
    decoders = DecoderFactory()
    with path.open("rb") as f:
        grids = [decoders.decoder_for("protobuf", s)(m.data) for s, c, m in make_reader(f).iter_messages()
                 if c.topic == "/traversability/grid"]
    last, result = grids[-1], _maps(live)[-1]
    assert last.frame_id == "odom" and [f.name for f in last.fields] == [
        "p_traversable",
        "red",
        "green",
        "blue",
        "alpha",
    ]
    cells = np.frombuffer(last.data, dtype=[("p", "<f4"), ("rgba", "u1", 4)]).reshape(-1, last.column_count)
    np.testing.assert_array_equal(cells["p"], result.grid.T)
    assert (cells["rgba"][..., 3] == np.where(np.isfinite(result.grid.T), 200, 0)).all()


def test_the_world_map_around_the_vehicle_is_recorded_in_odom(recorded):
    """/traversability/map: each WorldMapView the feed produced, p and RGBA, its corner in odom."""
    from onboard.core.world_map import WorldMapView

    path, live = recorded
    views = [o for o in live if isinstance(o, WorldMapView)]
    decoders = DecoderFactory()
    with path.open("rb") as f:
        grids = [decoders.decoder_for("protobuf", s)(m.data) for s, c, m in make_reader(f).iter_messages()
                 if c.topic == "/traversability/map"]
    assert len(grids) == len(views) >= 1
    last, view = grids[-1], views[-1]
    assert last.frame_id == "odom" and last.cell_size.x == view.resolution_m
    assert (last.pose.position.x, last.pose.position.y) == (view.x_min, view.y_min)
    cells = np.frombuffer(last.data, dtype=[("p", "<f4"), ("rgba", "u1", 4)]).reshape(-1, last.column_count)
    np.testing.assert_array_equal(cells["p"], view.p.T)
    assert np.isfinite(view.p).sum() > 100


def test_replay_gives_the_live_outputs(recorded, tmp_path):
    path, live = recorded
    again: list = []
    replay(path, tmp_path / "replay", collect=again, video=False)
    _same_maps(live, again)


def test_a_recording_written_by_the_format_1_writer_still_replays(config, drive, recorded, tmp_path):
    scene, messages = drive
    old = tmp_path / "old.mcap"
    live_old = _record(config, scene, messages, old, recorder_cls=LegacyRecorder)
    assert check_recording(old).format == "1"
    again: list = []
    summary = replay(old, tmp_path / "replay", collect=again, video=False)
    _same_maps(live_old, again)
    assert summary["truncated"] == []
    # format 1 kept exact float stamps, format 2 whole nanoseconds: the same drive, the same maps
    _same_maps(recorded[1], again)


def test_split_parts_replay_like_one_file(config, drive, recorded, tmp_path):
    scene, messages = drive
    path = tmp_path / "drive.mcap"
    rec_live = _record(config, scene, messages, path, split_bytes=400_000)
    parts = sorted(tmp_path.glob("drive-*.mcap"))
    assert len(parts) >= 3 and not path.exists()
    assert [check_recording(p).metadata["part"] for p in parts] == [str(i) for i in range(len(parts))]
    assert sum(1 for p in parts for _ in read_inputs(p)) == sum(1 for _ in read_inputs(recorded[0]))
    again: list = []
    replay(parts[::-1], tmp_path / "replay", collect=again, video=False)  # put in order by their metadata
    _same_maps(rec_live, again)


def test_recording_stops_before_the_disk_fills_and_the_run_goes_on(config, drive, tmp_path):
    scene, messages = drive
    free = iter([10**9] * 4 + [10**6] * 10**6)  # plenty for four looks (one a second), then 1 MB
    warnings: list[str] = []
    path = tmp_path / "drive.mcap"
    live = _record(config, scene, messages, path, min_free_bytes=50 * 10**6, disk_free=lambda p: next(free),
                   warn=warnings.append)
    assert len(warnings) == 1 and warnings[0].startswith("recording stopped: 1 MB free")
    info = check_recording(path)
    assert info.complete and 0 < info.inputs < len(messages)  # closed with its footer, before the end
    assert len(_maps(live)) == sum(isinstance(m, CameraFrame) for m in messages)  # the run went on


def test_parse_live():
    assert parse_live("") == ("127.0.0.1", 8765)
    assert parse_live("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_live(":0") == ("127.0.0.1", 0)
    with pytest.raises(ValueError, match="--live"):
        parse_live("host:port")
    from onboard.cli import _parser

    assert _parser().parse_args(["sim", "--live"]).live == ""  # bare --live: the default address
    assert _parser().parse_args(["run", "--config", "v.toml", "--live", ":9000"]).live == ":9000"
    assert _parser().parse_args(["replay", "a.mcap", "b.mcap"]).live is None


def _frame_result(t: float) -> FrameResult:
    grid = np.full((20, 16), np.nan, np.float32)
    grid[5:, :] = np.linspace(0, 1, 15 * 16, dtype=np.float32).reshape(15, 16)
    return FrameResult(frame_id=0, t=t, image=np.zeros((4, 4, 3), np.uint8), segments=np.zeros((4, 4), np.int32),
                       p={"5s": np.zeros(1)}, grid=grid)


async def _subscribe(port: int, topics: list[str], publish) -> dict[str, tuple[dict, bytes]]:
    import websockets

    # the Foxglove WebSocket protocol: "foxglove.websocket.v1", named "foxglove.sdk.v1" by foxglove-sdk 0.30
    protocols = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=protocols) as ws:
        assert ws.subprotocol in protocols
        channels: dict[str, dict] = {}
        while not set(topics) <= set(channels):
            msg = json.loads(await asyncio.wait_for(ws.recv(), 10))
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": channels[t]["id"]} for i, t in enumerate(topics)]}))
        await asyncio.sleep(0.5)
        publish()
        got: dict[str, tuple[dict, bytes]] = {}
        while len(got) < len(topics):
            data = await asyncio.wait_for(ws.recv(), 10)
            if isinstance(data, bytes) and data[0] == 0x01:  # messageData: sub id, timestamp, payload
                sub, _ts = struct.unpack_from("<IQ", data, 1)
                got[topics[sub]] = (channels[topics[sub]], data[13:])
        return got


def test_live_view_serves_grid_and_camera_in_their_advertised_schemas(tmp_path):
    import base64

    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    rec = Recorder(tmp_path / "live.mcap", live=("127.0.0.1", 0))  # the file and the server at once
    try:
        def publish(t: float = 1.0) -> None:
            rec.write_input(CameraFrame(t_host=t, image=image, frame_id=0))
            rec.write_frame(_frame_result(t), (1.0, 2.0, 0.5), 0.5, 4.0, 0.25)

        publish(0.5)  # the channels exist (are advertised) once something was logged on them
        got = asyncio.run(_subscribe(rec.sinks.live_port, ["/traversability/grid", "/camera"], publish))
    finally:
        rec.close()
    assert check_recording(tmp_path / "live.mcap").topics == {"/camera/frame": "inbc.CameraFrameInfo",
                                                              "/camera": "foxglove.CompressedImage",
                                                              "/tf": "foxglove.FrameTransforms",
                                                              "/pose": "foxglove.PoseInFrame",
                                                              "/path": "foxglove.PosesInFrame",
                                                              "/traversability/grid": "foxglove.Grid"}
    for topic, (channel, payload) in got.items():
        assert channel["encoding"] == "protobuf" and channel["schemaEncoding"] == "protobuf"
        schema = Schema(id=1, name=channel["schemaName"], encoding="protobuf", data=base64.b64decode(channel["schema"]))
        msg = DecoderFactory().decoder_for("protobuf", schema)(payload)
        if topic == "/camera":
            assert channel["schemaName"] == "foxglove.CompressedImage" and msg.format == "jpeg"
            assert msg.data[:2] == b"\xff\xd8"
        else:
            assert channel["schemaName"] == "foxglove.Grid" and msg.column_count == 20 and msg.cell_stride == 8
            cells = np.frombuffer(msg.data, dtype=[("p", "<f4"), ("rgba", "u1", 4)]).reshape(-1, 20)
            np.testing.assert_array_equal(cells["p"], _frame_result(1.0).grid.T)


def test_the_layout_file_is_current_and_names_channels_of_a_recording(recorded):
    import importlib.util
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "layouts"
    spec = importlib.util.spec_from_file_location("make_layout", root / "make_layout.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    committed = json.loads((root / "inbc.json").read_text())
    assert committed == json.loads(module.layout().to_json())  # regenerate: python layouts/make_layout.py
    text = json.dumps(committed)
    named = set(re.findall(r'"(/[a-z_/]+)', text)) | set(re.findall(r'(/[a-z_/]+)\.auc', text))
    channels = {c.topic for c in _summary(recorded[0]).channels.values()} | {"/log"}  # /log: events only
    assert {"/camera", "/overlay", "/traversability/grid", "/path", "/metrics", "/log"} <= named <= channels


def test_a_disk_full_from_the_start_records_nothing_and_says_so(tmp_path):
    warnings: list[str] = []
    image = np.zeros((48, 64, 3), np.uint8)
    with Recorder(tmp_path / "drive.mcap", min_free_bytes=10**9, disk_free=lambda p: 10**6,
                  warn=warnings.append) as rec:
        frame = rec.write_input(CameraFrame(t_host=1.0, image=image, frame_id=0))
        assert frame.image.shape == image.shape  # the run goes on, fed what it would replay
    assert warnings and "recording stopped: 1 MB free" in warnings[0]
    assert not (tmp_path / "drive.mcap").exists() and rec.paths == []
