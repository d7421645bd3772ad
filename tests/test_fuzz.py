"""Damaged files, the way disks and interrupted copies damage them: every case either gives
exactly the clean file's result or exits 2 with one line (no traceback, no output file).

Both formats get bit flips, zeroed blocks and truncations with a fixed seed, half of them
aimed at the structure (the first and last kilobytes, where MCAP keeps its header and summary
and HDF5 its superblock, object headers and B-trees) and half anywhere in the file. The counts
of each outcome are printed (``pytest -s tests/test_fuzz.py``).
"""

from __future__ import annotations

import shutil
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import make_dataset, run_vt
from vtdata.convert.ros2 import write_mcap_logs
from vtdata.sim import simulate
from vtdata.store import Dataset, load_dataset, write_dataset

SEED = 17
N_CASES = 36  # per format
STRUCTURE_BYTES = 4096


def mutations(size: int, rng: np.random.Generator, n: int) -> list[tuple[str, int, int]]:
    """(kind, offset, length) for ``n`` damages of a ``size``-byte file: bit flips, zeroed
    blocks and truncations in turn; even cases within the first or last STRUCTURE_BYTES."""
    out = []
    for i in range(n):
        kind = ("flip", "zero", "truncate")[i % 3]
        if i % 2 == 0:
            edge = min(STRUCTURE_BYTES, size // 2)
            offset = int(rng.integers(0, edge))
            if rng.random() < 0.5:
                offset = size - 1 - offset
        else:
            offset = int(rng.integers(0, size))
        length = int(rng.integers(0, 8)) if kind == "flip" else int(rng.integers(1, 513))
        out.append((kind, max(1, offset) if kind == "truncate" else offset, length))
    return out


def damaged(data: bytes, kind: str, offset: int, length: int) -> bytes:
    if kind == "truncate":
        return data[:offset]
    b = bytearray(data)
    if kind == "flip":
        b[offset] ^= 1 << length  # length: the bit
    else:
        end = min(len(b), offset + length)
        b[offset:end] = bytes(end - offset)
    return bytes(b)


def same_dataset(a: Dataset, b: Dataset) -> bool:
    fields = ("image", "config", "action", "point", "angle", "outcome", "ft", "tactile", "pose")
    return (
        all(np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True) for f in fields)
        and np.array_equal(a.config_object, b.config_object)
        and np.array_equal(a.config_com, b.config_com, equal_nan=True)
        and a.object_names == b.object_names
        and a.config_names == b.config_names
        and a.object_cells == b.object_cells
        and (
            (a.mask is None and b.mask is None)
            or (a.mask is not None and b.mask is not None and np.array_equal(a.mask, b.mask))
        )
        and a.name == b.name
        and a.source == b.source
    )


def outcome(code: int, err: str, output: Path | None) -> str:
    if code == 2:
        lines = err.strip().splitlines()
        one_line = len(lines) == 1 and lines[0].startswith("vt: error: ")
        leftover = output is not None and (
            output.exists() or any(output.parent.glob(f".{output.name}.*"))
        )
        if one_line and "Traceback" not in err and not leftover:
            return "clean error"
    return "other"


def report(info: str, path: Path) -> list[str]:
    """``vt info``'s words without the file's name and sha256 (which damage changes). Words, not
    lines: the console wraps the first line where the path's length puts it."""
    lines = [ln for ln in info.replace(str(path), "").splitlines() if not ln.startswith("sha256 ")]
    return " ".join(lines).split()


@pytest.fixture(scope="module", params=["zstd", "none"])
def small_log(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """sim-vtgp as one ROS 2 log: 12 trials in zstd chunks (about 2 MB), or 4 trials in
    uncompressed chunks (about 11 MB; damage there decompresses without complaint)."""
    sim = simulate("sim-vtgp", seed=SEED, scale=0.05)
    n = 6 if request.param == "zstd" else 2
    pick = np.concatenate(
        [np.flatnonzero(sim.action == 0)[:n], np.flatnonzero(sim.action == 1)[:n]]
    )
    d = tmp_path_factory.mktemp(f"log-{request.param}")
    (path,) = write_mcap_logs(sim.subset(np.sort(pick)), d, seed=SEED, compression=request.param)
    return path


def test_damaged_mcap_logs(
    small_log: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    clean_out = tmp_path / "clean.h5"
    code, _, err = run_vt(
        capsys, monkeypatch, "convert", "mcap", str(small_log), "-o", str(clean_out)
    )
    assert code == 0, err
    clean = load_dataset(clean_out)
    data = small_log.read_bytes()
    rng = np.random.default_rng(SEED)
    counts: Counter[str] = Counter()
    skipped: Counter[str] = Counter()
    for i, (kind, offset, length) in enumerate(mutations(len(data), rng, N_CASES)):
        case = tmp_path / f"case{i}"
        case.mkdir()
        log = case / small_log.name
        log.write_bytes(damaged(data, kind, offset, length))
        out = case / "out.h5"
        code, _, err = run_vt(capsys, monkeypatch, "convert", "mcap", str(log), "-o", str(out))
        if code == 0:
            same = same_dataset(load_dataset(out), clean)
            counts["identical" if same else "other"] += 1
            assert same, (kind, offset, length)
        else:
            result = outcome(code, err, out)
            counts[result] += 1
            assert result == "clean error", (kind, offset, length, code, err)
            assert str(log) in err, err
        # --skip-bad: whatever comes out is a subset of the clean samples, each exactly so
        out = case / "skip.h5"
        code, _, err = run_vt(
            capsys, monkeypatch, "convert", "mcap", str(log), "-o", str(out), "--skip-bad"
        )
        if code == 0:
            kept = load_dataset(out)
            rows = {
                (tuple(clean.point[j]), float(clean.angle[j])): j for j in range(clean.n_samples)
            }
            for j in range(kept.n_samples):
                k = rows.get((tuple(kept.point[j]), float(kept.angle[j])))
                assert k is not None, (kind, offset, length)
                assert np.array_equal(kept.image[j], clean.image[k])
                assert np.array_equal(kept.ft[j], clean.ft[k])
                assert np.array_equal(kept.tactile[j], clean.tactile[k])
                assert kept.config_names[kept.config[j]] == clean.config_names[clean.config[k]]
            n_skipped = int(kept.provenance["n_skipped"])
            skipped["converted"] += 1
            skipped["samples lost"] += clean.n_samples - kept.n_samples
            assert n_skipped > 0 or kept.n_samples == clean.n_samples
        else:
            skipped[outcome(code, err, out)] += 1
            assert outcome(code, err, out) == "clean error", (kind, offset, length, code, err)
        shutil.rmtree(case)  # an uncompressed case is over 11 MB: keep one on disk at a time
    print(
        f"\nmcap fuzz, {small_log.parent.name}, {len(data) / 1e6:.1f} MB ({N_CASES} cases, seed"
        f" {SEED}): {dict(counts)}; --skip-bad: {dict(skipped)}"
    )
    assert counts["other"] == 0 and skipped["other"] == 0
    assert counts["clean error"] > 0  # the damage was real
    assert skipped["converted"] > 0 and skipped["samples lost"] > 0  # --skip-bad skipped trials


def test_damaged_dataset_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    good = write_dataset(make_dataset(n_per_config=6, with_mask=True), tmp_path / "good.h5")
    clean = load_dataset(good)
    code, clean_info, err = run_vt(capsys, monkeypatch, "info", str(good))
    assert code == 0, err
    data = good.read_bytes()
    rng = np.random.default_rng(SEED)
    counts: Counter[str] = Counter()
    for i, (kind, offset, length) in enumerate(mutations(len(data), rng, N_CASES)):
        path = tmp_path / f"case{i}.h5"
        path.write_bytes(damaged(data, kind, offset, length))
        code, info, err = run_vt(capsys, monkeypatch, "info", str(path))
        if code == 0:
            same = same_dataset(load_dataset(path), clean) and report(info, path) == report(
                clean_info, good
            )
            counts["identical" if same else "other"] += 1
            assert same, (kind, offset, length, info)
        else:
            result = outcome(code, err, None)
            counts[result] += 1
            assert result == "clean error", (kind, offset, length, code, err)
            assert str(path) in err, err
        path.unlink()
    print(f"\ndataset fuzz ({N_CASES} cases, seed {SEED}): {dict(counts)}")
    assert counts["other"] == 0
    assert counts["clean error"] > 0 and counts["identical"] > 0
