"""The package's import graph: no import circles between modules, except the ones listed here as
debt (each with what would remove it), so that no new one creeps in and a removed one is struck off.

Every import counts, at module level or inside a function (a deferred import is still a
dependency). Two kinds of edge are left out: a package's ``__init__`` importing its own submodules
(re-exports) and a submodule importing from its own package (the base class a package's
``__init__`` defines), the usual shape of a Python package.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "src" / "kneelab"

#: circles that remain, each a sorted tuple of modules, with what removes it
KNOWN: dict = {}  #: none left: the last two were removed by kneelab.keydocs and the runtime facade

#: the layers of docs/architecture.md, bottom up: a module imports only from its own line or those
#: above it (a package's modules are placed by prefix; the longest prefix wins)
LAYERS = [
    ("kneelab.errors", "kneelab.layout", "kneelab.cliutil", "kneelab.seeds", "kneelab.csvtext", "kneelab.text", "kneelab.model._kernels",
     "kneelab.engine.rng", "kneelab._io", "kneelab.report.figures", "kneelab.provenance"),
    ("kneelab.schema", "kneelab._validate", "kneelab.contract", "kneelab.model", "kneelab.kernels"),
    ("kneelab.controllers", "kneelab.references", "kneelab.disturbances", "kneelab.sensors", "kneelab.phase"),
    ("kneelab.scenario", "kneelab.result", "kneelab.metrics"),
    ("kneelab.scenarios", "kneelab.keydocs"),
    ("kneelab.engine",),
    ("kneelab.runtime.core", "kneelab.runtime.sil", "kneelab.runtime.tick", "kneelab.runtime.supervisor",
     "kneelab.runtime.faults", "kneelab.uncertainty", "kneelab.backends", "kneelab.paper"),
    ("kneelab.experiment", "kneelab.config"),
    ("kneelab.runtime", "kneelab.compare", "kneelab.tuning", "kneelab.stability", "kneelab.report", "kneelab.hardware",
     "kneelab.check", "kneelab.warmup"),
    ("kneelab.cli", "kneelab.__main__", "kneelab"),
]


def layer_of(mod: str) -> int:
    best, at = -1, None
    for i, names in enumerate(LAYERS):
        for n in names:
            if (mod == n or mod.startswith(n + ".")) and len(n) > best:
                best, at = len(n), i
    assert at is not None, f"{mod} is in no layer: place it in tests/test_layers.py's LAYERS (and docs/architecture.md)"
    return at


def _modules() -> dict:
    out = {}
    for p in PKG.rglob("*.py"):
        parts = list(p.relative_to(PKG.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def _source(mod: str, is_pkg: bool, node) -> str:
    """The absolute module an ``ImportFrom`` node of module ``mod`` imports from."""
    if not node.level:
        return node.module or ""
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _targets(mod: str, is_pkg: bool, node, mods) -> set:
    if isinstance(node, ast.Import):
        return {a.name for a in node.names}
    m = _source(mod, is_pkg, node)
    subs = {f"{m}.{a.name}" for a in node.names if f"{m}.{a.name}" in mods}
    return subs if len(subs) == len(node.names) else subs | {m}


def import_graph() -> dict:
    mods = _modules()
    graph = {}
    for mod, path in mods.items():
        is_pkg = path.name == "__init__.py"
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                deps |= _targets(mod, is_pkg, node, mods)
        deps = {d for d in deps if d in mods and d != mod}
        # a package and its own submodules: re-exports and base classes (see the module docstring)
        deps = {d for d in deps if not d.startswith(mod + ".") and not mod.startswith(d + ".")}
        graph[mod] = deps
    return graph


def circles(graph: dict) -> set:
    """The strongly connected components of more than one module (Tarjan), as sorted tuples."""
    index, low, stack, on, out = {}, {}, [], set(), set()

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
                out.add(tuple(sorted(comp)))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_new_import_circle_and_the_known_ones_still_listed():
    found = circles(import_graph())
    new = found - set(KNOWN)
    assert not new, f"new import circles: {sorted(new)}"
    gone = set(KNOWN) - found
    assert not gone, f"these circles are gone: strike them off KNOWN: {sorted(gone)}"


def test_the_circle_finder_sees_a_circle():
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert circles(g) == {("a", "b", "c")}
    assert circles({"a": {"b"}, "b": set()}) == set()


def test_the_leaf_modules_import_nothing_of_kneelab():
    """layout (the accumulator) and errors sit below everything."""
    g = import_graph()
    assert g["kneelab.layout"] == set() and g["kneelab.errors"] == set() and g["kneelab.cliutil"] == set()
    assert g["kneelab.seeds"] == set()


def test_no_module_imports_from_a_layer_above_its_own():
    g = import_graph()
    up = sorted(f"{m} (layer {layer_of(m)}) imports {d} (layer {layer_of(d)})"
                for m, deps in g.items() for d in deps if layer_of(d) > layer_of(m))
    assert not up, "imports from a higher layer:\n" + "\n".join(up)


def test_the_layer_check_sees_an_upward_import():
    assert layer_of("kneelab.scenario") < layer_of("kneelab.runtime.core") < layer_of("kneelab.runtime")
    assert layer_of("kneelab.engine.template") == layer_of("kneelab.engine") and layer_of("kneelab.engine.rng") == 0


#: private names another module still imports, with what removes each
PRIVATE_KNOWN: dict = {}  #: none left


def private_imports() -> set:
    """(importer, module, name) for every ``from kneelab.x import _name`` of another module's
    private name (a leading underscore, not a dunder), in src/kneelab."""
    mods = _modules()
    out = set()
    for mod, path in mods.items():
        is_pkg = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.ImportFrom):
                continue
            src = _source(mod, is_pkg, node)
            if not src.startswith("kneelab"):
                continue
            for a in node.names:
                if a.name.startswith("_") and not a.name.startswith("__") and f"{src}.{a.name}" not in mods:
                    if src != mod and not mod.startswith(src + ".") and not src.startswith(mod + "."):
                        out.add((mod, src, a.name))
    return out


def test_no_module_imports_another_modules_private_name():
    found = private_imports()
    new = found - set(PRIVATE_KNOWN)
    assert not new, f"private names imported across modules (make them public where shared): {sorted(new)}"
    gone = set(PRIVATE_KNOWN) - found
    assert not gone, f"strike these off PRIVATE_KNOWN: {sorted(gone)}"
