"""Reading, validating and writing vt dataset files (format version 1, see :mod:`vtdata.schema`).

* :func:`write_dataset` writes to a temporary file in the output's folder and renames it only when
  the file is complete, so a crash never leaves a file that looks finished.
* :func:`open_dataset` validates every field (dtype, shape, range, version) without decoding the
  images and returns a :class:`DatasetFile` description; :func:`load_dataset` loads the whole file
  into memory (the datasets here are a few hundred MB at most).
* :func:`affordance_labels` and :func:`exploration_masks` are the only places where affordance
  labels and exploration masks are derived.

**Checksums.** The root attribute ``checksums`` holds the sha256 of every field's values (its
dtype, shape and bytes; strings as their JSON list) and of the root attributes, so that a flipped
bit anywhere in the data fails with the field's name instead of passing as valid. The images and
masks are also stored with HDF5's Fletcher-32 filter, so that a reader of single chunks
(``h5py`` directly) sees damage too. :func:`open_dataset` checks the attributes and every field
but the images and masks (it does not decode them); :func:`load_dataset` checks them all. A file
without checksums (written before they existed) is refused with the command that re-creates it.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from vtdata import schema as S
from vtdata.atomic import atomic_h5
from vtdata.errors import VtDataError

_LARGE = (S.IMAGE.path, S.MASK.path)  # chunked per sample; checked when loaded, not on open


@dataclass
class Dataset:
    """A whole dataset in memory. Arrays follow :mod:`vtdata.schema` (dtype, shape, unit)."""

    name: str
    source: str
    object_names: list[str]
    config_object: np.ndarray  # int16 [C]
    config_names: list[str]
    config_com: np.ndarray  # float32 [C, 2], m
    image: np.ndarray  # uint8 [N, H, W, 3]
    config: np.ndarray  # int16 [N]
    action: np.ndarray  # int8 [N]
    point: np.ndarray  # float32 [N, 2], px (x, y)
    angle: np.ndarray  # float32 [N], rad
    outcome: np.ndarray  # int8 [N]
    ft: np.ndarray  # float32 [N, 6], N and N·m
    tactile: np.ndarray  # float32 [N, 3, 48], N
    pose: np.ndarray  # float32 [N, 3], px px rad
    mask: np.ndarray | None = None  # uint8 [N, H, W]
    object_cells: dict[str, list[list[int]]] | None = None
    provenance: dict[str, Any] = field(default_factory=dict)
    created_utc: str = ""
    vt_version: str = ""

    @property
    def n_samples(self) -> int:
        return int(self.config.shape[0])

    @property
    def sample_object(self) -> np.ndarray:
        """Object index of every sample, int [N]."""
        return self.config_object.astype(np.int64)[self.config.astype(np.int64)]

    @property
    def affordances(self) -> list[str]:
        """The affordances this dataset has samples for, in :data:`schema.AFFORDANCES` order."""
        actions = set(np.unique(self.action).tolist())
        return [a for a in S.AFFORDANCES if S.AFFORDANCE_RULES[a][0] in actions]

    def subset(self, index: np.ndarray) -> Dataset:
        """The samples at ``index`` (objects and configurations are kept whole)."""
        index = np.asarray(index)
        return replace(
            self,
            image=self.image[index],
            config=self.config[index],
            action=self.action[index],
            point=self.point[index],
            angle=self.angle[index],
            outcome=self.outcome[index],
            ft=self.ft[index],
            tactile=self.tactile[index],
            pose=self.pose[index],
            mask=None if self.mask is None else self.mask[index],
        )


@dataclass(frozen=True)
class DatasetFile:
    """What :func:`open_dataset` learned about a valid file, without decoding its images."""

    path: Path
    attrs: dict[str, Any]
    n_samples: int
    n_configs: int
    n_objects: int
    image_size: tuple[int, int]
    has_mask: bool


# --------------------------------------------------------------------------------------------
# Derived labels and masks


def affordance_labels(action: np.ndarray, outcome: np.ndarray) -> np.ndarray:
    """Per-sample label for every affordance, int8 [N, 4] in :data:`schema.AFFORDANCES` order.

    ``1`` success, ``0`` failure, ``-1`` not applicable (the sample's action is another one).
    ``grasp`` applies to action 0 and succeeds on outcome 1 (stable); ``push_translate``,
    ``push_cw``, ``push_ccw`` apply to action 1 and succeed on outcome 1, 2, 3.
    """
    action = np.asarray(action)
    outcome = np.asarray(outcome)
    labels = np.full((action.shape[0], len(S.AFFORDANCES)), -1, dtype=np.int8)
    for j, name in enumerate(S.AFFORDANCES):
        act, success = S.AFFORDANCE_RULES[name]
        on = action == act
        labels[on, j] = (outcome[on] == success).astype(np.int8)
    return labels


def disk_masks(
    points: np.ndarray, size: tuple[int, int], radius: float = S.MASK_RADIUS_PX
) -> np.ndarray:
    """Disks of ``radius`` px around ``points`` (x = column, y = row), uint8 [N, H, W] in {0, 1}.

    A pixel (row r, column c) is inside when ``(c - x)^2 + (r - y)^2 <= radius^2``.
    """
    points = np.asarray(points, dtype=np.float32).reshape(-1, 2)
    h, w = size
    rows = np.arange(h, dtype=np.float32)[None, :, None]
    cols = np.arange(w, dtype=np.float32)[None, None, :]
    dx = cols - points[:, 0, None, None]
    dy = rows - points[:, 1, None, None]
    return (dx * dx + dy * dy <= np.float32(radius) ** 2).astype(np.uint8)


def exploration_masks(
    points: np.ndarray,
    size: tuple[int, int],
    masks: np.ndarray | None = None,
    radius: float = S.MASK_RADIUS_PX,
) -> np.ndarray:
    """The exploration region of each sample, uint8 [N, H, W] in {0, 1}.

    A sample's own recorded ``mask`` when the source has one, else a disk of ``radius`` px around
    its point (paper section III-A: "pixels within a circle with a radius of 5 pixels").
    """
    if masks is not None:
        return (np.asarray(masks) > 0).astype(np.uint8)
    return disk_masks(points, size, radius)


# --------------------------------------------------------------------------------------------
# Checksums


def _field_digest(f: S.Field, values: Any) -> str:
    """sha256 of one field: dtype, shape and bytes (C order, little endian); strings as the
    JSON list of their texts."""
    h = hashlib.sha256()
    if f.dtype == "str":
        texts = [x.decode("utf-8") if isinstance(x, bytes) else str(x) for x in values]
        h.update(b"str:" + json.dumps(texts, ensure_ascii=False).encode("utf-8"))
        return h.hexdigest()
    a = np.ascontiguousarray(values, dtype=np.dtype(f.dtype).newbyteorder("<"))
    h.update(f"{a.dtype.str}{a.shape}:".encode())
    h.update(a.data)
    return h.hexdigest()


def _attrs_digest(attrs: Mapping[str, Any], cells: str | None) -> str:
    """sha256 of the root attributes (all but ``checksums``) and the objects' cells."""
    items = {k: str(v) for k, v in attrs.items() if k != S.ATTR_CHECKSUMS}
    items["/objects/name cells"] = "" if cells is None else cells
    return hashlib.sha256(json.dumps(items, sort_keys=True).encode("utf-8")).hexdigest()


def _stored_checksums(path: Path, attrs: Mapping[str, Any]) -> dict[str, str]:
    text = attrs.get(S.ATTR_CHECKSUMS)
    if text is None:
        raise _fail(
            path,
            "attribute checksums",
            "is missing: the file was written before vt datasets carried checksums (or the"
            " attribute was lost): re-create it with vt convert or vt simulate",
        )
    try:
        sums = json.loads(text)
    except (TypeError, ValueError):
        sums = None
    if not isinstance(sums, dict) or not all(
        isinstance(k, str) and isinstance(v, str) for k, v in sums.items()
    ):
        raise _fail(path, "attribute checksums", "is not a JSON table of sha256 digests")
    return sums


def _check_digest(path: Path, where: str, stored: Mapping[str, str], key: str, got: str) -> None:
    want = stored.get(key)
    if want is None:
        raise _fail(path, where, "has no checksum in the checksums attribute: the file is damaged")
    if want != got:
        raise _fail(
            path,
            where,
            f"fails its checksum (sha256 {got[:12]}..., stored {want[:12]}...): the file is"
            " damaged; re-create it with vt convert or vt simulate, or restore a copy",
        )


def _check_sums(
    path: Path,
    attrs: Mapping[str, Any],
    cells: str | None,
    arrays: Mapping[str, Any],
) -> None:
    """Compare the attributes' and ``arrays``' digests with the stored ones."""
    stored = _stored_checksums(path, attrs)
    _check_digest(
        path, "root attributes", stored, S.CHECKSUM_ATTRIBUTES_KEY, _attrs_digest(attrs, cells)
    )
    by_path = {f.path: f for f in S.FIELDS}
    for key, values in arrays.items():
        _check_digest(path, key, stored, key, _field_digest(by_path[key], values))


# --------------------------------------------------------------------------------------------
# Validation


def _fail(path: Path | str, where: str, message: str) -> VtDataError:
    return VtDataError(f"{path}: {where} {message}")


def _expected_shape(f: S.Field, sizes: Mapping[str, int]) -> tuple[int, ...]:
    return tuple(sizes[d] if isinstance(d, str) else d for d in f.shape)


def _shape_text(shape: tuple[str | int, ...]) -> str:
    return "(" + ", ".join(str(d) for d in shape) + ")"


def _check_field(
    path: Path | str, f: S.Field, shape: tuple[int, ...], dtype: np.dtype, sizes: dict[str, int]
) -> None:
    """Check one field's dtype and shape, binding symbolic sizes (H, W) on first sight."""
    if f.dtype == "str":
        if dtype.kind not in ("O", "S", "U"):
            raise _fail(path, f.path, f"has dtype {dtype}, expected UTF-8 strings")
    elif dtype != np.dtype(f.dtype):
        raise _fail(path, f.path, f"has dtype {dtype}, expected {f.dtype}: re-run vt convert")
    if len(shape) != len(f.shape):
        raise _fail(
            path,
            f.path,
            f"has shape {shape}, expected {_shape_text(f.shape)}: re-run vt convert",
        )
    for got, want in zip(shape, f.shape, strict=True):
        if isinstance(want, str) and want not in sizes:
            sizes[want] = got
    expected = _expected_shape(f, sizes)
    if shape != expected:
        raise _fail(
            path,
            f.path,
            f"has shape {shape}, expected {_shape_text(f.shape)} = {expected}: re-run vt convert",
        )


def _check_values(path: Path | str, cols: Mapping[str, np.ndarray], n_configs: int) -> None:
    """Range checks on the small columns (indices, codes, finite coordinates)."""
    n_objects = len(cols[S.OBJECT_NAME.path])
    co = cols[S.CONFIG_OBJECT.path]
    if co.size and (co.min() < 0 or co.max() >= n_objects):
        raise _fail(path, S.CONFIG_OBJECT.path, f"holds values outside [0, {n_objects})")
    cfg = cols[S.CONFIG.path]
    if cfg.size and (cfg.min() < 0 or cfg.max() >= n_configs):
        raise _fail(path, S.CONFIG.path, f"holds values outside [0, {n_configs})")
    action = cols[S.ACTION.path]
    bad = ~np.isin(action, (S.ACTION_GRASP, S.ACTION_PUSH))
    if bad.any():
        raise _fail(
            path, S.ACTION.path, f"row {int(np.argmax(bad))} is {action[bad][0]}, expected 0 or 1"
        )
    outcome = cols[S.OUTCOME.path]
    n_out = np.where(action == S.ACTION_GRASP, len(S.GRASP_OUTCOMES), len(S.PUSH_OUTCOMES))
    bad = (outcome < 0) | (outcome >= n_out)
    if bad.any():
        i = int(np.argmax(bad))
        raise _fail(
            path,
            S.OUTCOME.path,
            f"row {i} is {outcome[i]}, expected 0..{n_out[i] - 1} for action {action[i]}",
        )
    for f in (S.POINT, S.ANGLE):
        v = cols[f.path]
        if not np.isfinite(v).all():
            i = int(np.argmax(~np.isfinite(v.reshape(v.shape[0], -1)).all(axis=1)))
            raise _fail(path, f.path, f"row {i} is not finite, expected a value in {f.unit}")


def _validate_columns(
    path: Path | str,
    attrs: Mapping[str, Any],
    shapes: Mapping[str, tuple[tuple[int, ...], np.dtype]],
    cols: Mapping[str, np.ndarray],
) -> dict[str, int]:
    """Validate attributes, every field's dtype/shape, and the small columns' values."""
    version = attrs.get(S.ATTR_FORMAT)
    if version is None:
        raise _fail(path, "attribute vt_format", "is missing: this is not a vt dataset file")
    if int(np.asarray(version)) != S.FORMAT_VERSION:
        raise _fail(
            path,
            "attribute vt_format",
            f"is {version}, expected {S.FORMAT_VERSION}: convert it with this vt version",
        )
    for a in S.ROOT_ATTRS:
        if a not in attrs:
            raise _fail(path, f"attribute {a}", "is missing")
    if attrs[S.ATTR_SOURCE] not in S.SOURCES:
        raise _fail(
            path, "attribute source", f"is {attrs[S.ATTR_SOURCE]!r}, expected one of {S.SOURCES}"
        )
    try:
        json.loads(attrs[S.ATTR_PROVENANCE])
    except (TypeError, ValueError) as e:
        raise _fail(path, "attribute provenance", f"is not valid JSON ({e})") from None
    sizes: dict[str, int] = {}
    for f in S.FIELDS:
        if f.path not in shapes:
            if f.required:
                raise _fail(path, f.path, "is missing: re-run vt convert")
            continue
        shape, dtype = shapes[f.path]
        if f.path == S.OBJECT_NAME.path:
            sizes["O"] = shape[0]
        elif f.path == S.CONFIG_OBJECT.path:
            sizes["C"] = shape[0]
        elif f.path == S.IMAGE.path:
            sizes["N"] = shape[0]
        _check_field(path, f, shape, dtype, sizes)
    _check_values(path, cols, sizes["C"])
    return sizes


@contextlib.contextmanager
def _open_h5(path: Path) -> Iterator[h5py.File]:
    if not path.exists():
        raise VtDataError(f"{path}: no such file")
    if path.is_dir():
        raise VtDataError(f"{path}: is a folder, expected a vt dataset file (.h5)")
    if not h5py.is_hdf5(path):
        raise VtDataError(f"{path}: not an HDF5 file (no HDF5 signature): expected a vt dataset")
    try:
        h = h5py.File(path, "r")
    except OSError as e:
        raise VtDataError(
            f"{path}: cannot be opened as HDF5, it is damaged or truncated ({e})"
        ) from None
    try:
        yield h
    finally:
        h.close()


def _read_layout(
    path: Path, h: h5py.File
) -> tuple[dict[str, Any], dict, dict[str, np.ndarray], str | None]:
    """The root attributes, every field's (shape, dtype), the values of every field but the
    images and masks, and the objects' cells attribute."""
    try:
        attrs = {k: _attr(v) for k, v in h.attrs.items()}
    except (OSError, KeyError, RuntimeError, UnicodeDecodeError) as e:
        raise VtDataError(f"{path}: unreadable attributes, the file is damaged ({e})") from None
    shapes: dict[str, tuple[tuple[int, ...], np.dtype]] = {}
    cols: dict[str, np.ndarray] = {}
    try:
        for f in S.FIELDS:
            if f.path in h:
                d = h[f.path]
                if not isinstance(d, h5py.Dataset):
                    raise _fail(path, f.path, "is a group, expected a dataset")
                shapes[f.path] = (tuple(d.shape), d.dtype)
        for f in S.FIELDS:
            if f.path in shapes and f.path not in _LARGE:
                cols[f.path] = h[f.path][()]
        cells = (
            h[S.OBJECT_NAME.path].attrs.get(S.OBJECTS_CELLS_ATTR)
            if S.OBJECT_NAME.path in h
            else None
        )
    except (OSError, KeyError, RuntimeError, UnicodeDecodeError) as e:
        raise VtDataError(f"{path}: unreadable, the file is damaged or truncated ({e})") from None
    return attrs, shapes, cols, None if cells is None else str(_attr(cells))


def _attr(v: Any) -> Any:
    if isinstance(v, bytes):
        return v.decode("utf-8")
    if isinstance(v, np.ndarray) and v.dtype.kind in ("O", "S"):
        return [x.decode("utf-8") if isinstance(x, bytes) else str(x) for x in v.tolist()]
    return v


def open_dataset(path: str | os.PathLike[str]) -> DatasetFile:
    """Validate a dataset file on open, without decoding its images: every field's dtype,
    shape and range, and the checksums of the attributes and of every field but the images
    and masks (:func:`load_dataset` checks those too).

    Raises :class:`VtDataError` naming the file, the field and what was expected.
    """
    path = Path(path)
    with _open_h5(path) as h:
        info, _cols, _cells = _open_checked(path, h)
    return info


def _open_checked(
    path: Path, h: h5py.File
) -> tuple[DatasetFile, dict[str, np.ndarray], str | None]:
    attrs, shapes, cols, cells = _read_layout(path, h)
    sizes = _validate_columns(path, attrs, shapes, cols)
    _check_sums(path, attrs, cells, cols)
    try:  # touch the last image chunk: a truncated file fails here, not mid-epoch
        n = sizes["N"]
        if n:
            h[S.IMAGE.path][n - 1]
    except (OSError, RuntimeError) as e:
        raise VtDataError(
            f"{path}: {S.IMAGE.path} is unreadable, the file is damaged or truncated ({e})"
        ) from None
    info = DatasetFile(
        path=path,
        attrs=attrs,
        n_samples=sizes["N"],
        n_configs=sizes["C"],
        n_objects=sizes["O"],
        image_size=(sizes["H"], sizes["W"]),
        has_mask=S.MASK.path in shapes,
    )
    return info, cols, cells


def _texts(values: np.ndarray) -> list[str]:
    return [x.decode("utf-8") if isinstance(x, bytes) else str(x) for x in values.tolist()]


def load_dataset(path: str | os.PathLike[str]) -> Dataset:
    """Validate and load a whole dataset file into memory, every field's checksum checked."""
    path = Path(path)
    with _open_h5(path) as h:
        info, cols, cells = _open_checked(path, h)
        try:
            large = {f: h[f][()] for f in _LARGE if f in h}
        except (OSError, RuntimeError) as e:
            raise VtDataError(
                f"{path}: {', '.join(f for f in _LARGE if f in h)} unreadable, the file is"
                f" damaged or truncated ({e})"
            ) from None
    _check_sums(path, info.attrs, cells, large)
    arrays = {**cols, **large}
    attrs = info.attrs
    return Dataset(
        name=str(attrs[S.ATTR_NAME]),
        source=str(attrs[S.ATTR_SOURCE]),
        object_names=_texts(arrays[S.OBJECT_NAME.path]),
        config_object=arrays[S.CONFIG_OBJECT.path],
        config_names=_texts(arrays[S.CONFIG_NAME.path]),
        config_com=arrays[S.CONFIG_COM.path],
        image=arrays[S.IMAGE.path],
        config=arrays[S.CONFIG.path],
        action=arrays[S.ACTION.path],
        point=arrays[S.POINT.path],
        angle=arrays[S.ANGLE.path],
        outcome=arrays[S.OUTCOME.path],
        ft=arrays[S.FT.path],
        tactile=arrays[S.TACTILE.path],
        pose=arrays[S.POSE.path],
        mask=arrays.get(S.MASK.path),
        object_cells=None if cells is None else json.loads(cells),
        provenance=json.loads(attrs[S.ATTR_PROVENANCE]),
        created_utc=str(attrs[S.ATTR_CREATED]),
        vt_version=str(attrs[S.ATTR_VERSION]),
    )


# --------------------------------------------------------------------------------------------
# Writing


def _columns(ds: Dataset) -> dict[str, np.ndarray]:
    cols = {
        S.OBJECT_NAME.path: np.asarray(ds.object_names, dtype=object),
        S.CONFIG_OBJECT.path: ds.config_object,
        S.CONFIG_NAME.path: np.asarray(ds.config_names, dtype=object),
        S.CONFIG_COM.path: ds.config_com,
        S.IMAGE.path: ds.image,
        S.CONFIG.path: ds.config,
        S.ACTION.path: ds.action,
        S.POINT.path: ds.point,
        S.ANGLE.path: ds.angle,
        S.OUTCOME.path: ds.outcome,
        S.FT.path: ds.ft,
        S.TACTILE.path: ds.tactile,
        S.POSE.path: ds.pose,
    }
    if ds.mask is not None:
        cols[S.MASK.path] = ds.mask
    return {k: np.asarray(v) for k, v in cols.items()}


def _root_attrs(ds: Dataset) -> dict[str, Any]:
    from vtdata import __version__

    return {
        S.ATTR_FORMAT: S.FORMAT_VERSION,
        S.ATTR_NAME: ds.name,
        S.ATTR_SOURCE: ds.source,
        S.ATTR_CREATED: ds.created_utc or datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        S.ATTR_VERSION: ds.vt_version or __version__,
        S.ATTR_PROVENANCE: json.dumps(ds.provenance, sort_keys=True),
        S.ATTR_AFFORDANCES: json.dumps(ds.affordances),
    }


def write_dataset(ds: Dataset, path: str | os.PathLike[str]) -> Path:
    """Validate ``ds`` and write it to ``path`` atomically (built in memory, then written
    beside ``path`` and renamed; :func:`vtdata.atomic.atomic_h5`).

    Raises :class:`VtDataError` before anything is written when a field is malformed.
    """
    path = Path(path)
    cols = _columns(ds)
    attrs = _root_attrs(ds)
    shapes = {k: (v.shape, v.dtype) for k, v in cols.items()}
    _validate_columns(f"{path} (being written)", attrs, shapes, cols)
    cells = None if ds.object_cells is None else json.dumps(ds.object_cells, sort_keys=True)
    by_path = {f.path: f for f in S.FIELDS}
    sums = {k: _field_digest(by_path[k], v) for k, v in cols.items()}
    sums[S.CHECKSUM_ATTRIBUTES_KEY] = _attrs_digest(attrs, cells)
    # HDF5 1.10 structures (object headers, B-trees and heaps carry checksums) and no
    # variable-length strings (HDF5's global heap has no checksum, and damage there can
    # hang the library): damaged metadata fails on open instead of being followed.
    with atomic_h5(path, libver=("v110", "v112")) as h:
        for k, v in attrs.items():
            h.attrs[k] = _fixed_text(v) if isinstance(v, str) else v
        h.attrs[S.ATTR_CHECKSUMS] = _fixed_text(json.dumps(sums, sort_keys=True))
        for f in S.FIELDS:
            if f.path not in cols:
                continue
            v = cols[f.path]
            if f.dtype == "str":
                texts = [str(x).encode("utf-8") for x in v.tolist()]
                width = max([1, *(len(t) for t in texts)])
                h.create_dataset(
                    f.path, data=np.array(texts, dtype=h5py.string_dtype("utf-8", width))
                )
            elif f.path in _LARGE and v.shape[0] > 0:
                h.create_dataset(
                    f.path,
                    data=v,
                    chunks=(1, *v.shape[1:]),
                    compression="gzip",
                    compression_opts=4,
                    shuffle=True,
                    fletcher32=True,
                )
            else:
                h.create_dataset(f.path, data=v)
            h[f.path].attrs["unit"] = _fixed_text(f.unit)
            h[f.path].attrs["doc"] = _fixed_text(f.doc)
        if cells is not None:
            h[S.OBJECT_NAME.path].attrs[S.OBJECTS_CELLS_ATTR] = _fixed_text(cells)
    return path


def _fixed_text(text: str) -> np.bytes_:
    """A UTF-8 string stored in place (fixed length), not in HDF5's global heap."""
    return np.bytes_(text.encode("utf-8"))


def file_sha256(path: str | os.PathLike[str]) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
