"""The YCBUSR raw layout (DESIGN section 4): writing it from a dataset, converting it to one.

Veres et al. (RA-L 2020) recorded suction-cup grasps with 6-D force/torque and no tactile data.
Their release layout is not documented publicly, so vt reads the common form of such releases:
a folder holding ``samples.csv``, one row per grasp, and the image files the rows name::

    image,object,config,u,v,angle,success,fx,fy,fz,tx,ty,tz
    images/00000.png,T,T/w2,161.5,90.25,0.0,1,0.41,-0.12,-3.9,0.012,0.004,-0.001

* ``image``: path relative to the folder (PNG, JPEG, anything OpenCV reads; any size);
* ``object``, ``config``: names; a configuration is scoped to its object, so releases that
  number configurations per object (``c0``, ``c1`` under every object) convert as they are: a
  configuration name used under several objects is stored as ``object/config`` (``T/c0``,
  ``L/c0``), a name used under one object is stored unchanged;
* ``u``, ``v``: the grasp point in the raw image's pixels (u = column, v = row, pixel centres at
  integers, the OpenCV convention);
* ``angle``: optional, rad in the image frame (suction grasps have no closing axis: 0 when the
  column is absent);
* ``success``: 1/0 (also true/false, yes/no);
* ``fx fy fz`` [N], ``tx ty tz`` [N·m]: the tared wrench.

``--columns MAP.toml`` renames columns for other layouts (see :class:`YcbusrLayout`). Images
become 88x88 by the converters' one image rule (:mod:`vtdata.convert.imaging`): by default the
largest centred square is cut out and area-resized, points mapped with it (a point outside the
square is a bad row); ``image_fit="stretch"`` resizes the whole image instead, points and angles
scaled per axis.
"""

from __future__ import annotations

import csv
import hashlib
import logging
import math
import os
import time
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vtdata import __version__
from vtdata import schema as S
from vtdata.atomic import atomic_path
from vtdata.convert.imaging import (
    DEFAULT_IMAGE_FIT,
    area_preimage,
    check_fit,
    image_window,
    sample_angle,
    sample_image,
    sample_points,
    scale_angle,
    scale_points,
)
from vtdata.convert.report import BadRecords, ConvertReport, write_and_report
from vtdata.convert.samples import SampleCollector
from vtdata.convert.toml_maps import check_keys, read_toml, string_table
from vtdata.errors import VtDataError
from vtdata.store import Dataset, file_sha256

log = logging.getLogger(__name__)

CSV_NAME = "samples.csv"
FT_COLUMNS = ("fx", "fy", "fz", "tx", "ty", "tz")
REQUIRED_COLUMNS = ("image", "object", "config", "u", "v", "success", *FT_COLUMNS)
OPTIONAL_COLUMNS = ("angle",)
COLUMNS = REQUIRED_COLUMNS + OPTIONAL_COLUMNS
_FT_UNITS = ("N", "N", "N", "N·m", "N·m", "N·m")
_TRUE = ("1", "1.0", "true", "yes", "y", "t")
_FALSE = ("0", "0.0", "false", "no", "n", "f")

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class YcbusrLayout:
    """How a release names things: the table's file name and the column names.

    ``columns`` maps vt's column names (:data:`COLUMNS`) to the release's header names; columns
    not listed keep vt's names. From TOML (``--columns MAP.toml``)::

        csv = "grasps.csv"        # the table, relative to RAW_DIR (default samples.csv)
        [columns]
        image = "rgb_file"
        u = "pixel_x"
        v = "pixel_y"
    """

    csv_name: str = CSV_NAME
    columns: Mapping[str, str] = field(default_factory=dict)

    def source(self, column: str) -> str:
        """The release's header name for vt's ``column``."""
        return self.columns.get(column, column)

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str]) -> YcbusrLayout:
        """Read a column map; unknown keys are errors naming the file and the key."""
        data = read_toml(path)
        check_keys(path, data, ("csv", "columns"), "the top level")
        csv_name = data.get("csv", CSV_NAME)
        if not isinstance(csv_name, str) or not csv_name:
            raise VtDataError(f"{path}: csv is {csv_name!r}, expected a file name")
        columns = string_table(path, data.get("columns", {}), "[columns]")
        check_keys(path, columns, COLUMNS, "[columns]")
        return cls(csv_name=csv_name, columns=columns)


# --------------------------------------------------------------------------------------------
# Writing the raw layout


def write_raw_ycbusr(ds: Dataset, out_dir: str | os.PathLike[str], image_size: int = 320) -> Path:
    """Write ``ds`` (grasps only) in the YCBUSR raw layout: ``out_dir/samples.csv`` and
    ``out_dir/images/NNNNN.png``, images ``image_size`` px square, points in their pixels.

    Images are upscaled with :func:`~vtdata.convert.imaging.area_preimage`, so converting the
    folder back gives the dataset's own images up to 8-bit rounding at hard edges. The table is
    written last, through a temporary file, so an interrupted write leaves no ``samples.csv``.
    Returns ``out_dir``.
    """
    out_dir = Path(out_dir)
    if ds.n_samples and (ds.action != S.ACTION_GRASP).any():
        raise VtDataError(
            f"dataset {ds.name!r}: the YCBUSR layout holds grasps only, but it has pushes:"
            " write it as MCAP logs instead"
        )
    if not np.isfinite(ds.ft).all():
        i = int(np.argmax(~np.isfinite(ds.ft).all(axis=1)))
        raise VtDataError(
            f"dataset {ds.name!r}: sample {i} has no F/T reading; the YCBUSR layout needs one"
            " per grasp"
        )
    if image_size < 1:
        raise VtDataError(f"image_size is {image_size}, expected a positive number of pixels")
    images_dir = out_dir / "images"
    images_dir.mkdir(parents=True, exist_ok=True)
    src = ds.image.shape[1:3]
    dst = (image_size, image_size)
    points = scale_points(ds.point, src, dst)
    angles = scale_angle(ds.angle, src, dst)
    obj = ds.sample_object
    rows = []
    for i in range(ds.n_samples):
        name = f"images/{i:05d}.png"
        big = area_preimage(ds.image[i], dst)
        if not cv2.imwrite(str(out_dir / name), cv2.cvtColor(big, cv2.COLOR_RGB2BGR)):
            raise VtDataError(f"{out_dir / name}: cannot be written")
        rows.append(
            [
                name,
                ds.object_names[obj[i]],
                ds.config_names[int(ds.config[i])],
                repr(float(points[i, 0])),
                repr(float(points[i, 1])),
                repr(float(angles[i])),
                str(int(ds.outcome[i])),
                *(repr(float(v)) for v in ds.ft[i]),
            ]
        )
    with atomic_path(out_dir / CSV_NAME) as tmp, tmp.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["image", "object", "config", "u", "v", "angle", "success", *FT_COLUMNS])
        w.writerows(rows)
    return out_dir


# --------------------------------------------------------------------------------------------
# Converting the raw layout


@dataclass(frozen=True)
class _Row:
    line: int
    values: dict[str, str]


@dataclass(frozen=True)
class _Parsed:
    """One converted row, or the reason it is bad."""

    line: int
    error: str | None = None
    image_name: str = ""
    sha256: str = ""
    n_bytes: int = 0
    image: np.ndarray | None = None
    object_name: str = ""
    config_name: str = ""
    point: np.ndarray | None = None
    angle: float = 0.0
    success: int = 0
    ft: np.ndarray | None = None


def _number(value: str) -> float | None:
    try:
        x = float(value)
    except ValueError:
        return None
    return x if math.isfinite(x) else None


def _parse_row(
    row: _Row,
    raw_dir: Path,
    csv_path: Path,
    layout: YcbusrLayout,
    has_angle: bool,
    size: int,
    fit: str,
) -> _Parsed:
    """Validate and convert one row (runs in a worker thread: no shared state)."""
    where = f"{csv_path} line {row.line}"
    v = row.values

    def bad(column: str, expected: str) -> _Parsed:
        src = layout.source(column)
        return _Parsed(row.line, error=f"{where}: column {src} is {v.get(src)!r}, {expected}")

    object_name = (v.get(layout.source("object")) or "").strip()
    if not object_name:
        return bad("object", "expected an object name")
    config_name = (v.get(layout.source("config")) or "").strip()
    if not config_name:
        return bad("config", "expected a configuration name")
    coords = []
    for c in ("u", "v"):
        x = _number(v.get(layout.source(c)) or "")
        if x is None:
            return bad(c, "expected a finite number in image pixels")
        coords.append(x)
    angle = 0.0
    if has_angle:
        a = _number(v.get(layout.source("angle")) or "")
        if a is None:
            return bad("angle", "expected a finite number in radians")
        angle = a
    flag = (v.get(layout.source("success")) or "").strip().lower()
    if flag in _TRUE:
        success = 1
    elif flag in _FALSE:
        success = 0
    else:
        return bad("success", "expected 1 or 0 (true/false)")
    ft = np.empty(6, dtype=np.float64)
    for j, (c, unit) in enumerate(zip(FT_COLUMNS, _FT_UNITS, strict=True)):
        x = _number(v.get(layout.source(c)) or "")
        if x is None:
            return bad(c, f"expected a finite number in {unit}")
        ft[j] = x

    image_name = (v.get(layout.source("image")) or "").strip()
    if not image_name:
        return bad("image", "expected an image path relative to the folder")
    image_path = (raw_dir / image_name).resolve()
    if not image_path.is_relative_to(raw_dir.resolve()):
        return bad("image", f"expected a path inside {raw_dir}")
    try:
        data = image_path.read_bytes()
    except FileNotFoundError:
        return _Parsed(row.line, error=f"{where}: image {image_path} does not exist")
    except OSError as e:
        return _Parsed(row.line, error=f"{where}: image {image_path} cannot be read ({e})")
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None
    if bgr is None:
        return _Parsed(
            row.line,
            error=f"{where}: image {image_path} is not a readable image (PNG, JPEG, ...)",
        )
    h, w = bgr.shape[:2]
    point = np.array(coords)
    if not (-0.5 <= point[0] <= w - 0.5 and -0.5 <= point[1] <= h - 0.5):
        return _Parsed(
            row.line,
            error=f"{where}: point (u={point[0]}, v={point[1]}) lies outside the image"
            f" {image_path.name} ({w}x{h} px)",
        )
    window = image_window(w, h, fit)
    if not window.contains(point[0], point[1]):
        return _Parsed(
            row.line,
            error=f"{where}: point (u={point[0]}, v={point[1]}) lies outside the centred square"
            f" ({window.describe()}) of the image {image_path.name} ({w}x{h} px):"
            " --image-fit stretch keeps the whole image",
        )
    rgb = cv2.cvtColor(sample_image(bgr, window, size), cv2.COLOR_BGR2RGB)
    return _Parsed(
        row.line,
        image_name=image_name,
        sha256=hashlib.sha256(data).hexdigest(),
        n_bytes=len(data),
        image=rgb,
        object_name=object_name,
        config_name=config_name,
        point=sample_points(point, window, size),
        angle=float(sample_angle(angle, window, size)),
        success=success,
        ft=ft,
    )


def _config_names(
    rows: list[_Row], layout: YcbusrLayout, csv_path: Path
) -> dict[tuple[str, str], str]:
    """The stored name of every (object, configuration) of the table: ``config`` when no other
    object uses that name, else ``object/config``. Two pairs that would get the same stored name
    are an error naming both lines."""
    objects: dict[str, set[str]] = {}
    first_line: dict[tuple[str, str], int] = {}
    for r in rows:
        o = (r.values.get(layout.source("object")) or "").strip()
        c = (r.values.get(layout.source("config")) or "").strip()
        if o and c:
            objects.setdefault(c, set()).add(o)
            first_line.setdefault((o, c), r.line)
    stored: dict[tuple[str, str], str] = {}
    owner: dict[str, tuple[str, str]] = {}
    for o, c in first_line:
        name = f"{o}/{c}" if len(objects[c]) > 1 else c
        other = owner.setdefault(name, (o, c))
        if other != (o, c):
            raise VtDataError(
                f"{csv_path}: configuration {c!r} of object {o!r} (line {first_line[(o, c)]})"
                f" and configuration {other[1]!r} of object {other[0]!r} (line"
                f" {first_line[other]}) would both be stored as {name!r}: rename one of them"
            )
        stored[(o, c)] = name
    return stored


def _read_table(csv_path: Path, layout: YcbusrLayout) -> tuple[list[_Row], bool]:
    """Rows of the table and whether it has an angle column; missing columns are errors."""
    try:
        f = open(csv_path, newline="", encoding="utf-8-sig")
    except FileNotFoundError:
        raise VtDataError(
            f"{csv_path}: no such file: expected the YCBUSR table (name another with"
            " csv = ... in --columns MAP.toml)"
        ) from None
    with f:
        reader = csv.DictReader(f)
        try:
            header = [h.strip() for h in (reader.fieldnames or [])]
            reader.fieldnames = header
            rows = [_Row(reader.line_num, dict(r)) for r in reader]
        except (csv.Error, UnicodeDecodeError) as e:
            raise VtDataError(f"{csv_path}: not a readable CSV table ({e})") from None
    for column in REQUIRED_COLUMNS:
        src = layout.source(column)
        if src not in header:
            renamed = f" (vt's {column!r})" if src != column else ""
            raise VtDataError(
                f"{csv_path}: missing column {src!r}{renamed}; the header has"
                f" {', '.join(header) or 'nothing'}: map it with --columns MAP.toml"
            )
    return rows, layout.source("angle") in header


def convert_ycbusr(
    raw_dir: str | os.PathLike[str],
    out: str | os.PathLike[str],
    columns: YcbusrLayout | Mapping[str, str] | None = None,
    skip_bad: bool = False,
    progress: Progress | None = None,
    *,
    name: str | None = None,
    image_size: int = S.IMAGE_SIZE,
    image_fit: str = DEFAULT_IMAGE_FIT,
    workers: int | None = None,
) -> ConvertReport:
    """Convert a YCBUSR raw folder to a vt dataset file at ``out`` (written atomically).

    Every row is validated; a bad row (missing or unreadable image, a non-numeric or non-finite
    F/T value, a point outside its image, ...) raises :class:`VtDataError` naming the file and
    line, or with ``skip_bad`` is counted and reported. The dataset has ``source="ycbusr"``,
    action grasp, outcome = success, tactile NaN, pose unknown, and provenance holding the
    converter's arguments and the sha256 of the table and of every image.
    ``image_fit`` is the image rule of :mod:`vtdata.convert.imaging` (``crop``: the centred
    square, ``stretch``: the whole image). ``progress(done, total)`` is called per row.
    ``workers`` threads decode images (default: up to 4).
    """
    t0 = time.perf_counter()
    raw_dir = Path(raw_dir)
    out = Path(out)
    if not raw_dir.is_dir():
        raise VtDataError(f"{raw_dir}: not a folder: expected the YCBUSR release folder")
    check_fit(image_fit)
    layout = columns if isinstance(columns, YcbusrLayout) else YcbusrLayout(columns=columns or {})
    check_keys("--columns", layout.columns, COLUMNS, "the column map")
    csv_path = raw_dir / layout.csv_name
    rows, has_angle = _read_table(csv_path, layout)
    if not rows:
        raise VtDataError(f"{csv_path}: the table has no rows")
    config_names = _config_names(rows, layout, csv_path)

    bad = BadRecords(skip_bad)
    collector = SampleCollector(image_size=image_size)
    inputs = {layout.csv_name: file_sha256(csv_path)}
    n_bytes = csv_path.stat().st_size
    n_workers = workers or min(4, os.cpu_count() or 1)
    nan_tactile = np.full((S.N_TACTILE_FRAMES, S.TACTILE_DIM), np.nan, dtype=np.float32)

    def parse(r: _Row) -> _Parsed:
        return _parse_row(r, raw_dir, csv_path, layout, has_angle, image_size, image_fit)

    with ThreadPoolExecutor(max_workers=n_workers) as pool:
        # Bounded look-ahead keeps memory flat; results come back in row order.
        window = 4 * n_workers
        pending = [pool.submit(parse, r) for r in rows[:window]]
        next_row = len(pending)
        done = 0
        while pending:
            p = pending.pop(0).result()
            if next_row < len(rows):
                pending.append(pool.submit(parse, rows[next_row]))
                next_row += 1
            done += 1
            if p.error is not None:
                bad.reject(p.error)
            else:
                assert p.image is not None and p.point is not None and p.ft is not None
                inputs[p.image_name] = p.sha256
                n_bytes += p.n_bytes
                collector.add(
                    image=p.image,
                    object_name=p.object_name,
                    config_name=config_names[(p.object_name, p.config_name)],
                    action=S.ACTION_GRASP,
                    point=p.point,
                    angle=p.angle,
                    outcome=p.success,
                    ft=p.ft,
                    tactile=nan_tactile,
                )
            if progress is not None:
                progress(done, len(rows))
    if collector.n_samples == 0:
        raise VtDataError(f"{csv_path}: no valid rows ({bad.n_skipped} skipped)")
    provenance: dict[str, Any] = {
        "converter": "vt convert ycbusr",
        "vt_version": __version__,
        "args": {
            "raw_dir": str(raw_dir),
            "csv": layout.csv_name,
            "columns": dict(layout.columns),
            "skip_bad": skip_bad,
            "image_size": image_size,
            "image_fit": image_fit,
        },
        "angle_column": has_angle,
        "config_names_scoped_to_object": sorted(
            {c for (o, c), name in config_names.items() if name != c}
        ),
        "n_rows": len(rows),
    }
    ds = collector.to_dataset(name or raw_dir.resolve().name or "ycbusr", "ycbusr", provenance)
    return write_and_report(ds, out, bad, inputs, n_bytes, t0)
