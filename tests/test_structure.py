"""House rules of the source tree, read from the source (ast), not from imports.

* The package's own modules import each other without a cycle (module-level
  imports only: a function-local import runs late and cannot deadlock a cycle).
* An import inside a function body is a deliberate lazy import: its line carries
  a ``# lazy:`` comment that says why.
* No module of the package is over 800 lines.
* No module imports pickle or another loader that runs code from a file, nor calls eval or exec.
"""

from __future__ import annotations

import ast
import io
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Source folder -> the dotted name it is installed as.
SOURCE_ROOTS = {"contour_fenicsx": "contour_fenicsx", "forms": "contour_fenicsx.forms",
                "meshes": "contour_fenicsx.meshes"}
MAX_LINES = 800


def _modules() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the package (a package is its ``__init__``)."""
    mods: dict[str, Path] = {}
    for folder, dotted in SOURCE_ROOTS.items():
        base = ROOT / folder
        for path in sorted(base.rglob("*.py")):
            rel = path.relative_to(base).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            mods[".".join([dotted, *parts])] = path
    return mods


MODULES = _modules()


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def _resolve(current: str, module: str | None, level: int) -> str:
    """Absolute dotted name of ``from <level dots><module> import ...`` in ``current``."""
    if level == 0:
        return module or ""
    base = current.split(".")
    if not _is_package(current):
        base = base[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([module] if module else []))


def _targets(current: str, node: ast.Import | ast.ImportFrom) -> set[str]:
    """The package's own modules that an import statement loads (a package: its ``__init__``)."""
    out: set[str] = set()

    def own(name: str) -> str | None:
        # the longest prefix of ``name`` that is one of our modules
        parts = name.split(".")
        for k in range(len(parts), 0, -1):
            cand = ".".join(parts[:k])
            if cand in MODULES:
                return cand
        return None

    if isinstance(node, ast.Import):
        for alias in node.names:
            if alias.name in MODULES:
                out.add(alias.name)
            elif (m := own(alias.name)) is not None and alias.name.startswith("contour_fenicsx"):
                out.add(m)
        return out
    base = _resolve(current, node.module, node.level)
    if not base.startswith("contour_fenicsx"):
        return out
    for alias in node.names:
        sub = f"{base}.{alias.name}"
        if sub in MODULES:
            out.add(sub)
        elif (m := own(base)) is not None:
            out.add(m)
    out.discard(current)
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _module_level_imports(tree: ast.Module):
    """Import statements that run when the module is imported (not in functions or TYPE_CHECKING blocks)."""
    stack: list[ast.AST] = list(tree.body)
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            continue
        elif isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend(node.orelse)
        else:
            stack.extend(ast.iter_child_nodes(node))


def _function_imports(tree: ast.Module):
    """Import statements inside a function body (at any depth)."""
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for node in ast.walk(fn):
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    yield node


def _parse(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), filename=str(path))


def import_graph() -> dict[str, set[str]]:
    """Module -> the package's own modules it imports at module level."""
    graph: dict[str, set[str]] = {}
    for name, path in MODULES.items():
        edges: set[str] = set()
        for node in _module_level_imports(_parse(path)):
            edges |= _targets(name, node)
        graph[name] = edges
    return graph


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle (as a closed path ``a -> ... -> a``) for every strongly connected component with one."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    comps: list[list[str]] = []
    counter = [0]

    def strongconnect(v: str) -> None:  # Tarjan (the graph is small: recursion is fine)
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph.get(v, ()):
                comps.append(comp)

    for v in sorted(graph):
        if v not in index:
            strongconnect(v)
    cycles = []
    for comp in comps:
        members = set(comp)
        start = min(comp)
        # breadth-first search for the shortest path back to start inside the component
        prev: dict[str, str] = {}
        frontier = [start]
        found = None
        while frontier and found is None:
            nxt = []
            for v in frontier:
                for w in sorted(graph[v] & members):
                    if w == start:
                        found = v
                        break
                    if w not in prev:
                        prev[w] = v
                        nxt.append(w)
                if found is not None:
                    break
            frontier = nxt
        path = [start]
        v = found
        while v is not None and v != start:
            path.append(v)
            v = prev.get(v)
        cycles.append([start, *reversed(path[1:]), start])
    return cycles


def test_the_checker_sees_a_cycle_and_resolves_relative_imports():
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []
    assert _resolve("contour_fenicsx.wall.model", "surfaces", 1) == "contour_fenicsx.wall.surfaces"
    assert _resolve("contour_fenicsx.wall", "model", 1) == "contour_fenicsx.wall.model"
    assert _resolve("contour_fenicsx.wall.model", None, 2) == "contour_fenicsx"
    tree = ast.parse("import os\nfrom contour_fenicsx.meshes import braid\nfrom contour_fenicsx.errors import InputError\n"
                     "def f():\n    import contour_fenicsx.log\n")
    targets = set().union(*(_targets("contour_fenicsx.metrics", n) for n in _module_level_imports(tree)))
    assert targets == {"contour_fenicsx.meshes.braid", "contour_fenicsx.errors"}
    assert len(list(_function_imports(tree))) == 1


def test_the_package_modules_import_each_other_without_a_cycle():
    assert "contour_fenicsx.meshes.braid" in MODULES and "contour_fenicsx.forms.beam" in MODULES
    cycles = find_cycles(import_graph())
    assert not cycles, "import cycles among the package's modules:\n" + "\n".join(" -> ".join(c) for c in cycles)


def _comment_lines(source: str) -> dict[int, str]:
    comments: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.string
    return comments


def test_function_local_imports_say_why_they_are_lazy():
    bad = []
    for name, path in MODULES.items():
        source = path.read_text()
        comments = _comment_lines(source)
        for node in _function_imports(ast.parse(source)):
            lines = range(node.lineno, (node.end_lineno or node.lineno) + 1)
            if not any(comments.get(k, "").lstrip("# ").startswith("lazy:") for k in lines):
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: {ast.unparse(node)}")
    assert not bad, "function-local imports without a '# lazy: <reason>' comment:\n" + "\n".join(bad)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_module_is_over_800_lines(name):
    n = len(MODULES[name].read_text().splitlines())
    assert n <= MAX_LINES, f"{MODULES[name].relative_to(ROOT)} has {n} lines (at most {MAX_LINES})"


#: Modules that run code from a file when they load it: no checkpoint, state or input may go through them.
CODE_LOADERS = {"pickle", "dill", "cloudpickle", "shelve", "marshal", "joblib", "torch"}


def test_no_module_loads_data_through_code_loaders():
    found = []
    for name, path in MODULES.items():
        for node in ast.walk(_parse(path)):
            if isinstance(node, ast.Import):
                roots = {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                roots = {node.module.split(".")[0]}
            elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in {"eval", "exec"}:
                roots = {node.func.id}
            else:
                continue
            found += [f"{name}:{node.lineno} {r}" for r in roots & (CODE_LOADERS | {"eval", "exec"})]
    assert not found, found
