"""Start-up time of the ``vt`` command: ``python bench/cli.py [--repeat N]``.

Prints the wall time (fastest and median of N runs, fresh process each) of ``vt --help``,
``vt --version``, ``vt COMMAND --help`` for every command and a few sub-commands, and
``vt info FILE`` on a small simulated dataset, each beside ``python -c pass`` (the interpreter's
own start-up) and ``python -c "import torch"`` measured in the same run. The target is 0.5 s for
``vt --help``, ``vt COMMAND --help`` and ``vt info FILE``.

Machines here are shared and noisy: compare the ratios, not the absolute figures.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from vtcli.app import COMMANDS

from vtdata.sim import simulate
from vtdata.store import write_dataset

TARGET_S = 0.5


def _vt() -> list[str]:
    script = Path(sys.executable).with_name("vt")
    return [str(script)] if script.exists() else [sys.executable, "-m", "vtcli.app"]


def _time(cmds: list[list[str]], repeat: int) -> list[tuple[float, float]]:
    """(fastest, median) wall time of each command over ``repeat`` fresh runs (output
    discarded). The commands take turns, so a change in the machine's load falls on all of
    them alike; the fastest run is the one least disturbed by other jobs."""
    times: list[list[float]] = [[] for _ in cmds]
    for _ in range(repeat):
        for cmd, t in zip(cmds, times, strict=True):
            t0 = time.perf_counter()
            subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
            t.append(time.perf_counter() - t0)
    return [(min(t), statistics.median(t)) for t in times]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs per command (median)")
    args = parser.parse_args()
    vt = _vt()
    with tempfile.TemporaryDirectory() as tmp:
        data = write_dataset(simulate("sim-ycbusr", seed=0, scale=0.05), Path(tmp) / "d.h5")
        cases: list[tuple[str, list[str]]] = [
            ("python -c pass", [sys.executable, "-c", "pass"]),
            ('python -c "import torch"', [sys.executable, "-c", "import torch"]),
            ("vt --help", [*vt, "--help"]),
            ("vt --version", [*vt, "--version"]),
            (f"vt info FILE ({data.stat().st_size // 1024} KiB)", [*vt, "info", str(data)]),
        ]
        cases += [(f"vt {c.name} --help", [*vt, c.name, "--help"]) for c in COMMANDS]
        for sub in (
            ("convert", "ycbusr"),
            ("convert", "mcap"),
            ("train", "agn-t"),
            ("train", "dqn"),
        ):
            cases.append((f"vt {' '.join(sub)} --help", [*vt, *sub, "--help"]))
        timed = _time([cmd for _, cmd in cases], args.repeat)
        rows = [(label, t) for (label, _), t in zip(cases, timed, strict=True)]
    base = rows[0][1][0]
    width = max(len(label) for label, _ in rows)
    print(f"start-up, {args.repeat} runs each ({' '.join(vt)}):")
    print(
        f"{'command':<{width}}  {'fastest s':>9}  {'median s':>8}  {'x python -c pass':>16}"
        f"  fastest <= {TARGET_S} s"
    )
    for label, (fastest, median) in rows:
        ok = "" if not label.startswith("vt") else ("yes" if fastest <= TARGET_S else "NO")
        print(f"{label:<{width}}  {fastest:9.3f}  {median:8.3f}  {fastest / base:16.1f}  {ok}")


if __name__ == "__main__":
    main()
