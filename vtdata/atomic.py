"""Atomic file output: write beside the target, rename into place only when complete.

A crash or an exception mid-write never leaves a file at the target path that looks finished,
and never clobbers an existing one. Temporary files get the usual permissions (the umask
applies), not ``tempfile.mkstemp``'s 0600: outputs are meant to be shared.

HDF5 files are built in memory and their bytes written by Python (:func:`atomic_h5`): when one
of HDF5's own writes fails part-way (a full disk, a file-size limit), the library crashes the
process while closing the file (h5py issue 914, in HDF5 itself), whereas Python's write raises.
"""

from __future__ import annotations

import contextlib
import itertools
import os
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vtdata.errors import VtError

if TYPE_CHECKING:
    import h5py

# The in-memory file grows in steps of this many bytes (HDF5's core driver increment).
_H5_BLOCK = 4 << 20
_h5_names = itertools.count()


def temp_beside(path: Path) -> Path:
    """A new empty file beside ``path`` (same folder, so the final rename is atomic)."""
    for i in range(1000):
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{i}.tmp")
        try:
            with tmp.open("xb"):
                return tmp
        except FileExistsError:
            continue
    raise VtError(f"{path.parent}: cannot create a temporary file there")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on normal exit rename it to ``path``, on an
    exception delete it. For writers that want a file name (h5py, np.save, cv2)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_beside(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically. A failed write (a full disk, no permission) is
    a :class:`VtError` naming the path, and leaves no file behind."""
    try:
        with atomic_path(path) as tmp:
            tmp.write_bytes(data)
    except OSError as e:
        raise VtError(f"{path}: cannot write the file ({e.strerror or e})") from None
    return Path(path)


@contextlib.contextmanager
def atomic_h5(path: str | os.PathLike[str], **kwargs: Any) -> Iterator[h5py.File]:
    """Yield a new HDF5 file held in memory (``kwargs`` go to :class:`h5py.File`, ``libver``
    say); on normal exit its bytes are written to ``path`` atomically, on an exception nothing
    is written. The file's bytes are those HDF5 would have written to disk."""
    import h5py  # here, not at the top: the JSON writers above are imported by light commands

    name = f"vt-in-memory-{os.getpid()}-{next(_h5_names)}.h5"
    with h5py.File(
        name, "w", driver="core", backing_store=False, block_size=_H5_BLOCK, **kwargs
    ) as h:
        yield h
        h.flush()
        image = h.id.get_file_image()
    write_bytes_atomic(path, image)


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return write_bytes_atomic(path, text.encode("utf-8"))
