"""The layout of the source tree: rooms by system, imports one way, no cycle, no long file.

The import graph is read from the source with :mod:`ast` (every ``import`` and ``from ...
import``, at module level, inside functions and under ``TYPE_CHECKING``), so that a lazy import
inside a function counts as much as one at the top.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# Import name of each top-level folder: cli/ installs as ``vtcli`` (pyproject.toml).
PACKAGES = {"vtdata": "vtdata", "vtmodels": "vtmodels", "cli": "vtcli"}
RL = "vtmodels.rl"
RL_MODULES = ("location", "explore_env", "transitions", "dqn", "policy_eval")
MAX_LINES = 650
LINE_CHECKED = ("vtdata", "vtmodels", "cli", "tests", "bench")


def module_files(root: Path = ROOT) -> dict[str, Path]:
    """Every module of the three packages by its import name (a package by its ``__init__``)."""
    found: dict[str, Path] = {}
    for folder, name in PACKAGES.items():
        for path in sorted((root / folder).rglob("*.py")):
            parts = [name, *path.relative_to(root / folder).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


def _is_package(path: Path) -> bool:
    return path.name == "__init__.py"


def imports_of(module: str, path: Path, known: set[str]) -> set[str]:
    """The modules of ``known`` that ``module`` imports anywhere in its source.

    ``from a.b import c`` is an edge to ``a.b.c`` when that is a module, else to ``a.b``;
    relative imports are resolved against ``module``'s package."""
    package = module if _is_package(path) else module.rpartition(".")[0]
    targets: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            targets.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                parts = parts[: len(parts) - (node.level - 1)]
                base = ".".join([*parts, *([node.module] if node.module else [])])
            else:
                base = node.module or ""
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                targets.add(sub if sub in known else base)
    edges = set()
    for target in targets:
        # A name under a package that is not a module of its own falls back to its longest
        # known prefix; names outside the three packages (numpy, torch) drop out.
        name = target
        while name and name not in known:
            name = name.rpartition(".")[0]
        if name and name != module:
            edges.add(name)
    return edges


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    files = module_files(root)
    known = set(files)
    return {m: imports_of(m, p, known) for m, p in files.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` as ``[a, b, ..., a]``, or None (iterative DFS)."""
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    for start in sorted(graph):
        if state.get(start):
            continue
        stack: list[tuple[str, list[str]]] = [(start, sorted(graph[start]))]
        path = [start]
        state[start] = 1
        while stack:
            node, todo = stack[-1]
            if not todo:
                stack.pop()
                path.pop()
                state[node] = 2
                continue
            nxt = todo.pop(0)
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            if not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                stack.append((nxt, sorted(graph.get(nxt, ()))))
    return None


def test_find_cycle_finds_a_cycle_and_only_a_cycle() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    # A diamond shares a node without a cycle.
    assert find_cycle({"a": {"b", "c"}, "b": {"d"}, "c": {"d"}, "d": set()}) is None


def test_imports_of_reads_lazy_relative_and_from_imports(tmp_path: Path) -> None:
    pkg = tmp_path / "vtmodels"
    (pkg / "rl").mkdir(parents=True)
    for name in ("__init__.py", "rl/__init__.py", "rl/dqn.py", "agn.py"):
        (pkg / name).write_text("", encoding="utf-8")
    (pkg / "rl" / "env.py").write_text(
        "from . import dqn\n\ndef f():\n    from vtmodels.agn import AGN\n", encoding="utf-8"
    )
    (pkg / "zoo.py").write_text("import vtmodels.rl.dqn\n", encoding="utf-8")
    (tmp_path / "vtdata").mkdir()
    (tmp_path / "cli").mkdir()
    graph = import_graph(tmp_path)
    assert graph["vtmodels.rl.env"] == {"vtmodels.rl.dqn", "vtmodels.agn"}
    assert graph["vtmodels.zoo"] == {"vtmodels.rl.dqn"}
    assert find_cycle(graph) is None


def test_no_import_cycle() -> None:
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_only_the_cli_imports_the_motion_planning_loop() -> None:
    """``vtmodels.rl`` uses the affordance models; nothing but itself and the CLI uses it."""
    graph = import_graph()
    missing = sorted(f"{RL}.{m}" for m in RL_MODULES if f"{RL}.{m}" not in graph)
    assert not missing, f"the motion-planning loop lives in {RL}: missing " + ", ".join(missing)
    wrong = sorted(
        f"{m} imports {t}"
        for m, targets in graph.items()
        if not (m == RL or m.startswith(RL + ".") or m.startswith("vtcli"))
        for t in targets
        if t == RL or t.startswith(RL + ".")
    )
    assert not wrong, "; ".join(wrong)


def test_imports_run_downward_from_the_cli_to_the_data() -> None:
    """``vtdata`` knows nothing of models; the library knows nothing of the CLI."""
    graph = import_graph()
    wrong = sorted(
        f"{m} imports {t}"
        for m, targets in graph.items()
        for t in targets
        if (m.startswith("vtdata") and not t.startswith("vtdata"))
        or (not m.startswith("vtcli") and t.startswith("vtcli"))
    )
    assert not wrong, "; ".join(wrong)


def test_no_source_file_over_the_line_limit() -> None:
    long = []
    for folder in LINE_CHECKED:
        for path in sorted((ROOT / folder).rglob("*.py")):
            n = len(path.read_text(encoding="utf-8").splitlines())
            if n > MAX_LINES:
                long.append(f"{path.relative_to(ROOT)} ({n} lines)")
    assert not long, f"over {MAX_LINES} lines: " + ", ".join(long)
