"""What a Foxglove user meets: the live server's handshake, URL and capabilities; the truth as an
image; the vehicle as a scene; the files attached to a recording; wall-clock stamps of a direct
drive; the overlay video in H.264 at the frames' own times."""
from __future__ import annotations

import asyncio
import json
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from drivers.messages import CameraFrame
from onboard.config.vehicle import Config
from onboard.core.frames import FrameTruth
from onboard.core.persistence import save_model
from onboard.core.pipeline import Pipeline
from onboard.recording.attachments import LAYOUT_NAME, read_attachments
from onboard.recording.live_view import announce
from onboard.recording.recorder import Recorder, recorder_for
from onboard.report.outputs import RunOutputs
from onboard.report.video import H264Writer, h264_available
from onboard.run.replay import replay
from onboard.run.runtime import process
from onboard.simulation.drive import build_scene, direct_drive

websockets = pytest.importorskip("websockets")


async def _handshake(port: int, protocols: list[str]) -> dict:
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=protocols, open_timeout=5) as ws:
        info = json.loads(await asyncio.wait_for(ws.recv(), 5))
        return {"subprotocol": ws.subprotocol, "info": info}


def test_the_live_server_prints_its_bound_url_and_speaks_only_the_sdk_subprotocol(tmp_path):
    rec = Recorder(tmp_path / "live.mcap", live=("127.0.0.1", 0))
    lines: list[str] = []
    try:
        announce(rec.sinks, lines.append)
        port = rec.sinks.live_port
        assert port > 0 and rec.sinks.live_url == f"ws://127.0.0.1:{port}"
        assert f"ws://127.0.0.1:{port}" in lines[0] and "inbc.json" in lines[0]
        assert "foxglove.websocket.v1" in lines[1] and str(tmp_path / "live.mcap") in lines[2]
        got = asyncio.run(_handshake(port, ["foxglove.sdk.v1"]))
        assert got["subprotocol"] == "foxglove.sdk.v1"
        assert got["info"]["op"] == "serverInfo" and got["info"]["capabilities"] == ["time"]
        with pytest.raises(websockets.exceptions.InvalidStatus) as refused:  # the documented refusal
            asyncio.run(_handshake(port, ["foxglove.websocket.v1"]))
        assert refused.value.response.status_code == 400
    finally:
        rec.close()


async def _time_after(port: int, publish) -> int:
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=5) as ws:
        await asyncio.wait_for(ws.recv(), 5)  # serverInfo
        publish()
        while True:
            data = await asyncio.wait_for(ws.recv(), 5)
            if isinstance(data, bytes) and data[0] == 0x02:  # time: u64 nanoseconds
                return int.from_bytes(data[1:9], "little")


def test_the_live_server_broadcasts_the_log_time_of_what_it_sends():
    rec = Recorder(None, live=("127.0.0.1", 0), clock_offset_ns=1_700_000_000 * 10**9)
    try:
        image = np.zeros((8, 8, 3), np.uint8)
        ns = asyncio.run(_time_after(rec.sinks.live_port, lambda: rec.write_input(
            CameraFrame(t_host=2.5, image=image, frame_id=0))))
    finally:
        rec.close()
    assert ns == 1_700_000_000 * 10**9 + 2_500_000_000


def _decoded(path, topic):
    with open(path, "rb") as f:
        return [(m.log_time, d) for _s, _c, m, d in make_reader(f, decoder_factories=[DecoderFactory()])
                .iter_decoded_messages(topics=[topic])]


def test_the_truth_is_an_image_and_the_vehicle_a_scene(tmp_path):
    from perception.footprint import FootprintConfig

    truth = np.full((6, 8), -1, np.int8)
    truth[3:, :4], truth[3:, 4:] = 1, 0
    with Recorder(tmp_path / "r.mcap") as rec:
        rec.write_input(FrameTruth(t_host=1.0, frame_id=0, traversable=truth, environment="T1"))
        rec.write_vehicle(1.0, FootprintConfig(length_m=2.0, width_m=1.0, rear_overhang_m=0.5))
        rec.write_vehicle(1.5, FootprintConfig())  # once a second
    [(_, image)] = _decoded(tmp_path / "r.mcap", "/truth/image")
    import cv2

    rgb = cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    assert image.format == "png" and rgb.shape == (6, 8, 3)
    assert tuple(rgb[0, 0]) == (128, 128, 128) and rgb[5, 0, 1] > 150 > rgb[5, 0, 0] and rgb[5, 7, 0] > 150
    [(_, scene)] = _decoded(tmp_path / "r.mcap", "/vehicle")
    ids = {e.id: e for e in scene.entities}
    assert set(ids) == {"vehicle", "footprint", "event_zone"}
    body = ids["vehicle"].cubes[0]
    assert ids["vehicle"].frame_id == "base_link" and ids["vehicle"].frame_locked
    assert (body.size.x, body.size.y, body.pose.position.x) == (2.0, 1.0, 0.5)
    xs = sorted({round(p.x, 6) for p in ids["footprint"].lines[0].points})
    assert xs == [-0.5, 1.5]


@pytest.fixture(scope="module")
def config() -> Config:
    return Config().replace(sim={"env_length_m": 12.0, "camera_fps": 2.0}, camera={"fps": 2.0})


@pytest.fixture(scope="module")
def prior_drive(config, shared_data, tmp_path_factory):
    """A recording made with a fleet prior (a model saved from a first drive), and that prior."""
    scene = build_scene(config, ycor_root=shared_data / "ycor" / "train")
    root = tmp_path_factory.mktemp("attach")
    first = Pipeline(config, scene.camera)
    for msg in direct_drive(scene, config, t_end=14.0):
        first.feed(msg)
    prior = save_model(first, root / "prior" / "merged.safetensors")
    cfg = config.replace(learner={"fleet_prior": str(prior)}, output={"directory": str(root / "run")})
    pipe = Pipeline(cfg, scene.camera)
    outputs = RunOutputs(root / "run", [lr.name for lr in pipe.learners], video=False)
    rec = recorder_for(cfg, root / "run", "sim", camera=scene.camera)
    with rec:
        for msg in direct_drive(scene, cfg, t_start=8.0, t_end=12.0):
            process(pipe, msg, rec, outputs)
    return rec.paths[0], prior


def test_a_recording_carries_its_layout_calibration_and_fleet_prior(prior_drive):
    from calibration import default_camera_info

    path, prior = prior_drive
    attached = read_attachments(path)
    assert set(attached) == {LAYOUT_NAME, "calibration/camera_info.yaml", "calibration/extrinsics.yaml",
                             "learner/fleet_prior.safetensors"}
    assert attached[LAYOUT_NAME] == (Path(__file__).resolve().parents[1] / "layouts" / "inbc.json").read_bytes()
    assert attached["calibration/camera_info.yaml"] == default_camera_info().read_bytes()
    assert attached["learner/fleet_prior.safetensors"] == prior.read_bytes()
    with open(path, "rb") as f:  # in the summary's index too (Foxglove lists them from there)
        assert {a.name for a in make_reader(f).iter_attachments()} == set(attached)


def test_replay_takes_the_attached_prior_when_the_prior_moved(prior_drive, tmp_path, capsys):
    path, prior = prior_drive
    before = replay(path, tmp_path / "before", video=False)
    moved = tmp_path / "elsewhere.safetensors"
    shutil.move(prior, moved)
    try:
        after = replay(path, tmp_path / "after", video=False)
    finally:
        shutil.move(moved, prior)
    err = capsys.readouterr().err
    assert f"learner.fleet_prior: {prior} not found; using the copy attached to the recording" in err
    assert (tmp_path / "after" / "attached" / "learner" / "fleet_prior.safetensors").read_bytes() == prior.read_bytes()
    assert after["samples"] == before["samples"] and after["rows"] == before["rows"]


def test_a_direct_drive_is_stamped_with_wall_clock_time(config, tmp_path):
    from onboard.fleet.drives import record_direct

    start = time.time_ns()
    record_direct(config.replace(sim={"max_duration_s": 1.0}), tmp_path / "d.mcap")
    with open(tmp_path / "d.mcap", "rb") as f:
        times = [m.log_time for _s, _c, m in make_reader(f).iter_messages(topics=["/imu"])]
    assert times and start <= times[0] <= time.time_ns() and times[-1] - times[0] < 1.1e9


@pytest.mark.skipif(not h264_available(), reason="PyAV without libx264")
def test_the_overlay_video_is_h264_at_the_frames_own_times(tmp_path):
    import av

    writer = H264Writer(tmp_path / "v.mp4", fps=4.0)
    times = [10.0, 10.7, 11.3, 12.0, 14.0]  # about 1.5 frames/s, with a gap
    for i, t in enumerate(times):
        writer.write(np.full((47, 63, 3), 40 * i, np.uint8), t)  # odd sizes: padded
    assert not (tmp_path / "v.mp4").exists()  # written under a temporary name until closed
    writer.close()
    with av.open(str(tmp_path / "v.mp4")) as c:
        stream = c.streams.video[0]
        shown = [round(float(f.time), 3) for f in c.decode(stream)]
        assert stream.codec_context.name == "h264" and stream.codec_context.pix_fmt == "yuv420p"
        assert (stream.codec_context.width, stream.codec_context.height) == (64, 48)
    assert shown == [round(t - times[0], 3) for t in times]


def test_a_run_with_live_port_0_prints_the_url_with_the_port_it_bound(tmp_path, capsys):
    cfg = Config().replace(output={"record": False, "directory": str(tmp_path)})
    rec = recorder_for(cfg, tmp_path, "run", live=("127.0.0.1", 0))
    try:
        port = rec.sinks.live_port
        err = capsys.readouterr().err
    finally:
        rec.close()
    assert port > 0 and f"[onboard] live view: ws://127.0.0.1:{port};" in err and "recording:" not in err
