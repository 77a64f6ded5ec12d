"""The rooms' import directions (docs/architecture.md), read from the source with ``ast``."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ("drivers", "estimation", "perception", "inbc", "calibration", "datasets", "hil_mocks", "onboard", "bench")

# room -> the rooms it may import (besides itself); bench and tests may import anything
ALLOWED = {
    "drivers": set(),
    "estimation": {"drivers", "calibration"},
    "perception": {"drivers", "estimation", "calibration"},
    "inbc": set(),
    "calibration": {"drivers", "datasets"},  # the calibration file formats: read by the rooms that apply them
    "datasets": set(),
    "hil_mocks": {"drivers", "estimation", "perception", "datasets", "calibration"},
    "onboard": {"drivers", "estimation", "perception", "inbc", "calibration", "datasets", "hil_mocks"},
}


def imported_rooms(path: Path) -> set[tuple[str, str]]:
    """``(room, module)`` of every absolute import in a file, type-checking-only ones included."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        out |= {(n.split(".")[0], n) for n in names if n.split(".")[0] in ROOMS}
    return out


def test_rooms_import_only_in_the_allowed_directions():
    bad = []
    for room, allowed in ALLOWED.items():
        for path in sorted((ROOT / room).rglob("*.py")):
            for other, module in imported_rooms(path):
                if other != room and other not in allowed:
                    bad.append(f"{path.relative_to(ROOT)} imports {module}")
    assert not bad, "\n".join(bad)


def test_drivers_import_only_their_own_messages_and_libraries():
    for path in (ROOT / "drivers").rglob("*.py"):
        assert {r for r, _ in imported_rooms(path)} <= {"drivers"}, path


def test_the_vehicle_path_does_not_import_the_simulator():
    """``onboard``'s modules for a real vehicle name no simulator module at import time."""
    sim_modules = {"onboard.simulation.drive", "hil_mocks"}
    for name in ("pipeline", "runtime", "learner", "evaluation", "config", "recording"):
        path = ROOT / "onboard" / f"{name}.py"
        if not path.exists():
            continue
        tree = ast.parse(path.read_text())
        top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
        mods = {getattr(n, "module", None) or n.names[0].name for n in top}
        assert not {m for m in mods if m and m.split(".")[0] in sim_modules or m in sim_modules}, path


@pytest.mark.parametrize("room", ["estimation", "perception", "inbc"])
def test_learning_estimation_and_vision_do_not_know_each_other(room):
    others = {"estimation", "perception", "inbc"} - {room}
    if room == "perception":
        others -= {"estimation"}  # footprint labelling consumes the vehicle state
    for path in (ROOT / room).rglob("*.py"):
        assert not ({r for r, _ in imported_rooms(path)} & others), path


PRODUCT = ("drivers", "estimation", "perception", "inbc", "calibration", "datasets", "hil_mocks", "onboard")
LIMITS = {"file": 600, "class": 400, "function": 60}


def _body_lines(node: ast.AST) -> int:
    """Lines of a def or class, its docstring left out."""
    n = node.end_lineno - node.lineno + 1
    first = node.body[0] if node.body else None
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
        n -= first.end_lineno - first.lineno + 1
    return n


def _has_reason(lines: list[str], node: ast.AST) -> bool:
    """A ``# long: why`` comment on the line of the def or the line above it."""
    here = lines[node.lineno - 1]
    above = lines[node.lineno - 2] if node.lineno >= 2 else ""
    return "# long:" in here or above.strip().startswith("# long:")


def test_no_file_class_or_function_is_too_long_without_a_reason():
    too_long = []
    for room in PRODUCT:
        for path in sorted((ROOT / room).rglob("*.py")):
            text = path.read_text()
            lines = text.splitlines()
            rel = path.relative_to(ROOT)
            if len(lines) > LIMITS["file"]:
                too_long.append(f"{rel}: {len(lines)} lines")
            for node in ast.walk(ast.parse(text)):
                kind = "class" if isinstance(node, ast.ClassDef) else \
                    "function" if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) else None
                if kind and _body_lines(node) > LIMITS[kind] and not _has_reason(lines, node):
                    too_long.append(f"{rel}:{node.lineno} {kind} {node.name}: {_body_lines(node)} lines")
    assert not too_long, "\n".join(too_long)
