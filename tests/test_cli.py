"""The ``vt`` command itself: what start-up imports, and the workflow-ordered help page.

Start-up times are measured by ``bench/cli.py``; these tests pin what makes them small: the
modules each start-up imports, checked in a fresh interpreter.
"""

from __future__ import annotations

import importlib
import json
import os
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest
import vtcli
from vtcli.app import COMMANDS, GROUPS, load_command

# Libraries that cost from 0.1 s (cv2, h5py) to 1.5 s (torch) to import.
HEAVY = ("torch", "torchvision", "sklearn", "scipy", "pandas", "matplotlib", "cv2", "h5py", "mcap")

_PROBE = """
import json, sys
sys.argv = ["vt", *json.loads(sys.argv[1])]
from vtcli.app import main
try:
    main()
    code = 0
except SystemExit as e:
    code = e.code if isinstance(e.code, int) else 1
print("\\nPROBE " + json.dumps({"code": code, "modules": sorted(sys.modules)}))
"""


def _start(*args: str) -> tuple[int, str, set[str]]:
    """Run ``vt ARGS`` in a fresh interpreter: (exit code, stdout, top-level modules imported)."""
    env = {**os.environ, "COLUMNS": "200", "NO_COLOR": "1", "PYTHONIOENCODING": "utf-8"}
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(args)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    out, _, probe = proc.stdout.rpartition("\nPROBE ")
    assert probe, proc.stderr
    result = json.loads(probe)
    return result["code"], out, {m.split(".")[0] for m in result["modules"]}


def test_vt_help_imports_no_heavy_library_and_no_command_module() -> None:
    code, out, modules = _start("--help")
    assert code == 0 and "Usage: vt" in out
    assert modules.isdisjoint(HEAVY), sorted(modules & set(HEAVY))
    assert "typer" in modules  # the probe does see what was imported
    code, _, modules = _start("--version")
    assert code == 0 and modules.isdisjoint(HEAVY)


@pytest.mark.parametrize("name", [c.name for c in COMMANDS])
def test_command_help_does_not_import_torch(name: str) -> None:
    code, out, modules = _start(name, "--help")
    assert code == 0 and f"Usage: vt {name}" in out
    heavy = {"torch", "sklearn", "pandas", "matplotlib", "scipy"} & modules
    assert not heavy, f"vt {name} --help imports {sorted(heavy)}"


@pytest.mark.parametrize(
    "args",
    [
        ("convert", "ycbusr"),
        ("convert", "mcap"),
        ("zoo", "show"),
        ("train", "agn-t"),
        ("train", "baseline"),
        ("train", "location"),
        ("train", "dqn"),
    ],
)
def test_sub_command_help_does_not_import_torch(args: tuple[str, ...]) -> None:
    code, out, modules = _start(*args, "--help")
    assert code == 0 and f"Usage: vt {' '.join(args)}" in out
    assert "torch" not in modules and "sklearn" not in modules


def test_vt_info_reads_a_file_without_torch_or_opencv(tmp_path: Path) -> None:
    from tests.conftest import make_dataset
    from vtdata.store import write_dataset

    path = write_dataset(make_dataset(n_per_config=2), tmp_path / "d.h5")
    code, out, modules = _start("info", str(path))
    assert code == 0 and "8 samples" in out
    assert modules.isdisjoint({"torch", "sklearn", "pandas", "matplotlib", "scipy", "cv2"})
    assert "h5py" in modules


def test_help_lists_every_command_in_workflow_order_with_one_line_summaries() -> None:
    code, out, _ = _start("--help")
    assert code == 0
    lines = out.splitlines()
    # Panel headings in workflow order, each command under its own heading, in table order.
    headings = [ln.split("─ ", 1)[1].split(" ─")[0] for ln in lines if ln.startswith("╭─ ")]
    assert headings == [
        "Options",
        "Start here",
        "Get data",
        "Inspect",
        "Split",
        "Train",
        "Evaluate",
        "Predict",
        "Plan",
    ]
    rows: list[tuple[str, str, str]] = []
    heading = ""
    for ln in lines:
        if ln.startswith("╭─ "):
            heading = ln.split("─ ", 1)[1].split(" ─")[0]
        elif ln.startswith("│ ") and heading != "Options":
            name, _, summary = ln.strip("│ ").partition(" ")
            rows.append((heading, name, summary.strip()))
    assert rows == [(c.panel, c.name, c.summary) for c in COMMANDS]  # one line each, COLUMNS=200
    assert all(len(c.summary) <= 64 for c in COMMANDS)  # one line at 80 columns too


def test_every_listed_command_loads_and_every_command_module_is_listed() -> None:
    for c in COMMANDS:
        cmd = load_command(c.name)
        assert cmd.name == c.name
        if c.name in GROUPS:
            assert cmd.list_commands(None), c.name  # a group with sub-commands
    listed = {m for c in COMMANDS for m in c.modules}
    defining = {
        m.name
        for m in pkgutil.iter_modules(vtcli.__path__)
        if hasattr(importlib.import_module(f"vtcli.{m.name}"), "register")
    }
    assert listed == defining


def test_unknown_command_suggests_the_near_name() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "vtcli.app", "inf"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2
    assert "No such command 'inf'" in proc.stderr and "'info'" in proc.stderr


def test_the_help_catalogue_names_the_registry() -> None:
    """vt train --help lists the models from the torch-free catalogue: the same names, default
    modalities and descriptions as the registry's classes and configs."""
    from vtmodels.catalogue import DESCRIPTIONS, MODALITIES
    from vtmodels.registry import MODELS

    assert list(MODALITIES) == list(MODELS) == list(DESCRIPTIONS)
    assert {name: config.modality for name, (_, config) in MODELS.items()} == MODALITIES


def test_train_and_eval_help_name_every_recipe_from_the_recipe_table() -> None:
    from vtmodels.training.recipes import RECIPES

    for args in (("train", "agn-t"), ("eval",)):
        code, out, _ = _start(*args, "--help")
        text = " ".join(out.replace("│", " ").split())  # the help panel's wrapped lines as one
        assert code == 0
        for recipe in RECIPES.values():
            assert recipe.brief and f"{recipe.name} ({recipe.brief})" in text, (args, recipe.name)
