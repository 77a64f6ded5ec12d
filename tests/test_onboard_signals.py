"""SIGTERM and SIGINT finish the session: ``python -m onboard sim`` stopped mid-drive closes the
recording (``replay`` of it exits 0), finalises the video, writes the model (it loads) and
``summary.json``, prints the summary, and exits 128 + the signal; checkpoints are written while
it drives and an orphan temporary file is removed at start."""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

import cv2
import pytest

from datasets.paths import PROJECT_ROOT
from onboard.config.vehicle import load_config
from onboard.core.persistence import load_model
from onboard.core.pipeline import Pipeline
from onboard.core.wiring import camera_model


def _python(*args: str, **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    return subprocess.Popen([sys.executable, "-m", "onboard", *args], cwd=PROJECT_ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


class Lines:
    """Reads a pipe on a thread, so neither pipe fills while the test waits."""

    def __init__(self, stream) -> None:
        self.lines: list[str] = []
        self._t = threading.Thread(target=lambda: self.lines.extend(stream), daemon=True)
        self._t.start()

    def text(self) -> str:
        self._t.join(10)
        return "".join(self.lines)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_stop_signal_mid_drive_finishes_the_session(tmp_path, sig, reap):
    out = tmp_path / "out"
    out.mkdir()
    orphan = out / ".model.safetensors.4194304.dead.inbc-partial"  # inbc.model_file's temporary name,
    orphan.write_bytes(b"left by a killed save")  # of a process that is gone (above the kernel's pid_max)
    config = tmp_path / "short.toml"
    config.write_text(f"""
[sim]
env_length_m = 8.0
max_duration_s = 60.0
camera_fps = 3.0
[camera]
fps = 3.0
[output]
directory = "{out}"
checkpoint_s = 2.0
""")
    proc = reap(_python("sim", "--config", str(config)))
    err, stdout = Lines(proc.stderr), Lines(proc.stdout)
    deadline = time.monotonic() + 150
    while time.monotonic() < deadline and proc.poll() is None:  # mid-drive: frames and samples in
        m = [re.search(r"frames (\d+).* \+(\d+)/", ln) for ln in list(err.lines)]
        if any(x and int(x.group(1)) >= 10 and int(x.group(2)) > 0 for x in m):
            break
        time.sleep(0.2)
    assert proc.poll() is None, err.text()
    proc.send_signal(sig)
    code = proc.wait(90)
    text = err.text()
    assert code == 128 + sig, text
    assert "Traceback" not in text and f"{signal.Signals(sig).name}: finishing the session" in text
    assert "left by an interrupted save" in text and not orphan.exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] >= 10 and summary["checkpoints"] >= 1 and summary["stopped_by_signal"]
    assert "| segment | memory |" in stdout.text()  # the summary was printed
    video = cv2.VideoCapture(str(out / "overlay.mp4"))
    ok, _ = video.read()
    assert ok and video.get(cv2.CAP_PROP_FRAME_COUNT) >= 10
    video.release()
    cfg = load_config(config)
    load_model(Pipeline(cfg, camera_model(cfg)), out / "model.safetensors")
    if sig == signal.SIGTERM:  # what systemd sends: the recording replays
        rep = reap(_python("replay", str(out / "drive.mcap"), "--out", str(tmp_path / "replay"), "--no-video"))
        rep_out, rep_err = rep.communicate(timeout=300)
        assert rep.returncode == 0, rep_err
        assert json.loads((tmp_path / "replay" / "summary.json").read_text())["frames"] == summary["frames"]
        _replay_stopped_by_sigterm(out / "drive.mcap", tmp_path / "replay-stopped", summary["frames"])


def _replay_stopped_by_sigterm(recording, out, frames: int) -> None:
    """SIGTERM in ``replay`` (in this process, so the signal lands mid-replay) finishes it too."""
    from onboard.cli import main

    previous = signal.signal(signal.SIGTERM, lambda *_: None)  # a late signal must not end pytest
    timer = threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGTERM))
    try:
        timer.start()
        code = main(["replay", str(recording), "--out", str(out), "--no-video"])
    finally:
        timer.cancel()
        timer.join()
        signal.signal(signal.SIGTERM, previous)
    assert code == 128 + signal.SIGTERM
    assert 0 < json.loads((out / "summary.json").read_text())["frames"] < frames
