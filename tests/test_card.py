"""``vt card``: the Hugging Face header and the Datasheets body hold the file's own figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.conftest import make_dataset
from tests.convert_support import run_vt
from vtdata.card import TEMPLATES, build_card
from vtdata.errors import VtDataError
from vtdata.store import file_sha256, write_dataset

SECTIONS = (
    "## Motivation",
    "## Composition",
    "## Collection process",
    "## Preprocessing, cleaning, labeling",
    "## Uses",
    "## Distribution",
    "## Maintenance",
)


def _header(text: str) -> dict:
    assert text.startswith("---\n")
    head, _, _ = text[4:].partition("\n---\n")
    return yaml.safe_load(head)


def test_card_header_and_body_hold_the_files_figures(tmp_path: Path) -> None:
    ds = make_dataset(n_per_config=8, seed=2)
    ds.tactile[:3] = np.nan  # partially recorded
    ds.provenance = {
        "converter": "test",
        "inputs_sha256": {f"f{i}.png": "ab" * 32 for i in range(25)},
    }
    path = write_dataset(ds, tmp_path / "tiny.h5")
    text = build_card(path)
    head = _header(text)
    assert head["license"] == TEMPLATES["sim"].license
    assert head["task_categories"] == ["robotics"]
    assert head["size_categories"] == ["n<1K"]  # 32 samples
    info = head["dataset_info"]
    assert info["splits"] == [
        {"name": "train", "num_bytes": path.stat().st_size, "num_examples": 32}
    ]
    names = [f["name"] for f in info["features"]]
    assert names[:3] == ["image", "object", "config"] and "tactile" in names
    # body: sections in the Datasheets order
    positions = [text.index(s) for s in SECTIONS]
    assert positions == sorted(positions)
    # figures computed here from the arrays
    n_grasp = int((ds.action == 0).sum())
    grasp_rate = float((ds.outcome[ds.action == 0] == 1).mean())
    translate = float((ds.outcome[ds.action == 1] == 1).mean())
    assert f"32 samples ({n_grasp} grasps, {32 - n_grasp} pushes) of 2 objects in 4" in text
    assert f"grasp {100 * grasp_rate:.2f} %" in text
    assert f"push_translate {100 * translate:.2f} %" in text
    assert f"sha256 `{file_sha256(path)}`" in text
    assert "tactile partial" in text and "ft present" in text
    for c in ds.config_names:
        assert f"| {c} |" in text
    assert "`/samples/ft` | float32 | (N, 6) | N, N·m |" in text
    # 25 inputs: 20 listed, the rest counted
    assert text.count("`ab" * 1) == 20 and "5 more" in text


def test_tags_follow_what_the_file_holds(tmp_path: Path) -> None:
    ds = make_dataset(n_per_config=8)
    assert _header(build_card(write_dataset(ds, tmp_path / "all.h5")))["tags"] == [
        "visuo-tactile",
        "affordance",
        "grasping",
        "pushing",
        "force-torque",
        "tactile",
    ]
    grasps = ds.subset(np.flatnonzero(ds.action == 0))
    grasps.tactile[:] = np.nan  # suction data: F/T only
    head = _header(build_card(write_dataset(grasps, tmp_path / "grasps.h5")))
    assert head["tags"] == ["visuo-tactile", "affordance", "grasping", "force-torque"]


def test_templates_by_source_and_unknown_template(tmp_path: Path) -> None:
    ds = make_dataset(n_per_config=2)
    ds.source = "ycbusr"
    path = write_dataset(ds, tmp_path / "y.h5")
    text = build_card(path)
    assert "Veres" in text and "## Citation" in text
    assert _header(text)["pretty_name"] == TEMPLATES["ycbusr"].pretty_name
    assert "Edit this paragraph" in build_card(path, template="mcap")
    with pytest.raises(VtDataError, match="unknown card template 'nope'"):
        build_card(path, template="nope")


def test_vt_card_writes_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    path = write_dataset(make_dataset(n_per_config=2), tmp_path / "t.h5")
    out = tmp_path / "cards" / "t.md"
    code, stdout, err = run_vt(capsys, monkeypatch, "card", str(path), "-o", str(out))
    assert code == 0, err
    assert out.read_text() == build_card(path) and "wrote" in stdout
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not hdf5")
    code, _, err = run_vt(capsys, monkeypatch, "card", str(bad), "-o", str(tmp_path / "b.md"))
    assert code == 2 and len(err.strip().splitlines()) == 1 and "not an HDF5 file" in err
    assert not (tmp_path / "b.md").exists()


@pytest.mark.parametrize(
    ("provenance", "fragment"),
    [
        (
            {"converter": "vt convert ycbusr", "args": {"image_fit": "crop"}},
            "Images (`--image-fit crop`): the largest centred square of each raw image",
        ),
        (
            {"converter": "vt convert mcap", "args": {"topics": {"crop": None, "fit": "stretch"}}},
            "Images (`--image-fit stretch`): each whole raw image is resized",
        ),
        # converted before the rule was shared: ycbusr resized the whole image
        ({"converter": "vt convert ycbusr", "args": {}}, "(`--image-fit stretch`)"),
        (
            {"converter": "vt convert mcap", "args": {"topics": {"crop": [80, 0, 480]}}},
            "the 480x480 px square at x0=80, y0=0 of each camera frame",
        ),
        ({"generator": "vtdata.sim.simulate"}, "rendered by the simulator at 88x88 px"),
    ],
)
def test_preprocessing_states_the_image_rule_the_file_records(
    tmp_path: Path, provenance: dict[str, object], fragment: str
) -> None:
    ds = make_dataset(n_per_config=2)
    ds.provenance = provenance
    text = build_card(write_dataset(ds, tmp_path / "d.h5"))
    preprocessing = text.split("## Preprocessing, cleaning, labeling", 1)[1].split("\n## ")[0]
    assert fragment in preprocessing
