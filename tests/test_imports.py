"""The package's import graph: imports go one way (no cycles) and the physics packages never
read the config schema (docs/architecture.md); no test module imports another test module or a
conftest (the shared test helpers reach the tests as fixtures of tests/conftest.py and
tests/flow/conftest.py).

The graph comes from the source (ast), so it holds every import, top-level and inside a
function: a function-local import hides a cycle from Python's import machinery but not from
the design."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "dempore_warp"
TESTS = Path(__file__).resolve().parent
PHYSICS = ("dempore_warp.dem", "dempore_warp.flow", "dempore_warp.network", "dempore_warp.coupling")
CONFIG = "dempore_warp.config"
# the package modules a function may import where it needs them: they import matplotlib
DEFERRED = ("dempore_warp.plots", "dempore_warp.plots_flow")


def modules():
    """{dotted module name: path} of every module of the package."""
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _owner(name, mods):
    """The module of the package that a dotted import target names (a module, or a name in one)."""
    while name not in mods and "." in name:
        name = name.rsplit(".", 1)[0]
    return name if name in mods else None


def import_edges(local_only=False):
    """[(importer, imported, 'file:line')]: every import of one package module by another (with
    ``local_only``: the imports inside a function). An import of a module's own parent package
    (``from . import __version__``) is left out: Python runs a parent package's ``__init__``
    before any of its modules anyway."""
    mods = modules()
    edges = {}
    for mod, path in sorted(mods.items()):
        package = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
        tree = ast.parse(path.read_text(), str(path))
        roots = (
            [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
            if local_only
            else [tree]
        )
        for node in (n for root in roots for n in ast.walk(root)):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = ".".join(package[: len(package) - node.level + 1] + ([node.module] if node.module else []))
                else:
                    base = node.module
                targets = [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            where = f"{path.relative_to(PACKAGE.parent)}:{node.lineno}"
            for t in targets:
                owner = _owner(t, mods)
                if owner is not None and owner != mod and not mod.startswith(owner + "."):
                    edges.setdefault((mod, owner, where), None)
    return list(edges)


def cycles(edges):
    """The strongly connected components of more than one module (Tarjan), each a sorted list."""
    graph = {}
    for a, b, _ in edges:
        graph.setdefault(a, set()).add(b)
        graph.setdefault(b, set())
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_graph_sees_the_package():
    edges = import_edges()
    assert len(modules()) > 40
    assert ("dempore_warp.driver", "dempore_warp.config") in {(a, b) for a, b, _ in edges}


def test_no_import_cycles():
    edges = import_edges()
    bad = cycles(edges)
    lines = []
    for comp in bad:
        inside = set(comp)
        lines.append(" <-> ".join(comp))
        lines += [f"    {a} -> {b}  ({where})" for a, b, where in edges if a in inside and b in inside]
    assert not bad, "import cycles:\n" + "\n".join(lines)


def test_physics_does_not_import_config():
    bad = [
        f"{a} -> {b}  ({where})"
        for a, b, where in import_edges()
        if b == CONFIG and any(a == p or a.startswith(p + ".") for p in PHYSICS)
    ]
    assert not bad, "physics modules import the config schema:\n" + "\n".join(bad)


def test_function_local_imports_only_defer_plots():
    """Inside a function the package imports only the plotting modules (matplotlib: loaded when a
    figure is drawn); any other import of the package is at the top of its module."""
    bad = [f"{a} -> {b}  ({where})" for a, b, where in import_edges(local_only=True) if b not in DEFERRED]
    assert not bad, "function-local imports of the package (move them to the top):\n" + "\n".join(bad)


def _is_test_module(name):
    """Whether a dotted name names a test module or a conftest (in any of its parts)."""
    return any(part.startswith("test_") or part == "conftest" for part in name.split("."))


def imports_of_test_modules(source, where="<source>"):
    """['where:line  import'] for each import in ``source`` of a test module or a conftest:
    ``import test_x``, ``from test_x import ...``, ``from conftest import ...``, and from a
    package of the tests (``tests.flow``, or a relative one) ``import test_x`` / ``conftest``."""
    out = []
    for node in ast.walk(ast.parse(source, where)):
        if isinstance(node, ast.Import):
            bad = [a.name for a in node.names if _is_test_module(a.name)]
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if _is_test_module(module):
                bad = [module]
            elif node.level or module.split(".")[0] == "tests":
                bad = [f"{module}.{a.name}" for a in node.names if _is_test_module(a.name)]
            else:
                bad = []
        else:
            continue
        out += [f"{where}:{node.lineno}  {'.' * getattr(node, 'level', 0)}{b}" for b in bad]
    return out


def test_tests_do_not_import_test_modules():
    """A test module imports no other test module and no conftest: the shared helpers are
    fixtures (tests/conftest.py, tests/flow/conftest.py). The check itself sees every form of such
    an import, at the top of a module and inside a function, and none of the package's."""
    src = (
        "from test_flow import P0\nimport conftest\nfrom .test_amg import csr\nfrom tests.flow import test_flow\n"
        "def f():\n    from conftest import flow\n"
        "from dempore_warp.flow import build_flow\nimport numpy\nfrom . import helpers\n"
    )
    assert [line.split("  ")[0] for line in imports_of_test_modules(src)] == [
        "<source>:1",
        "<source>:2",
        "<source>:3",
        "<source>:4",
        "<source>:6",
    ]
    paths = sorted(TESTS.rglob("*.py"))
    assert len(paths) > 20
    bad = [
        line
        for path in paths
        for line in imports_of_test_modules(path.read_text(), str(path.relative_to(TESTS.parent)))
    ]
    assert not bad, "test modules import test modules (give the helpers as fixtures of a conftest):\n" + "\n".join(bad)
