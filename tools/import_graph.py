"""The package-level import graph of ``vla0_data``, read from the source with ``ast`` (nothing is
imported, no dependency beyond the standard library).

A node is a subpackage or top-level module of ``vla0_data`` (``sources``, ``convert``,
``errors``, ...); an edge ``a -> b`` means some module of ``a`` imports one of ``b``, at the
top of a file or inside a function (a deferred import is still a dependency). Imports guarded
by ``if TYPE_CHECKING:`` are edges too unless ``--runtime`` is given. ``vla0_data`` itself (its
``__init__``, which re-exports names lazily) is the node ``vla0_data``.

    python tools/import_graph.py                 # one line per package: what it imports
    python tools/import_graph.py --mermaid       # a mermaid flowchart
    python tools/import_graph.py --mermaid --runtime --reduce   # the one in docs/architecture.md
    python tools/import_graph.py --dot > g.dot   # Graphviz
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "vla0_data"


@dataclass(frozen=True)
class Import:
    """One import of a vla0_data module by another."""

    source: str  # the importing module, dotted
    target: str  # the imported module (or the package whose name it imports), dotted
    line: int
    type_only: bool  # under ``if TYPE_CHECKING:``


def module_name(path: Path, package_dir: Path) -> str:
    rel = path.relative_to(package_dir.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST, module: str, is_package: bool) -> Iterator[tuple[str, int, bool]]:
    """(imported module, line, type only) for every import in ``tree``."""

    def walk(node: ast.AST, type_only: bool) -> Iterator[tuple[str, int, bool]]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                for sub in child.body:
                    yield from walk_one(sub, True)
                for sub in child.orelse:
                    yield from walk_one(sub, type_only)
                continue
            yield from walk_one(child, type_only)

    def walk_one(node: ast.AST, type_only: bool) -> Iterator[tuple[str, int, bool]]:
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno, type_only
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the importing module's package
                here = module.split(".") if is_package else module.split(".")[:-1]
                anchor = here[: len(here) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            for alias in node.names:
                # ``from pkg import sub`` imports the module pkg.sub when there is one
                yield f"{base}.{alias.name}", node.lineno, type_only
        else:
            yield from walk(node, type_only)

    yield from walk(tree, False)


def collect(package_dir: Path = ROOT / PACKAGE) -> list[Import]:
    """Every import of a vla0_data module by a vla0_data module."""
    files = sorted(package_dir.rglob("*.py"))
    modules = {module_name(p, package_dir) for p in files}
    out = []
    for path in files:
        name = module_name(path, package_dir)
        tree = ast.parse(path.read_text(), str(path))
        for target, line, type_only in _imports(tree, name, path.name == "__init__.py"):
            if target != PACKAGE and not target.startswith(PACKAGE + "."):
                continue
            while target not in modules and "." in target:  # a name, not a module: its module
                target = target.rsplit(".", 1)[0]
            out.append(Import(name, target, line, type_only))
    return out


def node_of(module: str) -> str:
    """The package-level node of a module: ``vla0_data.sources.lerobot.meta`` -> ``sources``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def graph(imports: list[Import], runtime: bool = False) -> dict[str, set[str]]:
    """Node -> the other nodes it imports."""
    out: dict[str, set[str]] = {}
    for imp in imports:
        if runtime and imp.type_only:
            continue
        a, b = node_of(imp.source), node_of(imp.target)
        out.setdefault(a, set())
        out.setdefault(b, set())
        if a != b:
            out[a].add(b)
    return out


def reduce(g: dict[str, set[str]]) -> dict[str, set[str]]:
    """The graph without the edges another path implies (``convert -> core`` where ``convert ->
    runner -> ... -> core``): what a drawing needs. The graph must have no cycle."""

    def reach(a: str, skip: tuple[str, str]) -> set[str]:
        seen: set[str] = set()
        todo = [b for b in g[a] if (a, b) != skip]
        while todo:
            n = todo.pop()
            if n not in seen:
                seen.add(n)
                todo += g[n]
        return seen

    return {a: {b for b in bs if b not in reach(a, (a, b))} for a, bs in g.items()}


def mermaid(g: dict[str, set[str]]) -> str:
    lines = ["flowchart BT"]
    for a in sorted(g):
        for b in sorted(g[a]):
            lines.append(f"    {a} --> {b}")
    return "\n".join(lines) + "\n"


def dot(g: dict[str, set[str]]) -> str:
    lines = ["digraph vla0_data {", "    rankdir=BT;"]
    for a in sorted(g):
        lines.append(f'    "{a}";')
        for b in sorted(g[a]):
            lines.append(f'    "{a}" -> "{b}";')
    return "\n".join([*lines, "}"]) + "\n"


def text(g: dict[str, set[str]]) -> str:
    return "".join(f"{a}: {', '.join(sorted(g[a])) or '-'}\n" for a in sorted(g))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    form = ap.add_mutually_exclusive_group()
    form.add_argument("--mermaid", action="store_true", help="a mermaid flowchart")
    form.add_argument("--dot", action="store_true", help="a Graphviz digraph")
    ap.add_argument("--runtime", action="store_true", help="leave out imports under TYPE_CHECKING")
    ap.add_argument("--reduce", action="store_true", help="leave out the edges other paths imply")
    args = ap.parse_args(argv)
    g = graph(collect(), args.runtime)
    g = reduce(g) if args.reduce else g
    sys.stdout.write(mermaid(g) if args.mermaid else dot(g) if args.dot else text(g))
    return 0


if __name__ == "__main__":
    sys.exit(main())
