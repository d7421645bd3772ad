"""``vt convert ycbusr RAW_DIR -o OUT.h5`` and ``vt convert mcap PATH -o OUT.h5``: raw data to a
validated vt dataset file."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.console import Console

from vtdata.convert.imaging import DEFAULT_IMAGE_FIT
from vtdata.convert.ros2_layout import HISTORY_S, PRE_CONTACT_S, TOLERANCE_S, LogLayout
from vtdata.schema import IMAGE_SIZE

from .progress import progress_bar

if TYPE_CHECKING:
    from vtdata.convert.report import ConvertReport

_SHOWN_SKIPS = 10

# The one image rule of both converters (vtdata.convert.imaging).
_IMAGE_FIT_HELP = (
    "How a frame becomes the square sample image: crop (default) cuts out the largest centred"
    " square, keeping the aspect ratio (a point outside it is a bad record); stretch takes the"
    " whole frame, changing the aspect ratio (x and y scale apart, angles with them). Either"
    " way the part kept is area-resized to --image-size and the point mapped with it."
)


def _print_report(report: ConvertReport) -> None:
    out = Console()
    rate = report.n_samples / report.seconds if report.seconds > 0 else float("inf")
    mb_s = report.n_input_bytes / 1e6 / report.seconds if report.seconds > 0 else float("inf")
    out.print(
        f"wrote {report.output}: {report.n_samples} samples from {report.n_input_files} input"
        f" files ({report.n_input_bytes / 1e6:.1f} MB) in {report.seconds:.1f} s"
        f" ({rate:.0f} samples/s, {mb_s:.1f} MB/s)  sha256 {report.sha256}",
        soft_wrap=True,
    )
    if report.n_skipped:
        err = Console(stderr=True)
        err.print(f"[yellow]skipped {report.n_skipped} bad records[/yellow]:", soft_wrap=True)
        for reason in report.skipped[:_SHOWN_SKIPS]:
            err.print(f"  {reason}", soft_wrap=True, markup=False)
        if report.n_skipped > _SHOWN_SKIPS:
            err.print(
                f"  ... and {report.n_skipped - _SHOWN_SKIPS} more (listed in the file's"
                " provenance, up to 200)",
                soft_wrap=True,
            )


def ycbusr(
    raw_dir: Path = typer.Argument(
        ..., help="The release folder: samples.csv and the images its rows name."
    ),
    output: Path = typer.Option(..., "-o", "--output", help="The dataset file to write (.h5)."),
    columns: Path | None = typer.Option(
        None,
        "--columns",
        help="A TOML map for other layouts: csv = TABLE (default samples.csv) and a [columns]"
        " table mapping vt's names (image object config u v success fx fy fz tx ty tz angle)"
        " to the release's header names.",
    ),
    skip_bad: bool = typer.Option(
        False,
        "--skip-bad",
        help="Skip bad rows (missing or unreadable image, non-numeric value, point outside its"
        " image) and report how many, instead of stopping at the first.",
    ),
    image_size: int = typer.Option(
        IMAGE_SIZE, "--image-size", help="Side of the stored images in px."
    ),
    image_fit: str = typer.Option(DEFAULT_IMAGE_FIT, "--image-fit", help=_IMAGE_FIT_HELP),
    name: str | None = typer.Option(
        None, "--name", help="Dataset name (default: the folder's name)."
    ),
) -> None:
    """Convert the YCBUSR release (Veres et al., suction grasps, 6-D F/T in N and N·m, no
    tactile) to a vt dataset. Rows: image, object, config, u and v (grasp point in the raw
    image's pixels, u = column), success (1/0), fx fy fz [N], tx ty tz [N·m], optional angle
    [rad]. A configuration is scoped to its object: a config name used under several objects
    (c0, c1 under every object) is stored as object/config. Images become 88x88 by --image-fit
    (default: the centred square, area-resized); the file records every input's sha256."""
    from vtdata.convert.ycbusr import YcbusrLayout, convert_ycbusr

    layout = YcbusrLayout.from_toml(columns) if columns is not None else None
    with progress_bar("ycbusr", "rows") as progress:
        report = convert_ycbusr(
            raw_dir,
            output,
            columns=layout,
            skip_bad=skip_bad,
            progress=progress,
            name=name,
            image_size=image_size,
            image_fit=image_fit,
        )
    _print_report(report)


def mcap(
    path: Path = typer.Argument(
        ..., help="An .mcap file, a folder of them, or a rosbag2 folder (metadata.yaml + .mcap)."
    ),
    output: Path = typer.Option(..., "-o", "--output", help="The dataset file to write (.h5)."),
    topics: Path | None = typer.Option(
        None,
        "--topics",
        help="A TOML map: [topics] image/ft/tactile/events = TOPIC, [tactile] sensor_pos = N,"
        " [image] crop = [x0, y0, side] (camera px). Defaults: /camera/color/image_raw (or"
        " .../compressed), /robotiq_ft_wrench, /xServTopic, /vt/exploration; first tactile"
        " sensor; centred square crop.",
    ),
    calibration: Path | None = typer.Option(
        None,
        "--calibration",
        help="XELA calibration JSON: counts_per_newton per axis {x, y, z}. Default: the packaged"
        " nominal 1000 counts/N on every axis.",
    ),
    no_tactile: bool = typer.Option(
        False, "--no-tactile", help="Convert logs without the tactile topic; tactile is NaN."
    ),
    skip_bad: bool = typer.Option(
        False,
        "--skip-bad",
        help="Skip bad trials (no camera frame before contact, times out of order, no sensor"
        " data near the event times, messages lost in a damaged chunk) and report how many,"
        " instead of stopping at the first.",
    ),
    image_size: int = typer.Option(
        IMAGE_SIZE, "--image-size", help="Side of the stored images in px."
    ),
    image_fit: str = typer.Option(
        DEFAULT_IMAGE_FIT,
        "--image-fit",
        help=_IMAGE_FIT_HELP + " A crop in --topics is used as it is.",
    ),
    tolerance: float = typer.Option(
        TOLERANCE_S,
        "--tolerance",
        help="Largest gap in s between an event time and the nearest sensor message.",
    ),
    pre_contact: float = typer.Option(
        PRE_CONTACT_S,
        "--pre-contact",
        help="Tare window before contact in s.",
    ),
    history: float = typer.Option(
        HISTORY_S,
        "--history",
        help="Seconds of messages kept while streaming; an event must be logged within this"
        " of its contact.",
    ),
    name: str | None = typer.Option(
        None, "--name", help="Dataset name (default: the file's or folder's name)."
    ),
    jobs: int = typer.Option(
        1,
        "--jobs",
        "-j",
        min=1,
        help="Threads: with N > 1, N - 1 workers decompress and check the next chunks, crop the"
        " frames the trials take and hash the inputs while the log is read (2 on a 2-core"
        " machine). The output is the same for every N.",
    ),
) -> None:
    """Convert ROS 2 robot logs (MCAP) to a vt dataset: one sample per exploration event. F/T
    (N, N·m) is the wrench at t_mid minus the pre-contact mean; tactile (N) the XELA frames at
    t_contact, t_mid and t_end minus the pre-contact mean, divided by counts per newton; the
    image is the last camera frame before contact, made 88x88 by --image-fit (default: the
    centred square, area-resized). Streams through the log (memory does not grow with its
    length), checking every CRC the MCAP files carry (a damaged chunk is an error naming its
    offset, or with --skip-bad a counted skip of the trials it touched); the file records every
    input's sha256."""
    from vtdata.convert.ros2 import convert_mcap

    layout = LogLayout.from_toml(topics) if topics is not None else LogLayout()
    layout = dataclasses.replace(layout, fit=image_fit)
    with progress_bar("mcap", "messages") as progress:
        report = convert_mcap(
            path,
            output,
            topics=layout,
            calibration=calibration,
            no_tactile=no_tactile,
            skip_bad=skip_bad,
            image_size=image_size,
            tolerance_s=tolerance,
            progress=progress,
            name=name,
            pre_contact_s=pre_contact,
            history_s=history,
            jobs=jobs,
        )
    _print_report(report)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    groups["convert"].command("ycbusr")(ycbusr)
    groups["convert"].command("mcap")(mcap)
