"""What a newcomer runs first: the README's commands as pasted, and a missing data folder told in
one line (exit 2) instead of a traceback."""
from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_missing_shared_data_is_one_line_and_exit_2(tmp_path):
    env = {**os.environ, "INBC_SHARED_DATA": str(tmp_path / "x"), "INBC_CACHE": str(tmp_path / "cache")}
    for args in (["sim", "--duration", "1"], ["sim", "--direct", "--duration", "1"]):
        proc = subprocess.run([sys.executable, "-m", "onboard", *args, "--out", str(tmp_path / "out")], env=env,
                              cwd=ROOT, capture_output=True, text=True, timeout=120)
        err = proc.stderr.strip().splitlines()
        assert proc.returncode == 2, proc.stderr
        assert err[-1] == (f"inbc-onboard: error: no YCOR frames (iid*/rgb.jpg, labels.png) under "
                           f"{tmp_path / 'x' / 'ycor' / 'train'}: the shared data must be beside the project "
                           "(../shared/data) or named by INBC_SHARED_DATA")
        assert "Traceback" not in proc.stderr


def test_the_console_lines_read_as_text():
    from types import SimpleNamespace

    from onboard.run.runtime import Runtime
    from onboard.run.session import fault_line

    assert fault_line({"imu_stall": 1, "bumper_unplug": 1, "can_garbage_frames": 60}) == \
        "faults injected: imu stall 1, bumper unplug 1, can garbage frames 60"
    pipeline = SimpleNamespace(stats=SimpleNamespace(samples_traversable=5, samples_non_traversable=2),
                               labelling_paused=False)
    runtime = Runtime(pipeline, sink=None, progress=None, clock=lambda: 0.0)
    runtime.stats.frames = 120
    assert "| frames 120 |" in runtime.line()  # nothing dropped: nothing said
    runtime.stats.frames_dropped = 2
    assert "| frames 120 (2 dropped) |" in runtime.line()


def _readme_commands() -> list[list[str]]:
    """Every command of the README's ``sh`` blocks, as the shell would split it (comments dropped)."""
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"^```sh\n(.*?)^```", text, flags=re.S | re.M)
    return [shlex.split(line, comments=True) for block in blocks for line in block.splitlines() if line.strip()]


def test_every_readme_command_runs_as_pasted_from_a_fresh_clone():
    """``make TARGET`` or the venv's Python (which ``make`` creates), a module that exists, options
    its parser takes; no pipeline, no usage brackets, no placeholder."""
    import importlib.util

    from calibration.__main__ import build_parser as calibration_parser
    from hil_mocks.__main__ import _parser as hil_parser
    from onboard.cli import _parser as onboard_parser

    parsers = {"onboard": onboard_parser, "calibration": calibration_parser, "hil_mocks": hil_parser}
    targets = set(re.findall(r"^([a-z][a-z-]*):", (ROOT / "Makefile").read_text(), flags=re.M))
    commands = _readme_commands()
    assert len(commands) > 20
    for argv in commands:
        assert not {"|", "&&", ";"} & set(argv) and not any(a.startswith("[") for a in argv), argv
        if argv[0] == "make":
            assert argv[1] in targets, argv
            continue
        assert argv[:2] == [".venv/bin/python", "-m"], argv  # the venv's Python, written out
        module = argv[2]
        assert importlib.util.find_spec(module) is not None, argv
        parser = parsers.get(module)
        if parser is not None and "--help" not in argv:
            parser().parse_args(argv[3:])  # SystemExit (a failed test) for an option that does not exist
