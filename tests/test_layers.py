"""The layers the source tree shows, kept: imports run down the layers, never in a circle, never to another
module's private names; modules stay small; imports inside functions are only for the heavy libraries.

The layers, bottom to top (docs/architecture.md draws them): ``io`` (files, formats, errors), ``config``,
``run`` (the registry, the runner, provenance, executors, locks), the domain packages (``geometry``, then
``robots`` and ``selection``, ``bim``, ``records``, ``navigation``, ``planning``, ``visibility`` and
``simulation``, ``adapt``), ``report``,
``stages``, ``tools``, and on top the API (``viewsel/__init__.py``) and the CLI. A module may import its own
package and any package of a lower rank; packages of one rank are independent of each other.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src" / "viewsel"

RANK: dict[str, int] = {
    "version": 0,
    "io": 1,
    "config": 2,
    "run": 3,
    "geometry": 4,
    "robots": 5,
    "selection": 5,
    "bim": 6,
    "records": 7,
    "navigation": 8,
    "planning": 9,
    "visibility": 10,
    "simulation": 10,
    "adapt": 11,
    "report": 12,
    "stages": 13,
    "tools": 14,
    "__init__": 15,
    "cli": 16,
}
"""Each top-level module or package of viewsel, by its layer: imports go to a lower number (or the same package)."""

HEAVY = {"open3d", "pybullet", "pybullet_data", "ompl", "dask", "distributed", "viser",
         # named others: slow to import (a second or more between them) and needed by one command or stage each
         "matplotlib", "pymoo", "numba", "ifcopenshell", "rhino3dm", "pyarrow", "trimesh", "scipy", "PIL",
         "shapely", "xacro"}
"""Libraries a function may import where it needs them, so that `viewsel --help` and ``import viewsel`` stay
fast (tests/test_cli.py checks what start-up imports)."""

LAZY_VIEWSEL = {
    "__init__": "the API imports what each call needs when it is called, so `import viewsel` stays light",
    "cli/main.py": "each command imports its stage or tool when it runs, so `viewsel --help` stays fast",
}
"""Modules that may import viewsel modules inside functions, and why."""

SIZE_LIMIT = 600
SIZE_EXCEPTIONS: dict[str, str] = {}
"""Modules allowed over SIZE_LIMIT lines, each with its reason."""


def modules() -> list[Path]:
    return sorted(p for p in SRC.rglob("*.py") if "__pycache__" not in p.parts and p.parts[len(SRC.parts)] != "examples")


def dotted(path: Path, root: Path = SRC) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(["viewsel"] + parts)


def top_of(name: str) -> str:
    """The layer key of a dotted viewsel module name: ``viewsel.run.registry`` -> ``run``, ``viewsel`` -> ``__init__``."""
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def imports(path: Path, root: Path = SRC) -> list[tuple[str, list[str], int, bool]]:
    """(module, names, line, inside a function) of every import of a viewsel module in a file, relative
    imports resolved."""
    tree = ast.parse(path.read_text())
    me = dotted(path, root)
    package = me.split(".") if path.name == "__init__.py" else me.split(".")[:-1]
    found = []

    def visit(node, in_func: bool):
        for child in ast.iter_child_nodes(node):
            inner = in_func or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package[:len(package) - (child.level - 1)]
                    mod = ".".join(base + ([child.module] if child.module else []))
                else:
                    mod = child.module or ""
                found.append((mod, [a.name for a in child.names], child.lineno, in_func))
            elif isinstance(child, ast.Import):
                for a in child.names:
                    found.append((a.name, [], child.lineno, in_func))
            visit(child, inner)

    visit(tree, False)
    return found


def viewsel_targets(mod: str, names: list[str], known: set[str]) -> list[str]:
    """The viewsel modules an import statement depends on: ``from viewsel.bim import scene`` -> viewsel.bim.scene."""
    if not (mod == "viewsel" or mod.startswith("viewsel.")):
        return []
    subs = [f"{mod}.{n}" for n in names if f"{mod}.{n}" in known]
    return subs + ([mod] if len(subs) < len(names) or not names else [])


def graph(root: Path = SRC, paths=None):
    paths = paths if paths is not None else modules()
    known = {dotted(p, root) for p in paths}
    edges = defaultdict(set)
    for p in paths:
        me = dotted(p, root)
        for mod, names, _, _ in imports(p, root):
            for t in viewsel_targets(mod, names, known):
                if t != me:
                    edges[me].add(t)
    return known, edges


def upward_imports(root: Path = SRC, paths=None) -> list[str]:
    known, edges = graph(root, paths)
    bad = []
    for a in sorted(edges):
        for b in sorted(edges[a]):
            ta, tb = top_of(a), top_of(b)
            if ta == tb or tb == "version" and ta == "__init__":
                continue
            if ta not in RANK or tb not in RANK:
                bad.append(f"{a} -> {b}: a package without a layer (add it to RANK)")
            elif RANK[tb] >= RANK[ta]:
                bad.append(f"{a} -> {b}: {ta} (layer {RANK[ta]}) imports {tb} (layer {RANK[tb]})")
    return bad


def circles(root: Path = SRC, paths=None) -> list[list[str]]:
    """Every import circle among modules (Tarjan's strongly connected components of more than one module)."""
    known, edges = graph(root, paths)
    index, low, stack, on, out = {}, {}, [], set(), []

    def strong(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                strong(w)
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
                out.append(sorted(comp))

    for v in sorted(known):
        if v not in index:
            strong(v)
    return out


def private_imports(root: Path = SRC, paths=None) -> list[str]:
    """``from other import _name`` and ``other._name`` across viewsel modules."""
    paths = paths if paths is not None else modules()
    known = {dotted(p, root) for p in paths}
    bad = []
    for p in paths:
        me = dotted(p, root)
        bound = {}
        for mod, names, line, _ in imports(p, root):
            if not (mod == "viewsel" or mod.startswith("viewsel.")):
                continue
            for n in names:
                if f"{mod}.{n}" in known:
                    bound[n] = f"{mod}.{n}"
                elif n.startswith("_") and not n.startswith("__") and mod != me:
                    bad.append(f"{p.relative_to(root)}:{line} imports {mod}.{n}")
        for node in ast.walk(ast.parse(p.read_text())):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in bound
                    and node.attr.startswith("_") and not node.attr.startswith("__")):
                bad.append(f"{p.relative_to(root)}:{node.lineno} uses {bound[node.value.id]}.{node.attr}")
    return bad


def function_imports(root: Path = SRC, paths=None) -> list[str]:
    """Imports inside functions that are neither of a heavy library nor in a module allowed to (LAZY_VIEWSEL)."""
    paths = paths if paths is not None else modules()
    bad = []
    for p in paths:
        rel = p.relative_to(root).as_posix()
        lazy_ok = rel in LAZY_VIEWSEL or (rel == "__init__.py" and "__init__" in LAZY_VIEWSEL)
        for mod, names, line, in_func in imports(p, root):
            if not in_func:
                continue
            top = mod.split(".")[0]
            if top == "viewsel" and lazy_ok:
                continue
            if top in HEAVY:
                continue
            bad.append(f"{rel}:{line} imports {mod or names} inside a function")
    return bad


def long_modules(root: Path = SRC, paths=None) -> list[str]:
    paths = paths if paths is not None else modules()
    out = []
    for p in paths:
        rel = p.relative_to(root).as_posix()
        n = len(p.read_text().splitlines())
        if n > SIZE_LIMIT and rel not in SIZE_EXCEPTIONS:
            out.append(f"{rel}: {n} lines")
    return out


def test_every_package_has_a_layer():
    tops = {top_of(dotted(p)) for p in modules()}
    assert tops <= set(RANK), sorted(tops - set(RANK))


def test_imports_run_down_the_layers():
    bad = upward_imports()
    assert not bad, "imports that run up the layers (or across one layer):\n" + "\n".join(bad)


def test_no_import_circle():
    found = circles()
    assert not found, "import circles:\n" + "\n".join(" -> ".join(c) for c in found)


def test_no_module_imports_another_modules_private_name():
    bad = private_imports()
    assert not bad, "\n".join(bad)


def test_imports_inside_functions_are_only_for_heavy_libraries():
    bad = function_imports()
    assert not bad, "\n".join(bad)


def test_no_module_is_over_the_size_limit():
    bad = long_modules()
    assert not bad, f"modules over {SIZE_LIMIT} lines (split them, or name the exception and why):\n" + "\n".join(bad)


def test_no_stage_imports_another_stage():
    known, edges = graph()
    bad = [f"{a} -> {b}" for a in edges for b in edges[a]
           if top_of(a) == top_of(b) == "stages" and a != "viewsel.stages" and b != "viewsel.stages"]
    assert not bad, "stage modules reach each other through the registry, never by import:\n" + "\n".join(bad)


def test_the_checkers_find_what_they_are_for(tmp_path):
    """Each check above is only as good as its reader of imports: a made-up tree with one of each fault."""
    root = tmp_path / "viewsel"
    for rel, text in {
        "__init__.py": "",
        "io/__init__.py": "",
        "io/files.py": "from ..stages import plan\n\ndef _hidden():\n    pass\n",  # up the layers
        "stages/__init__.py": "",
        "stages/plan.py": "from viewsel.io.files import _hidden\nfrom . import optimize\n",
        "stages/optimize.py": "def f():\n    from viewsel.stages import plan\n    import numpy\n    import open3d\n",
        "run/__init__.py": "",
        "run/a.py": "from viewsel.run import b\nfrom viewsel.io import files\nfiles._hidden()\n",
        "run/b.py": "from . import a\n" + "x = 1\n" * 700,
    }.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    paths = sorted(root.rglob("*.py"))
    assert upward_imports(root, paths) == ["viewsel.io.files -> viewsel.stages.plan: io (layer 1) imports stages (layer 13)"]
    assert sorted(map(tuple, circles(root, paths))) == [
        ("viewsel.io.files", "viewsel.stages.optimize", "viewsel.stages.plan"), ("viewsel.run.a", "viewsel.run.b")]
    assert private_imports(root, paths) == ["run/a.py:3 uses viewsel.io.files._hidden",
                                            "stages/plan.py:1 imports viewsel.io.files._hidden"]
    assert function_imports(root, paths) == ["stages/optimize.py:2 imports viewsel.stages inside a function",
                                             "stages/optimize.py:3 imports numpy inside a function"]
    assert long_modules(root, paths) == ["run/b.py: 701 lines"]
