"""Configuration limits: every numeric key has a physical range, derived sizes are checked
before anything is allocated, device names are validated, and unreadable files give one line
naming the file and the key; the command line prints it without a traceback and exits 2."""
from __future__ import annotations

import dataclasses
import subprocess
import sys
import tracemalloc
import typing
from pathlib import Path

import pytest

from drivers.can_wheels import SignalMapping
from drivers.vectornav import ImuLimits
from onboard.config.vehicle import DERIVED, IMU_PROTOCOLS, SECTIONS, Config, ConfigError, load_config

ROOT = Path(__file__).resolve().parents[1]


def _numeric(hint) -> bool:
    if hint in (int, float):
        return True
    return any(_numeric(a) for a in typing.get_args(hint) if a is not Ellipsis and a is not type(None))


def _numeric_fields(cls, prefix, skip=()):
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if not f.metadata.get("toml", True) or f.name in skip:
            continue
        if _numeric(hints[f.name]):
            yield f"{prefix}.{f.name}", f


def test_every_numeric_key_has_a_physical_range():
    classes = [(name, type(getattr(Config(), name)), DERIVED.get(name, {})) for name in SECTIONS
               if getattr(Config(), name) is not None]
    classes += [(f"imu[{k}]", cls, {}) for k, cls in IMU_PROTOCOLS.items()]
    classes += [("imu.limits", ImuLimits, {}), ("wheels.mapping", SignalMapping, {})]
    missing, seen = [], 0
    for prefix, cls, derived in classes:
        for key, f in _numeric_fields(cls, prefix, derived):
            seen += 1
            lo_hi = f.metadata.get("range")
            if lo_hi is None or not all(isinstance(b, (int, float)) and abs(b) < 1e300 for b in lo_hi):
                missing.append(key)
    assert seen > 130 and not missing, missing


def write(tmp_path: Path, text: str | bytes, name: str = "v.toml") -> Path:
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


@pytest.mark.parametrize("text, message", [
    ("[grid]\nresolution_m = 1e-9\n", "grid.resolution_m: 1e-09 is outside [0.01, 10] (m)"),
    ("[grid]\nresolution_m = 0.01\nx_max_m = 200.0\ny_half_m = 100.0\n", "cells (at most 1,000,000)"),
    ("[sim]\nenv_length_m = 1e9\n", "sim.env_length_m: 1000000000.0 is outside [5.5, 1000] (m)"),
    ("[sim]\nseed = -1\n", "sim.seed: -1 is outside [0, 4294967295]"),
    ("[camera]\nfps = nan\n", "camera.fps: must be a finite number"),
    ("[learner]\nmax_pending_samples = 1000000000\n", "learner.max_pending_samples"),
    ("[footprint]\nhorizon_s = 600\n[perception]\nlabel_fps = 120\n[camera]\nfps = 120\n",
     "keeps 108,002 frames (at most 2,000)"),
    ("[perception]\nrequire_fresh = ['imu', 'lidar']\n",
     "perception.require_fresh[1]: must be one of 'imu', 'wheels', 'bumper', 'gnss', 'camera', 'cmd_vel', got 'lidar'"),
    ("[perception]\nrequire_fresh = ['imu', 'gnss']\n[gnss]\nenabled = false\n",
     "perception.require_fresh: 'gnss' is listed but [gnss] enabled = false"),
    ("[wheels]\nqueue_size = 0\n", "wheels.queue_size: 0 is outside [1, 1000000]"),
    ("[imu]\nbaudrate = 0\n", "imu.baudrate: 0 is outside [300, 4000000] (baud)"),
])
def test_impossible_values_are_refused_before_allocating(tmp_path, text, message):
    path = write(tmp_path, text)
    tracemalloc.start()
    try:
        with pytest.raises(ConfigError) as err:
            load_config(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert str(err.value).startswith(f"{path}: ") and message in str(err.value), str(err.value)
    assert "\n" not in str(err.value) and peak < 50e6  # nothing the size of the request was allocated


def nested(depth: int, yaml: bool = False) -> str:
    if yaml:
        return "sim: " + "[" * depth + "]" * depth + "\n"
    return "[sim]\nseed = " + "[" * depth + "]" * depth + "\n"


@pytest.mark.parametrize("name, content, message", [
    ("v.toml", nested(100_000), "nested deeper"),
    ("v.yaml", nested(100_000, yaml=True), "nested deeper"),
    ("v.toml", nested(40), "nested deeper than 6 levels"),
    ("v.yaml", nested(40, yaml=True), "nested deeper than 6 levels"),
    ("v.toml", b"[sim]\nseed = 1\n# caf\xe9\n", "line 3: not UTF-8 text (byte 0xe9)"),
    ("v.toml", "[camera\n", "not valid TOML"),
    ("v.yaml", "camera: [1, 2\n", "not valid YAML"),
    ("v.yaml", "- 1\n- 2\n", "the top level must be a table"),
])
def test_unreadable_files_are_one_line_naming_the_file(tmp_path, name, content, message):
    path = write(tmp_path, content, name)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert str(err.value).startswith(f"{path}: ") and message in str(err.value), str(err.value)
    assert "\n" not in str(err.value)


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(ConfigError, match=r"missing.toml: configuration file not found$"):
        load_config(tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match=r"is a folder"):
        load_config(tmp_path)


@pytest.mark.parametrize("content, message", [
    (None, "configuration file not found"),
    (nested(100_000), "nested deeper"),
    (b"\xff\xfe[sim]\n", "not UTF-8"),
    ("[sim]\nseed = -1\n", "sim.seed"),
    ("[grid]\nresolution_m = 1e-9\n", "grid.resolution_m"),
    ("[perception]\nrequire_fresh = ['lidar']\n", "perception.require_fresh"),
])
def test_the_command_line_prints_one_line_and_exits_2(tmp_path, capsys, content, message):
    from onboard.cli import main

    path = tmp_path / "v.toml"
    if content is not None:
        write(tmp_path, content)
    for argv in (["run", "--config", str(path)], ["sim", "--config", str(path)]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"inbc-onboard: error: {path}: ") and message in err and "\n" not in err, err
        assert "Traceback" not in err


def test_a_separate_process_exits_2_without_a_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "onboard", "run", "--config", str(tmp_path / "none.toml")],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip() == f"inbc-onboard: error: {tmp_path / 'none.toml'}: configuration file not found"


def test_a_moved_key_is_refused_with_its_new_place_and_read_from_old_recordings():
    from onboard.config.vehicle import config_from_dict

    with pytest.raises(ConfigError, match=r"perception\.label_horizon_s: moved to footprint\.horizon_s"):
        config_from_dict({"perception": {"label_horizon_s": 4.0}})
    old = {"perception": {"label_horizon_s": 4.0, "min_coverage": 0.7, "color_backend": "kornia"},
           "camera": {"camera_info": ""}, "imu": {"rate_hz": 50.0}}
    cfg = config_from_dict(old, legacy=True)
    assert cfg.footprint.horizon_s == 4.0
    assert cfg.footprint.min_coverage == cfg.footprint.event_min_coverage == 0.7
    assert cfg.features.color_backend == "kornia" and cfg.sim.imu_rate_hz == 50.0
