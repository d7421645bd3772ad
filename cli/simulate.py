"""``vt simulate PROFILE -o OUT.h5``: generate a built-in dataset with the simulator."""

from __future__ import annotations

import time
from pathlib import Path

import typer
from rich.console import Console

from vtdata.errors import VtError
from vtdata.sim.profiles import PROFILES

from .progress import progress_bar


def simulate_command(
    profile: str = typer.Argument(..., help=f"Simulator profile: {' or '.join(PROFILES)}."),
    output: Path = typer.Option(..., "-o", "--output", help="The dataset file to write (.h5)."),
    seed: int = typer.Option(0, "--seed", help="Seed of every random draw (default 0)."),
    scale: float = typer.Option(
        1.0,
        "--scale",
        help="Multiplies every sample count (default 1.0: 2868 sim-ycbusr grasps; 2442 grasps and"
        " 3234 pushes for sim-vtgp). Every configuration keeps at least 6 samples per action.",
    ),
    raw_ycbusr: Path | None = typer.Option(
        None,
        "--raw-ycbusr",
        help="Also write the samples in the raw YCBUSR layout (samples.csv + images) to this"
        " folder; grasp-only profiles (sim-ycbusr).",
    ),
    mcap: Path | None = typer.Option(
        None,
        "--mcap",
        help="Also write the trials as ROS 2 MCAP logs (camera, wrench, XELA tactile where the"
        " profile has it, exploration events) to this folder, 500 trials per file.",
    ),
) -> None:
    """Simulate a built-in dataset: polyomino objects with hidden weights, grasps (two-finger
    or suction) and pushes, wrist F/T (N, N·m) and 4x4x3 tactile frames (N), 88x88 top-down
    images. Deterministic: the same seed gives the same /samples bytes."""
    from vtdata.sim import simulate
    from vtdata.sim.profiles import get_profile
    from vtdata.store import file_sha256, write_dataset

    if profile not in PROFILES:
        raise VtError(f"unknown profile {profile!r}: expected one of {', '.join(PROFILES)}")
    if not scale > 0:
        raise VtError(f"--scale must be > 0, got {scale}")
    prof = get_profile(profile)
    if raw_ycbusr is not None and prof.n_push > 0:
        raise VtError(
            f"--raw-ycbusr: the YCBUSR layout holds grasps only and {profile} has pushes:"
            " use it with sim-ycbusr"
        )
    start = time.perf_counter()
    with progress_bar(profile, "steps") as progress:
        ds = simulate(profile, seed=seed, scale=scale, progress=progress)
    write_dataset(ds, output)
    elapsed = time.perf_counter() - start
    out = Console()
    out.print(
        f"wrote {output}: {ds.n_samples} samples "
        f"({int((ds.action == 0).sum())} grasps, {int((ds.action == 1).sum())} pushes) "
        f"in {elapsed:.1f} s  sha256 {file_sha256(output)}",
        soft_wrap=True,
    )
    if raw_ycbusr is not None:
        from vtdata.convert.ycbusr import write_raw_ycbusr

        path = write_raw_ycbusr(ds, raw_ycbusr)
        out.print(f"wrote raw YCBUSR layout to {path}")
    if mcap is not None:
        from vtdata.convert.ros2 import write_mcap_logs

        with progress_bar("mcap", "trials") as progress:
            files = write_mcap_logs(ds, mcap, seed=seed, progress=progress)
        out.print(f"wrote {len(files)} MCAP file(s) to {mcap}")


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    app.command("simulate")(simulate_command)
