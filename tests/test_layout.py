"""The layout of the source tree: rooms by system, imports one way, no cycle, no crowded folder,
no long file.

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
MAX_MODULES = 15
ROOM_CHECKED = ("vtdata", "vtmodels")
# The rooms of vtmodels from the bottom up; a module imports only from its own layer and those
# below. "" is the top of vtmodels (registry, catalogue, budgets, checkpoints, results files,
# metrics): the networks sit below it, every other room above it, the zoo above evaluation.
MODEL_LAYERS = ("nets", "", "training", "prediction", "evaluation", "zoo", "rl")
# The rooms of vtdata stand on the dataset format at its top and import none of each other.
DATA_ROOMS = ("sim", "convert", "fewshot")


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


def model_layer(module: str) -> int | None:
    """The index in :data:`MODEL_LAYERS` of a module of vtmodels, None for any other module."""
    parts = module.split(".")
    if parts[0] != "vtmodels":
        return None
    room = parts[1] if len(parts) > 1 and parts[1] in MODEL_LAYERS else ""
    return MODEL_LAYERS.index(room)


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """Every edge of ``graph`` from a layer of vtmodels to a higher one."""
    wrong = []
    for m, targets in graph.items():
        for t in targets:
            low, high = model_layer(m), model_layer(t)
            if low is not None and high is not None and high > low:
                wrong.append(f"{m} ({MODEL_LAYERS[low] or 'top'}) imports {t}")
    return sorted(wrong)


def data_room(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "vtdata" and len(parts) > 1 and parts[1] in DATA_ROOMS else None


def crowded_folders(root: Path = ROOT) -> list[str]:
    """Package folders under :data:`ROOM_CHECKED` with more than :data:`MAX_MODULES` modules
    (``.py`` files directly in the folder, ``__init__.py`` not counted)."""
    crowded = []
    for top in ROOM_CHECKED:
        for init in sorted((root / top).rglob("__init__.py")):
            n = sum(1 for path in init.parent.glob("*.py") if path.name != "__init__.py")
            if n > MAX_MODULES:
                crowded.append(f"{init.parent.relative_to(root)} ({n} modules)")
    return crowded


def test_upward_imports_finds_an_import_up_the_layers() -> None:
    graph = {
        "vtmodels.nets.agn": {"vtmodels.nets.blocks"},
        "vtmodels.registry": {"vtmodels.nets.agn"},
        "vtmodels.training.train": {"vtmodels.registry", "vtmodels.evaluation.results"},
        "vtmodels.rl.zoo": {"vtmodels.zoo", "vtdata.store"},
    }
    assert upward_imports(graph) == [
        "vtmodels.training.train (training) imports vtmodels.evaluation.results"
    ]
    assert upward_imports({"vtmodels.nets.agn": {"vtmodels.registry"}}) == [
        "vtmodels.nets.agn (nets) imports vtmodels.registry"
    ]


def test_crowded_folders_counts_the_modules_of_each_package(tmp_path: Path) -> None:
    for top in ROOM_CHECKED:
        (tmp_path / top / "room").mkdir(parents=True)
        (tmp_path / top / "__init__.py").write_text("", encoding="utf-8")
        (tmp_path / top / "room" / "__init__.py").write_text("", encoding="utf-8")
    for i in range(MAX_MODULES):
        (tmp_path / "vtmodels" / f"m{i}.py").write_text("", encoding="utf-8")
        (tmp_path / "vtdata" / "room" / f"m{i}.py").write_text("", encoding="utf-8")
    assert crowded_folders(tmp_path) == []
    (tmp_path / "vtdata" / "room" / "one_more.py").write_text("", encoding="utf-8")
    assert crowded_folders(tmp_path) == [f"vtdata/room ({MAX_MODULES + 1} modules)"]


def test_no_package_folder_over_the_module_limit() -> None:
    crowded = crowded_folders()
    assert not crowded, f"over {MAX_MODULES} modules, wants rooms: " + ", ".join(crowded)


def test_the_rooms_of_vtmodels_import_downward() -> None:
    """nets < the top of vtmodels < training < prediction < evaluation < zoo < rl."""
    graph = import_graph()
    missing = sorted(
        f"vtmodels.{room}" for room in MODEL_LAYERS if room and f"vtmodels.{room}" not in graph
    )
    assert not missing, "missing rooms: " + ", ".join(missing)
    wrong = upward_imports(graph)
    assert not wrong, "; ".join(wrong)


def test_the_rooms_of_vtdata_import_none_of_each_other() -> None:
    graph = import_graph()
    missing = sorted(f"vtdata.{room}" for room in DATA_ROOMS if f"vtdata.{room}" not in graph)
    assert not missing, "missing rooms: " + ", ".join(missing)
    wrong = sorted(
        f"{m} imports {t}"
        for m, targets in graph.items()
        for t in targets
        if data_room(m) and data_room(t) and data_room(m) != data_room(t)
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
