"""The package layout: rooms import only lower rooms (function-level imports included), no cycles,
importing stsopt has no global side effects."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "stsopt"

#: the data flow, lowest first; a module may import its own room and lower ones
ROOMS = ["version", "errors", "checks", "processes", "lru", "staging", "files", "folders", "problem", "model",
         "manifold", "nlp", "solver", "analysis", "report", "bench", "export", "sim", "view", "cli"]


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Every stsopt module imported anywhere in the file (top level or inside functions)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 and node.module.startswith("stsopt"):
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level > 0:
            raise AssertionError(f"{path}: relative import (use absolute stsopt.<room>.<module> imports)")
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("stsopt"))
    return found


def _graph() -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        graph[name] = {m for m in _imports(path) if m in modules and m != name}
    return graph


def _room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "stsopt"


def test_rooms_import_only_lower_rooms():
    bad = []
    for module, deps in _graph().items():
        room = _room(module)
        if room in ("stsopt", "problems", "__main__"):
            continue
        assert room in ROOMS, f"{module}: room {room} is not in the documented order {ROOMS}"
        for dep in deps:
            dep_room = _room(dep)
            if dep_room == "stsopt" or ROOMS.index(dep_room) > ROOMS.index(room):
                bad.append(f"{module} -> {dep}")
    assert not bad, "imports of higher rooms (or of the package __init__):\n" + "\n".join(sorted(bad))


def test_no_import_cycles():
    graph = _graph()
    state: dict[str, int] = {}
    cycles = []

    def visit(node, stack):
        state[node] = 1
        for dep in sorted(graph[node]):
            if state.get(dep) == 1:
                cycles.append(" -> ".join(stack[stack.index(dep):] + [dep]) if dep in stack else dep)
            elif dep not in state:
                visit(dep, stack + [dep])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert not cycles, cycles


def test_no_module_is_a_scroll():
    """One concept per module: none longer than 700 lines."""
    long = {p.relative_to(PACKAGE).as_posix(): n for p in PACKAGE.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > 700}
    assert not long, long


@pytest.mark.parametrize("module", ["stsopt", "stsopt.report.compare", "stsopt.sim", "stsopt.view", "stsopt.cli"])
def test_importing_keeps_the_matplotlib_backend(module):
    code = (f"import matplotlib; matplotlib.use('svg'); import {module}; "
            "import sys; b = matplotlib.get_backend().lower(); sys.exit(0 if b == 'svg' else b)")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr or run.stdout


def test_public_api_imports():
    import stsopt

    for name in ["load_problem", "build", "solve", "solve_problem", "Manifold", "load_manifold", "verify",
                 "load_exported", "sweep", "ManifoldNLP"]:
        assert hasattr(stsopt, name), name
    nlp_methods = ["active_at", "add_cost", "add_constraint", "with_values", "evaluate"]
    assert all(hasattr(stsopt.ManifoldNLP, m) for m in nlp_methods)


def test_importing_the_cli_loads_no_viewer_or_physics():
    """`import stsopt.cli` (every command's parser) and `import stsopt.view` stay light: viser, MuJoCo,
    imageio and Pinocchio's visualizers load only in the commands that need them."""
    code = ("import sys, stsopt, stsopt.cli, stsopt.view; "
            "heavy = [m for m in ('viser', 'mujoco', 'imageio', 'pinocchio.visualize') if m in sys.modules]; "
            "sys.exit(','.join(heavy) or 0)")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr or run.stdout


def test_the_documented_rooms_are_the_subpackages_in_order():
    """docs/api/stsopt.md lists the rooms from `stsopt.cli.docgen.SUBPACKAGES`: every subpackage, in ROOMS order."""
    from stsopt.cli.docgen import SUBPACKAGES

    subpackages = [room for room in ROOMS if (PACKAGE / room / "__init__.py").exists()]
    assert SUBPACKAGES == subpackages
