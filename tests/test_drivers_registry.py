"""Drivers as plug-ins: the registry, make_driver, declared counters, one constructor."""
from __future__ import annotations

import inspect

import pytest

from drivers import registry
from drivers.base import Driver, DriverStats, MessageSink
from drivers.bumper import BumperDriver
from drivers.can_wheels import CanWheelsDriver
from drivers.gnss import GnssConfig, GnssDriver
from drivers.registry import DRIVERS, make_config, make_driver
from drivers.vectornav import VectorNavDriver
from drivers.witmotion import WitMotionDriver


@pytest.mark.parametrize(("name", "cls"), [("vectornav", VectorNavDriver), ("witmotion", WitMotionDriver),
                                           ("nmea", GnssDriver), ("bumper", BumperDriver),
                                           ("can_wheels", CanWheelsDriver)])
def test_every_registered_device_builds_from_a_table_into_a_shared_sink(name, cls):
    table = {"channel": "x", "interface": "virtual"} if name == "can_wheels" else {"port": "/dev/null"}
    sink = MessageSink()
    d = make_driver(name, table, sink)
    assert type(d) is cls and d.sink is sink and isinstance(d.config, cls.config_class)


def test_nested_tables_and_lists_become_config_types():
    d = make_driver("vectornav", {"port": "/dev/null", "limits": {"max_gyro_rps": 10.0}})
    assert d.config.limits.max_gyro_rps == 10.0
    assert make_config("nmea", {"port": "/dev/null", "epoch_sentences": ["RMC"]}).epoch_sentences == ("RMC",)
    mapped = make_config(
        "can_wheels",
        {
            "channel": "x",
            "interface": "virtual",
            "mapping": {
                "message": "WHEEL_ENCODERS",
                "signals": {"fl": "TICKS_FL", "fr": "TICKS_FR", "rl": "TICKS_RL", "rr": "TICKS_RR"},
                "unit": "rpm",
            },
        },
    )
    assert mapped.mapping.signals[0] == "TICKS_FL"


@pytest.mark.parametrize(
    ("name", "table", "message"),
    [
        ("gps", {}, "unknown device 'gps'; known: bumper, can_wheels, nmea, vectornav, witmotion"),
        ("vectornav", {"port": "/dev/null", "baud": 9600}, "vectornav.baud: unknown key (known: baudrate,"),
        ("vectornav", {}, "vectornav.port: required"),
        ("bumper", {"port": "/dev/null", "debounce_count": 0}, "bumper.debounce_count: 0 is outside [1, 1000]"),
        ("vectornav", {"port": "/dev/null", "limits": {"max_gyro_rps": -1}},
         "vectornav.limits.max_gyro_rps: -1.0 is outside"),
        ("can_wheels", {"channel": "x", "interface": "nope"}, "can_wheels.interface: must be one of 'canalystii',"),
    ],
)
def test_bad_tables_give_one_error_naming_the_device_and_field(name, table, message):
    with pytest.raises(ValueError) as info:
        make_driver(name, table)
    assert str(info.value).startswith(message)


def test_a_config_of_the_wrong_type_is_refused():
    with pytest.raises(ValueError, match="nmea: config must be a GnssConfig"):
        make_driver("nmea", object())
    with pytest.raises(ValueError, match="config must be a GnssConfig"):
        GnssDriver(object())


def test_register_adds_a_plug_in(monkeypatch):
    monkeypatch.setattr(registry, "DRIVERS", dict(DRIVERS))  # the registry is restored afterwards
    with pytest.raises(ValueError, match="unknown device 'vn100-alias'"):
        registry.driver_class("vn100-alias")
    registry.register("vn100-alias", "drivers.vectornav", "VectorNavDriver")
    assert registry.driver_class("vn100-alias") is VectorNavDriver
    assert registry.config_class("vn100-alias") is VectorNavDriver.config_class
    registry.register("broken", "drivers.base", "MessageSink")
    with pytest.raises(TypeError, match="not a Driver"):
        registry.driver_class("broken")
    with pytest.raises(ValueError, match="non-empty string"):
        registry.register("", "drivers.vectornav", "VectorNavDriver")


def test_subclasses_declare_counters_and_keep_the_base_stats_and_sink():
    d = CanWheelsDriver(make_config("can_wheels", {"channel": "x", "interface": "virtual", "queue_size": 7}))
    assert d.sink.stats is d.stats and d.sink.maxsize == 7 and d.name == "wheels"
    assert d.stats.fields[: len(DriverStats.FIELDS)] == DriverStats.FIELDS
    assert {"frames", "ignored", "stale_counters", "clock_resets"} <= set(d.stats.fields)
    g = GnssDriver(GnssConfig(port="/dev/null"))
    assert {"non_ascii", "bad_hemisphere", "bad_time", "bad_date"} <= set(g.stats.fields)
    assert g.sink.maxsize == 256 and g.name == "gnss"
    assert "frames" not in g.stats.fields and "bad_time" not in d.stats.fields


@pytest.mark.parametrize("cls", [VectorNavDriver, WitMotionDriver, GnssDriver, BumperDriver, CanWheelsDriver])
def test_no_driver_repeats_the_keyword_block(cls):
    # the options (name, callback, maxsize, sink, clock) are declared once, in Driver
    own = cls.__dict__.get("__init__")
    if own is not None:
        params = inspect.signature(own).parameters
        assert not {"callback", "maxsize", "sink"} & set(params)
    assert issubclass(cls, Driver) and cls.config_class is not None
