"""One generic loader from TOML/YAML tables to the rooms' own frozen dataclasses.

Each option is declared once, as a field of the dataclass that uses it (``EstimatorConfig``,
``FootprintConfig``, ``VectorNavConfig``, ...). Constraints are declared beside the field in
``dataclasses.field(metadata=...)`` and read here; no room imports this module:

- ``"range": (lo, hi)``: closed physical range of a number (each item of a tuple of numbers);
  non-finite numbers are always refused. Every numeric field a configuration reaches has one
  (``tests/test_onboard_config_limits.py`` checks).
- ``"choices": (...)``: allowed values (``typing.Literal`` hints give them too).
- ``"unit"``, ``"doc"``: for people (``vehicle.example.toml`` repeats them).
- ``"key": "name"``: the key's name in the file when it differs from the field's.
- ``"keys": ("fl", "fr", ...)``: a fixed-length tuple that may also be written as a table.
- ``"file": True``: a path that must name an existing file; relative paths are taken from the
  configuration file's folder, ``""`` keeps the default.

TOML has no null: ``""`` leaves an optional (``X | None``) value unset.
- ``"toml": False``: not a configuration key (set by the program).

A section of :class:`onboard.config.vehicle.Config` may also carry, in its own field metadata,
``"derived": {"field": "section.key"}`` (the field is set from another section, never written
twice) and ``"variants": {"tag-value": cls}`` with ``"tag": "protocol"`` (a table that picks its
dataclass, e.g. ``[imu] protocol = "witmotion"``).

Every problem is a :class:`ConfigError` (a ``ValueError``) with one line that names the file and
the key: ``vehicle.toml: grid.resolution_m: 1e-09 is outside [0.01, 10] (m)``.
"""
from __future__ import annotations

import dataclasses
import math
import os
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["ConfigError", "MAX_DEPTH", "MAX_FILE_BYTES", "build", "dump", "fmt", "key_of", "read_tables"]

MAX_DEPTH = 6  # tables within tables: [can.mapping.signals] is 3 deep
MAX_FILE_BYTES = 1 << 20


class ConfigError(ValueError):
    """A configuration that cannot be used: one line naming the file and the key."""


def key_of(f: dataclasses.Field) -> str:
    return f.metadata.get("key", f.name)


def _fields(cls: type) -> list[dataclasses.Field]:
    return [f for f in dataclasses.fields(cls) if f.metadata.get("toml", True) and f.init]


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
        import yaml

        try:
            return yaml.safe_load(text) or {}
        except RecursionError:
            raise ConfigError(f"{path}: nested deeper than the parser allows; no key is that deep") from None
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f"line {mark.line + 1}: " if mark is not None else ""
            raise ConfigError(f"{path}: {where}not valid YAML: {getattr(exc, 'problem', None) or exc}") from None
    import tomllib

    try:
        return tomllib.loads(text)
    except RecursionError:
        raise ConfigError(f"{path}: nested deeper than the parser allows; no key is that deep") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


# --------------------------------------------------------------------------------------------
# values


def _is_dataclass_type(hint: Any) -> bool:
    return isinstance(hint, type) and dataclasses.is_dataclass(hint)


def _check_number(key: str, v: float, meta: Mapping[str, Any]) -> None:
    if not math.isfinite(v):
        raise ConfigError(f"{key}: must be a finite number, got {v!r}")
    if "range" in meta:
        lo, hi = meta["range"]
        if not lo <= v <= hi:
            unit = f" ({meta['unit']})" if meta.get("unit") else ""
            raise ConfigError(f"{key}: {v!r} is outside [{fmt(lo)}, {fmt(hi)}]{unit}")


def _coerce(key: str, value: Any, hint: Any, meta: Mapping[str, Any], ctx: Mapping[str, Any]) -> Any:
    """``value`` checked against the type hint and the field's metadata."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Annotated:
        return _coerce(key, value, args[0], meta, ctx)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        if value is None and len(options) < len(args):
            return None
        if str in options and Path in options:
            return _coerce(key, value, Path, meta, ctx)
        errors = []
        for option in options:
            try:
                return _coerce(key, value, option, meta, ctx)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0])
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{key}: must be one of {', '.join(map(repr, args))}, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: must be true or false, got {value!r}")
        return value
    if hint is int or hint is float:
        ok = isinstance(value, int) if hint is int else isinstance(value, (int, float))
        if isinstance(value, bool) or not ok:
            raise ConfigError(f"{key}: must be {'an integer' if hint is int else 'a number'}, got {value!r}")
        value = hint(value)
        _check_number(key, value, meta)
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: must be a string, got {value!r}")
        if "choices" in meta and value not in meta["choices"]:
            raise ConfigError(f"{key}: must be one of {', '.join(map(repr, meta['choices']))}, got {value!r}")
        return value
    if hint is Path:
        return _path(key, value, meta, ctx)
    if origin is tuple:
        return _tuple(key, value, args, meta, ctx)
    if origin in (dict, Mapping) or hint is dict or origin is typing.Mapping:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: must be a table, got {value!r}")
        for k, v in value.items():
            if isinstance(v, (Mapping, list)):
                raise ConfigError(f"{key}.{k}: must be a plain value, got {v!r}")
        return dict(value)
    if _is_dataclass_type(hint):
        return build(hint, value, key, ctx=ctx)
    raise ConfigError(f"{key}: the loader cannot read a {hint!r}")  # a programming error


def _path(key: str, value: Any, meta: Mapping[str, Any], ctx: Mapping[str, Any]) -> Path:
    if not isinstance(value, (str, Path)) or not str(value):
        raise ConfigError(f"{key}: must be a non-empty path, got {value!r}")
    path = Path(value).expanduser()
    if not path.is_absolute() and ctx.get("base_dir") is not None:
        path = Path(ctx["base_dir"]) / path
    path = Path(os.path.normpath(path))
    if meta.get("file") and not path.is_file():
        raise ConfigError(f"{key}: file not found: {path}")
    return path


def _tuple(key: str, value: Any, args: tuple, meta: Mapping[str, Any], ctx: Mapping[str, Any]) -> tuple:
    names = meta.get("keys")
    if names and isinstance(value, Mapping):
        unknown = sorted(set(value) - set(names))
        missing = [n for n in names if n not in value]
        if unknown or missing:
            raise ConfigError(f"{key}: needs exactly the keys {', '.join(names)}"
                              + (f"; unknown {unknown}" if unknown else f"; missing {missing}"))
        value = [value[n] for n in names]
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{key}: must be a list, got {value!r}")
    if len(args) == 2 and args[1] is Ellipsis:
        items = [args[0]] * len(value)
    else:
        items = list(args)
        if len(value) != len(items):
            raise ConfigError(f"{key}: must list {len(items)} values, got {len(value)}")
    item_meta = {k: v for k, v in meta.items() if k not in ("keys",)}
    return tuple(_coerce(f"{key}[{i}]", v, h, item_meta, ctx) for i, (v, h) in enumerate(zip(value, items)))


# --------------------------------------------------------------------------------------------
# dataclasses


def build(cls: type, data: Any, prefix: str, *, base: Any = None, derived: Mapping[str, Any] | None = None,
          ctx: Mapping[str, Any] | None = None) -> Any:
    """An instance of the dataclass ``cls`` from the table ``data`` (keys named ``prefix.key``).

    Missing keys keep ``base``'s values (default: the class defaults); ``derived`` maps fields set
    by the program (from other sections) to their values: such fields are not keys of the table.
    """
    ctx = ctx or {}
    derived = dict(derived or {})
    if not isinstance(data, Mapping):
        raise ConfigError(f"{prefix}: must be a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    by_key = {key_of(f): f for f in _fields(cls) if f.name not in derived}
    values: dict[str, Any] = {}
    for key, value in data.items():
        f = by_key.get(key)
        if f is None:
            if any(key_of(g) == key for g in dataclasses.fields(cls) if g.name in derived):
                raise ConfigError(f"{prefix}.{key}: set by {ctx.get('derived_from', {}).get((prefix, key), 'another key')}"
                                  ", not here")
            raise ConfigError(f"{prefix}.{key}: unknown key (known: {', '.join(sorted(by_key))})")
        if value == "" and _optional(hints[f.name]):
            values[f.name] = None  # TOML has no null: "" leaves an optional value unset
            continue
        if value == "" and f.metadata.get("file"):
            continue  # "": the default file
        values[f.name] = _coerce(f"{prefix}.{key}", value, hints[f.name], f.metadata, ctx)
    values.update(derived)
    if base is None:
        for f in dataclasses.fields(cls):
            no_default = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
            if f.init and no_default and f.name not in values:
                raise ConfigError(f"{prefix}.{key_of(f)}: required")
    try:
        return dataclasses.replace(base, **values) if base is not None else cls(**values)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{prefix}: {_one_line(exc)}") from None


def _optional(hint: Any) -> bool:
    return typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in typing.get_args(hint)


def fmt(x: float) -> str:
    """A bound as people write it: ``4000000``, ``0.001``, ``1e-06``."""
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e16 else f"{x:g}"


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def dump(obj: Any, *, skip: frozenset[str] = frozenset()) -> Any:
    """A dataclass as the plain tables :func:`build` reads (tuples as lists, paths as strings);
    fields that are not keys, and ``skip``, are left out."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {key_of(f): dump(getattr(obj, f.name)) for f in _fields(type(obj)) if f.name not in skip}
    if isinstance(obj, tuple):
        return [dump(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, Mapping):
        return {k: dump(v) for k, v in obj.items()}
    return obj
