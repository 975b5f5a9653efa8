"""The package layout keeps its architecture: layers import only downwards, no import
cycles, no private names across modules, no star imports, small files and functions
(docstrings not counted).

Layers, bottom to top (a module may import its own layer and the layers below):
model -> components -> loads -> io -> control -> simulation -> analysis -> tuning -> ocp -> mpc -> apps.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "iehec_ocp"
LAYERS = ("model", "components", "loads", "io", "control", "simulation", "analysis", "tuning", "ocp", "mpc", "apps")
MAX_FILE_LINES = 500
MAX_FUNCTION_LINES = 100


def _module_name(path: Path) -> str:
    parts = ("iehec_ocp", *path.relative_to(PACKAGE).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@cache
def _modules() -> dict[str, tuple[Path, ast.Module]]:
    return {_module_name(p): (p, ast.parse(p.read_text(), str(p))) for p in sorted(PACKAGE.rglob("*.py"))}


def _resolve(module: str, name: str) -> str:
    """The module an imported dotted name refers to (the longest prefix that is a module)."""
    mods = _modules()
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        cand = ".".join(parts[:k])
        if cand in mods:
            return cand
    return name


def _imports(module: str) -> list[tuple[str, list[str], int]]:
    """(imported module, names imported from it, line) of every iehec_ocp import in a module, anywhere."""
    path, tree = _modules()[module]
    is_pkg = path.name == "__init__.py"
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(_resolve(module, a.name), [], node.lineno) for a in node.names if a.name.startswith("iehec_ocp")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_pkg else module.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            if not target.startswith("iehec_ocp"):
                continue
            names = [a.name for a in node.names]
            subs = [f"{target}.{n}" for n in names if f"{target}.{n}" in _modules()]
            if subs:  # ``from package import submodule``
                out += [(s, [], node.lineno) for s in subs]
            else:
                out.append((_resolve(module, target), names, node.lineno))
    return out


def _layer(module: str) -> int | None:
    parts = module.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else None


def test_every_module_is_in_a_layer():
    stray = [m for m in _modules() if m != "iehec_ocp" and _layer(m) is None]
    assert not stray, f"modules outside the layer packages {LAYERS}: {stray}"


def test_layers_import_only_downwards():
    bad = []
    for module in _modules():
        mine = _layer(module)
        if mine is None:
            continue  # the package's lazy flat namespace
        for target, _, line in _imports(module):
            theirs = _layer(target)
            if theirs is not None and theirs > mine:
                bad.append(f"{module}:{line} imports {target} ({LAYERS[mine]} -> {LAYERS[theirs]})")
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_no_import_cycles():
    graph = {m: {t for t, _, _ in _imports(m) if t in _modules() and t != m} for m in _modules()}
    # a package's __init__ importing its own submodules is not a cycle of responsibilities
    for m in graph:
        graph[m] = {t for t in graph[m] if not t.startswith(m + ".")}
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                cycles.append(stack[stack.index(t):] + [t])
            elif t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_no_private_names_across_modules():
    bad = []
    for module in _modules():
        for target, names, line in _imports(module):
            if target != module:
                bad += [f"{module}:{line} imports {target}.{n}" for n in names if n.startswith("_")]
    assert not bad, "private names imported from another module:\n" + "\n".join(bad)


def test_no_star_imports():
    bad = [f"{m}:{node.lineno}" for m, (_, tree) in _modules().items() for node in ast.walk(tree)
           if isinstance(node, ast.ImportFrom) and any(a.name == "*" for a in node.names)]
    assert not bad, f"star imports: {bad}"


def _docstring_lines(tree: ast.Module) -> set[int]:
    """Line numbers of the module's, classes' and functions' docstrings.

    The size limits are about code: tests/test_docstrings.py asks every public parameter and return
    value to be documented, which took eight modules past 500 lines of text.
    """
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) \
                    and isinstance(first.value.value, str):
                lines.update(range(first.lineno, first.end_lineno + 1))
    return lines


@pytest.mark.parametrize("limit", [MAX_FILE_LINES])
def test_files_are_small(limit):
    big = {}
    for p, tree in _modules().values():
        n = len(p.read_text().splitlines()) - len(_docstring_lines(tree))
        if n > limit:
            big[str(p.relative_to(PACKAGE))] = n
    assert not big, f"files over {limit} lines (docstrings not counted): {big}"


def test_functions_are_small():
    long = []
    for module, (_, tree) in _modules().items():
        doc = _docstring_lines(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1 - len(doc & set(range(node.lineno, node.end_lineno + 1)))
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{module}.{node.name} ({n} lines)")
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines (docstrings not counted): {long}"
