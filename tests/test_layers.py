"""The package's layers, read from its own imports (``ast``, nothing imported).

``docs/layout.md`` states the order: a module imports only from its own folder and the folders
before it. No import circle, in module-level and function-local imports alike; outside the
command line (whose commands load their code when they run, so ``mirage --help`` stays fast),
a function-local import carries a one-line reason in a comment.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "mirage_drake"
LAYOUT_PAGE = PACKAGE.parent / "docs" / "layout.md"

# Lowest first. "scenario" is the module mirage_drake/scenario.py; the top-level package
# (its __init__ and __main__) comes last.
LAYERS = ("core", "scenario", "models", "recording", "operator_model", "hardware", "network",
          "mmipn", "systems", "display", "station", "calibration", "task", "session", "study",
          "cli", "")


def _ModuleName(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _Layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] != "__main__" else ""


def _Imports():
    """(module, imported module, line, function-local) for every import of the package's own
    modules."""
    modules = {_ModuleName(p): p for p in PACKAGE.rglob("*.py")}
    found = []
    for module, path in modules.items():
        tree = ast.parse(path.read_text())
        local = {id(node) for function in ast.walk(tree)
                 if isinstance(function, (ast.FunctionDef, ast.AsyncFunctionDef))
                 for node in ast.walk(function)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            for name in names:
                # The deepest module the name is (``from a import b``: b if it is a module).
                if name in modules and name != module and name.startswith("mirage_drake"):
                    found.append((module, name, node.lineno, id(node) in local))
    return modules, found


def test_the_layers_are_the_ones_the_layout_page_lists():
    folders = {p.parent.name for p in PACKAGE.glob("*/__init__.py")}
    stated = re.findall(r"^\s*\d+\.\s+`([a-z_]+)(?:/|\.py)`", LAYOUT_PAGE.read_text(), flags=re.M)
    assert tuple(stated) == LAYERS[:-1], f"docs/layout.md's layer list: {stated}"
    code_folders = folders - {"scenarios", "operator_profiles"}  # Packaged YAML, no code.
    assert code_folders <= set(LAYERS), f"folders without a layer: {code_folders - set(LAYERS)}"


def test_no_module_imports_from_a_later_layer():
    _, imports = _Imports()
    upward = [f"{m} (line {line}) imports {target}" for m, target, line, _ in imports
              if LAYERS.index(_Layer(target)) > LAYERS.index(_Layer(m))]
    assert not upward, "imports against the layer order of docs/layout.md:\n" + "\n".join(upward)


def test_no_import_circle():
    _, imports = _Imports()
    graph: dict[str, set[str]] = {}
    for module, target, _, _ in imports:
        if not module.startswith(target + "."):  # A package's own __init__ is not a circle.
            graph.setdefault(module, set()).add(target)
    circles, state = [], {}

    def visit(module, path):
        state[module] = "open"
        for target in sorted(graph.get(module, ())):
            if state.get(target) == "open":
                circles.append(" -> ".join(path[path.index(target):] + [target]))
            elif target not in state:
                visit(target, path + [target])
        state[module] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert not circles, "import circles:\n" + "\n".join(circles)


def test_function_local_imports_say_why():
    unexplained = []
    for path in PACKAGE.rglob("*.py"):
        if _Layer(_ModuleName(path)) == "cli":
            continue
        lines = path.read_text().splitlines()
        tree = ast.parse("\n".join(lines))
        for function in ast.walk(tree):
            if not isinstance(function, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(function):
                if not isinstance(node, (ast.Import, ast.ImportFrom)):
                    continue
                line, above = lines[node.lineno - 1], lines[node.lineno - 2].strip()
                if "#" in line or above.startswith(("#", "import ", "from ")):
                    continue  # A reason on the line or above it (or the group's first has it).
                unexplained.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno}: "
                                   f"{line.strip()}")
    assert not unexplained, ("function-local imports without a reason (import at the top, or "
                             "say why in a comment):\n" + "\n".join(unexplained))


def test_the_reader_finds_the_imports_it_judges():
    """Without this, a reader that found nothing would pass every test above."""
    modules, imports = _Imports()
    pairs = {(m, target) for m, target, _, _ in imports}
    assert ("mirage_drake.station.teleop", "mirage_drake.station.simulated") in pairs
    assert ("mirage_drake.systems.mmipn_grasp_planner", "mirage_drake.mmipn.estimator") in pairs
    assert len(modules) > 100 and len(imports) > 300
    assert _Layer("mirage_drake.scenario") == "scenario" and _Layer("mirage_drake") == ""


def test_no_module_is_over_700_lines():
    """A module that long holds more than one thing: split it where its parts meet."""
    long = {str(p.relative_to(PACKAGE.parent)): n for p in PACKAGE.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > 700}
    assert not long, f"modules over 700 lines: {long}"
