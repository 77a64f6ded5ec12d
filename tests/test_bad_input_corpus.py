"""Every bad input of the corpus (``tests/bad_inputs.py``: corrupt models, recordings (to
``replay``, and with bad outputs to ``export-ros2``) and configurations) through the command
line: exit 2, one ``inbc-onboard: error:`` line naming the file and the problem, no traceback;
a sample of them in a separate process as well."""
from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest
from bad_inputs import config_corpus, export_corpus, model_corpus, recording_corpus

from onboard.cli import main
from onboard.config.vehicle import Config, to_dict
from onboard.recording.recorder import Recorder
from onboard.simulation.drive import build_scene, direct_drive


@pytest.fixture(scope="module")
def good(tmp_path_factory, shared_data):
    """A 6-second drive recorded, and the model its replay learned."""
    folder = tmp_path_factory.mktemp("corpus")
    config = Config().replace(sim={"env_length_m": 12.0, "camera_fps": 2.0}, camera={"fps": 2.0})
    scene = build_scene(config, ycor_root=shared_data / "ycor" / "train")
    recording = folder / "drive.mcap"
    with Recorder(recording, metadata={"config": json.dumps(to_dict(config)), "mode": "sim"}) as rec:
        for msg in direct_drive(scene, config, t_start=6.0, t_end=12.0):
            rec.write_input(msg)
    assert main(["replay", str(recording), "--out", str(folder / "out"), "--no-video"]) == 0
    model = folder / "out" / "model.safetensors"
    assert model.is_file()
    return {"recording": recording, "model": model}


def _one_line_refusal(code: int, err: str, words: tuple[str, ...]) -> None:
    assert code == 2, err
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.startswith("inbc-onboard: error:")]
    assert len(lines) == 1, err
    assert all(w in lines[0] for w in words), lines[0]


def _argv(kind: str, path, good, tmp_path) -> list[str]:
    if kind == "model":
        return ["replay", str(good["recording"]), "--model", str(path), "--no-video", "--out", str(tmp_path / "o")]
    if kind == "recording":
        return ["replay", str(path), "--no-video", "--out", str(tmp_path / "o")]
    if kind == "export":
        return ["export-ros2", str(path), str(tmp_path / "bag")]
    return ["run", "--config", str(path), "--duration", "1"]


def _corpus(good):
    return ([("model", *e) for e in model_corpus(good["model"])]
            + [("recording", *e) for e in recording_corpus(good["recording"])]
            + [("export", *e) for e in export_corpus()]
            + [("config", *e) for e in config_corpus()])


def test_every_bad_input_is_one_line_and_exit_2(good, tmp_path, capsys):
    failures = []
    corpus = _corpus(good)
    assert len(corpus) >= 40
    for kind, name, write, words in corpus:
        folder = tmp_path / re.sub(r"\W+", "_", name)
        folder.mkdir()
        path = write(folder)
        code = main(_argv(kind, path, good, folder))
        err = capsys.readouterr().err
        try:
            _one_line_refusal(code, err, words)
            assert not (folder / "bag").exists(), "a half-written bag was left"  # export: nothing left behind
        except AssertionError as exc:
            failures.append(f"{kind} / {name}: {exc}")
    assert not failures, "\n\n".join(failures)


@pytest.mark.parametrize("kind,index", [("model", 3), ("recording", 0), ("config", 5), ("export", 1)])
def test_a_separate_process_refuses_without_a_traceback(good, tmp_path, kind, index):
    entries = [e for e in _corpus(good) if e[0] == kind]
    _, name, write, words = entries[index]
    path = write(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "onboard", *_argv(kind, path, good, tmp_path)],
                          capture_output=True, text=True, timeout=300)
    _one_line_refusal(proc.returncode, proc.stderr, words)
