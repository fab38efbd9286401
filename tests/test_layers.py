"""The layers the imports draw (issue 21): the base layer (wmrgen/base/) under the generator
(derive/) and the runtime (the rest of wmrgen/); derive never imports the runtime, the
runtime imports derive only in its ``wmrgen derive`` command, and no module imports itself
back through a cycle.

The graph is read from the source with ``ast``: every import statement, at module level or
inside a function (a lazy import is still an arrow), except those under ``if TYPE_CHECKING:``
(annotations only, never executed).  A package's ``__init__`` importing its own submodules is
an arrow like any other.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("wmrgen", "derive")
BASE = "wmrgen.base"
DERIVE_COMMAND = "wmrgen.cli.derive"  # the runtime's one door into derive/


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = path
    return mods


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    """ids of the import nodes inside ``if TYPE_CHECKING:`` blocks (exactly that test: not
    ``if not TYPE_CHECKING:``, whose imports run)."""
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
            for stmt in node.body:
                out.update(id(n) for n in ast.walk(stmt))
    return out


def _targets(mods: dict[str, Path], here: str, node: ast.Import | ast.ImportFrom) -> list[str]:
    """The project modules an import statement loads (a name imported from a package that is a
    submodule counts as that submodule)."""
    names = []
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        base = node.module or ""
        if node.level:
            parts = here.split(".")
            if mods[here].name != "__init__.py":
                parts = parts[:-1]
            parts = parts[:len(parts) - (node.level - 1)]
            base = ".".join(parts + ([base] if base else []))
        names = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
    out = []
    for name in names:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        if name and name != here:
            out.append(name)
    return out


def import_graph() -> dict[str, dict[str, int]]:
    """module -> {imported project module: line of the first such import}."""
    mods = _modules()
    graph: dict[str, dict[str, int]] = {}
    for name, path in mods.items():
        tree = ast.parse(path.read_text(), str(path))
        skip = _type_checking_nodes(tree)
        edges: dict[str, int] = {}
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)) and id(node) not in skip:
                for t in _targets(mods, name, node):
                    edges.setdefault(t, node.lineno)
        graph[name] = edges
    return graph


def cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        x = stack.pop()
                        on_stack.discard(x)
                        comp.append(x)
                        if x == v:
                            break
                    if len(comp) > 1:
                        found.append(sorted(comp))
            elif w not in index:
                index[w] = low[w] = counter
                counter += 1
                stack.append(w)
                on_stack.add(w)
                work.append((w, iter(sorted(graph.get(w, {})))))
            elif w in on_stack:
                low[v] = min(low[v], index[w])
    return found


def _in(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def _arrows(graph, source, target) -> list[str]:
    return [f"{a}:{line} -> {b}" for a, edges in sorted(graph.items()) if source(a)
            for b, line in sorted(edges.items()) if target(b)]


GRAPH = import_graph()


def test_the_graph_reads_the_project():
    """The reader finds the layers' known arrows (a reader that saw nothing would pass every rule)."""
    assert len(GRAPH) > 100
    assert "wmrgen.base.errors" in GRAPH["wmrgen.base.reader"]
    assert "derive.pipeline" in GRAPH[DERIVE_COMMAND]  # a lazy import inside a function
    assert "wmrgen.sim.simulator" in GRAPH["wmrgen.sim"]


def test_no_import_cycles():
    assert cycles(GRAPH) == []


def test_cycle_finder_finds_a_cycle():
    g = {"a": {"b": 1}, "b": {"c": 1}, "c": {"a": 1}, "d": {"a": 1}}
    assert cycles(g) == [["a", "b", "c"]]


def test_the_base_imports_only_itself():
    """(The package wmrgen itself counts as above: its lazy names load runtime modules.)"""
    bad = _arrows(GRAPH, lambda a: _in(a, BASE), lambda b: not _in(b, BASE))
    assert bad == [], "the base layer imports from above it:\n" + "\n".join(bad)


# The one string import allowed below the runtime: the friction-law registry imports the modules
# of its own package (wmrgen/base/friction/*.py, which the reader sees as modules of the base) and
# the user's law modules named in WMRGEN_FRICTION_LAWS (outside every layer).
STRING_IMPORTS = {"wmrgen.base.friction"}


def test_no_import_by_string_below_the_runtime():
    """An import the reader cannot see (importlib.import_module, __import__) could cross a layer
    unseen: the base and the generator have none but the friction-law registry's."""
    found = []
    for name, path in _modules().items():
        if not (_in(name, BASE) or _in(name, "derive")):
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Call) and ast.unparse(node.func).split(".")[-1] in ("import_module", "__import__"):
                found.append(name)
    assert set(found) == STRING_IMPORTS and len(found) == 1, found


def test_the_derive_command_imports_derive_only_when_it_runs():
    """wmrgen/cli/derive.py reaches derive/ inside its functions only, so that every other command
    (and `import wmrgen.cli`) runs without SymPy."""
    path = _modules()[DERIVE_COMMAND]
    tree = ast.parse(path.read_text(), str(path))
    top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    mods = _modules()
    assert not [n.lineno for n in top if any(_in(t, "derive") for t in _targets(mods, DERIVE_COMMAND, n))]


def test_derive_imports_only_the_base_of_wmrgen():
    bad = _arrows(GRAPH, lambda a: _in(a, "derive"), lambda b: _in(b, "wmrgen") and not _in(b, BASE))
    assert bad == [], "derive/ imports the runtime:\n" + "\n".join(bad)


def test_the_runtime_imports_derive_only_in_its_derive_command():
    bad = _arrows(GRAPH, lambda a: _in(a, "wmrgen") and a != DERIVE_COMMAND, lambda b: _in(b, "derive"))
    assert bad == [], "the runtime imports derive/ outside `wmrgen derive`:\n" + "\n".join(bad)


@pytest.mark.parametrize("module", ["wmrgen.base.reader", "wmrgen.base.c_emit", "derive.pipeline"])
def test_importing_a_lower_layer_loads_nothing_above_it(module):
    """What the rules mean at run time: importing the base (or the generator) executes no runtime module."""
    code = (f"import sys, {module}\n"
            "print('\\n'.join(m for m in sys.modules if m.startswith('wmrgen')"
            " and m != 'wmrgen' and not m.startswith('wmrgen.base')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == []


def test_the_command_line_loads_neither_derive_nor_sympy():
    code = ("import sys, wmrgen.cli\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('derive', 'sympy')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
