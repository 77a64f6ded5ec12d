"""Every command-line path ends in one line, never a traceback: an ``--out`` that is a file or
cannot be written, a ``--live`` address that cannot be served, SIGINT while the modules load;
SIGHUP finishes the session as SIGTERM does; ``summary.json`` holds the exit code the process
returns; a model that cannot be written is said, and the summary still written."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading

import pytest

from onboard.cli import main
from onboard.config.vehicle import Config, to_dict
from onboard.recording.recorder import Recorder
from onboard.run.replay import replay
from onboard.run.session import record_exit_code
from onboard.service.systemd import StopSignals
from onboard.simulation.drive import build_scene, direct_drive

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def recording(tmp_path_factory, shared_data):
    """A 4-second drive recorded (frames at 2 Hz)."""
    config = Config().replace(sim={"env_length_m": 12.0, "camera_fps": 2.0}, camera={"fps": 2.0})
    scene = build_scene(config, ycor_root=shared_data / "ycor" / "train")
    path = tmp_path_factory.mktemp("cli") / "drive.mcap"
    with Recorder(path, metadata={"config": json.dumps(to_dict(config)), "mode": "sim"}) as rec:
        for msg in direct_drive(scene, config, t_start=8.0, t_end=12.0):
            rec.write_input(msg)
    return path


def _one_line(code: int, err: str, *words: str) -> None:
    assert code == 2 and "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.startswith("inbc-onboard: error:")]
    assert len(lines) == 1 and all(w in lines[0] for w in words), err


def test_out_naming_a_file_or_an_unwritable_place_is_one_line(recording, tmp_path, capsys):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    _one_line(main(["replay", str(recording), "--out", str(a_file)]), capsys.readouterr().err,
              "--out", "a_file", "a file, not a folder")
    _one_line(main(["sim", "--out", "/proc/inbc-out", "--duration", "1"]), capsys.readouterr().err,
              "--out /proc/inbc-out", "cannot write there")


def test_a_live_address_that_cannot_be_served_is_one_line(recording, tmp_path, capsys):
    code = main(
        ["replay", str(recording), "--no-video", "--out", str(tmp_path / "o"), "--live", "no-such-host.invalid:0"]
    )
    _one_line(code, capsys.readouterr().err, "--live no-such-host.invalid:0", "cannot serve there")


def test_summary_json_holds_the_exit_code_returned(recording, tmp_path, capsys):
    cut = tmp_path / "cut.mcap"
    data = recording.read_bytes()
    cut.write_bytes(data[: len(data) * 3 // 4])
    assert main(["replay", str(cut), "--no-video", "--out", str(tmp_path / "o")]) == 3
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["exit_code"] == 3
    record_exit_code(tmp_path / "o" / "summary.json", 143)  # what main does after SIGTERM
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["exit_code"] == 143


def test_a_model_that_cannot_be_written_is_said_and_the_summary_still_written(recording, tmp_path, capsys):
    summary = replay(recording, tmp_path / "o", video=False,
                     overrides={"output": {"model": "/proc/inbc-no-such-folder/model.safetensors"}})
    assert summary["model"].startswith("not saved:")
    assert "model not saved" in capsys.readouterr().err
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["model"].startswith("not saved:")


def test_sighup_finishes_the_session_like_sigterm():
    with StopSignals() as signals:
        os.kill(os.getpid(), signal.SIGHUP)
        assert signals.stopping.wait(5.0)
    assert signals.exit_code == 128 + signal.SIGHUP


def test_sigint_while_the_modules_load_is_one_line_and_exit_130(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "onboard", "sim", "--out", str(tmp_path / "o")], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    timer = threading.Timer(1.0, proc.send_signal, args=(signal.SIGINT,))
    timer.start()
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        timer.cancel()
        proc.kill()
        proc.wait(timeout=30)
    assert proc.returncode == 130 and "Traceback" not in err, err
