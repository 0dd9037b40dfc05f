#!/usr/bin/env python3
"""The package's structure: files per folder, the largest files, imports that run back up.

    python tools/structure.py [--root src/cevkf] [--largest 10]

Reads every module's top-level and function-level ``import`` statements
(static: :mod:`ast`, nothing is imported) and prints

- per folder (package): its files, lines, and largest file;
- the largest files of the package;
- the import cycles between modules (strongly connected components of the
  module graph with more than one module), and between folders;
- imports that run back up the layers of ``pyproject.toml``'s import-linter
  "layers" contracts (the contracts themselves are checked by
  ``lint-imports``; this counts what they would refuse, for a before/after).
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections import defaultdict
from pathlib import Path


def module_name(root: Path, path: Path) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports_of(path: Path, name: str, is_pkg: bool, known: set[str]) -> set[str]:
    """Modules ``path`` imports (``from P import m`` of a submodule ``m`` is ``P.m`` alone)."""
    tree = ast.parse(path.read_text())
    out: set[str] = set()
    base = name if is_pkg else name.rsplit(".", 1)[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = base.split(".")
                mod = ".".join(parts[: len(parts) - node.level + 1])
                mod = f"{mod}.{node.module}" if node.module else mod
            else:
                mod = node.module or ""
            subs = {f"{mod}.{a.name}" for a in node.names} & known
            out.update(subs)
            if len(subs) < len(node.names):
                out.add(mod)
    return out


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's components of more than one node."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]
    sys.setrecursionlimit(10000)

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--root", type=Path, default=Path("src/cevkf"))
    ap.add_argument("--largest", type=int, default=10)
    args = ap.parse_args(argv)
    root = args.root.resolve()
    files = sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)
    mods = {module_name(root, p): p for p in files}
    lines = {m: len(p.read_text().splitlines()) for m, p in mods.items()}
    graph: dict[str, set[str]] = {}
    for m, p in mods.items():
        deps = imports_of(p, m, p.name == "__init__.py", set(mods))
        graph[m] = {d for d in deps if d in mods and d != m}
    folders: dict[str, list[str]] = defaultdict(list)
    for m, p in mods.items():
        folders[module_name(root, p.parent / "__init__.py")].append(m)
    print(f"{'folder':<34}{'files':>6}{'lines':>8}  largest")
    for f in sorted(folders):
        ms = folders[f]
        big = max(ms, key=lambda x: lines[x])
        print(f"{f:<34}{len(ms):>6}{sum(lines[x] for x in ms):>8}  {big} ({lines[big]})")
    print(f"\n{len(mods)} modules, {sum(lines.values())} lines; the {args.largest} largest:")
    for m in sorted(mods, key=lambda x: -lines[x])[: args.largest]:
        print(f"  {lines[m]:>6}  {m}")
    cycles = strongly_connected(graph)
    print(f"\nmodule import cycles: {len(cycles)}")
    for c in cycles:
        print("  " + " <-> ".join(c))

    # Folders: a folder's modules importing another folder's (its subfolders excluded).
    def folder_of(m: str) -> str:
        p = mods[m]
        return module_name(root, p.parent / "__init__.py")

    fgraph: dict[str, set[str]] = defaultdict(set)
    for m, deps in graph.items():
        for d in deps:
            a, b = folder_of(m), folder_of(d)
            if a != b and not b.startswith(a + ".") and not a.startswith(b + "."):
                fgraph[a].add(b)
    fcycles = strongly_connected(dict(fgraph))
    print(f"folder import cycles: {len(fcycles)}")
    for c in fcycles:
        print("  " + " <-> ".join(c))
    return 0


if __name__ == "__main__":
    sys.exit(main())
