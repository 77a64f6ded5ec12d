"""``python -m onboard replay`` trusts a recording only after checking it: a truncated one replays
as far as it goes (exit 3), corrupt or foreign files are refused in one line (exit 2), and every
option works."""
from __future__ import annotations

import json

import pytest
from mcap.writer import Writer

from onboard.cli import main
from onboard.config.vehicle import Config, to_dict
from onboard.recording.recorder import Recorder
from onboard.recording.source import check_recording
from onboard.simulation.drive import build_scene, direct_drive


@pytest.fixture(scope="module")
def recording(tmp_path_factory, shared_data):
    """A 4-second drive (frames at 2 Hz from t = 8 s) recorded in format 2, without outputs."""
    config = Config().replace(sim={"env_length_m": 12.0, "camera_fps": 2.0}, camera={"fps": 2.0})
    scene = build_scene(config, ycor_root=shared_data / "ycor" / "train")
    path = tmp_path_factory.mktemp("replay") / "drive.mcap"
    with Recorder(path, metadata={"config": json.dumps(to_dict(config)), "mode": "sim"}) as rec:
        for msg in direct_drive(scene, config, t_start=8.0, t_end=12.0):
            rec.write_input(msg)
    return path


def _run(argv, capsys):
    code = main(argv)
    err = capsys.readouterr().err
    return code, err


def _refused(argv, capsys, *words):
    code, err = _run(argv, capsys)
    assert code == 2, err
    assert "Traceback" not in err
    line = [ln for ln in err.splitlines() if ln.startswith("inbc-onboard: error:")]
    assert len(line) == 1 and all(w in line[0] for w in words), err
    return line[0]


def test_a_truncated_recording_replays_what_it_holds_and_exits_3(recording, tmp_path, capsys):
    data = recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    code, err = _run(["replay", str(cut), "--out", str(tmp_path / "out"), "--no-video"], capsys)
    assert code == 3, err
    assert "truncated (no footer)" in err and "recovered" in err and "Traceback" not in err
    full = check_recording(recording)
    part = check_recording(cut)
    assert not part.complete and 0 < part.inputs < full.inputs
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert 0 < summary["frames"] < 9 and summary["truncated"]


def test_a_chunk_failing_its_crc_is_refused(recording, tmp_path, capsys):
    data = bytearray(recording.read_bytes())
    data[len(data) // 2] ^= 0xFF  # inside a chunk's (JPEG) payload
    bad = tmp_path / "crc.mcap"
    bad.write_bytes(bytes(data))
    _refused(["replay", str(bad)], capsys, "crc.mcap", "corrupt recording")  # LZ4 or MCAP checksum
    assert not (tmp_path / "replay").exists()


@pytest.mark.parametrize("content, words", [
    (b"this is not a recording\n", ("not an MCAP recording",)),
    (b"", ("not an MCAP recording",)),
    (b"\x89MCAP0\r\n" + b"\x01" + b"\xff" * 8 + b"garbage", ("corrupt recording",)),
])
def test_files_that_are_not_recordings_are_refused(tmp_path, capsys, content, words):
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    _refused(["replay", str(path)], capsys, "x.mcap", *words)


def test_a_recording_of_another_program_is_refused(tmp_path, capsys):
    path = tmp_path / "other.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="rosbag2")
        sid = w.register_schema(name="std_msgs/msg/String", encoding="ros2msg", data=b"string data")
        ch = w.register_channel(topic="/chatter", message_encoding="cdr", schema_id=sid)
        w.add_message(channel_id=ch, log_time=1, publish_time=1, data=b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00")
        w.finish()
    line = _refused(["replay", str(path)], capsys, "other.mcap", "not a recording of inbc-onboard")
    assert "rosbag2" in line


def test_missing_recording_and_bad_topics_file(recording, tmp_path, capsys):
    _refused(["replay", str(tmp_path / "missing.mcap")], capsys, "recording not found")
    toml = tmp_path / "topics.toml"
    toml.write_text('[camera]\ntopic = "/x"\n')
    _refused(["replay", str(tmp_path), "--topics", str(toml)], capsys, "topics.toml", "unknown input 'camera'")


def test_replay_no_video_writes_no_video_and_the_default_writes_one(recording, tmp_path, capsys):
    assert _run(["replay", str(recording), "--out", str(tmp_path / "a"), "--no-video"], capsys)[0] == 0
    assert not (tmp_path / "a" / "overlay.mp4").exists() and not (tmp_path / "a" / "overlay").exists()
    assert (tmp_path / "a" / "world_map.npz").exists() and (tmp_path / "a" / "world_map.png").exists()
    assert _run(["replay", str(recording), "--out", str(tmp_path / "b")], capsys)[0] == 0
    assert (tmp_path / "b" / "overlay.mp4").exists() or (tmp_path / "b" / "overlay").is_dir()
    # --model starts from the model the first replay saved
    assert _run(["replay", str(recording), "--out", str(tmp_path / "c"), "--no-video",
                 "--model", str(tmp_path / "a" / "model.safetensors")], capsys)[0] == 0


def test_replay_live_serves_while_it_replays(recording, tmp_path, capsys):
    assert _run(["replay", str(recording), "--out", str(tmp_path / "d"), "--no-video", "--live", "127.0.0.1:0"],
                capsys)[0] == 0
    assert json.loads((tmp_path / "d" / "summary.json").read_text())["frames"] > 0
    _refused(["replay", str(recording), "--live", "127.0.0.1:http"], capsys, "--live: expected HOST:PORT")
