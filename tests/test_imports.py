"""The package's import graph: no cycle, and every import runs down the layers of
``docs/conventions.md`` ("Package layers"), counting the imports inside functions (lazy ones)
and those under ``if TYPE_CHECKING:`` (a typing import upward is still an upward arrow)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("tracker", "viz")

#: The layers, lowest first; a unit may import its own layer's other units only where
#: ``SIDEWAYS`` allows it, and any unit of a lower layer.
LAYERS = (
    ("errors", "util"),
    ("body", "camera"),
    ("io",),
    ("contours", "evidence"),
    ("fit", "ik"),
    ("track",),
    ("synth",),
    ("pipeline",),
    ("cli", "viz"),
)
#: Imports allowed between units of one layer (importer -> imported).
SIDEWAYS = {("util", "errors"), ("camera", "body"), ("cli", "viz")}
#: The most modules allowed at tracker/'s root besides its subpackages.
MAX_ROOT_MODULES = 8
MAX_MODULE_LINES = 400


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(tree: ast.AST, module: str, is_package: bool, typing_too: bool) -> set[str]:
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        if not typing_too and isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base[: len(base) - node.level + (1 if is_package else 0)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            found.add(prefix)
            found.update(f"{prefix}.{alias.name}" for alias in node.names)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def _files() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}


def import_graph(typing_too: bool = True) -> dict[str, set[str]]:
    """Module -> the project modules it imports (a package counts as its __init__): at run time,
    lazy imports included, and with ``typing_too`` those under ``if TYPE_CHECKING:`` as well."""
    files = _files()
    graph = {}
    for name, path in files.items():
        imported = _imports(ast.parse(path.read_text()), name, path.name == "__init__.py", typing_too)
        # importing a.b.c runs a/__init__ and a/b/__init__ first
        imported |= {".".join(m.split(".")[:k]) for m in imported for k in range(1, m.count(".") + 1)}
        graph[name] = {m for m in imported if m in files and m != name and not name.startswith(m + ".")}
    return graph


def unit(module: str) -> str:
    """The layer unit of a module: ``tracker.fit.solver`` -> ``fit``, ``viz.cli`` -> ``viz``,
    ``tracker`` (the package root) -> ``tracker``."""
    parts = module.split(".")
    if parts[0] == "viz":
        return "viz"
    return parts[1] if len(parts) > 1 else "tracker"


def upward_imports(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """(importer, imported) pairs that do not run downward."""
    rank = {u: i for i, row in enumerate(LAYERS) for u in row}
    bad = []
    for a, targets in graph.items():
        ua = unit(a)
        for b in targets:
            ub = unit(b)
            if ub == "tracker" or ua == ub:  # the root package's __init__ (the version), own unit
                continue
            if ua not in rank or ub not in rank:
                bad.append((a, b))  # a unit outside the table is an error too
            elif rank[ub] > rank[ua] or (rank[ub] == rank[ua] and (ua, ub) not in SIDEWAYS):
                bad.append((a, b))
    return sorted(bad)


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def dfs(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt) :] + [nxt]
            if nxt not in state and (cycle := dfs(nxt)):
                return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := dfs(node)):
            return cycle
    return None


def test_the_import_graph_sees_lazy_and_typing_imports():
    graph = import_graph()
    assert "viz.cli" in graph["tracker.cli.parser"]  # imported inside build_parser
    assert "tracker.io.frames" in graph["tracker.io.take"]
    assert "tracker.io.frames" in graph["tracker.evidence.builder"]  # under TYPE_CHECKING
    assert "tracker.io.frames" not in import_graph(typing_too=False)["tracker.evidence.builder"]


def test_the_packages_have_no_import_cycle_lazy_and_typing_imports_included():
    cycle = find_cycle(import_graph())
    assert cycle is None, " -> ".join(cycle)


def test_imports_only_run_down_the_layers():
    up = upward_imports(import_graph())
    assert not up, "\n".join(f"{a} imports {b}" for a, b in up)


@pytest.mark.parametrize(
    ("importer", "imported"),
    [("tracker.body.body", "tracker.camera.camera"), ("tracker.contours.extremal", "tracker.evidence.sampling"),
     ("tracker.util.atomic", "tracker.io.trc"), ("tracker.fit.solver", "tracker.ik.solver")],
)  # fmt: skip
def test_the_layer_check_catches_an_upward_or_sideways_import(importer, imported):
    graph = import_graph()
    graph[importer] = graph[importer] | {imported}
    assert (importer, imported) in upward_imports(graph)


def test_the_root_stays_thin_and_modules_small():
    root = sorted(p.name for p in (ROOT / "tracker").glob("*.py") if p.name != "__init__.py")
    assert len(root) <= MAX_ROOT_MODULES, root
    big = {str(p.relative_to(ROOT)): n for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")
           if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}  # fmt: skip
    assert not big, big


def test_every_subpackage_says_what_it_holds_and_may_import():
    for init in sorted((ROOT / "tracker").glob("*/__init__.py")):
        doc = ast.get_docstring(ast.parse(init.read_text())) or ""
        assert "May import" in doc, f"{init.relative_to(ROOT)}: no 'May import' line in its docstring"
