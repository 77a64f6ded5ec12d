"""The onboard configuration: validated TOML, errors that name the field."""
from pathlib import Path

import pytest

from onboard.config import Config, config_from_dict, load_config, to_dict

EXAMPLE = Path(__file__).resolve().parents[1] / "onboard" / "vehicle.example.toml"


def test_example_file_loads_and_matches_the_defaults():
    cfg = load_config(EXAMPLE)
    assert cfg == Config()  # the example documents every default
    assert cfg.learner.memories_s == (5.0, 100.0)
    assert cfg.perception.require_fresh == ("imu", "wheels", "bumper")


def test_overrides_and_int_for_float(tmp_path):
    path = tmp_path / "v.toml"
    path.write_text('[camera]\nfps = 10\n[learner]\nmemories_s = [2, 50.5]\n')
    cfg = load_config(path)
    assert cfg.camera.fps == 10.0 and isinstance(cfg.camera.fps, float)
    assert cfg.learner.memories_s == (2.0, 50.5)
    assert cfg.imu == Config().imu


@pytest.mark.parametrize("text, field", [
    ("[camera]\nfsp = 5\n", "camera.fsp"),
    ("[camera]\nfps = -1\n", "camera.fps"),
    ("[camera]\nfps = 'fast'\n", "camera.fps"),
    ("[learner]\nmemories_s = []\n", "learner.memories_s"),
    ("[learner]\nmemories_s = [5, 5]\n", "learner.memories_s"),
    ("[learner]\ncovariance_type = 'spherical'\n", "learner.covariance_type"),
    ("[learner]\nconsolidate = -1.0\n", "learner.consolidate"),
    ("[perception]\nsuperpixel_backend = 'watershed'\n", "perception.superpixel_backend"),
    ("[perception]\nhorizon_samples = -1\n", "perception.horizon_samples"),
    ("[perception]\nhorizon_margin_deg = 95.0\n", "perception.horizon_margin_deg"),
    ("[perception]\nposition_bins = -2\n", "perception.position_bins"),
    ("[perception]\nsmoothing = 1.0\n", "perception.smoothing"),
    ("[can]\ninterface = 'nope'\n", "can.interface"),
    ("[grid]\nx_max_m = -1.0\n", "grid.x_max_m"),
    ("[output]\nrecord = 1\n", "output.record"),
    ("[wheels]\nx = 1\n", "[wheels]"),
    ("camera = 5\n", "camera"),
])
def test_bad_values_name_the_field(tmp_path, text, field):
    path = tmp_path / "v.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        load_config(path)


def test_bad_toml_and_missing_calibration_file(tmp_path):
    path = tmp_path / "v.toml"
    path.write_text("[camera\n")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_config(path)
    with pytest.raises(ValueError, match="camera.camera_info: file not found"):
        config_from_dict({"camera": {"camera_info": str(tmp_path / "missing.yaml")}})


def test_replace_validates_and_round_trips():
    cfg = Config().replace(sim={"camera_fps": 2.0})
    assert cfg.sim.camera_fps == 2.0
    assert config_from_dict(to_dict(cfg)) == cfg
    with pytest.raises(ValueError, match="sim.camera_fps"):
        Config().replace(sim={"camera_fps": 0})


def test_cli_reports_bad_configuration_and_missing_recording(tmp_path, capsys):
    from onboard.cli import main

    bad = tmp_path / "v.toml"
    bad.write_text("[camera]\nfps = -3\n")
    assert main(["run", "--config", str(bad)]) == 2
    assert "camera.fps" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "missing.mcap")]) == 2
    assert "recording not found" in capsys.readouterr().err


def test_learner_options_reach_inbc():
    from onboard.pipeline import Pipeline
    from onboard.sim import default_camera

    cfg = Config().replace(learner={"covariance_type": "full", "consolidate": 0.0})
    pipe = Pipeline(cfg, default_camera(cfg))
    assert [(lr.model.covariance_type, lr.model.consolidate) for lr in pipe.learners] == [("full", 0.0)] * 2
    default = Pipeline(Config(), default_camera(Config()))
    assert all(lr.model.covariance_type == "auto" and lr.model.consolidate == 1.0 for lr in default.learners)
