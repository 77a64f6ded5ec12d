"""The one builder from a table (TOML, YAML, a driver's mapping) to a settings dataclass, and back.

:func:`build` turns plain values into the field's type (a list into a tuple, a table into a nested
dataclass, a path relative to the file's folder, ``""`` into an unset optional) and refuses
unknown and missing keys; the constraints themselves (``range``, ``choices``) are the dataclass's
own, checked by its constructor (:func:`drivers.settings.check_settings`), so a table and a
constructor refuse a value with the same words. Every refusal is a
:class:`~drivers.settings.SettingError` naming the whole key: ``grid.resolution_m: 1e-09 is
outside [0.01, 10] (m)``. :func:`dump` writes the tables :func:`build` reads.

The metadata keys read here (``key``, ``keys``, ``file``, ``toml``) are listed in
:mod:`drivers.settings`.
"""
from __future__ import annotations

import dataclasses
import os
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from drivers.settings import SettingError

MAX_LIST_ITEMS = 256  # a list option's length, unless its field's metadata says ``max_items``

__all__ = ["build", "dump", "key_of", "table_fields"]


def key_of(f: dataclasses.Field) -> str:
    """The field's key in a table."""
    return f.metadata.get("key", f.name)


def table_fields(cls: type) -> list[dataclasses.Field]:
    """The fields of ``cls`` that a table may set."""
    return [f for f in dataclasses.fields(cls) if f.metadata.get("toml", True) and f.init]


def _optional(hint: Any) -> bool:
    return typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in typing.get_args(hint)


def _union(key: str, value: Any, args: tuple, meta: Mapping[str, Any], ctx: Mapping[str, Any]) -> Any:
    options = [a for a in args if a is not type(None)]
    if value is None and len(options) < len(args):
        return None
    if str in options and Path in options:
        return _path(key, value, meta, ctx)
    errors = []
    for option in options:
        try:
            return _coerce(key, value, option, meta, ctx)
        except SettingError as exc:
            errors.append(exc)
    raise errors[0]


def _scalar(key: str, value: Any, hint: Any) -> Any:
    if hint is bool:
        if not isinstance(value, bool):
            raise SettingError(key, f"must be true or false, got {value!r}")
        return value
    if hint is int or hint is float:
        ok = isinstance(value, int) if hint is int else isinstance(value, (int, float))
        if isinstance(value, bool) or not ok:
            raise SettingError(key, f"must be {'an integer' if hint is int else 'a number'}, got {value!r}")
        try:
            return hint(value)
        except OverflowError:  # an integer too large for a float (400 digits)
            raise SettingError(key, f"{len(str(abs(value)))}-digit number, out of any range") from None
    if not isinstance(value, str):
        raise SettingError(key, f"must be a string, got {value!r}")
    return value


def _coerce(key: str, value: Any, hint: Any, meta: Mapping[str, Any], ctx: Mapping[str, Any]) -> Any:
    """``value`` as the type ``hint`` wants it (the constructor checks its range and choices)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Annotated:
        return _coerce(key, value, args[0], meta, ctx)
    if origin in (typing.Union, types.UnionType):
        return _union(key, value, args, meta, ctx)
    if origin is typing.Literal:
        if value not in args:
            raise SettingError(key, f"must be one of {', '.join(map(repr, args))}, got {value!r}")
        return value
    if hint in (bool, int, float, str):
        return _scalar(key, value, hint)
    if hint is Path:
        return _path(key, value, meta, ctx)
    if origin is tuple:
        return _tuple(key, value, args, meta, ctx)
    if origin in (dict, Mapping) or hint is dict:
        if not isinstance(value, Mapping):
            raise SettingError(key, f"must be a table, got {value!r}")
        for k, v in value.items():
            if isinstance(v, (Mapping, list)):
                raise SettingError(f"{key}.{k}", f"must be a plain value, got {v!r}")
        return dict(value)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return value if isinstance(value, hint) else build(hint, value, key, ctx=ctx)
    raise SettingError(key, f"no table can set a {hint!r}")  # a programming error


def _path(key: str, value: Any, meta: Mapping[str, Any], ctx: Mapping[str, Any]) -> Path:
    if not isinstance(value, (str, Path)) or not str(value):
        raise SettingError(key, f"must be a non-empty path, got {value!r}")
    path = Path(value).expanduser()
    if not path.is_absolute() and ctx.get("base_dir") is not None:
        path = Path(ctx["base_dir"]) / path
    path = Path(os.path.normpath(path))
    if meta.get("file") and not path.is_file():
        raise SettingError(key, f"file not found: {path}")
    return path


def _tuple(key: str, value: Any, args: tuple, meta: Mapping[str, Any], ctx: Mapping[str, Any]) -> tuple:
    names = meta.get("keys")
    if names and isinstance(value, Mapping):
        unknown = sorted(set(value) - set(names))
        missing = [n for n in names if n not in value]
        if unknown or missing:
            raise SettingError(key, f"needs exactly the keys {', '.join(names)}"
                                    + (f"; unknown {unknown}" if unknown else f"; missing {missing}"))
        value = [value[n] for n in names]
    if not isinstance(value, (list, tuple)):
        raise SettingError(key, f"must be a list, got {value!r}")
    if len(args) == 2 and args[1] is Ellipsis:
        most = meta.get("max_items", MAX_LIST_ITEMS)
        if len(value) > most:
            raise SettingError(key, f"lists {len(value)} values (at most {most})")
        items = [args[0]] * len(value)
    else:
        items = list(args)
        if len(value) != len(items):
            raise SettingError(key, f"must list {len(items)} values, got {len(value)}")
    return tuple(_coerce(f"{key}[{i}]", v, h, meta, ctx) for i, (v, h) in enumerate(zip(value, items)))


def _values(cls: type, data: Mapping[str, Any], prefix: str, derived: Mapping[str, Any],
            ctx: Mapping[str, Any]) -> dict[str, Any]:
    """The table's values by field name, coerced to the fields' types."""
    hints = typing.get_type_hints(cls)
    by_key = {key_of(f): f for f in table_fields(cls) if f.name not in derived}
    values: dict[str, Any] = {}
    for key, value in data.items():
        f = by_key.get(key)
        if f is None:
            if any(key_of(g) == key for g in dataclasses.fields(cls) if g.name in derived):
                source = ctx.get("derived_from", {}).get((prefix, key), "another key")
                raise SettingError(f"{prefix}.{key}", f"set by {source}, not here")
            raise SettingError(f"{prefix}.{key}", f"unknown key (known: {', '.join(sorted(by_key))})")
        if value == "" and _optional(hints[f.name]):
            values[f.name] = None  # TOML has no null: "" leaves an optional value unset
        elif not (value == "" and f.metadata.get("file")):  # "": the default file
            values[f.name] = _coerce(f"{prefix}.{key}", value, hints[f.name], f.metadata, ctx)
    return values


def build(cls: type, data: Any, prefix: str, *, base: Any = None, derived: Mapping[str, Any] | None = None,
          ctx: Mapping[str, Any] | None = None) -> Any:
    """An instance of the dataclass ``cls`` from the table ``data`` (keys named ``prefix.key``).

    Missing keys keep ``base``'s values (default: the class defaults); ``derived`` maps fields set
    by the program (from other sections) to their values: such fields are not keys of the table.
    ``ctx``: ``base_dir`` (relative paths start there) and ``derived_from`` (``(prefix, key)`` ->
    the key that sets a derived field, for the error).
    """
    ctx, derived = ctx or {}, dict(derived or {})
    if not isinstance(data, Mapping):
        raise SettingError(prefix, f"must be a table, got {data!r}")
    values = {**_values(cls, data, prefix, derived, ctx), **derived}
    if base is None:
        missing = [key_of(f) for f in dataclasses.fields(cls) if f.init and f.name not in values
                   and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
        if missing:
            raise SettingError(f"{prefix}.{missing[0]}", "required")
    try:
        return dataclasses.replace(base, **values) if base is not None else cls(**values)
    except SettingError as exc:
        name, _, index = exc.field.partition("[")
        f = next((g for g in dataclasses.fields(cls) if g.name == name), None)
        key = (key_of(f) if f is not None else name) + (f"[{index}" if index else "")
        raise SettingError(f"{prefix}.{key}", exc.problem) from None
    except (ValueError, TypeError) as exc:
        raise SettingError(prefix, " ".join(str(exc).split())) from None


def dump(obj: Any, *, skip: frozenset[str] = frozenset()) -> Any:
    """A dataclass as the plain tables :func:`build` reads (tuples as lists, paths as strings);
    fields that are not keys, and ``skip``, are left out."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {key_of(f): dump(getattr(obj, f.name)) for f in table_fields(type(obj)) if f.name not in skip}
    if isinstance(obj, tuple):
        return [dump(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, Mapping):
        return {k: dump(v) for k, v in obj.items()}
    return obj
