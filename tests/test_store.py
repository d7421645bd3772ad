"""The dataset file: round trip, derived labels and masks, validation errors, atomic writes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from tests.conftest import make_dataset
from vtdata import schema as S
from vtdata.errors import VtDataError
from vtdata.store import (
    affordance_labels,
    exploration_masks,
    load_dataset,
    open_dataset,
    write_dataset,
)


def test_round_trip_every_field_bit_exact(tmp_path: Path) -> None:
    ds = make_dataset(with_mask=True)
    ds.tactile[3] = np.nan  # NaN must survive as NaN
    out = write_dataset(ds, tmp_path / "d.h5")
    back = load_dataset(out)
    for name in (
        "config_object",
        "config_com",
        "image",
        "config",
        "action",
        "point",
        "angle",
        "outcome",
        "ft",
        "tactile",
        "pose",
        "mask",
    ):
        a, b = getattr(ds, name), getattr(back, name)
        assert a.dtype == b.dtype, name
        assert a.shape == b.shape, name
        assert a.tobytes() == b.tobytes(), name  # bit-exact, NaN payloads included
    assert back.object_names == ds.object_names
    assert back.config_names == ds.config_names
    assert back.object_cells == ds.object_cells
    assert back.provenance == ds.provenance
    assert back.name == "tiny" and back.source == "sim"
    with h5py.File(out) as h:
        assert h.attrs["vt_format"] == 1
        assert h["/samples/image"].chunks == (1, 88, 88, 3)
        assert h["/samples/image"].compression == "gzip"
        assert h["/samples/image"].fletcher32 and h["/samples/mask"].fletcher32
        assert h["/samples/ft"].attrs["unit"].decode() == "N, N·m"


def test_affordance_labels_by_hand() -> None:
    action = np.array([0, 0, 1, 1, 1, 1], dtype=np.int8)
    outcome = np.array([0, 1, 0, 1, 2, 3], dtype=np.int8)
    #                  grasp  translate  cw  ccw
    expected = np.array(
        [
            [0, -1, -1, -1],  # failed grasp
            [1, -1, -1, -1],  # stable grasp
            [-1, 0, 0, 0],  # mixed push: fails every push affordance
            [-1, 1, 0, 0],  # translate
            [-1, 0, 1, 0],  # cw
            [-1, 0, 0, 1],  # ccw
        ],
        dtype=np.int8,
    )
    np.testing.assert_array_equal(affordance_labels(action, outcome), expected)
    assert S.AFFORDANCES == ("grasp", "push_translate", "push_cw", "push_ccw")


def test_disk_mask_by_hand() -> None:
    m = exploration_masks(np.array([[10.0, 20.0]]), (88, 88))[0]
    # A radius-5 disk on integer centres holds the lattice points with dx^2 + dy^2 <= 25: 81.
    assert m.sum() == 81
    assert m[20, 10] == 1 and m[20, 15] == 1 and m[25, 10] == 1  # x = column, y = row
    assert m[20, 16] == 0 and m[24, 14] == 0  # 16 + 16 = 32 > 25
    assert m[23, 14] == 1  # 9 + 16 = 25
    # Off-lattice centre: every pixel within 5 px of (40.5, 40.5) and nothing else.
    m = exploration_masks(np.array([[40.5, 40.5]]), (88, 88))[0]
    rr, cc = np.nonzero(m)
    assert ((cc - 40.5) ** 2 + (rr - 40.5) ** 2 <= 25).all()
    # By hand, one quadrant: offsets dx, dy in {0.5, ..., 4.5} with dx^2 + dy^2 <= 25 give
    # 5 (dx=0.5) + 5 (1.5) + 4 (2.5) + 4 (3.5) + 2 (4.5) = 20 pixels; four quadrants: 80.
    assert m.sum() == 80


def test_own_mask_wins_over_disk() -> None:
    own = np.zeros((1, 88, 88), dtype=np.uint8)
    own[0, 0:3, 0:4] = 7
    m = exploration_masks(np.array([[50.0, 50.0]]), (88, 88), masks=own)
    assert m.sum() == 12 and m.max() == 1 and m[0, 50, 50] == 0


def test_open_dataset_reports_sizes(tmp_path: Path) -> None:
    info = open_dataset(write_dataset(make_dataset(), tmp_path / "d.h5"))
    assert (info.n_samples, info.n_configs, info.n_objects) == (32, 4, 2)
    assert info.image_size == (88, 88) and not info.has_mask


def test_writer_rejects_bad_field_before_writing(tmp_path: Path) -> None:
    ds = make_dataset()
    ds.ft = ds.ft[:, :5]
    with pytest.raises(VtDataError, match=r"/samples/ft has shape \(32, 5\), expected \(N, 6\)"):
        write_dataset(ds, tmp_path / "d.h5")
    assert list(tmp_path.iterdir()) == []


def test_writer_killed_midway_leaves_no_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = h5py.Group.create_dataset
    calls = {"n": 0}

    def dying(self, name, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 6:
            raise RuntimeError("killed")
        return real(self, name, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", dying)
    with pytest.raises(RuntimeError, match="killed"):
        write_dataset(make_dataset(), tmp_path / "d.h5")
    assert list(tmp_path.iterdir()) == []  # neither the output nor the temporary file


def test_writer_killed_does_not_clobber_existing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = write_dataset(make_dataset(seed=1), tmp_path / "d.h5")
    before = out.read_bytes()

    def dying(*args, **kwargs):
        raise RuntimeError("killed")

    monkeypatch.setattr(h5py.Group, "create_dataset", dying)
    with pytest.raises(RuntimeError):
        write_dataset(make_dataset(seed=2), out)
    assert out.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["d.h5"]


# --- vt info on bad files: exit 2 and one line --------------------------------------------------


def _bad_files(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    good = write_dataset(make_dataset(), tmp_path / "good.h5")
    text = tmp_path / "text.h5"
    text.write_text("not hdf5\n")
    trunc = tmp_path / "trunc.h5"
    trunc.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    wrong_version = tmp_path / "v2.h5"
    wrong_version.write_bytes(good.read_bytes())
    with h5py.File(wrong_version, "a") as h:
        h.attrs["vt_format"] = 2
    bad_ft = tmp_path / "ft.h5"
    bad_ft.write_bytes(good.read_bytes())
    with h5py.File(bad_ft, "a") as h:
        del h["/samples/ft"]
        h.create_dataset("/samples/ft", data=np.zeros((32, 5), np.float32))
    no_image = tmp_path / "noimage.h5"
    no_image.write_bytes(good.read_bytes())
    with h5py.File(no_image, "a") as h:
        del h["/samples/image"]
    return {
        "missing": (tmp_path / "absent.h5", "no such file"),
        "text": (text, "not an HDF5 file"),
        "truncated": (trunc, "truncated"),
        "version": (wrong_version, "vt_format is 2, expected 1"),
        "ft_shape": (bad_ft, "/samples/ft has shape (32, 5), expected (N, 6)"),
        "no_image": (no_image, "/samples/image is missing"),
    }


@pytest.mark.parametrize(
    "case", ["missing", "text", "truncated", "version", "ft_shape", "no_image"]
)
def test_vt_info_bad_file_exits_2_with_one_line(tmp_path: Path, case: str) -> None:
    path, expected = _bad_files(tmp_path)[case]
    r = subprocess.run(
        [sys.executable, "-m", "vtcli.app", "info", str(path)], capture_output=True, text=True
    )
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert expected in lines[0] and str(path) in lines[0]
    assert "Traceback" not in r.stderr and r.stdout == ""


def test_vt_info_good_file(tmp_path: Path) -> None:
    path = write_dataset(make_dataset(), tmp_path / "good.h5")
    r = subprocess.run(
        [sys.executable, "-m", "vtcli.app", "info", str(path)],
        capture_output=True,
        text=True,
        env={"COLUMNS": "200", "PATH": ""},
    )
    assert r.returncode == 0, r.stderr
    assert "32 samples" in r.stdout and "valid (vt_format 1" in r.stdout
    assert "T/w2" in r.stdout and "long_L" in r.stdout


# --- checksums ------------------------------------------------------------------------------


def _flip_in(path: Path, field: str, index: int) -> None:
    """Flip one bit of the byte ``index`` of a contiguous field's stored data."""
    with h5py.File(path) as h:
        offset = h[field].id.get_offset()
    assert offset is not None
    data = bytearray(path.read_bytes())
    data[offset + index] ^= 0x04
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("field", ["/samples/ft", "/samples/tactile", "/configs/name"])
def test_a_flipped_bit_in_a_field_fails_its_checksum_on_open(tmp_path: Path, field: str) -> None:
    path = write_dataset(make_dataset(), tmp_path / "d.h5")
    _flip_in(path, field, 5)
    for read in (open_dataset, load_dataset):
        with pytest.raises(VtDataError, match=f"{field} fails its checksum") as e:
            read(path)
        assert str(path) in str(e.value) and "re-create it" in str(e.value)


def test_damaged_image_chunk_fails_on_load(tmp_path: Path) -> None:
    path = write_dataset(make_dataset(), tmp_path / "d.h5")
    with h5py.File(path) as h:
        info = h["/samples/image"].id.get_chunk_info(7)
    offset, size = info.byte_offset, info.size
    data = bytearray(path.read_bytes())
    data[offset + size // 2] ^= 0x01
    path.write_bytes(bytes(data))
    open_dataset(path)  # the images are not decoded on open
    with pytest.raises(VtDataError, match="/samples/image") as e:
        load_dataset(path)
    assert "damaged" in str(e.value)


def test_a_changed_attribute_fails_the_attributes_checksum(tmp_path: Path) -> None:
    path = write_dataset(make_dataset(), tmp_path / "d.h5")
    with h5py.File(path, "a") as h:
        h.attrs["source"] = np.bytes_(b"mcap")  # still a valid source: only the digest knows
    with pytest.raises(VtDataError, match="root attributes fails its checksum"):
        open_dataset(path)


def test_a_file_without_checksums_is_refused_with_the_fix(tmp_path: Path) -> None:
    path = write_dataset(make_dataset(), tmp_path / "d.h5")
    with h5py.File(path, "a") as h:
        del h.attrs[S.ATTR_CHECKSUMS]
    with pytest.raises(VtDataError, match="checksums is missing") as e:
        load_dataset(path)
    assert "vt convert or vt simulate" in str(e.value)


def test_checksums_are_sha256_of_the_values(tmp_path: Path) -> None:
    import hashlib
    import json

    ds = make_dataset()
    path = write_dataset(ds, tmp_path / "d.h5")
    with h5py.File(path) as h:
        sums = json.loads(h.attrs[S.ATTR_CHECKSUMS])
    ft = np.ascontiguousarray(ds.ft, dtype="<f4")
    want = hashlib.sha256(f"<f4{ft.shape}:".encode() + ft.tobytes()).hexdigest()
    assert sums["/samples/ft"] == want
    names = json.dumps(ds.config_names).encode()
    assert sums["/configs/name"] == hashlib.sha256(b"str:" + names).hexdigest()
