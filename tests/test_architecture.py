"""The house's import rules, read from the source with `ast` (nothing is imported).

The flow is one way: the ground package `common` imports nothing of ours; the stages
`motions` ← `simulate`, `motions` ← `realdata` and `motions` ← `train` import only
downwards (train reads data only through `common.layout`); only the top floor
`lidarcap` imports every stage. Every import counts for the layers, also those inside
functions (a lazy import is still a dependency); import circles are looked for among
the imports that run when a module is imported (module level, not under
`if TYPE_CHECKING:`), the ones that can break an import.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("common", "motions", "simulate", "realdata", "train", "lidarcap")
# Which of our top-level packages each one must not import.
FORBIDDEN = {
    "common": {"motions", "simulate", "realdata", "train", "lidarcap"},
    "motions": {"simulate", "realdata", "train", "lidarcap"},
    "simulate": {"realdata", "train", "lidarcap"},
    "realdata": {"simulate", "train", "lidarcap"},
    "train": {"simulate", "realdata", "lidarcap"},
    "lidarcap": set(),
}


@dataclass(frozen=True)
class Edge:
    source: str        # importing module, dotted
    target: str        # imported module of ours, dotted (the deepest one that exists)
    path: Path         # file of the import statement
    line: int
    module_level: bool  # runs when `source` is imported

    def __str__(self) -> str:
        return f"{self.source} -> {self.target} ({self.path}:{self.line})"


def find_modules(root: Path, packages: tuple[str, ...]) -> dict[str, Path]:
    """Dotted module name -> file, for every .py file under the packages."""
    modules = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join(parts)] = path
    return modules


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
        (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _import_nodes(tree: ast.Module) -> list[tuple[ast.Import | ast.ImportFrom, bool]]:
    """Every import statement with whether it runs at import time of the module."""
    found = []

    def visit(node: ast.AST, module_level: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                found.append((child, module_level))
            elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                visit(child, False)
            elif isinstance(child, ast.If) and _is_type_checking(child.test):
                for stmt in child.body:
                    visit(ast.Module(body=[stmt], type_ignores=[]), False)
                for stmt in child.orelse:
                    visit(ast.Module(body=[stmt], type_ignores=[]), module_level)
            else:
                visit(child, module_level)

    visit(tree, True)
    return found


def _ours(name: str, modules: dict[str, Path]) -> str | None:
    """The deepest module of ours that `name` (a dotted module or module.attribute) names."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        candidate = ".".join(parts[:n])
        if candidate in modules:
            return candidate
    return None


def import_edges(root: Path, packages: tuple[str, ...] = PACKAGES) -> list[Edge]:
    """Every import from one of our modules to another, including function-level ones."""
    modules = find_modules(root, packages)
    edges = []
    for source, path in modules.items():
        is_package = path.name == "__init__.py"
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node, module_level in _import_nodes(tree):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            else:
                base = node.module or ""
                if node.level:
                    # `from . import x` in a/b.py is a.x; in a/__init__.py it is a.x as well.
                    anchor = source.split(".")
                    anchor = anchor[: len(anchor) - node.level + (1 if is_package else 0)]
                    base = ".".join(anchor + ([base] if base else []))
                # `from a import b` imports the module a.b when there is one, else a's name b.
                names = [f"{base}.{alias.name}" if alias.name != "*" else base for alias in node.names]
            for name in names:
                target = _ours(name, modules)
                if target is not None and target != source:
                    rel = path.relative_to(root)
                    edges.append(Edge(source, target, rel, node.lineno, module_level))
    return edges


def layer_violations(edges: list[Edge]) -> list[str]:
    bad = []
    for e in edges:
        src, dst = e.source.split(".")[0], e.target.split(".")[0]
        if dst in FORBIDDEN.get(src, set()):
            bad.append(f"{e}: {src} must not import {dst}")
    return bad


def _strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's components of the graph (iterative: no recursion limit to meet)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                components.append(sorted(component))
    return components


def import_circles(edges: list[Edge]) -> list[str]:
    """One circle per strongly connected group of module-level imports, edge by edge."""
    graph: dict[str, set[str]] = {}
    where: dict[tuple[str, str], Edge] = {}
    for e in edges:
        if e.module_level:
            graph.setdefault(e.source, set()).add(e.target)
            graph.setdefault(e.target, set())
            where.setdefault((e.source, e.target), e)
    circles = []
    for component in _strongly_connected(graph):
        if len(component) < 2:
            continue
        members = set(component)
        # Shortest way back to the first member, within the component.
        start = component[0]
        came_from: dict[str, str] = {}
        frontier = [start]
        while start not in came_from:
            nxt = []
            for node in frontier:
                for child in sorted(graph[node] & members):
                    if child not in came_from:
                        came_from[child] = node
                        nxt.append(child)
            frontier = nxt
        path = [start]
        while path[-1] != start or len(path) == 1:
            path.append(came_from[path[-1]])
        path.reverse()
        circles.append("circle: " + "; ".join(str(where[a, b]) for a, b in zip(path, path[1:])))
    return circles


def test_stages_import_only_downwards():
    bad = layer_violations(import_edges(ROOT))
    assert not bad, "imports against the flow common <- motions <- simulate/realdata/train <- lidarcap:\n" + \
        "\n".join(bad)


def test_no_import_circles():
    circles = import_circles(import_edges(ROOT))
    assert not circles, "module-level import circles:\n" + "\n".join(circles)


def test_the_checker_finds_what_it_looks_for(tmp_path):
    """A small tree with one of each offence: the checks above can fail."""
    files = {
        "common/__init__.py": "",
        "common/errors.py": "def f():\n    from motions import body\n",           # ground imports a stage
        "motions/__init__.py": "",
        "motions/body.py": "from . import kinds\n",                                  # circle body <-> kinds
        "motions/kinds.py": "from motions.body import forward\n",
        "motions/lazy.py": "def g():\n    import motions.body\n",                    # lazy: no circle
        "simulate/__init__.py": "",
        "simulate/scan.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import train.loop\n"
                            "import common.errors\n",                                # layer, not circle
        "train/__init__.py": "",
        "train/loop.py": "import simulate.scan\nimport numpy\n",                     # train imports simulate
        "lidarcap/__init__.py": "",
        "lidarcap/cli.py": "from simulate import scan\nfrom train.loop import x\nimport motions\n",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    edges = import_edges(tmp_path)
    assert {(e.source, e.target, e.module_level) for e in edges} == {
        ("common.errors", "motions.body", False),
        ("motions.body", "motions.kinds", True),
        ("motions.kinds", "motions.body", True),
        ("motions.lazy", "motions.body", False),
        ("simulate.scan", "train.loop", False),
        ("simulate.scan", "common.errors", True),
        ("train.loop", "simulate.scan", True),
        ("lidarcap.cli", "simulate.scan", True),
        ("lidarcap.cli", "train.loop", True),
        ("lidarcap.cli", "motions", True),
    }
    assert layer_violations(edges) == [
        f"common.errors -> motions.body ({Path('common/errors.py')}:2): common must not import motions",
        f"simulate.scan -> train.loop ({Path('simulate/scan.py')}:3): simulate must not import train",
        f"train.loop -> simulate.scan ({Path('train/loop.py')}:1): train must not import simulate",
    ]
    # simulate.scan -> train.loop is under TYPE_CHECKING, so train.loop <-> simulate.scan is no circle.
    assert import_circles(edges) == [
        f"circle: motions.body -> motions.kinds ({Path('motions/body.py')}:1); "
        f"motions.kinds -> motions.body ({Path('motions/kinds.py')}:1)"]
