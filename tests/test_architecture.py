"""The rooms' import directions (docs/architecture.md), read from the source with ``ast``."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# A room is a folder: a top-level package, or a subpackage of ``onboard`` (one concern each).
# room -> the rooms it may import (besides itself); tests may import anything.
ONBOARD_ROOMS = {
    "onboard/config": set(),
    "onboard/core": {"onboard/config"},
    "onboard/report": {"onboard/core", "onboard/config"},
    "onboard/recording": {"onboard/core", "onboard/config"},
    "onboard/service": {"onboard/core", "onboard/report", "onboard/config"},
    "onboard/run": {"onboard/service", "onboard/recording", "onboard/report", "onboard/core", "onboard/config"},
    "onboard/simulation": {"onboard/core", "onboard/config"},
    "onboard/fleet": {"onboard/run", "onboard/simulation", "onboard/recording", "onboard/report", "onboard/core",
                      "onboard/config"},
    "onboard": {"onboard/fleet", "onboard/run", "onboard/simulation", "onboard/service", "onboard/recording",
                "onboard/report", "onboard/core", "onboard/config"},  # the command line, on top
}
PROJECT = {"drivers", "estimation", "perception", "inbc", "calibration", "datasets", "hil_mocks"}
ALLOWED = {
    "drivers": set(),
    "estimation": {"drivers", "calibration"},
    "perception": {"drivers", "estimation", "calibration"},
    "inbc": set(),
    "calibration": {"drivers", "datasets"},  # the calibration file formats: read by the rooms that apply them
    "datasets": set(),
    "hil_mocks": {"drivers", "estimation", "perception", "datasets", "calibration"},
    **{room: PROJECT | inner for room, inner in ONBOARD_ROOMS.items()},
    "bench": PROJECT | set(ONBOARD_ROOMS),
}
ROOMS = tuple(ALLOWED)


def room_of_module(module: str) -> str | None:
    """The room (folder) a dotted module name lies in, or None outside the project."""
    parts = module.split(".")
    if parts[0] == "onboard" and len(parts) > 1 and (ROOT / "onboard" / parts[1]).is_dir():
        return f"onboard/{parts[1]}"
    return parts[0] if parts[0] in {r.split("/")[0] for r in ROOMS} else None


def room_of_path(path: Path) -> str:
    rel = path.relative_to(ROOT).parts
    if rel[0] == "onboard" and len(rel) > 2:
        return f"onboard/{rel[1]}"
    return rel[0]


def imported_modules(path: Path) -> set[str]:
    """Every absolute import of the project in a file, lazy and type-checking-only ones included
    (``from a.b import c`` names both ``a.b`` and ``a.b.c``)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        out |= {n for n in names if room_of_module(n)}
    return out


def imported_rooms(path: Path) -> set[tuple[str, str]]:
    """``(room, module)`` of every import of the project in a file."""
    return {(room_of_module(m), m) for m in imported_modules(path)}


def product_files(room: str) -> list[Path]:
    """The files of a room: its folder, less the folders of rooms inside it."""
    inner = [r for r in ROOMS if r != room and r.startswith(room + "/")]
    return sorted(p for p in (ROOT / room).rglob("*.py") if not any(p.is_relative_to(ROOT / r) for r in inner))


def test_every_folder_of_onboard_is_a_room():
    folders = {f"onboard/{p.name}" for p in (ROOT / "onboard").iterdir() if (p / "__init__.py").exists()}
    assert folders == set(ONBOARD_ROOMS) - {"onboard"}


def test_rooms_import_only_in_the_allowed_directions():
    bad = []
    for room, allowed in ALLOWED.items():
        for path in product_files(room):
            for other, module in imported_rooms(path):
                if other != room and other not in allowed:
                    bad.append(f"{path.relative_to(ROOT)} ({room}) imports {module} ({other})")
    assert not bad, "\n".join(bad)


def _module_graph() -> dict[str, set[str]]:
    modules = {}
    for room in ROOMS:
        for path in product_files(room):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path

    def resolve(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for name, path in modules.items():
        deps = {resolve(m) for m in imported_modules(path)} - {None, name}
        graph[name] = {d for d in deps if not name.startswith(d + ".")}  # a package's own __init__
    return graph


def import_circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, on_stack, stack, circles, counter = {}, {}, set(), [], [], [0]
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter[0]
                    counter[0] += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    circles.append(sorted(component))
    return circles


def test_import_circles_are_found():
    assert import_circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert import_circles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_anywhere():
    """Lazy and type-checking-only imports count: a circle is a circle whenever it closes."""
    circles = import_circles(_module_graph())
    assert not circles, "\n".join(" <-> ".join(c) for c in circles)


def test_drivers_import_only_their_own_messages_and_libraries():
    for path in (ROOT / "drivers").rglob("*.py"):
        assert {r for r, _ in imported_rooms(path)} <= {"drivers"}, path


@pytest.mark.parametrize("room", ["onboard/core", "onboard/config", "onboard/recording", "onboard/run",
                                  "onboard/service", "onboard/report"])
def test_the_vehicle_path_does_not_import_the_simulator(room):
    """The rooms a real vehicle runs name no simulator module at import time."""
    for path in product_files(room):
        tree = ast.parse(path.read_text())
        top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
        mods = {getattr(n, "module", None) or n.names[0].name for n in top}
        assert not {m for m in mods if m and (m.startswith("onboard.simulation") or m.split(".")[0] == "hil_mocks")}, (
            path
        )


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
