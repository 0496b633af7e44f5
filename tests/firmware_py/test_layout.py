"""The firmware's layout rules (issue 8, ``docs/architecture.md``), checked on the source itself.

- plain Python: ``firmware_py/`` imports the standard library, itself, and the MAVLink bindings
  (``mavlink_defs`` / ``pymavlink``) only, and those only in the protocol side (``hal/``,
  ``modules/``, ``runtime``, ``__main__``); ``lib/`` (pure libraries: control laws, mixer,
  minimum-jerk, fixed point, rotations, geodesy, scheduler), ``topics`` and ``params/`` not even
  those; no import by name (``importlib`` / ``__import__``) outside ``__main__``;
- imports run down only (the import rules of ``docs/architecture.md``): ``lib/`` imports only
  ``lib/`` and the typed messages of ``topics.py`` (as PX4's libraries use uORB message
  definitions); ``hal/`` adds nothing above ``lib/``; ``modules/`` may use ``params/``; nothing
  imports ``sitl`` or ``ground_station``;
- no import cycle between the firmware's modules (function-level imports included: a lazy import
  hides a cycle, it does not remove it);
- no class over 300 lines, no function over 60 lines.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / "firmware_py"
MAX_CLASS_LINES = 300
MAX_FUNCTION_LINES = 60
BINDINGS = {"mavlink_defs", "pymavlink"}
NO_BINDINGS = ("lib", "topics", "params")  # parts that must not touch MAVLink at all
ENTRY_POINTS = ("", "runtime", "__main__")  # the package, the task table and the process: compose all


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _sources() -> dict[str, ast.Module]:
    return {_module_name(p): ast.parse(p.read_text(), str(p)) for p in sorted(PKG.rglob("*.py"))}


SOURCES = _sources()


def _imports(name: str, tree: ast.Module) -> set[str]:
    """Absolute names a module imports; ``from pkg import sub`` counts as ``pkg.sub`` when
    ``sub`` is a module of the firmware (importing a submodule is not depending on its package)."""
    package = name if (PKG / Path(*name.split(".")[1:]) / "__init__.py").exists() else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            for a in node.names:
                full = f"{base}.{a.name}"
                out.add(full if full in SOURCES else base)
    return out


IMPORTS = {name: _imports(name, tree) for name, tree in SOURCES.items()}


def _internal(name: str) -> set[str]:
    return {m for m in IMPORTS[name] if m in SOURCES and m != name}


def _dynamic_imports(tree: ast.Module) -> set[str]:
    """``__import__(...)`` calls (an import the rules above cannot see)."""
    return {"__import__" for n in ast.walk(tree)
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id == "__import__"}


def test_the_rules_see_the_whole_package():
    assert len(SOURCES) > 40 and "firmware_py.lib.control.asmc" in SOURCES
    assert "firmware_py.lib.control.asmc" in _internal("firmware_py.lib.control.asmc_fixed_obs")


def test_firmware_is_plain_python():
    std = set(sys.stdlib_module_names)
    bad = {}
    for name, deps in IMPORTS.items():
        roots = {d.split(".")[0] for d in deps} - {"firmware_py", "__future__"} - std
        extra = roots if _part(name) in NO_BINDINGS else roots - BINDINGS
        by_name = ({d.split(".")[0] for d in deps} & {"importlib"}) | _dynamic_imports(SOURCES[name])
        if _part(name) != "__main__" and by_name:
            extra = extra | {"importlib / __import__"}
        if extra:
            bad[name] = sorted(extra)
    assert not bad, f"third-party imports in firmware_py: {bad}"


#: what each part of the firmware may import (docs/architecture.md, "Import rules"); the entry
#: points (``__main__``, ``runtime``) compose everything
ALLOWED = {"lib": {"lib", "topics"}, "hal": {"hal", "lib", "topics"}, "topics": {"topics"},
           "params": {"params", "lib"}, "modules": {"modules", "lib", "topics", "params"}}


def _part(name: str) -> str:
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_imports_run_down_only():
    """No import runs upward (a library into a module, the HAL into the commander, ...), and
    nothing in the firmware imports the simulator or the ground station."""
    bad = {}
    for name in SOURCES:
        part = _part(name)
        deps = IMPORTS[name]
        wrong = sorted(d for d in deps if d.split(".")[0] in ("sitl", "ground_station", "tests"))
        if part not in ALLOWED and part not in ENTRY_POINTS:
            wrong.append(f"(a new part {part!r}: give it a row in ALLOWED)")
        elif part in ALLOWED:
            wrong += sorted(d for d in _internal(name) if _part(d) not in ALLOWED[part])
        if wrong:
            bad[name] = wrong
    assert not bad, f"imports against the layout: {bad}"


def test_no_import_cycle():
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in _internal(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in SOURCES:
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


@pytest.mark.parametrize("kind, limit", [(ast.ClassDef, MAX_CLASS_LINES),
                                         ((ast.FunctionDef, ast.AsyncFunctionDef), MAX_FUNCTION_LINES)])
def test_no_class_or_function_too_long(kind, limit):
    long = sorted((node.end_lineno - node.lineno + 1, f"{name}.{node.name}")
                  for name, tree in SOURCES.items() for node in ast.walk(tree)
                  if isinstance(node, kind) and node.end_lineno - node.lineno + 1 > limit)
    assert not long, f"over {limit} lines: {long}"
