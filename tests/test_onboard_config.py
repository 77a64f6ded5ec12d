"""The onboard configuration: the rooms' own dataclasses through one loader; every key of the
example files is read, and every field of every section is in the example."""
import dataclasses
import re
import tomllib
from pathlib import Path

import pytest

from datasets.paths import SHARED_DATA
from drivers.can_wheels import SignalMapping
from drivers.vectornav import VectorNavConfig
from drivers.witmotion import WitMotionConfig
from estimation.estimator import EstimatorConfig
from estimation.vehicle import VehicleGeometry
from onboard.config.loader import key_of
from onboard.config.vehicle import SECTIONS, Config, ConfigError, config_from_dict, load_config, to_dict
from perception.features import FeatureConfig
from perception.footprint import FootprintConfig

ONBOARD = Path(__file__).resolve().parents[1] / "onboard"
EXAMPLE = ONBOARD / "vehicle.example.toml"
RAV4 = ONBOARD / "rav4.example.toml"


def rav4_example(tmp_path: Path) -> Path:
    """The RAV4 example, its DBC path pointed at wherever the shared data lives here."""
    text = RAV4.read_text().replace("../../shared/data", str(SHARED_DATA))
    path = tmp_path / "rav4.toml"
    path.write_text(text)
    return path


def _leaf_keys(table: dict, prefix: str = "") -> set[str]:
    out = set()
    for k, v in table.items():
        if isinstance(v, dict) and v:
            out |= _leaf_keys(v, f"{prefix}{k}.")
        else:
            out.add(f"{prefix}{k}")
    return out


def test_vehicle_example_is_every_default_and_lists_every_key():
    assert load_config(EXAMPLE) == Config()
    written = _leaf_keys(tomllib.loads(EXAMPLE.read_text()))
    expected = _leaf_keys(to_dict(Config()))  # every key the configuration reads
    assert expected == written


def test_example_changes_reach_every_key(tmp_path):
    """Each key of the example, set to another valid value, changes the loaded configuration."""
    text = EXAMPLE.read_text()
    base = Config()
    changed = 0
    for line in text.splitlines():
        m = re.match(r"^(\w+) = (\S+)", line)
        if not m or m.group(1) in ("protocol", "enabled", "mapping", "dbc", "bus_kwargs", "imu_to_base"):
            continue
        key, value = m.groups()
        if value in ("true", "false"):
            new = "false" if value == "true" else "true"
        elif value.startswith('"'):
            continue  # strings: choices and paths are tested below
        elif value.startswith("["):
            continue  # lists: below
        else:
            number = float(value)
            new = repr(number * 0.9 if number else 0.01) if "." in value else str(int(number) + 1)
        section = _section_of(text, line)
        cfg = _load_with(tmp_path, f"[{section}]\n{key} = {new}\n")
        assert cfg != base or to_dict(cfg) != to_dict(base), f"{section}.{key}"
        changed += 1
    assert changed > 120


#: another valid value for every key that is not a plain number or boolean (those are changed
#: generically above); the calibration files are in test_onboard_config_calibration.py
OTHER_VALUES = {
    "camera.source": '"1"',
    "imu.port": '"/dev/ttyS1"',
    "imu.frame": '"sensor"',
    "imu.limits.temp_c": "[-40.0, 85.0]",
    "imu.limits.pressure_kpa": "[10.0, 150.0]",
    "gnss.port": '"/dev/ttyS2"',
    "gnss.epoch_sentences": '["RMC"]',
    "bumper.port": '"/dev/ttyS3"',
    "wheels.channel": '"vcan0"',
    "wheels.interface": '"virtual"',
    "wheels.bus_kwargs": "{bitrate = 500000}",
    "wheels.dbc": '"DBC"',
    "wheels.encoder_message": '"ENCODERS_B"',
    "estimator.world_frame": '"enu"',
    "estimator.initial_speed": "1.5",
    "estimator.imu_to_base": "[[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]",
    "slip.per": '"side"',
    "footprint.event_width_m": "0.8",
    "features.hsv_bins": "[6, 3, 4]",
    "features.hsv_layout": '"hsv"',
    "features.lbp_mapping": '"uniform"',
    "features.lbp_interpolation": '"bilinear"',
    "features.color_backend": '"kornia"',
    "perception.superpixel_backend": '"slic"',
    "perception.presegment_worker": '"process"',
    "perception.position_block": '"row"',
    "perception.require_fresh": '["imu"]',
    "learner.memories_s": "[10.0]",
    "learner.representation": '"mean"',
    "learner.classifier": '"pu"',
    "learner.knn_weight": "0.25",
    "learner.knn_weight_gain": "2.0",
    "learner.split_growth": "0.5",
    "learner.fleet_prior": '"fleet.safetensors"',
    "learner.covariance_type": '"full"',
    "output.directory": '"elsewhere"',
    "output.model": '"m.safetensors"',
    "imu.protocol": '"witmotion"',
    "gnss.enabled": "false",
    "bumper.enabled": "false",
    "sim.route": '"T3,T1"',
    "sim.robot": '"small-diff"',
    "runtime.drivers": '"process"',
    "sim.textures": '"tune"',
}


def test_every_other_key_of_the_example_reaches_the_configuration(tmp_path):
    from drivers.can_protocol import ENCODER_DBC

    dbc = ENCODER_DBC.read_text().replace("WHEEL_ENCODERS", "ENCODERS_B")
    (tmp_path / "DBC").write_text(ENCODER_DBC.read_text())
    (tmp_path / "dbc_b.dbc").write_text(dbc)
    base = to_dict(Config())
    for key, value in OTHER_VALUES.items():
        *sections, name = key.split(".")
        extra = {"wheels.encoder_message": '\ndbc = "dbc_b.dbc"',
                 "bumper.enabled": '\n[perception]\nrequire_fresh = ["imu", "wheels"]'}.get(key, "")
        cfg = _load_with(tmp_path, f"[{'.'.join(sections)}]\n{name} = {value}{extra}\n")
        assert to_dict(cfg) != base, key
    written = {k for k in _leaf_keys(tomllib.loads(EXAMPLE.read_text()))
               if not isinstance(_get(tomllib.loads(EXAMPLE.read_text()), k), (int, float))}
    assert written - set(OTHER_VALUES) == {"calibration.camera_info", "calibration.extrinsics",
                                           "calibration.imu_bias", "calibration.wheel_radius", "wheels.mapping"}


def _get(table: dict, key: str):
    for part in key.split("."):
        table = table[part]
    return table


def _section_of(text: str, line: str) -> str:
    head = text[: text.index(line + "\n")]
    return re.findall(r"^\[([\w.]+)\]", head, re.M)[-1]


def _load_with(tmp_path: Path, text: str, name: str = "v.toml") -> Config:
    path = tmp_path / name
    path.write_text(text)
    return load_config(path)


def test_rav4_example_configures_the_toyota_dbc(tmp_path):
    cfg = load_config(rav4_example(tmp_path))
    assert cfg.wheels.mapping == SignalMapping("WHEEL_SPEEDS", ("WHEEL_SPEED_FL", "WHEEL_SPEED_FR",
                                                             "WHEEL_SPEED_RL", "WHEEL_SPEED_RR"), "km/h", 1.0)
    assert cfg.wheels.dbc_strict is False and cfg.wheels.dbc == SHARED_DATA / "dbc" / "_toyota_2017.dbc"
    assert (cfg.wheels.stale_timeout_s, cfg.wheels.queue_size) == (0.5, 4096)
    assert cfg.gnss is None and cfg.bumper is None
    assert cfg.perception.require_fresh == ("imu", "wheels")
    # the body reaches every part that needs it
    assert cfg.estimator.track_width == cfg.slip.track_width == 1.6
    assert (cfg.footprint.length_m, cfg.footprint.width_m, cfg.footprint.rear_overhang_m) == (4.6, 1.86, 1.0)
    assert cfg.wheels.wheel_radius_m == 0.36 and cfg.vehicle.wheelbase_m == 2.69
    assert (cfg.estimator.accel_noise, cfg.estimator.accel_bias_walk) == (0.3, 0.05)
    assert (cfg.camera.fps, cfg.imu.stale_timeout_s, cfg.imu.frame) == (20.0, 0.3, "base")
    written = {re.sub(r"^wheels.mapping.signals.*", "wheels.mapping.signals", k)
               for k in _leaf_keys(tomllib.loads(RAV4.read_text()))}
    assert written <= _leaf_keys(to_dict(cfg))


def test_the_rav4_dbc_strict_is_one_line_naming_the_fix(tmp_path):
    path = rav4_example(tmp_path)
    path.write_text(path.read_text().replace("strict = false", "strict = true"))
    with pytest.raises(ConfigError) as err:
        load_config(path)
    msg = str(err.value)
    assert "\n" not in msg and "wheels.dbc" in msg and "overlapping" in msg and "wheels.strict = false" in msg


def test_a_vehicle_dbc_without_mapping_or_with_a_wrong_signal_is_refused(tmp_path):
    dbc = SHARED_DATA / "dbc" / "_toyota_2017.dbc"
    with pytest.raises(ConfigError, match=r"wheels.encoder_message.*\[wheels.mapping\]"):
        _load_with(tmp_path, f'[wheels]\ndbc = "{dbc}"\nstrict = false\n')
    bad = (f'[wheels]\ndbc = "{dbc}"\nstrict = false\n[wheels.mapping]\nmessage = "WHEEL_SPEEDS"\n'
           'signals = ["WHEEL_SPEED_FL", "WHEEL_SPEED_FR", "WHEEL_SPEED_RL", "NOPE"]\n')
    with pytest.raises(ConfigError, match=r"wheels.mapping.*NOPE"):
        _load_with(tmp_path, bad)
    with pytest.raises(ConfigError, match=r"wheels.mapping.signals: needs exactly the keys fl, fr, rl, rr"):
        _load_with(tmp_path, f'[wheels]\ndbc = "{dbc}"\nstrict = false\n[wheels.mapping]\nmessage = 170\n'
                             '[wheels.mapping.signals]\nfl = "A"\n')
    with pytest.raises(ConfigError, match=r"wheels.mapping.message: required"):
        _load_with(tmp_path, f'[wheels]\ndbc = "{dbc}"\nstrict = false\n[wheels.mapping]\nunit = "km/h"\n')


def test_imu_protocol_selects_the_driver_config(tmp_path):
    cfg = _load_with(tmp_path, '[imu]\nprotocol = "witmotion"\nport = "/dev/ttyS3"\naccel_range_g = 8.0\n')
    assert type(cfg.imu) is WitMotionConfig
    assert (cfg.imu.port, cfg.imu.accel_range_g, cfg.imu.baudrate) == ("/dev/ttyS3", 8.0, 9600)
    assert to_dict(cfg)["imu"]["protocol"] == "witmotion"
    assert config_from_dict(to_dict(cfg)) == cfg
    assert type(Config().imu) is VectorNavConfig
    assert Config().replace(imu={"protocol": "witmotion", "port": "/dev/ttyS3", "accel_range_g": 8.0}) == cfg
    assert Config().replace(imu=WitMotionConfig(port="/dev/ttyS3", accel_range_g=8.0)) == cfg
    assert Config().replace(gnss=None).gnss is None
    with pytest.raises(ConfigError, match=r"imu.protocol: must be one of 'vectornav', 'witmotion'"):
        _load_with(tmp_path, '[imu]\nprotocol = "xsens"\n')
    with pytest.raises(ConfigError, match=r"imu.accel_range_g: unknown key"):
        _load_with(tmp_path, '[imu]\naccel_range_g = 8.0\n')  # a WitMotion key for the VectorNav


def test_one_declaration_no_default_disagrees():
    cfg, body = Config(), VehicleGeometry()
    from hil_mocks.vehicle import VehicleGeometry as SimGeometry

    assert SimGeometry is VehicleGeometry
    fp = FootprintConfig()
    assert (fp.length_m, fp.width_m, fp.rear_overhang_m) == (body.length_m, body.width_m, body.rear_overhang_m)
    assert EstimatorConfig().track_width == body.track_m
    assert cfg.wheels.wheel_radius_m == body.wheel_radius_m and cfg.wheels.ticks_per_rev == body.ticks_per_rev
    # sections are the rooms' own presets, not copies of their fields
    assert cfg.estimator == EstimatorConfig.small_robot(track_width=body.track_m)
    assert cfg.features == FeatureConfig.realtime()
    # the defaults equal what the loader derives from an empty file
    assert config_from_dict({}) == cfg


def test_camera_keys_agree_with_the_camera_drivers_defaults(tmp_path):
    import inspect

    from drivers.camera import CameraDriver, ImageFolderSource, VideoCaptureSource
    from onboard.core.wiring import build_drivers, camera_model

    cam = Config().camera
    assert inspect.signature(CameraDriver).parameters["stale_timeout_s"].default == cam.stale_timeout_s
    assert inspect.signature(VideoCaptureSource).parameters["max_retries"].default == cam.max_retries
    assert inspect.signature(ImageFolderSource).parameters["loop"].default == cam.loop
    import cv2
    import numpy as np

    (tmp_path / "f").mkdir()
    cv2.imwrite(str(tmp_path / "f" / "0.png"), np.zeros((480, 640, 3), np.uint8))
    cfg = Config().replace(camera={"source": str(tmp_path / "f"), "loop": True, "stale_timeout_s": 2.5},
                           gnss={"enabled": False}, bumper={"enabled": False}, perception={"require_fresh": ["imu"]})
    drivers = build_drivers(cfg, None, camera=camera_model(cfg))
    assert set(drivers) == {"imu", "wheels", "camera"}
    assert drivers["camera"].source.loop is True and drivers["camera"]._watchdog.timeout_s == 2.5


def test_derived_keys_are_refused_where_they_would_be_declared_twice(tmp_path):
    with pytest.raises(ConfigError, match=r"footprint.length_m: set by vehicle.length_m"):
        _load_with(tmp_path, "[footprint]\nlength_m = 1.2\n")
    with pytest.raises(ConfigError, match=r"estimator.track_width: set by vehicle.track_m"):
        _load_with(tmp_path, "[estimator]\ntrack_width = 1.2\n")
    cfg = _load_with(tmp_path, "[vehicle]\nlength_m = 1.2\ntrack_m = 0.7\nticks_per_rev = 2048\n")
    assert cfg.footprint.length_m == 1.2 and cfg.estimator.track_width == cfg.slip.track_width == 0.7
    assert cfg.wheels.ticks_per_rev == 2048.0


def test_overrides_int_for_float_and_yaml(tmp_path):
    cfg = _load_with(tmp_path, "[camera]\nfps = 10\n[learner]\nmemories_s = [2, 50.5]\n")
    assert cfg.camera.fps == 10.0 and isinstance(cfg.camera.fps, float)
    assert cfg.learner.memories_s == (2.0, 50.5)
    assert cfg.imu == Config().imu
    y = _load_with(tmp_path, "camera:\n  fps: 10\nlearner:\n  memories_s: [2, 50.5]\n", "v.yaml")
    assert y == cfg


@pytest.mark.parametrize("text, field", [
    ("[camera]\nfsp = 5\n", "camera.fsp: unknown key"),
    ("[camera]\nfps = -1\n", "camera.fps: -1.0 is outside"),
    ("[camera]\nfps = 'fast'\n", "camera.fps: must be a number"),
    ("[learner]\nmemories_s = []\n", "learner: memories_s"),
    ("[learner]\nmemories_s = [5, 5]\n", "learner: memories_s"),
    ("[learner]\ncovariance_type = 'spherical'\n", "learner.covariance_type: must be one of"),
    ("[learner]\nconsolidate = -1.0\n", "learner.consolidate"),
    ("[perception]\nsuperpixel_backend = 'watershed'\n", "perception.superpixel_backend"),
    ("[footprint]\nhorizon_samples = -1\n", "footprint.horizon_samples"),
    ("[footprint]\nhorizon_margin_deg = 95.0\n", "footprint.horizon_margin_deg"),
    ("[perception]\nposition_bins = -2\n", "perception.position_bins"),
    ("[perception]\nposition_block = 'column'\n", "perception.position_block: must be one of"),
    ("[perception]\nposition_far_m = 1.0\n", "perception: position_far_m (1) must be beyond position_near_m (1)"),
    ("[perception]\nsmoothing = 1.0\n", "perception.smoothing"),
    ("[wheels]\ninterface = 'nope'\n", "wheels.interface: must be one of"),
    ("[grid]\nx_max_m = -1.0\n", "grid: x_max_m"),
    ("[output]\nrecord = 1\n", "output.record: must be true or false"),
    ("[features]\nlbp_mapping = 'x'\n", "features.lbp_mapping: must be one of"),
    ("[slip]\nper = 'axle'\n", "slip.per: must be one of"),
    ("[estimator]\nimu_to_base = [[1, 0], [0, 1]]\n", "estimator.imu_to_base[0]: must list 3 values"),
    ("[estimator]\nimu_to_base = [[0, 1, 0], [1, 0, 0], [0, 0, 1]]\n", "estimator: EstimatorConfig.imu_to_base"),
    ("[lidar]\nx = 1\n", "unknown section [lidar]"),
    ("camera = 5\n", "camera: must be a table"),
])
def test_bad_values_name_the_file_and_the_key(tmp_path, text, field):
    path = tmp_path / "v.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert str(err.value).startswith(f"{path}: ") and field in str(err.value) and "\n" not in str(err.value)


def test_relative_paths_are_from_the_config_file_and_missing_files_are_named(tmp_path):
    from calibration import default_camera_info

    (tmp_path / "cal").mkdir()
    (tmp_path / "cal" / "cam.yaml").write_text(Path(default_camera_info()).read_text())
    cfg = _load_with(tmp_path, '[calibration]\ncamera_info = "cal/cam.yaml"\n')
    assert cfg.calibration.camera_info == tmp_path / "cal" / "cam.yaml"
    with pytest.raises(ConfigError, match=r"calibration.camera_info: file not found: .*missing.yaml"):
        _load_with(tmp_path, '[calibration]\ncamera_info = "missing.yaml"\n')


def test_replace_validates_and_round_trips():
    cfg = Config().replace(sim={"camera_fps": 2.0}, vehicle={"track_m": 0.8})
    assert cfg.sim.camera_fps == 2.0 and cfg.estimator.track_width == 0.8
    assert config_from_dict(to_dict(cfg)) == cfg
    assert Config().replace(vehicle=VehicleGeometry(length_m=1.5)).footprint.length_m == 1.5
    with pytest.raises(ConfigError, match="sim.camera_fps"):
        Config().replace(sim={"camera_fps": 0})
    assert set(SECTIONS) == set(to_dict(Config()))


def test_every_field_of_every_section_is_a_key_or_derived():
    """No field of a section's dataclass is out of reach: each is a key of the example or is set
    from another key (DERIVED)."""
    from onboard.config.vehicle import DERIVED

    tables = to_dict(Config())
    for name in SECTIONS:
        value = getattr(Config(), name)
        for f in dataclasses.fields(value):
            if f.metadata.get("toml", True):
                assert key_of(f) in tables[name] or f.name in DERIVED.get(name, {}), f"{name}.{f.name}"


def test_an_enu_frame_without_gnss_is_refused_naming_both_keys(tmp_path):
    with pytest.raises(ConfigError, match=r"estimator.world_frame: 'enu' needs GNSS fixes, but \[gnss\] enabled"):
        _load_with(tmp_path, '[estimator]\nworld_frame = "enu"\n[gnss]\nenabled = false\n')
    assert _load_with(tmp_path, '[estimator]\nworld_frame = "enu"\n').estimator.world_frame == "enu"
    assert _load_with(tmp_path, "[gnss]\nenabled = false\n").gnss is None  # odom needs no fixes
