"""Configuration files: read a TOML/YAML file into tables, and build the rooms' dataclasses from them.

Each option is declared once, as a field of the dataclass that uses it (``EstimatorConfig``,
``FootprintConfig``, ``VectorNavConfig``, ...), with its constraints in the field's metadata
(``range``, ``choices``, ``unit``, ``doc``, ``key``, ``keys``, ``file``, ``toml``; listed in
:mod:`drivers.settings`). The dataclass's constructor enforces them
(:func:`drivers.settings.check_settings`) and :func:`drivers.settings_tables.build` turns a
table into the dataclass, so a file and a constructor refuse a value with the same words. This
module adds what only a file has: reading it (size, encoding, nesting, syntax) and
:class:`ConfigError`. No room imports it.

A section of :class:`onboard.config.vehicle.Config` may also carry, in its own field metadata,
``"switch": "enabled"`` (``enabled = false``: no device) and ``"variants": {"tag-value": cls}``
with ``"tag": "protocol"`` (a table that picks its dataclass, e.g. ``[imu] protocol =
"witmotion"``); fields set from another section are listed in ``onboard.config.vehicle.DERIVED``.

Every problem is a :class:`ConfigError` (a ``ValueError``) with one line that names the file and
the key: ``vehicle.toml: grid.resolution_m: 1e-09 is outside [0.01, 10] (m)``.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from drivers import settings_tables
from drivers.settings import SettingError, fmt
from drivers.settings_tables import dump, key_of

__all__ = ["ConfigError", "MAX_DEPTH", "MAX_FILE_BYTES", "build", "dump", "fmt", "key_of", "read_tables"]

MAX_DEPTH = 6  # tables within tables: [wheels.mapping.signals] is 3 deep
MAX_FILE_BYTES = 1 << 20


class ConfigError(ValueError):
    """A configuration that cannot be used: one line naming the file and the key."""


# --------------------------------------------------------------------------------------------
# reading files


def _depth(value: Any, level: int = 0) -> int:
    """Nesting depth of tables and lists (iterative: no RecursionError on hostile input)."""
    deepest, stack = level, [(value, level)]
    while stack:
        v, d = stack.pop()
        deepest = max(deepest, d)
        if d > MAX_DEPTH:
            break
        if isinstance(v, Mapping):
            stack.extend((x, d + 1) for x in v.values())
        elif isinstance(v, list):
            stack.extend((x, d + 1) for x in v)
    return deepest


def read_tables(path: str | Path) -> dict[str, Any]:
    """The top-level table of a ``.toml``, ``.yaml`` or ``.yml`` file; :class:`ConfigError` for a
    file that is missing, not UTF-8, too large, too deeply nested or not valid TOML/YAML."""
    path = Path(path)
    try:
        raw = path.read_bytes() if path.stat().st_size <= MAX_FILE_BYTES else None
    except FileNotFoundError:
        raise ConfigError(f"{path}: configuration file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder, not a configuration file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if raw is None:
        raise ConfigError(f"{path}: larger than {MAX_FILE_BYTES} bytes; not a configuration file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(f"{path}: line {line}: not UTF-8 text (byte 0x{raw[exc.start]:02x})") from None
    data = _parse(path, text)
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a table of sections, got {type(data).__name__}")
    if _depth(data) > MAX_DEPTH:
        raise ConfigError(f"{path}: tables nested deeper than {MAX_DEPTH} levels; no key is that deep")
    return data


def _parse(path: Path, text: str) -> Any:
    if path.suffix.lower() in (".yaml", ".yml"):
        from calibration.safe_yaml import YamlRefused, load_yaml

        try:
            return load_yaml(text) or {}
        except YamlRefused as exc:
            raise ConfigError(f"{path}: {exc}") from None
    import tomllib

    try:
        return tomllib.loads(text)
    except RecursionError:
        raise ConfigError(f"{path}: nested deeper than the parser allows; no key is that deep") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


# --------------------------------------------------------------------------------------------
# tables -> dataclasses (the one builder, drivers.settings_tables, with this module's error)


def build(cls: type, data: Any, prefix: str, *, base: Any = None, derived: Mapping[str, Any] | None = None,
          ctx: Mapping[str, Any] | None = None) -> Any:
    """:func:`drivers.settings_tables.build`, its refusals as :class:`ConfigError`."""
    try:
        return settings_tables.build(cls, data, prefix, base=base, derived=derived, ctx=ctx)
    except SettingError as exc:
        raise ConfigError(str(exc)) from None
