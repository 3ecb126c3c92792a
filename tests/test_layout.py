"""The package's shape: no import circles, arrows that point down (cli -> stages -> core), small modules.

The import graph is read from the source with ``ast`` (every ``import``, also those inside functions), so a
circle that only shows at run time in one code path is caught too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "lsi_tools"

# stage -> stages it may import (besides itself). Facade modules at the root re-export core for users.
ALLOWED = {
    "core": set(),
    "ingest": {"core"},
    "split": {"core"},
    "synth": {"core"},
    "validate": {"core", "split"},
    "export": {"core", "split"},
    "localize": {"core", "split", "export"},
    "torch": {"core", "split", "validate", "localize"},
    "cli": {"core", "ingest", "split", "synth", "validate", "export", "torch", "localize", "root"},
    "root": {"core"},
}
FACADES = {"lsi_tools.io", "lsi_tools.schema", "lsi_tools.errors"}
MAX_LINES = 350
MAX_ROOT_MODULES = 8


def module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def all_modules() -> dict[str, Path]:
    return {module_name(p): p for p in PKG.rglob("*.py")}


def imports_of(path: Path, name: str, known: set[str]) -> set[str]:
    """lsi_tools modules that ``path`` imports by name (``from a import b`` counts as a.b when that is a module)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative import
                anchor = name.split(".") if is_pkg else name.split(".")[:-1]
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        out.update(t for t in targets if t in known and t != name)
    return out


def import_graph() -> dict[str, set[str]]:
    mods = all_modules()
    known = set(mods)
    return {m: imports_of(p, m, known) for m, p in mods.items()}


def stage_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in ALLOWED) else "root"


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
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
    return out


def test_cycle_finder_finds_a_circle():
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    cycles = find_cycles(import_graph())
    assert not cycles, "import circles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_arrows_point_down():
    bad = []
    for mod, deps in import_graph().items():
        if mod == "lsi_tools":
            continue
        src = stage_of(mod)
        for dep in deps:
            dst = stage_of(dep)
            if dep in FACADES:
                bad.append(f"{mod} imports the facade {dep} (import lsi_tools.core.* inside the package)")
            elif dst != src and dst not in ALLOWED[src] and dep != "lsi_tools":
                bad.append(f"{mod} ({src}) imports {dep} ({dst})")
    assert not bad, "\n".join(bad)


def test_core_imports_no_stage():
    graph = import_graph()
    for mod, deps in graph.items():
        if stage_of(mod) == "core":
            assert all(stage_of(d) == "core" for d in deps), (mod, deps)


@pytest.mark.parametrize("path", sorted(PKG.rglob("*.py")), ids=lambda p: str(p.relative_to(PKG)))
def test_module_size(path):
    n = len(path.read_text().splitlines())
    assert n <= MAX_LINES, f"{path.relative_to(PKG)} has {n} lines (at most {MAX_LINES}: split it by what it holds)"


def test_few_modules_loose_at_the_root():
    loose = sorted(p.name for p in PKG.glob("*.py"))
    assert len(loose) <= MAX_ROOT_MODULES, loose
