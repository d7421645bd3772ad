"""The README shows today's CLI: every ``vt`` command in its code blocks parses against the app,
the quick ones run on the built-in data, and every path the README and the docs pages name exists.

A command line is a line of a code block: in a block with ``$ `` prompts only the prompted lines
(and their ``\\`` continuations), elsewhere every line. Shell operators (``&&``, ``;``, ``|``)
separate commands; a command is a ``vt`` invocation when its first word is ``vt`` or ends in
``/vt`` (``.venv/bin/vt``), or when a launcher (``torchrun``, ``time``) runs such a word.
"""

from __future__ import annotations

import importlib
import re
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import typer

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))

FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", re.MULTILINE | re.DOTALL)
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
INLINE_CODE = re.compile(r"`([^`\n]+)`")
OPERATORS = {"&&", "||", ";", "|", "&"}
LAUNCHERS = {"torchrun", "time"}
# Folders of the repository: an inline-code word that starts with one of them names a file.
REPO_FOLDERS = ("bench/", "cli/", "data_cards/", "docs/", "tests/", "vtdata/", "vtmodels/")
OUTPUT_FLAGS = {"-o", "--output", "--out"}
# A word with a glob or a placeholder part (``data_cards/NAME.md``, ``runs/RUN``) names no file.
PLACEHOLDER = re.compile(r"[*…]|\.\.\.|(^|/)[A-Z][A-Z_]+(\.|/|$)")
# Commands quick enough to run in the test (seconds on 2 cores), by their first words.
QUICK = {("simulate",), ("info",), ("show",), ("split",), ("zoo", "list")}
QUICK_SCALE = "0.05"  # `vt simulate` runs at this --scale in the test


def _usage_error() -> type[Exception]:
    """click's UsageError: from the click that typer carries (typer >= 0.2x) or from click."""
    try:
        return importlib.import_module("typer._click.exceptions").UsageError
    except ModuleNotFoundError:
        return importlib.import_module("click.exceptions").UsageError


UsageError = _usage_error()


def code_blocks(text: str) -> list[str]:
    return FENCE.findall(text)


def command_lines(block: str) -> list[str]:
    """The block's command lines, prompts stripped and ``\\`` continuations joined."""
    lines = block.splitlines()
    prompted = any(line.startswith("$ ") for line in lines)
    commands: list[str] = []
    current: str | None = None
    for line in lines:
        if current is not None:
            current += " " + line.strip()
        elif prompted:
            if not line.startswith("$ "):
                continue  # output
            current = line[2:].strip()
        else:
            current = line.strip()
        if current.endswith("\\"):
            current = current[:-1].rstrip()
            continue
        commands.append(current)
        current = None
    return commands


def is_vt(word: str) -> bool:
    return word == "vt" or word.endswith("/vt")


def vt_invocations(line: str) -> list[list[str]]:
    """The argument lists of every ``vt`` command on one command line."""
    lexer = shlex.shlex(line, posix=True, punctuation_chars=True)
    lexer.whitespace_split = True
    lexer.commenters = "#"
    segments: list[list[str]] = [[]]
    for token in lexer:
        if token in OPERATORS:
            segments.append([])
        else:
            segments[-1].append(token)
    found = []
    for words in segments:
        if not words:
            continue
        if is_vt(words[0]):
            found.append(words[1:])
        elif words[0] in LAUNCHERS:
            at = next((i for i, w in enumerate(words) if is_vt(w)), None)
            if at is not None:
                found.append(words[at + 1 :])
    return found


def invocations(page: Path = README) -> list[list[str]]:
    text = page.read_text(encoding="utf-8")
    return [
        args
        for block in code_blocks(text)
        for line in command_lines(block)
        for args in vt_invocations(line)
    ]


def parse(args: list[str]) -> None:
    """Parse ``vt ARGS`` against the app down to the command that would run; an unknown command,
    option or choice, or a missing argument, raises click's UsageError. ``--help`` counts as
    valid."""
    from vtcli.app import app

    command: Any = typer.main.get_command(app)
    name, rest = "vt", list(args)
    parent = None
    try:
        while True:
            ctx = command.make_context(name, rest, parent=parent, resilient_parsing=False)
            if not hasattr(command, "resolve_command"):
                return  # a command, not a group: parsed
            protected = getattr(ctx, "_protected_args", None)
            rest = [*(ctx.protected_args if protected is None else protected), *ctx.args]
            if not rest:
                raise UsageError(f"{name}: no command given")
            name, command, rest = command.resolve_command(ctx, rest)
            parent = ctx
    except typer.Exit as e:
        if e.exit_code != 0:
            raise


def test_readme_is_a_front_page() -> None:
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n <= 250, f"README.md has {n} lines; the details belong in docs/"


def test_readme_has_vt_commands() -> None:
    found = invocations()
    assert len(found) >= 10, found
    first = code_blocks(README.read_text(encoding="utf-8"))[0]
    assert first.splitlines() == [
        'python3 -m venv .venv && .venv/bin/pip install -e ".[dev]" && .venv/bin/vt quickstart',
        ".venv/bin/python -m pytest",
    ]


@pytest.mark.parametrize("args", invocations(), ids=" ".join)
def test_readme_command_parses(args: list[str]) -> None:
    parse(args)


@pytest.mark.parametrize("args", [a for page in DOCS for a in invocations(page)], ids=" ".join)
def test_docs_command_parses(args: list[str]) -> None:
    parse(args)


def test_a_made_up_option_fails_to_parse() -> None:
    with pytest.raises(UsageError):
        parse(["split", "data.h5", "-o", "s.json", "--no-such-option"])
    with pytest.raises(UsageError):
        parse(["no-such-command"])
    with pytest.raises(UsageError):
        parse(["train", "no-such-model", "data.h5", "-o", "run"])


def quick(args: list[str]) -> bool:
    return "--help" in args or any(tuple(args[: len(q)]) == q for q in QUICK)


def test_readme_quick_commands_run(tmp_path: Path) -> None:
    """The quick commands, in the README's order, in one folder: ``vt simulate`` at a small
    ``--scale`` so that the rest runs on the data it wrote."""
    runs = [args for args in invocations() if quick(args)]
    assert any(a[:1] == ["simulate"] for a in runs) and any(a[:1] == ["split"] for a in runs)
    for args in runs:
        if args[:1] == ["simulate"] and "--scale" not in args:
            args = [*args, "--scale", QUICK_SCALE]
        for flag in OUTPUT_FLAGS & set(args):
            Path(tmp_path, args[args.index(flag) + 1]).parent.mkdir(parents=True, exist_ok=True)
        done = subprocess.run(
            [sys.executable, "-m", "vtcli.app", *args],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert done.returncode == 0, f"vt {' '.join(args)}: {done.stderr[-2000:]}"


def anchors(page: Path) -> set[str]:
    """GitHub's anchors of the page's headings: lower case, punctuation dropped, spaces as -."""
    headings = re.findall(r"^#+ (.+)$", FENCE.sub("", page.read_text(encoding="utf-8")), re.M)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in headings}


def broken_anchors(page: Path) -> list[str]:
    """Links of ``page`` to a heading (``x.md#heading``, ``#heading``) that the target lacks."""
    broken = []
    for target in LINK.findall(page.read_text(encoding="utf-8")):
        if re.match(r"[a-z]+:", target) or "#" not in target:
            continue
        file, anchor = target.split("#", 1)
        linked = page.parent / file if file else page
        if linked.suffix == ".md" and linked.exists() and anchor not in anchors(linked):
            broken.append(target)
    return broken


def named_paths(page: Path) -> list[tuple[str, Path]]:
    """(as written, resolved path) of every relative link of ``page`` (resolved from the page's
    folder) and every inline-code word that starts with a repository folder (from the root)."""
    text = page.read_text(encoding="utf-8")
    found = []
    for target in LINK.findall(text):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        target = target.split("#")[0]
        found.append((target, page.parent / target))
    prose = FENCE.sub("", text)
    for span in INLINE_CODE.findall(prose):
        words = span.split()
        for i, word in enumerate(words):
            if i and words[i - 1] in OUTPUT_FLAGS:
                continue  # a file the command writes
            word = word.rstrip(".,;:)")
            if word.startswith(REPO_FOLDERS) and not PLACEHOLDER.search(word):
                found.append((word, ROOT / word))
    return found


@pytest.mark.parametrize("page", [README, *DOCS], ids=lambda p: str(p.relative_to(ROOT)))
def test_named_paths_exist(page: Path) -> None:
    missing = [written for written, path in named_paths(page) if not path.exists()]
    assert not missing, f"{page.name} names paths that do not exist: {missing}"
    broken = broken_anchors(page)
    assert not broken, f"{page.name} links to headings that do not exist: {broken}"


def test_readme_links_every_docs_page() -> None:
    linked = {path.resolve() for _, path in named_paths(README)}
    assert {page.resolve() for page in DOCS} <= linked
