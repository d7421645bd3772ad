"""vt's MCAP record reader (vtdata/convert/ros2_reader.py) against the ``mcap`` library's own
stream reader on the same files: every message, in the same order, with the same bytes, whichever
way vt reads (worker threads, chunk CRCs checked or left to the data-section CRC, frames read
again from a kept chunk or from the file); and a damaged chunk CRC in a log that has no
data-section CRC (as ``ros2 bag record`` writes) is refused in one line."""

from __future__ import annotations

import struct
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from tests.conftest import run_vt
from tests.convert_support import assert_bad_input
from vtdata.convert.ros2 import write_mcap_logs
from vtdata.convert.ros2_reader import Batch, ChunkRereader, McapFile
from vtdata.sim import simulate
from vtdata.store import load_dataset

SEED = 7
Read = list[tuple[int, int, bytes]]  # channel id, log time, payload


def _library(path: Path) -> Read:
    """The messages as the mcap library's stream reader yields them (file order, every chunk
    CRC checked by it)."""
    with open(path, "rb") as f:
        return [
            (r.channel_id, r.log_time, bytes(r.data))
            for r in StreamReader(f, validate_crcs=True).records
            if isinstance(r, Message)
        ]


def _vt(path: Path, jobs: int, check_every_chunk: bool) -> tuple[Read, list[Batch]]:
    batches: list[Batch] = []
    with open(path, "rb") as f, ThreadPoolExecutor(max(1, jobs - 1)) as pool:
        mf = McapFile(path, f, check_every_chunk=check_every_chunk)
        for b in mf.file_order(pool if jobs > 1 else None):
            assert isinstance(b, Batch), b
            batches.append(b)
        assert mf.data_crc in ("ok", "absent")
    read = [
        (cid, t, bytes(d))
        for b in batches
        for cid, t, d in zip(b.channel_ids, b.log_times, b.data, strict=True)
    ]
    return read, batches


def _random_log(path: Path) -> None:
    """Many small zstd chunks written by the mcap library: three channels, payloads from empty
    to 200 kB of noise, log times not in order across channels."""
    rng = np.random.default_rng(SEED)
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=64 << 10, compression=CompressionType.ZSTD)
        w.start(profile="", library="test")
        sid = w.register_schema("raw", "", b"")
        channels = [w.register_channel(f"/c{k}", "", sid) for k in range(3)]
        for i in range(600):
            n = int(rng.choice([0, 1, 31, 4000, 200_000], p=[0.1, 0.2, 0.3, 0.3, 0.1]))
            data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
            t = 1_000_000 * (i + 1) + int(rng.integers(-500_000, 500_000))
            w.add_message(int(rng.choice(channels)), log_time=t, data=data, publish_time=t)
        w.finish()


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("reader-logs")
    sim = simulate("sim-vtgp", seed=SEED, scale=0.05).subset(np.arange(6))
    (with_data_crc,) = write_mcap_logs(sim, d / "a", seed=SEED, camera_noise=2.0)
    (chunk_crcs,) = write_mcap_logs(sim, d / "b", seed=SEED, camera_noise=2.0, data_crc=False)
    _random_log(d / "random.mcap")
    return {
        "vt, data CRC": with_data_crc,
        "vt, chunk CRCs only": chunk_crcs,
        "mcap's": d / "random.mcap",
    }


@pytest.mark.parametrize("name", ["vt, data CRC", "vt, chunk CRCs only", "mcap's"])
@pytest.mark.parametrize("jobs", [1, 2])
@pytest.mark.parametrize("check_every_chunk", [False, True])
def test_messages_order_and_bytes_match_the_mcap_library(
    logs: dict[str, Path], name: str, jobs: int, check_every_chunk: bool
) -> None:
    path = logs[name]
    expected = _library(path)
    got, batches = _vt(path, jobs, check_every_chunk)
    assert len(expected) > 100 and len(batches) >= 3
    assert [m[:2] for m in got] == [m[:2] for m in expected]  # channels and times, in order
    assert got == expected  # and every payload byte
    # a payload read again by its chunk's offset: from the kept chunk, then from the file
    for kept_bytes in (1 << 30, 0):
        rereader = ChunkRereader(kept_bytes=kept_bytes)
        j = 0
        for b in batches:
            rereader.keep(path, b.offset, b.records)
            for d, start in zip(b.data, b.starts, strict=True):
                assert bytes(rereader.payload(path, b.offset, start, len(d))) == expected[j][2]
                j += 1
        assert rereader.n_read_again == 0
        rereader.close()
    rereader = ChunkRereader(kept_bytes=0)  # keeps only the last two chunks it read
    for b in batches[::-1]:
        if b.data:
            d, start = b.data[0], b.starts[0]
            assert bytes(rereader.payload(path, b.offset, start, len(d))) == bytes(d)
    assert rereader.n_read_again == sum(1 for b in batches if b.data)
    rereader.close()


def test_file_without_data_crc_has_every_chunk_crc_checked(
    logs: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    src = logs["vt, chunk CRCs only"]
    clean = tmp_path / "clean.h5"
    code, _, err = run_vt(capsys, monkeypatch, "convert", "mcap", str(src), "-o", str(clean))
    assert code == 0, err
    with open(src, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunks = sorted(c.chunk_start_offset for c in summary.chunk_indexes)
    offset = chunks[len(chunks) // 2]
    data = bytearray(src.read_bytes())
    crc_at = offset + 9 + 8 + 8 + 8  # opcode, length, start and end times, uncompressed size
    (stored,) = struct.unpack_from("<I", data, crc_at)
    struct.pack_into("<I", data, crc_at, stored ^ 1)  # the records decompress as before
    log = tmp_path / src.name
    log.write_bytes(bytes(data))
    for jobs in ("1", "2"):
        out = tmp_path / f"out{jobs}.h5"
        code, _, err = run_vt(
            capsys, monkeypatch, "convert", "mcap", str(log), "-o", str(out), "--jobs", jobs
        )
        assert_bad_input(code, err, out, str(log), f"chunk at offset {offset}:", "CRC mismatch")
        code, _, err = run_vt(
            capsys,
            monkeypatch,
            "convert",
            "mcap",
            str(log),
            "-o",
            str(out),
            "--jobs",
            jobs,
            "--skip-bad",
        )
        assert code == 0, err
        assert 0 < load_dataset(out).n_samples < load_dataset(clean).n_samples
