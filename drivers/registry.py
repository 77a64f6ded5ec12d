"""Drivers as plug-ins: a table from a device name to its driver class, and ``make_driver``.

Modelled on python-can's backend table (``can.interfaces.BACKENDS``: interface name ->
``(module, class name)``, imported on first use), so naming a device does not import every
driver's dependencies. Each driver class declares its configuration dataclass
(``config_class``), so the table needs no second column for it::

    from drivers.registry import make_driver
    imu = make_driver("vectornav", {"port": "/dev/ttyUSB0", "baudrate": 921600}, sink)

A configuration is either an instance of the driver's ``config_class`` or a table of its keys,
as read from TOML/YAML and built by the one builder, :func:`drivers.settings_tables.build`
(lists become tuples, nested tables nested config dataclasses, ``[wheels.mapping]`` a
``SignalMapping``). Bad input raises one ``ValueError`` naming the device and the key
(``bumper.debounce_count: 0 is outside [1, 1000]``). A new driver is added with :func:`register`.

The camera is not in the table: :class:`~drivers.camera.CameraDriver` is built from a frame
source (a device, a file or a folder), not from a configuration dataclass.
"""
from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any, Unpack

from drivers.base import DeliveryOptions, Driver, MessageSink
from drivers.settings_tables import build

__all__ = ["DRIVERS", "config_class", "driver_class", "make_config", "make_driver", "register"]

#: Device name -> (module, driver class name).
DRIVERS: dict[str, tuple[str, str]] = {
    "vectornav": ("drivers.vectornav", "VectorNavDriver"),
    "witmotion": ("drivers.witmotion", "WitMotionDriver"),
    "nmea": ("drivers.gnss", "GnssDriver"),
    "bumper": ("drivers.bumper", "BumperDriver"),
    "can_wheels": ("drivers.can_wheels", "CanWheelsDriver"),
}


def register(name: str, module: str, class_name: str) -> None:
    """Add (or replace) the driver ``module.class_name`` under ``name``."""
    if not name or not isinstance(name, str):
        raise ValueError(f"device name must be a non-empty string, got {name!r}")
    DRIVERS[name] = (module, class_name)


def driver_class(name: str) -> type[Driver]:
    """The driver class registered under ``name`` (imported now)."""
    try:
        module, class_name = DRIVERS[name]
    except KeyError:
        raise ValueError(f"unknown device {name!r}; known: {', '.join(sorted(DRIVERS))}") from None
    cls = getattr(importlib.import_module(module), class_name)
    if not (isinstance(cls, type) and issubclass(cls, Driver)):
        raise TypeError(f"{module}.{class_name} registered as {name!r} is not a Driver")
    return cls


def config_class(name: str) -> type:
    """The configuration dataclass of the driver registered under ``name``."""
    cls = driver_class(name).config_class
    if cls is None:
        raise TypeError(f"driver {name!r} declares no config_class")
    return cls


def make_config(name: str, values: Mapping[str, Any]) -> Any:
    """The driver's configuration from a mapping of its fields; ``ValueError`` names the field."""
    cls = config_class(name)
    if not isinstance(values, Mapping):
        raise ValueError(f"{name}: the configuration must be a table of options, got {type(values).__name__}")
    return build(cls, values, name)


def make_driver(name: str, config: Any, sink: MessageSink | None = None, **options: Unpack[DeliveryOptions]) -> Driver:
    """The driver registered as ``name``, built from ``config`` (its config dataclass, or a mapping
    of its fields) delivering into ``sink``; ``options`` as for any driver (:class:`DriverOptions`, less
    ``name``, which here is the registry's)."""
    cls = driver_class(name)
    if isinstance(config, Mapping):
        config = make_config(name, config)
    elif cls.config_class is not None and not isinstance(config, cls.config_class):
        raise ValueError(f"{name}: config must be a {cls.config_class.__name__} or a mapping, "
                         f"got {type(config).__name__}")
    return cls(config, sink=sink, **options)
