"""One truth per setting: a field's metadata is enforced by its constructor, a configuration file
is refused with the same words, and the example file's comments are made from the metadata."""
from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

import pytest

from drivers.settings import SettingError, check_number
from drivers.settings_tables import key_of, table_fields
from estimation.estimator import EstimatorConfig
from onboard.config import example
from onboard.config.vehicle import DERIVED, Config, ConfigError, GridSection, load_config


def _ranged_scalars():
    """``(table, section default, field)`` of every scalar number with a range a file can set."""
    cfg = Config()
    tables = [(name, getattr(cfg, name)) for name in (f.name for f in table_fields(Config))]
    tables.append(("imu.limits", cfg.imu.limits))
    for table, obj in tables:
        if obj is None:
            continue
        hints = typing.get_type_hints(type(obj))
        for f in table_fields(type(obj)):
            if "range" in f.metadata and hints[f.name] in (int, float) and f.name not in DERIVED.get(table, {}):
                yield pytest.param(table, obj, f, hints[f.name], id=f"{table}.{f.name}")


@pytest.mark.parametrize("table, obj, f, hint", list(_ranged_scalars()))
def test_a_value_outside_the_range_is_refused_alike_by_constructor_and_file(tmp_path, table, obj, f, hint):
    lo, hi = f.metadata["range"]
    bad = hint(hi + max(abs(hi), 1))
    with pytest.raises(SettingError) as built:
        dataclasses.replace(obj, **{f.name: bad})
    assert str(built.value).startswith(f"{f.name}: {bad!r} is outside [")
    path = tmp_path / "v.toml"
    path.write_text(f"[{table}]\n{key_of(f)} = {bad!r}\n")
    with pytest.raises(ConfigError) as loaded:
        load_config(path)
    assert key_of(f) == f.name and str(loaded.value) == f"{path}: {table}.{built.value}"


def test_the_code_is_as_strict_as_the_file():
    """The ranges the file has always had now hold for code too (e.g. the wheel gate's probability)."""
    with pytest.raises(ValueError, match=r"gate_probability: 0.3 is outside \[0.5, 0.999999\]"):
        EstimatorConfig(gate_probability=0.3)
    with pytest.raises(ValueError, match=r"resolution_m: 1e-09 is outside \[0.01, 10\] \(m\)"):
        GridSection(resolution_m=1e-9)
    with pytest.raises(ValueError, match=r"^count: must be an integer, got 2.0$"):
        check_number("count", 2.0, integer=True)
    with pytest.raises(ValueError, match=r"^timeout_s: must be a finite number, got nan$"):
        check_number("timeout_s", float("nan"), positive=True)
    with pytest.raises(ValueError, match=r"^timeout_s: must be > 0, got 0$"):
        check_number("timeout_s", 0, positive=True)


def test_the_example_comments_are_the_metadata():
    text = example.EXAMPLE.read_text()
    assert example.render(text) == text, "run: python -m onboard.config.example"
    gate = "gate_probability = 0.999          # chi-square gate on each wheel's innovation (1 dof); [0.5, 0.999999]"
    assert gate in text.splitlines()


def test_a_drifted_comment_is_found_and_rewritten(tmp_path: Path, capsys):
    text = example.EXAMPLE.read_text()
    drifted = text.replace("(1 dof); [0.5, 0.999999]", "(1 dof); [0, 1]")
    assert drifted != text
    path = tmp_path / "vehicle.example.toml"
    path.write_text(drifted)
    assert example.main(["--check", str(path)]) == 1
    assert "comments differ from the metadata" in capsys.readouterr().err
    assert example.main([str(path)]) == 0 and path.read_text() == text
    assert example.main(["--check", str(path)]) == 0
    with pytest.raises(ValueError, match=r"^grid.cell_m: no field declares this key$"):
        example.render("[grid]\ncell_m = 0.1\n")


def test_the_earlier_name_of_the_wheels_table_still_loads_and_says_so(tmp_path: Path):
    from onboard.config.legacy import LegacyNameWarning

    old, new = tmp_path / "old.toml", tmp_path / "new.toml"
    old.write_text("[can]\ninterface = 'virtual'\nchannel = 'x'\nqueue_size = 7\n")
    new.write_text("[wheels]\ninterface = 'virtual'\nchannel = 'x'\nqueue_size = 7\n")
    with pytest.warns(LegacyNameWarning, match=r"^\[can\] is now called \[wheels\]; read as \[wheels\]"):
        cfg = load_config(old)
    assert cfg == load_config(new) and cfg.wheels.queue_size == 7
    both = tmp_path / "both.toml"
    both.write_text("[can]\nqueue_size = 7\n[wheels]\nqueue_size = 8\n")
    with pytest.raises(ConfigError, match=r"both.toml: \[can\] and \[wheels\]: \[can\] is the earlier name"):
        load_config(both)
    bad = tmp_path / "bad.toml"
    bad.write_text("[can]\nqueue_size = 0\n")
    refused = r"wheels.queue_size: 0 is outside \[1, 1000000\]"
    with pytest.warns(LegacyNameWarning), pytest.raises(ConfigError, match=refused):
        load_config(bad)


def test_a_recording_made_with_the_earlier_name_replays_without_a_warning(recwarn):
    from onboard.config.vehicle import config_from_dict, to_dict

    data = to_dict(Config())
    data["can"] = data.pop("wheels")
    assert config_from_dict(data, legacy=True) == Config()
    assert not [w for w in recwarn if "is now called" in str(w.message)]


def test_one_name_per_thing():
    import estimation.events
    import hil_mocks.vehicle
    import onboard.simulation.drive
    from drivers.messages import WheelSpeeds, WheelTicks

    sources = {cls.__dataclass_fields__["source"].default for cls in (WheelTicks, WheelSpeeds)}
    assert sources == {"wheels"}
    assert "wheels" in Config.__dataclass_fields__ and "can" not in Config.__dataclass_fields__
    assert not hasattr(estimation.events, "BumperConfig") and hasattr(estimation.events, "BumperEventConfig")
    drive = onboard.simulation.drive
    assert hasattr(drive, "SimulatedDrive") and not hasattr(drive, "SimulatedVehicle")
    assert hasattr(hil_mocks.vehicle, "VehicleSimulator")
