"""The comments of ``onboard/vehicle.example.toml``, made from the fields' metadata.

Each key line of the example ends in a comment built from its field's ``doc``, ``range``,
``unit`` and ``choices`` (or ``typing.Literal``) metadata, so the file cannot say another range
than the code enforces. The values and the prose lines between keys are the file's own (a test
checks that the values are the defaults). Regenerate after changing a field's metadata::

    python -m onboard.config.example          # rewrites onboard/vehicle.example.toml
    python -m onboard.config.example --check  # exit 1 when the file is not what it would write
"""
from __future__ import annotations

import argparse
import dataclasses
import re
import sys
import typing
from pathlib import Path
from typing import Any

from drivers.settings import fmt
from drivers.settings_tables import key_of, table_fields
from onboard.config.vehicle import DERIVED, Config

__all__ = ["EXAMPLE", "comment", "render"]

EXAMPLE = Path(__file__).resolve().parents[1] / "vehicle.example.toml"
COMMENT_COLUMN = 34  # where a key line's "#" stands when the key and value are shorter
MAX_CHOICES = 8  # longer lists of choices (python-can's interfaces) are left to the doc
_KEY_LINE = re.compile(r"^(?P<key>\w+) = (?P<value>.*?)(?:\s+#\s.*)?$")
_TABLE_LINE = re.compile(r"^\[(?P<table>[\w.]+)\]")


def _choices(hint: Any, meta: typing.Mapping[str, Any]) -> str:
    if "choices" in meta:
        values = [repr(c) if isinstance(c, str) else str(c) for c in meta["choices"]]
    else:
        args = typing.get_args(hint)
        literal = hint if typing.get_origin(hint) is typing.Literal else next(
            (a for a in args if typing.get_origin(a) is typing.Literal), None)
        values = [repr(c) for c in typing.get_args(literal)] if literal is not None else []
    return " | ".join(values) if 0 < len(values) <= MAX_CHOICES else ""


def comment(f: dataclasses.Field, hint: Any) -> str:
    """The comment of a field's key line: ``doc; [lo, hi] unit; a | b``."""
    meta = f.metadata
    bounds = ""
    if "range" in meta:
        lo, hi = meta["range"]
        bounds = f"[{fmt(lo)}, {fmt(hi)}]" + (f" {meta['unit']}" if meta.get("unit") else "")
    elif meta.get("unit"):
        bounds = meta["unit"]
    return "; ".join(part for part in (meta.get("doc", ""), bounds, _choices(hint, meta)) if part)


def _table_comments(name: str, obj: Any) -> dict[str, str]:
    """Key -> comment for the table ``name`` whose default is ``obj``."""
    hints = typing.get_type_hints(type(obj))
    skip = DERIVED.get(name, {})
    out = {key_of(f): comment(f, hints[f.name]) for f in table_fields(type(obj)) if f.name not in skip}
    meta = Config.__dataclass_fields__[name].metadata if name in Config.__dataclass_fields__ else {}
    if "variants" in meta:
        out[meta["tag"]] = " | ".join(map(repr, meta["variants"]))
    if "switch" in meta:
        out[meta["switch"]] = ""
    return out


def _tables() -> dict[str, dict[str, str]]:
    """Every table of the default configuration (nested dataclasses as ``[a.b]``) -> its comments."""
    cfg = Config()
    out: dict[str, dict[str, str]] = {}
    stack = [(name, getattr(cfg, name)) for name in (f.name for f in table_fields(Config))]
    while stack:
        name, obj = stack.pop()
        if obj is None or not dataclasses.is_dataclass(obj):
            continue
        out[name] = _table_comments(name, obj)
        stack += [(f"{name}.{key_of(f)}", getattr(obj, f.name)) for f in table_fields(type(obj))]
    return out


def _line(key: str, value: str, text: str) -> str:
    head = f"{key} = {value}"
    return f"{head:<{COMMENT_COLUMN - 1}} # {text}" if text else head


def render(text: str) -> str:
    """``text`` (an example configuration) with each key line's comment made from the metadata;
    keys that no field declares are refused with ``ValueError`` naming the table and key."""
    tables, table, out = _tables(), None, []
    for line in text.splitlines():
        if m := _TABLE_LINE.match(line):
            table = m["table"]
        elif (m := _KEY_LINE.match(line)) and table is not None:
            comments = tables.get(table, {})
            if m["key"] not in comments:
                raise ValueError(f"{table}.{m['key']}: no field declares this key")
            line = _line(m["key"], m["value"], comments[m["key"]])
        out.append(line)
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m onboard.config.example", description=__doc__.split("\n")[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the file differs from what would be written")
    parser.add_argument("path", nargs="?", type=Path, default=EXAMPLE)
    args = parser.parse_args(argv)
    text = args.path.read_text()
    new = render(text)
    if args.check:
        if new != text:
            print(f"{args.path}: comments differ from the metadata; run python -m onboard.config.example",
                  file=sys.stderr)
            return 1
        return 0
    args.path.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
