"""The ``vt`` command. Each verb lives in its own module and registers itself on :data:`app`.

:data:`COMMANDS` is the one list of commands: ``vt --help`` shows them in this order (the
workflow: get data, inspect, split, train, evaluate, predict, plan) with their one-line summaries,
and a command's module is imported only when that command runs or shows its own help, so that
``vt --help`` and the light commands start without importing torch.

Exit codes: 0 ok, 2 bad input (one line on stderr, no traceback), 1 a bug.
"""

from __future__ import annotations

import importlib
import sys
from dataclasses import dataclass
from functools import cache
from typing import Any

import typer
from typer.core import TyperCommand, TyperGroup

from vtdata import __version__
from vtdata.errors import VtError


@dataclass(frozen=True)
class Command:
    """One entry of ``vt --help``: its name, the modules whose ``register(app, groups)`` define
    it, the heading it is listed under and its one-line summary (``vt NAME --help`` has the
    rest)."""

    name: str
    modules: tuple[str, ...]
    panel: str
    summary: str


# Workflow order. A command group (``vt train agn``, ``vt train dqn``) may gather commands from
# several modules; its summary is the group's help too.
# fmt: off
COMMANDS = (
    Command("quickstart", ("quickstart",), "Start here",
            "Run the whole chain on a small built-in dataset."),
    Command("simulate", ("simulate",), "Get data",
            "Generate a built-in dataset with the simulator."),
    Command("convert", ("convert",), "Get data",
            "Convert a YCBUSR release or ROS 2 MCAP logs to a dataset."),
    Command("info", ("info",), "Inspect",
            "Summarise and validate a dataset file."),
    Command("show", ("show",), "Inspect",
            "Draw one configuration's samples as a contact sheet PNG."),
    Command("card", ("card",), "Inspect",
            "Write a dataset's data card (Markdown)."),
    Command("split", ("split",), "Split",
            "Make the seen and unseen cross-validation folds."),
    Command("train", ("train", "rl"), "Train",
            "Train AGN, baseline, location classifier or offline DQN."),
    Command("eval", ("evaluate",), "Evaluate",
            "Cross-validate models: AUROC, leaderboard, ROC curves."),
    Command("score", ("score",), "Evaluate",
            "Score one trained run on its fold's evaluation episodes."),
    Command("leaderboard", ("leaderboard",), "Evaluate",
            "Export or show the leaderboard of a results folder."),
    Command("zoo", ("zoo",), "Evaluate",
            "Named model recipes: configs, paper references, scores."),
    Command("predict", ("predict",), "Predict",
            "Predict one affordance map for an image and draw it."),
    Command("explorations", ("predict",), "Predict",
            "Write an example input for vt predict from a dataset."),
    Command("transitions", ("rl",), "Plan",
            "Log a behaviour policy's transitions for the offline DQN."),
    Command("eval-policy", ("rl",), "Plan",
            "Success rates of the six frameworks after e explorations."),
    Command("plan", ("rl",), "Plan",
            "The whole Table IV run (DQNs and success rates) on a budget."),
)
# fmt: on
_BY_NAME = {c.name: c for c in COMMANDS}
GROUPS = ("train", "convert", "leaderboard", "zoo")


@cache
def load_command(name: str) -> Any:
    """The click command ``name``: its modules imported, registered on a fresh app."""
    entry = _BY_NAME[name]
    root = typer.Typer()
    groups = {
        g: typer.Typer(name=g, help=_BY_NAME[g].summary, no_args_is_help=True) for g in GROUPS
    }
    for module in entry.modules:
        importlib.import_module(f"{__package__ or 'vtcli'}.{module}").register(root, groups)
    if name in groups:
        return typer.main.get_group(groups[name])
    return typer.main.get_group(root).commands[name]


class WorkflowGroup(TyperGroup):
    """The root group: lists :data:`COMMANDS` in their order from their summaries, without
    importing their modules; loads a command's module when it is invoked.

    ``self.commands`` holds the listing's stand-ins (name, summary, heading), which is also what
    click's "Did you mean ...?" reads."""

    _listing = False

    def __init__(self, **attrs: Any) -> None:
        super().__init__(**attrs)
        self.commands = {
            c.name: TyperCommand(
                c.name, help=c.summary, short_help=c.summary, rich_help_panel=c.panel
            )
            for c in COMMANDS
        }

    def list_commands(self, ctx: Any) -> list[str]:
        return [c.name for c in COMMANDS]

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        if cmd_name not in self.commands:
            return None
        return self.commands[cmd_name] if self._listing else load_command(cmd_name)

    def format_help(self, ctx: Any, formatter: Any) -> None:
        self._listing = True
        try:
            super().format_help(ctx, formatter)
        finally:
            self._listing = False


app = typer.Typer(
    name="vt",
    cls=WorkflowGroup,
    help="Visuo-tactile affordance datasets, benchmarks and models. `vt COMMAND --help` gives"
    " a command's options and details.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode="markdown",
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"vt {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Visuo-tactile affordance datasets, benchmarks and models."""


def main() -> None:
    """Console entry point: runs the app and turns user errors into one line and exit code 2.

    Usage errors (unknown option, missing argument) are click's own: exit code 2 as well.
    """
    try:
        app()
    except VtError as e:
        print(f"vt: error: {e}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
