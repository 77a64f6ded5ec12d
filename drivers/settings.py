"""Settings declared once: a dataclass field's metadata is its constraint, checked on construction.

Each option is a field of the frozen dataclass that uses it (``SerialConfig``, ``EstimatorConfig``,
``FootprintConfig``, the onboard sections, ...). Its constraints sit beside it in
``dataclasses.field(metadata=...)``, and :func:`check_settings`, called from ``__post_init__``,
enforces them, so a constructor, a driver table (:mod:`drivers.registry`) and a configuration file
(:mod:`onboard.config.loader`) refuse the same value with the same message::

    @dataclass(frozen=True)
    class GridSection:
        resolution_m: float = field(default=0.1, metadata={"range": (0.01, 10.0), "unit": "m"})

        def __post_init__(self) -> None:
            check_settings(self)

    GridSection(resolution_m=1e-9)  # SettingError: resolution_m: 1e-09 is outside [0.01, 10] (m)

Metadata keys:

- ``"range": (lo, hi)``: closed range of a number (of each number of a tuple); non-finite numbers
  are always refused; an ``int`` field must hold an integer.
- ``"choices": (...)``: the allowed values (of a string, or of each item of a tuple).
- ``"unit"``, ``"doc"``: for people (the comments of ``onboard/vehicle.example.toml`` are made
  from them).
- For tables (:func:`build`): ``"key"`` (the key's name when it differs from the field's),
  ``"keys"`` (a fixed-length tuple that may be written as a table), ``"file"`` (a path that must
  name an existing file), ``"toml": False`` (not a key: set by the program).

What metadata cannot say (one field against another, a rotation matrix, a file's contents) stays
in the class's own ``__post_init__``. This module lives in ``drivers/`` because drivers import
nothing of the project and every room may import them; it imports nothing of the project itself.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
import types
import typing
from collections.abc import Mapping
from typing import Any

__all__ = ["SettingError", "check_number", "check_settings", "fmt"]


class SettingError(ValueError):
    """A setting refused: ``str(err)`` is ``"<field>: <problem>"``."""

    def __init__(self, field: str, problem: str) -> None:
        super().__init__(f"{field}: {problem}")
        self.field, self.problem = field, problem


def fmt(x: float) -> str:
    """A bound as people write it: ``4000000``, ``0.001``, ``1e-06``."""
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e16 else f"{x:g}"


def check_number(name: str, value: Any, bounds: tuple[float, float] | None = None, *, unit: str | None = None,
                 integer: bool = False, positive: bool = False) -> None:
    """Raise :class:`SettingError` naming ``name`` unless ``value`` is a finite number (an integer
    when ``integer``) within the closed ``bounds`` (and ``> 0`` when ``positive``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral if integer else numbers.Real):
        raise SettingError(name, f"must be {'an integer' if integer else 'a number'}, got {value!r}")
    # an int of any size is finite and compares exactly (math.isfinite would overflow on 10**400)
    number = int(value) if isinstance(value, numbers.Integral) else float(value)
    if isinstance(number, float) and not math.isfinite(number):
        raise SettingError(name, f"must be a finite number, got {value!r}")
    if positive and not number > 0:
        raise SettingError(name, f"must be > 0, got {value!r}")
    if bounds is not None and not bounds[0] <= number <= bounds[1]:
        raise SettingError(name, f"{value!r} is outside [{fmt(bounds[0])}, {fmt(bounds[1])}]"
                                 + (f" ({unit})" if unit else ""))


def _check_choice(name: str, value: Any, choices: tuple) -> None:
    if value not in choices:
        raise SettingError(name, f"must be one of {', '.join(map(repr, choices))}, got {value!r}")


def _is_number_hint(hint: Any) -> str | None:
    """``"int"`` or ``"float"`` for a hint that holds one kind of number (``None`` allowed)."""
    options = {a for a in typing.get_args(hint) if a is not type(None)} if _is_union(hint) else {hint}
    if options == {int}:
        return "int"
    return "float" if options in ({float}, {int, float}) else None


def _is_union(hint: Any) -> bool:
    return typing.get_origin(hint) in (typing.Union, types.UnionType)


def _check_value(name: str, value: Any, hint: Any, meta: Mapping[str, Any]) -> None:
    if value is None:
        return
    if typing.get_origin(hint) is tuple and isinstance(value, (tuple, list)):
        args = typing.get_args(hint)
        items = [args[0]] * len(value) if len(args) == 2 and args[1] is Ellipsis else list(args)
        for i, (item, item_hint) in enumerate(zip(value, items)):
            _check_value(f"{name}[{i}]", item, item_hint, meta)
        return
    kind = _is_number_hint(hint)
    if kind is not None or (isinstance(value, numbers.Real) and not isinstance(value, bool) and "range" in meta):
        check_number(name, value, meta.get("range"), unit=meta.get("unit"), integer=kind == "int")
    if "choices" in meta and (isinstance(value, str) or kind is not None):
        _check_choice(name, value, tuple(meta["choices"]))


_DECLARED: dict[type, tuple[tuple[str, Any, Mapping[str, Any]], ...]] = {}


def _declared(cls: type) -> tuple[tuple[str, Any, Mapping[str, Any]], ...]:
    """``(name, type hint, metadata)`` of the fields of ``cls`` that declare a constraint (cached)."""
    if cls not in _DECLARED:
        hints = typing.get_type_hints(cls)
        _DECLARED[cls] = tuple((f.name, hints[f.name], f.metadata) for f in dataclasses.fields(cls)
                               if "range" in f.metadata or "choices" in f.metadata or _is_number_hint(hints[f.name]))
    return _DECLARED[cls]


def check_settings(obj: Any) -> None:
    """Check every field of the dataclass instance ``obj`` against its type and metadata
    (``range``, ``choices``); raise :class:`SettingError` naming the first field refused."""
    for name, hint, meta in _declared(type(obj)):
        _check_value(name, getattr(obj, name), hint, meta)
