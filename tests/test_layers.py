"""The package's layers point one way, and no modules import each other in a circle.

Read from the source (``ast``), not by importing: every ``import`` and ``from ... import`` of a
zspuffin module, at module level or inside a function, is an edge. The layers, lowest first,
are those of docs/architecture.md; a module may import its own layer and those below."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "zspuffin"
LAYERS = [  # lowest first
    ("core", ("zspuffin.core", "zspuffin.config")),
    ("environment and component laws", ("zspuffin.environment", "zspuffin.components")),
    ("vehicle", ("zspuffin.vehicle",)),
    ("physics", ("zspuffin.physics",)),
    ("simulation", ("zspuffin.sim",)),
    ("analysis", ("zspuffin.analysis",)),
    ("control", ("zspuffin.control",)),
    ("scenarios", ("zspuffin.scenarios",)),
    ("report", ("zspuffin.report",)),
    ("application", ("zspuffin.app", "zspuffin.__main__")),
]
FACADE = "zspuffin"  # the curated public API (zspuffin/__init__.py) may import any layer


def modules() -> dict[str, Path]:
    out = {}
    for p in PACKAGE.rglob("*.py"):
        parts = ("zspuffin",) + p.relative_to(PACKAGE).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The zspuffin modules ``name`` imports (a package counts as its __init__)."""
    is_pkg = path.name == "__init__.py"
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                pkg = base[:len(base) - (node.level - 1)]
                mod = ".".join(pkg + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # "from pkg import module" imports the module
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in known else mod for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def layer_of(name: str) -> int:
    for i, (_, prefixes) in enumerate(LAYERS):
        if any(name == p or name.startswith(p + ".") for p in prefixes):
            return i
    raise AssertionError(f"{name} is in no layer: add it to LAYERS (and to docs/architecture.md)")


GRAPH = {n: imports(n, p, set(modules())) for n, p in modules().items()}


def test_every_module_has_a_layer():
    for name in GRAPH:
        if name != FACADE:
            layer_of(name)


def test_no_module_imports_a_higher_layer():
    upward = [f"{a} ({LAYERS[layer_of(a)][0]}) imports {b} ({LAYERS[layer_of(b)][0]})"
              for a, targets in GRAPH.items() if a != FACADE for b in targets
              if b != FACADE and layer_of(b) > layer_of(a)]
    assert not upward, "\n".join(upward)


def test_no_module_imports_the_public_facade():
    # importing zspuffin from inside the package would tie every module to every layer
    bad = [a for a, targets in GRAPH.items() if FACADE in targets and a != FACADE]
    assert not bad, bad


def _cycle(graph):
    """A circle of imports as a list of modules, or None (depth-first search)."""
    state, stack = {}, []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state:
                found = visit(m)
                if found:
                    return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state:
            found = visit(n)
            if found:
                return found
    return None


def test_no_import_circles():
    cycle = _cycle({a: {b for b in t if b != FACADE} for a, t in GRAPH.items()})
    assert cycle is None, " -> ".join(cycle)


@pytest.mark.parametrize("graph, circular", [({"a": {"b"}, "b": {"c"}, "c": {"a"}}, True),
                                             ({"a": {"b", "c"}, "b": {"c"}, "c": set()}, False)])
def test_the_circle_finder_finds_circles(graph, circular):
    assert (_cycle(graph) is not None) == circular


def test_the_import_reader_sees_relative_and_deferred_imports():
    # the physics' derivative imports the geometry stage; the CLI the runner
    assert "zspuffin.physics.geometry" in GRAPH["zspuffin.physics.derivative"]
    assert "zspuffin.app.runner" in GRAPH["zspuffin.app.cli"]
    assert "zspuffin.config" in GRAPH["zspuffin.vehicle.loader"]  # "from .. import config"
