"""``vt convert ycbusr``: a hand-written release folder with values worked out by hand, the
round trip through the simulator's raw layout, column maps, and every bad input of issue 4."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.conftest import make_dataset
from tests.convert_support import assert_bad_input, run_vt
from vtdata.convert.ycbusr import YcbusrLayout, convert_ycbusr, write_raw_ycbusr
from vtdata.errors import VtDataError
from vtdata.sim import simulate
from vtdata.splits import make_splits
from vtdata.store import file_sha256, load_dataset

HEADER = ["image", "object", "config", "u", "v", "success", "fx", "fy", "fz", "tx", "ty", "tz"]


def write_release(root: Path, rows: list[list[str]], header: list[str] = HEADER) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    with open(root / "samples.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return root


def block_image(root: Path, name: str, colour: tuple[int, int, int], size: int = 176) -> None:
    """A size x size PNG of one colour, except its top-left 2x2 block which is white."""
    img = np.empty((size, size, 3), np.uint8)
    img[:] = colour
    img[:2, :2] = 255
    (root / name).parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(root / name), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))


def good_rows(root: Path) -> list[list[str]]:
    block_image(root, "img/a.png", (10, 20, 30))
    block_image(root, "img/b.png", (200, 100, 50))
    return [
        ["img/a.png", "T", "T/w1", "87.5", "0", "1", "0.5", "-1", "2.25", "0.01", "0", "-0.02"],
        ["img/b.png", "L", "L/w0", "0", "175.5", "false", "1", "2", "3", "0.1", "0.2", "0.3"],
        ["img/a.png", "T", "T/w1", "-0.5", "10", "0", "-4", "0", "0", "0", "0", "0"],
    ]


def test_hand_written_release_converts_to_the_values_worked_out_by_hand(tmp_path: Path) -> None:
    raw = write_release(tmp_path / "raw", good_rows(tmp_path / "raw"))
    report = convert_ycbusr(raw, tmp_path / "out.h5")
    ds = load_dataset(tmp_path / "out.h5")
    assert report.n_samples == 3 and report.n_skipped == 0
    assert ds.source == "ycbusr" and ds.name == "raw"
    assert ds.object_names == ["T", "L"] and ds.config_names == ["T/w1", "L/w0"]
    assert ds.config.tolist() == [0, 1, 0] and ds.config_object.tolist() == [0, 1]
    assert ds.action.tolist() == [0, 0, 0] and ds.outcome.tolist() == [1, 0, 0]
    # 176 -> 88 px is a factor of 2: x' = (x + 0.5) / 2 - 0.5
    np.testing.assert_allclose(ds.point, [[43.5, -0.25], [-0.25, 87.5], [-0.5, 4.75]])
    np.testing.assert_array_equal(ds.angle, 0.0)  # no angle column: suction grasps
    np.testing.assert_allclose(ds.ft[0], [0.5, -1, 2.25, 0.01, 0, -0.02], rtol=1e-6)
    np.testing.assert_allclose(ds.ft[1], [1, 2, 3, 0.1, 0.2, 0.3], rtol=1e-6)
    # the white 2x2 block becomes the first pixel; the rest keeps its colour
    np.testing.assert_array_equal(ds.image[0, 0, 0], (255, 255, 255))
    np.testing.assert_array_equal(ds.image[0, 1:, 1:], np.broadcast_to((10, 20, 30), (87, 87, 3)))
    np.testing.assert_array_equal(ds.image[1, 5, 5], (200, 100, 50))
    assert np.isnan(ds.tactile).all() and np.isnan(ds.pose).all()
    prov = ds.provenance
    assert prov["converter"] == "vt convert ycbusr" and prov["angle_column"] is False
    assert prov["inputs_sha256"] == {
        "samples.csv": file_sha256(raw / "samples.csv"),
        "img/a.png": file_sha256(raw / "img/a.png"),
        "img/b.png": file_sha256(raw / "img/b.png"),
    }
    assert report.sha256 == file_sha256(tmp_path / "out.h5")


def banded_image(root: Path, name: str) -> tuple[tuple[int, int, int], ...]:
    """A 320x240 PNG: columns 0-39 in one colour, the centred 240x240 square in another,
    columns 280-319 in a third. Returns the three colours (RGB)."""
    left, inner, right = (200, 30, 30), (20, 90, 160), (40, 220, 60)
    img = np.empty((240, 320, 3), np.uint8)
    img[:, :40], img[:, 40:280], img[:, 280:] = left, inner, right
    assert cv2.imwrite(str(root / name), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    return left, inner, right


def test_non_square_image_default_is_the_centred_square(tmp_path: Path) -> None:
    root = tmp_path / "raw"
    root.mkdir()
    _, inner, _ = banded_image(root, "wide.png")
    header = [*HEADER, "angle"]
    row = ["wide.png", "I", "I/w0", "100", "30", "1", *["0"] * 6, str(np.pi / 4)]
    write_release(root, [row], header)
    convert_ycbusr(root, tmp_path / "out.h5")
    ds = load_dataset(tmp_path / "out.h5")
    # square x0 = 40, side 240, then 240 -> 88: x' = (x - 40 + 0.5) * 88 / 240 - 0.5
    want = [(100 - 40 + 0.5) * 88 / 240 - 0.5, (30 + 0.5) * 88 / 240 - 0.5]
    np.testing.assert_allclose(ds.point[0], want, atol=1e-5)  # (21.683, 10.683)
    assert ds.angle[0] == pytest.approx(np.pi / 4)  # one scale for both axes
    np.testing.assert_array_equal(ds.image[0], np.broadcast_to(inner, (88, 88, 3)))
    assert ds.provenance["args"]["image_fit"] == "crop"


def test_non_square_image_stretched_scales_points_and_angles_per_axis(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    root = tmp_path / "raw"
    root.mkdir()
    left, inner, right = banded_image(root, "wide.png")
    header = [*HEADER, "angle"]
    rows = [
        ["wide.png", "I", "I/w0", "100", "30", "1", *["0"] * 6, str(np.pi / 4)],
        ["wide.png", "I", "I/w0", "20", "30", "0", *["0"] * 6, "0"],  # in the left band
    ]
    write_release(root, rows, header)
    out = tmp_path / "out.h5"
    args = ("convert", "ycbusr", str(root), "-o", str(out))
    # the default crop has no pixel for the second row's point: a bad row, naming the way out
    code, _, err = run_vt(capsys, monkeypatch, *args)
    assert_bad_input(code, err, out, "line 3", "outside the centred square", "--image-fit stretch")
    code, _, err = run_vt(capsys, monkeypatch, *args, "--image-fit", "stretch")
    assert code == 0, err
    ds = load_dataset(out)
    # x scales by 88 / 320, y by 88 / 240
    want = [
        [100.5 * 88 / 320 - 0.5, 30.5 * 88 / 240 - 0.5],
        [20.5 * 88 / 320 - 0.5, 30.5 * 88 / 240 - 0.5],
    ]
    np.testing.assert_allclose(ds.point, want, atol=1e-5)  # (27.1375, 10.683), (5.1375, ...)
    assert ds.angle[0] == pytest.approx(np.arctan2(88 / 240, 88 / 320), abs=1e-6)
    # each 40-px band becomes exactly 40 * 88 / 320 = 11 columns
    np.testing.assert_array_equal(ds.image[0, :, :11], np.broadcast_to(left, (88, 11, 3)))
    np.testing.assert_array_equal(ds.image[0, :, 11:77], np.broadcast_to(inner, (88, 66, 3)))
    np.testing.assert_array_equal(ds.image[0, :, 77:], np.broadcast_to(right, (88, 11, 3)))
    assert ds.provenance["args"]["image_fit"] == "stretch"
    other = tmp_path / "other.h5"
    code, _, err = run_vt(
        capsys, monkeypatch, "convert", "ycbusr", str(root), "-o", str(other), "--image-fit", "sq"
    )
    assert_bad_input(code, err, other, "image fit 'sq' is unknown: expected crop or stretch")


def test_column_map_renames_columns_and_the_table(tmp_path: Path) -> None:
    root = tmp_path / "raw"
    rows = good_rows(root)
    header = ["rgb", "object", "config", "px", "py", "grasp_ok", "fx", "fy", "fz", "tx", "ty", "tz"]
    root.mkdir(exist_ok=True)
    with open(root / "grasps.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    toml = tmp_path / "map.toml"
    toml.write_text(
        'csv = "grasps.csv"\n[columns]\nimage = "rgb"\nu = "px"\nv = "py"\nsuccess = "grasp_ok"\n'
    )
    layout = YcbusrLayout.from_toml(toml)
    convert_ycbusr(root, tmp_path / "out.h5", columns=layout)
    ds = load_dataset(tmp_path / "out.h5")
    assert ds.n_samples == 3 and ds.outcome.tolist() == [1, 0, 0]
    toml.write_text('[columns]\nimgae = "rgb"\n')
    with pytest.raises(VtDataError, match="unknown key 'imgae'"):
        YcbusrLayout.from_toml(toml)


def test_round_trip_through_the_simulators_raw_layout(tmp_path: Path) -> None:
    """sim-ycbusr -> raw layout (320 px PNGs) -> convert equals the simulator's own dataset.

    Bound on images: the raw images are area preimages, exact after the converter's area
    downscale except where the preimage had to clip to [0, 255] (hard black/white edges). On the
    simulator's images that leaves at most 0.1 % of the pixel values off, by at most 16 levels.
    """
    sim = simulate("sim-ycbusr", seed=0, scale=0.05)
    raw = write_raw_ycbusr(sim, tmp_path / "raw")
    assert (raw / "samples.csv").is_file()
    first = cv2.imread(str(raw / "images/00000.png"))
    assert first is not None and first.shape == (320, 320, 3)
    convert_ycbusr(raw, tmp_path / "back.h5")
    back = load_dataset(tmp_path / "back.h5")
    assert back.n_samples == sim.n_samples
    names = np.array(sim.config_names)[sim.config]
    assert (np.array(back.config_names)[back.config] == names).all()
    sim_objects = np.array(sim.object_names)[sim.sample_object]
    assert (np.array(back.object_names)[back.sample_object] == sim_objects).all()
    np.testing.assert_array_equal(back.action, sim.action)
    np.testing.assert_array_equal(back.outcome, sim.outcome)
    np.testing.assert_allclose(back.point, sim.point, atol=1e-4)
    np.testing.assert_allclose(back.angle, sim.angle, atol=1e-6)
    np.testing.assert_array_equal(back.ft, sim.ft)  # float32 -> repr -> float32 is exact
    assert np.isnan(back.tactile).all() and np.isnan(sim.tactile).all()
    err = np.abs(back.image.astype(int) - sim.image.astype(int))
    assert (err > 0).mean() <= 1e-3
    assert err.max() <= 16


def test_writer_refuses_pushes_and_missing_ft(tmp_path: Path) -> None:
    ds = make_dataset(2)
    with pytest.raises(VtDataError, match="grasps only"):
        write_raw_ycbusr(ds, tmp_path / "a")
    g = ds.subset(np.flatnonzero(ds.action == 0))
    g.ft[1, 2] = np.nan
    with pytest.raises(VtDataError, match="sample 1 has no F/T"):
        write_raw_ycbusr(g, tmp_path / "b")
    assert not (tmp_path / "b" / "samples.csv").exists()


# -- bad input through the CLI: exit 2, one line, no file at the output path


def test_missing_column(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    raw = tmp_path / "raw"
    rows = [r[:8] + r[9:] for r in good_rows(raw)]
    write_release(raw, rows, HEADER[:8] + HEADER[9:])  # no "fz"
    out = tmp_path / "out.h5"
    code, _, err = run_vt(capsys, monkeypatch, "convert", "ycbusr", str(raw), "-o", str(out))
    assert_bad_input(code, err, out, "samples.csv", "missing column 'fz'", "--columns")


@pytest.mark.parametrize("problem", ["missing", "unreadable"])
def test_row_whose_image_is_missing_or_unreadable(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    problem: str,
) -> None:
    raw = tmp_path / "raw"
    rows = good_rows(raw)
    if problem == "missing":
        rows[1][0] = "img/gone.png"
        fragment = "does not exist"
    else:
        (raw / "img/broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really an image")
        rows[1][0] = "img/broken.png"
        fragment = "not a readable image"
    write_release(raw, rows)
    out = tmp_path / "out.h5"
    code, _, err = run_vt(capsys, monkeypatch, "convert", "ycbusr", str(raw), "-o", str(out))
    assert_bad_input(code, err, out, "samples.csv line 3", fragment, "--skip-bad")


def test_non_numeric_ft_value(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    raw = tmp_path / "raw"
    rows = good_rows(raw)
    rows[2][8] = "3,5"  # a decimal comma
    write_release(raw, rows)
    out = tmp_path / "out.h5"
    code, _, err = run_vt(capsys, monkeypatch, "convert", "ycbusr", str(raw), "-o", str(out))
    assert_bad_input(code, err, out, "samples.csv line 4", "column fz is '3,5'", "number in N")


def test_non_finite_ft_value_is_bad_too(tmp_path: Path) -> None:
    raw = tmp_path / "raw"
    rows = good_rows(raw)
    rows[0][10] = "nan"
    write_release(raw, rows)
    with pytest.raises(VtDataError, match="line 2: column ty is 'nan'"):
        convert_ycbusr(raw, tmp_path / "out.h5")


def test_skip_bad_counts_and_reports_skips(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    raw = tmp_path / "raw"
    rows = good_rows(raw)
    rows[0][0] = "img/gone.png"
    rows[2][3] = "9999"  # outside the 176 px image
    write_release(raw, rows)
    out = tmp_path / "out.h5"
    argv = ["convert", "ycbusr", str(raw), "-o", str(out), "--skip-bad"]
    code, stdout, err = run_vt(capsys, monkeypatch, *argv)
    assert code == 0, err
    assert "1 samples" in stdout and "skipped 2 bad records" in err
    ds = load_dataset(out)
    assert ds.n_samples == 1 and ds.object_names == ["L"]
    assert ds.provenance["n_skipped"] == 2
    reasons = ds.provenance["skipped"]
    assert "line 2" in reasons[0] and "line 4" in reasons[1] and "outside the image" in reasons[1]
    assert json.loads(json.dumps(ds.provenance)) == ds.provenance


def test_per_object_numbering_scopes_each_configuration_to_its_object(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # c0 and c1 under both objects (the usual per-object numbering), w9 under L only.
    raw = tmp_path / "raw"
    block_image(raw, "img/a.png", (10, 20, 30))
    rows = [
        ["img/a.png", "T", "c0", "1.5", "3.5", "1", "1", "0", "0", "0", "0", "0"],
        ["img/a.png", "L", "c0", "5.5", "7.5", "0", "2", "0", "0", "0", "0", "0"],
        ["img/a.png", "T", "c1", "9.5", "11.5", "0", "3", "0", "0", "0", "0", "0"],
        ["img/a.png", "L", "w9", "13.5", "15.5", "1", "4", "0", "0", "0", "0", "0"],
        ["img/a.png", "L", "c1", "17.5", "19.5", "1", "5", "0", "0", "0", "0", "0"],
        ["img/a.png", "T", "c0", "21.5", "23.5", "0", "6", "0", "0", "0", "0", "0"],
    ]
    write_release(raw, rows)
    out = tmp_path / "out.h5"
    code, _, err = run_vt(capsys, monkeypatch, "convert", "ycbusr", str(raw), "-o", str(out))
    assert code == 0, err
    ds = load_dataset(out)
    assert ds.object_names == ["T", "L"]
    assert ds.config_names == ["T/c0", "L/c0", "T/c1", "w9", "L/c1"]
    assert ds.config_object.tolist() == [0, 1, 0, 1, 1]
    assert ds.config.tolist() == [0, 1, 2, 3, 4, 0]
    assert ds.outcome.tolist() == [1, 0, 0, 1, 1, 0]
    np.testing.assert_allclose(ds.ft[:, 0], [1, 2, 3, 4, 5, 6])
    # 176 -> 88 px: x' = (x + 0.5) / 2 - 0.5
    np.testing.assert_allclose(ds.point[:, 0], [0.5, 2.5, 4.5, 6.5, 8.5, 10.5])
    np.testing.assert_allclose(ds.point[:, 1], [1.5, 3.5, 5.5, 7.5, 9.5, 11.5])
    assert ds.provenance["config_names_scoped_to_object"] == ["c0", "c1"]
    # the seen split holds out configurations: T/c0 and L/c0 are two of them
    doc = make_splits(ds, n_folds=5, seed=0, dataset_sha256="0" * 64, settings=["seen"])
    held_out = sorted(c for f in doc["settings"]["seen"] for c in f["test_configs"])
    assert held_out == sorted(ds.config_names)


def test_two_configurations_that_would_share_a_stored_name_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # c0 repeats (T and L), so T's c0 is stored as T/c0, the name T's other configuration has.
    raw = tmp_path / "raw"
    block_image(raw, "img/a.png", (10, 20, 30))
    rows = [
        ["img/a.png", "T", "c0", "1", "1", "1", *["0"] * 6],
        ["img/a.png", "L", "c0", "1", "1", "1", *["0"] * 6],
        ["img/a.png", "T", "T/c0", "1", "1", "1", *["0"] * 6],
    ]
    write_release(raw, rows)
    out = tmp_path / "out.h5"
    code, _, err = run_vt(capsys, monkeypatch, "convert", "ycbusr", str(raw), "-o", str(out))
    assert_bad_input(code, err, out, "line 2", "line 4", "would both be stored as 'T/c0'")
