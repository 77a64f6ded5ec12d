"""Configuration variants: ``section.key=value`` overrides of an :class:`onboard.config.vehicle.Config`.

    "perception.smoothing=0, learner.consolidate=1.0"
        -> {"perception": {"smoothing": 0}, "learner": {"consolidate": 1.0}}

The syntax ``bench.drive_ab --variant`` and ``python -m onboard fleet --variant`` take: a
comma-separated list of dotted keys, each value a Python literal (a bare word is a string).
"""
from __future__ import annotations

import ast
from typing import Any

__all__ = ["check_variant", "parse_variant"]


def parse_variant(text: str) -> dict[str, dict[str, Any]]:
    """``"perception.smoothing=0, learner.consolidate=1.0"`` -> ``{"perception": {"smoothing": 0}, ...}``.

    Raises ``ValueError`` for an item that is not ``section.key=value``.
    """
    out: dict[str, dict[str, Any]] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        key, sep, value = item.partition("=")
        section, dot, name = key.strip().partition(".")
        if not sep or not dot or not section or not name:
            raise ValueError(f"variant item {item!r}: expected section.key=value")
        try:
            parsed = ast.literal_eval(value.strip())
        except (ValueError, SyntaxError):
            parsed = value.strip()  # a bare string such as seeds
        out.setdefault(section, {})[name] = parsed
    return out


def check_variant(overrides: dict[str, dict[str, Any]], label: str = "variant") -> None:
    """Validate overrides against the default configuration; ``ValueError`` names the field."""
    from onboard.config.vehicle import Config

    try:
        Config().replace(**overrides)
    except ValueError as exc:
        raise ValueError(f"{label}: {exc}") from None
