"""The layers of docs/architecture.md, checked over the import graph of src/beadflow.

Every ``import`` and ``from ... import`` of a beadflow module is collected from the source (at module
level and inside functions alike) and checked against the layer table: no module imports a layer above
its own, none imports the root package for a name it defines, and the import graph has no cycle, at
module level or inside functions.
"""
from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
PKG = SRC / "beadflow"

#: (module prefix, layer): a higher layer may import a lower one, never the reverse.
LAYERS = (
    ("beadflow._version", 0), ("beadflow.errors", 0), ("beadflow.fileio", 0), ("beadflow.plotting", 0), ("beadflow.forked", 0),
    ("beadflow.provenance", 0), ("beadflow.tomlread", 0), ("beadflow.serialize", 0),
    ("beadflow.model", 1),
    ("beadflow.units", 2),
    ("beadflow.sweep", 3), ("beadflow.bench", 3), ("beadflow.results_io", 3),
    ("beadflow.lab", 4),
    ("beadflow.maps", 5),
    ("beadflow.fit", 6),
    ("beadflow.report", 7),
    ("beadflow.pipeline", 8),
    ("beadflow.cli", 9), ("beadflow.__main__", 9),
)

#: what the numerical core may not touch: units, files, tables, plotting (it returns plain data)
MODEL_FORBIDDEN = ("beadflow.units", "beadflow.fileio", "beadflow.plotting", "pandas", "matplotlib", "pint")


def module_name(path: Path, src: Path = SRC) -> str:
    rel = path.relative_to(src).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def is_module(name: str, src: Path = SRC) -> bool:
    base = src.joinpath(*name.split("."))
    return base.with_suffix(".py").exists() or (base / "__init__.py").exists()


def imports_of(path: Path, src: Path = SRC):
    """``(imported module, line, at module level)`` for every import in ``path``, relative ones resolved."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    me = module_name(path, src)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    top = {id(n) for n in tree.body}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno, id(node) in top
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for alias in node.names:
                sub = f"{mod}.{alias.name}"
                yield (sub if is_module(sub, src) else mod), node.lineno, id(node) in top


def layer(name: str) -> int | None:
    best = None
    for prefix, rank in LAYERS:
        if name == prefix or name.startswith(prefix + "."):
            best = rank
    return best


def graph(src: Path = SRC):
    edges = []
    for path in sorted((src / "beadflow").rglob("*.py")):
        me = module_name(path, src)
        for target, line, toplevel in imports_of(path, src):
            edges.append((me, target, f"{path.relative_to(src)}:{line}", toplevel))
    return edges


def upward(edges) -> list[str]:
    wrong = []
    for me, target, where, _ in edges:
        if not target.startswith("beadflow.") or me == "beadflow":
            continue
        a, b = layer(me), layer(target)
        if a is not None and b is not None and b > a:
            wrong.append(f"{where}: {me} (layer {a}) imports {target} (layer {b})")
    return wrong


EDGES = graph()


def test_every_module_has_a_layer():
    missing = sorted({me for me, *_ in EDGES if me != "beadflow" and layer(me) is None}
                     | {module_name(p) for p in PKG.rglob("*.py")
                        if module_name(p) != "beadflow" and layer(module_name(p)) is None})
    assert not missing, f"modules outside the layer table of docs/architecture.md: {missing}"


def test_no_upward_import():
    wrong = upward(EDGES)
    assert not wrong, "upward imports:\n" + "\n".join(wrong)


def test_nothing_imports_the_root_package():
    wrong = [f"{where}: {me} imports the root package" for me, target, where, _ in EDGES
             if target == "beadflow" and me != "beadflow" and me != "beadflow.__main__"]
    assert not wrong, "\n".join(wrong)


def test_model_returns_data():
    wrong = [f"{where}: {me} imports {target}" for me, target, where, _ in EDGES
             if me.startswith("beadflow.model") and any(target == f or target.startswith(f + ".")
                                                         for f in MODEL_FORBIDDEN)]
    assert not wrong, "the numerical core must not touch units, files or plotting:\n" + "\n".join(wrong)


def test_no_pyplot_in_the_library():
    wrong = [f"{where}: {me} imports pyplot" for me, target, where, _ in EDGES
             if target == "matplotlib.pyplot" and not me.startswith("beadflow.cli")]
    assert not wrong, "library figures are free-standing (beadflow.plotting):\n" + "\n".join(wrong)


def cycles(edges) -> list[str]:
    """Every import cycle among beadflow's modules, module- or function-level alike: one line per strongly
    connected component of the import graph, naming each of its imports (file and line)."""
    adj: dict = {}
    for me, target, where, _ in edges:
        if target.startswith("beadflow") and target != me:
            adj.setdefault(me, {}).setdefault(target, []).append(where)
    index, low, on, stack, found = {}, {}, set(), [], []
    for root in sorted(adj):  # Tarjan's algorithm, iterative
        if root in index:
            continue
        work = [(root, iter(sorted(adj.get(root, ()))))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            node, nexts = work[-1]
            nxt = next(nexts, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = len(index)
                    stack.append(nxt)
                    on.add(nxt)
                    work.append((nxt, iter(sorted(adj.get(nxt, ())))))
                elif nxt in on:
                    low[node] = min(low[node], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    m = stack.pop()
                    on.discard(m)
                    comp.append(m)
                    if m == node:
                        break
                if len(comp) > 1:
                    inside = sorted(f"{a} -> {b} ({', '.join(adj[a][b])})" for a in comp for b in adj.get(a, ())
                                    if b in comp)
                    found.append("; ".join(inside))
    return found


def test_no_import_cycle():
    """No cycle at all, whether the imports run at module level or inside functions (a function-level
    cycle is still two modules that cannot be understood, tested or moved apart)."""
    found = cycles(EDGES)
    assert not found, "import cycles:\n" + "\n".join(found)


def test_the_check_sees_a_cycle_behind_function_level_imports(tmp_path):
    """A made-up tree with a -> b at module level and b -> c -> a inside functions: one cycle of three."""
    for rel, text in {"beadflow/__init__.py": "", "beadflow/fit/__init__.py": "",
                      "beadflow/fit/a.py": "from beadflow.fit import b\n",
                      "beadflow/fit/b.py": "def f():\n    from . import c\n",
                      "beadflow/fit/c.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from beadflow.fit.a import X\n",
                      "beadflow/fit/d.py": "from beadflow.fit import a\n"}.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    found = cycles(graph(tmp_path))
    assert found == ["beadflow.fit.a -> beadflow.fit.b (beadflow/fit/a.py:1); "
                     "beadflow.fit.b -> beadflow.fit.c (beadflow/fit/b.py:2); "
                     "beadflow.fit.c -> beadflow.fit.a (beadflow/fit/c.py:3)"], found


def test_the_check_sees_a_wrong_way_import(tmp_path):
    """A made-up tree with one upward import (model -> lab, inside a function, relative) is flagged."""
    for rel, text in {"beadflow/__init__.py": "", "beadflow/model/__init__.py": "", "beadflow/lab/__init__.py": "",
                      "beadflow/lab/scene.py": "X = 1\n",
                      "beadflow/model/solve.py": "def f():\n    from ..lab import scene\n    return scene\n"}.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    wrong = upward(graph(tmp_path))
    assert wrong == ["beadflow/model/solve.py:2: beadflow.model.solve (layer 1) imports beadflow.lab.scene (layer 4)"]
