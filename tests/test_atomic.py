"""Atomic output: complete file or nothing, existing file untouched on failure, shareable mode;
a failed write (a full disk) is one clear error, not a crash."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from vtdata.atomic import atomic_h5, atomic_path, write_text_atomic


def test_complete_write_lands_with_umask_permissions(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        out = write_text_atomic(tmp_path / "sub" / "a.json", "{}\n")
    finally:
        os.umask(old)
    assert out.read_text() == "{}\n"
    assert out.stat().st_mode & 0o777 == 0o644
    assert sorted(p.name for p in out.parent.iterdir()) == ["a.json"]


def test_failure_leaves_existing_file_and_no_temporary(tmp_path: Path) -> None:
    out = write_text_atomic(tmp_path / "a.txt", "old")
    with pytest.raises(RuntimeError), atomic_path(out) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed")
    assert out.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_h5_file_is_built_in_memory_and_lands_whole(tmp_path: Path) -> None:
    data = np.arange(3 * 8 * 8, dtype=np.float32).reshape(3, 8, 8)
    out = tmp_path / "a.h5"
    with atomic_h5(out, libver=("v110", "v112")) as h:
        h.attrs["name"] = "x"
        h.create_dataset("g/maps", data=data, chunks=(1, 8, 8), compression="gzip", shuffle=True)
        assert not out.exists() and list(tmp_path.iterdir()) == []  # nothing on disk yet
    with h5py.File(out, "r") as h:
        assert h.attrs["name"] == "x"
        np.testing.assert_array_equal(h["g/maps"][()], data)
        assert h["g/maps"].compression == "gzip" and h["g/maps"].chunks == (1, 8, 8)
    assert [p.name for p in tmp_path.iterdir()] == ["a.h5"]


def test_h5_failure_inside_leaves_existing_file(tmp_path: Path) -> None:
    out = write_text_atomic(tmp_path / "a.h5", "old")
    with pytest.raises(RuntimeError), atomic_h5(out) as h:
        h.create_dataset("x", data=np.zeros(4))
        raise RuntimeError("killed")
    assert out.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.h5"]


# A child process whose files may not grow past LIMIT bytes (RLIMIT_FSIZE): every write past it
# fails with EFBIG, as writes on a full disk fail with ENOSPC. Written straight to disk, HDF5
# then crashes the process (signal 11) while closing the file.
_FULL_DISK = """
import json, resource, signal, sys
from pathlib import Path
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
limit = int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
from vtdata.errors import VtError
from tests.test_transitions import write_log
try:
    write_log(Path(sys.argv[2]))
    print("TRANSITIONS written")
except VtError as e:
    print("TRANSITIONS " + str(e))
sys.argv = ["vt", "simulate", "sim-vtgp", "--scale", "0.02", "-o", sys.argv[3]]
from vtcli.app import main
main()
"""


def test_a_full_disk_is_one_line_and_exit_2_not_a_crash(tmp_path: Path) -> None:
    resource = pytest.importorskip("resource")
    if not hasattr(resource, "RLIMIT_FSIZE"):
        pytest.skip("no file-size limit on this platform")
    out = tmp_path / "sim.h5"
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "COLUMNS": "200", "NO_COLOR": "1"}
    proc = subprocess.run(
        [sys.executable, "-c", _FULL_DISK, str(64 << 10), str(tmp_path), str(out)],
        capture_output=True,
        text=True,
        env=env,
        cwd=Path(__file__).resolve().parent.parent,
        timeout=300,
    )
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    # the transitions file (over 64 KiB) was refused with the writer's own words
    assert f"TRANSITIONS {tmp_path / 't.h5'}: cannot write the file (" in proc.stdout, proc.stdout
    assert proc.stderr.strip().splitlines() == [
        f"vt: error: {out}: cannot write the file (File too large)"
    ], proc.stderr
    assert list(tmp_path.iterdir()) == []  # no output, no temporary file
