"""vt predict: the map equals the model's output on a hand-built episode, the PNG is the JET
overlay the formula says, and every bad input is one line with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import torch

from tests.conftest import make_dataset
from tests.test_zoo import run_vt
from vtdata.fewshot.episodes import EpisodeDataset, EpisodeList, episode_loader
from vtdata.fewshot.touch import TouchStats
from vtdata.segment import object_mask
from vtdata.splits import make_splits, splits_from_dict
from vtdata.store import write_dataset
from vtmodels.checkpoint import load_checkpoint
from vtmodels.prediction.overlay import affordance_overlay
from vtmodels.training.train import train
from vtmodels.training.train_config import TrainConfig

K = 3
SCALE = 3


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny AGN-T trained for 30 steps on the conftest dataset (every affordance): enough for
    its batch norm's running statistics to leave their initial values, so that the map in eval
    mode has structure."""
    ds = make_dataset()
    splits = splits_from_dict(make_splits(ds, n_folds=2, seed=0))
    cfg = TrainConfig(
        model="agn-t", tiny=True, k=K, epochs=5, max_steps=30, batch_size=4, eval_every=0
    )
    return train(ds, splits, cfg, tmp_path_factory.mktemp("run") / "run")


def write_png(path: Path, rgb: np.ndarray) -> None:
    assert cv2.imwrite(str(path), rgb[..., ::-1])


def make_explorations(folder: Path, seed: int = 0) -> dict[str, Any]:
    """A query image and K explorations of other sizes, written under ``folder``; returns the
    EXP.json document (relative image paths), also written as folder/exp.json."""
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    query = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    query[30:90, 50:110] = (200, 40, 40)  # an object on the noisy table, so the map has structure
    write_png(folder / "query.png", query)
    entries = []
    for i, (h, w) in enumerate([(88, 88), (200, 300), (64, 48)]):
        (folder / "views").mkdir(exist_ok=True)
        write_png(folder / "views" / f"{i}.png", rng.integers(0, 256, (h, w, 3), dtype=np.uint8))
        tactile = rng.normal(0, 0.1, (3, 48)) if i != 1 else rng.normal(0, 0.1, 48)
        entries.append(
            {
                "image": f"views/{i}.png",
                "point": [float(rng.uniform(5, w - 5)), float(rng.uniform(5, h - 5))],
                "success": i != 1,
                "ft": rng.normal(0, 1, 6).tolist(),
                "tactile": tactile.tolist(),
            }
        )
    doc = {"vt_explorations": 1, "explorations": entries}
    (folder / "exp.json").write_text(json.dumps(doc))
    return doc


def rgb(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert image is not None, path
    return image[..., ::-1]


def hand_batch(run: Path, folder: Path, doc: dict[str, Any], affordance: int) -> dict:
    """The episode built here from the files: area resize, x' = (x + 0.5) 88 / W - 0.5, a disk
    of radius 5 px painted green/red, touch (ft, tactile mid frame) standardised with the
    checkpoint's statistics, one-hot affordance."""
    meta = json.loads((run / "checkpoint.json").read_text())
    mean = np.asarray(meta["touch_stats"]["mean"], np.float32)
    std = np.asarray(meta["touch_stats"]["std"], np.float32)

    def small(image: np.ndarray) -> np.ndarray:
        out = cv2.resize(image, (88, 88), interpolation=cv2.INTER_AREA)
        return out.transpose(2, 0, 1).astype(np.float32) / np.float32(255)

    rows, cols = np.mgrid[0:88, 0:88].astype(np.float32)
    images, masks, touch, labels, points, objects, angles = [], [], [], [], [], [], []
    for e in doc["explorations"]:
        full = rgb(folder / e["image"])
        h, w = full.shape[:2]
        x = (e["point"][0] + 0.5) * 88 / w - 0.5
        y = (e["point"][1] + 0.5) * 88 / h - 0.5
        points.append([x, y])
        angles.append(e.get("angle", 0.0))
        objects.append(object_mask(cv2.resize(full, (88, 88), interpolation=cv2.INTER_AREA)))
        disk = (cols - np.float32(x)) ** 2 + (rows - np.float32(y)) ** 2 <= 25
        im = small(full)
        im[:, disk] = np.array([0, 1, 0] if e["success"] else [1, 0, 0], np.float32)[:, None]
        images.append(im)
        masks.append(disk.astype(np.float32))
        tac = np.asarray(e["tactile"], np.float32)
        mid = tac[1] if tac.ndim == 2 else tac
        touch.append((np.concatenate([np.asarray(e["ft"], np.float32), mid]) - mean) / std)
        labels.append(float(e["success"]))
    one_hot = np.zeros(4, np.float32)
    one_hot[affordance] = 1
    t = torch.from_numpy
    return {
        "query_image": t(small(rgb(folder / "query.png")))[None],
        "query_point": torch.zeros(1, 2),
        "query_angle": torch.zeros(1),
        "affordance": t(one_hot)[None],
        "label": torch.zeros(1),
        "support_image": t(np.stack(images))[None],
        "support_mask": t(np.stack(masks))[None],
        "support_touch": t(np.stack(touch).astype(np.float32))[None],
        "support_label": torch.tensor([labels]),
        "support_angle": torch.tensor([angles], dtype=torch.float32),
        "support_point": torch.tensor([points], dtype=torch.float32),
        # an exploration's success is the asked affordance's; a failure fails every one of the
        # action's affordances (the file says no more), the other action's are -1
        "support_labels": t(support_labels(labels, affordance))[None],
        "support_valid": torch.ones(1, len(labels)),
        "query_object": t(object_mask(small_rgb(folder / "query.png")).astype(np.float32))[None],
        "support_object": t(np.stack(objects).astype(np.float32))[None],
    }


def support_labels(success: list[float], affordance: int) -> np.ndarray:
    """[k, 4] labels of explorations that succeeded or failed at ``affordance``."""
    grasp = affordance == 0
    out = np.full((len(success), 4), -1.0, np.float32)
    own = [0] if grasp else [1, 2, 3]
    out[:, own] = 0.0
    out[:, affordance] = success
    return out


def small_rgb(path: Path) -> np.ndarray:
    return cv2.resize(rgb(path), (88, 88), interpolation=cv2.INTER_AREA)


def model_map(run: Path, batch: dict) -> np.ndarray:
    model, _ = load_checkpoint(run)
    with torch.no_grad():
        return model(batch)["map"][0, 0].numpy()


def jet_by_hand(v: np.ndarray) -> np.ndarray:
    """The classic JET: R = clip(1.5 - |4x - 3|), G = clip(1.5 - |4x - 2|), B = clip(1.5 - |4x
    - 1|) at x = round(255 v) / 255, times 255 (OpenCV's table is within half a level)."""
    x = np.rint(np.clip(v, 0, 1) * 255) / 255
    return np.stack([np.clip(1.5 - np.abs(4 * x - c), 0, 1) for c in (3, 2, 1)], -1) * 255


def test_vt_predict_without_explorations_is_the_map_from_the_image_alone(
    run_dir: Path, tmp_path: Path
) -> None:
    doc = make_explorations(tmp_path / "in")
    out = tmp_path / "out" / "map.png"
    r = subprocess.run(
        [sys.executable, "-m", "vtcli.app", "predict", str(run_dir),
         str(tmp_path / "in" / "query.png"), "--affordance", "grasp", "-o", str(out)],
        capture_output=True,
        text=True,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "0 explorations" in r.stdout
    assert not out.with_name("map.explorations.png").exists()  # nothing to show
    amap = np.load(out.with_suffix(".npy"), allow_pickle=False)
    batch = hand_batch(run_dir, tmp_path / "in", doc, affordance=0)
    empty = {  # the same episode with no support: every support field with K = 0
        key: value[:, :0] if key.startswith("support_") else value for key, value in batch.items()
    }
    np.testing.assert_allclose(amap, model_map(run_dir, empty), rtol=0, atol=1e-6)


def test_vt_predict_map_png_and_npy(run_dir: Path, tmp_path: Path) -> None:
    doc = make_explorations(tmp_path / "in")
    out = tmp_path / "out" / "map.png"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "vtcli.app",
            "predict",
            str(run_dir),
            str(tmp_path / "in" / "query.png"),
            "--affordance",
            "grasp",
            "--explorations",
            str(tmp_path / "in" / "exp.json"),
            "-o",
            str(out),
            "--scale",
            str(SCALE),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    amap = np.load(out.with_suffix(".npy"), allow_pickle=False)
    assert amap.shape == (88, 88) and amap.dtype == np.float32

    # The raw map is the model's output for the episode built independently here.
    batch = hand_batch(run_dir, tmp_path / "in", doc, affordance=0)
    expected = model_map(run_dir, batch)
    assert float(expected.max() - expected.min()) > 1e-3  # a map with structure to compare
    np.testing.assert_allclose(amap, expected, rtol=0, atol=1e-6)
    batch["support_label"] = 1 - batch["support_label"]  # the outcomes matter
    assert np.abs(model_map(run_dir, batch) - amap).max() > 1e-4

    # The PNG: 88 x 88 enlarged SCALE times; away from the argmax ring every pixel is
    # round(0.5 image + 0.5 JET(map)) of its map pixel (no exploration is on this view).
    picture = rgb(out)
    assert picture.shape == (88 * SCALE, 88 * SCALE, 3)
    query = cv2.resize(rgb(tmp_path / "in" / "query.png"), (88, 88), interpolation=cv2.INTER_AREA)
    blend = np.rint(0.5 * query + 0.5 * jet_by_hand(amap))
    blend = np.repeat(np.repeat(blend, SCALE, 0), SCALE, 1)
    row, col = np.unravel_index(np.argmax(amap), amap.shape)
    yy, xx = np.mgrid[0 : 88 * SCALE, 0 : 88 * SCALE]
    cx, cy = (col + 0.5) * SCALE - 0.5, (row + 0.5) * SCALE - 0.5
    dist = np.hypot(xx - cx, yy - cy)
    ring = (dist > 4 * SCALE) & (dist < 8 * SCALE)
    diff = np.abs(picture.astype(float) - blend)
    assert diff[~ring].max() <= 1
    assert (diff[ring] > 20).any()  # the ring is drawn
    # The argmax pixel itself keeps its colour: JET of the map's maximum.
    block = picture[row * SCALE : (row + 1) * SCALE, col * SCALE : (col + 1) * SCALE]
    assert np.abs(block - blend[row * SCALE, col * SCALE]).max() <= 1

    strip = rgb(tmp_path / "out" / "map.explorations.png")
    assert strip.shape == (88 * SCALE, K * 88 * SCALE, 3)
    assert "argmax x=" in r.stdout


def test_overlay_red_high_blue_low() -> None:
    grey = np.full((88, 88, 3), 100, np.uint8)
    amap = np.tile(np.linspace(0, 1, 88, dtype=np.float32), (88, 1))  # 0 left .. 1 right
    pic = affordance_overlay(grey, amap, scale=2, alpha=0.5)
    assert pic.shape == (176, 176, 3)
    # v = 1: OpenCV JET (128, 0, 0) dark red, blended with grey 100 -> (114, 50, 50).
    assert tuple(pic[10, 175]) == (114, 50, 50)
    # v = 0: JET (0, 0, 128) dark blue -> (50, 50, 114).
    assert tuple(pic[10, 0]) == (50, 50, 114)
    # v = 0.5 (level 128): green; OpenCV JET there is (130, 255, 126).
    mid = pic[10, 2 * 44]
    assert mid[1] > mid[0] and mid[1] > mid[2]


def test_exploration_on_the_query_view_is_ringed(run_dir: Path, tmp_path: Path) -> None:
    doc = make_explorations(tmp_path / "in")
    doc["explorations"][0] = dict(doc["explorations"][0], image="query.png", point=[40.0, 60.0])
    (tmp_path / "in" / "exp.json").write_text(json.dumps(doc))
    out = tmp_path / "map.png"
    code, _, err = _predict(run_dir, tmp_path / "in", out, "--scale", "4")
    assert code == 0, err
    picture = rgb(out)
    # the point maps to x' = 40.5 * 88 / 160 - 0.5, y' = 60.5 * 88 / 120 - 0.5; the ring passes
    # 5 px to its right, at the centre of enlarged pixel ((x' + 5 + 0.5) * 4 - 0.5, ...)
    x = 40.5 * 88 / 160 - 0.5 + 5
    y = 60.5 * 88 / 120 - 0.5
    px = picture[round((y + 0.5) * 4 - 0.5), round((x + 0.5) * 4 - 0.5)].astype(int)
    assert px[1] > 180 and px[1] - max(px[0], px[2]) > 100  # green: a successful exploration


def _predict(run: Path, folder: Path, out: Path, *extra: str, capsys=None, monkeypatch=None):
    args = [
        "predict",
        str(run),
        str(folder / "query.png"),
        "--explorations",
        str(folder / "exp.json"),
        "-o",
        str(out),
        *extra,
    ]
    if capsys is None:
        r = subprocess.run(
            [sys.executable, "-m", "vtcli.app", *args], capture_output=True, text=True
        )
        return r.returncode, r.stdout, r.stderr
    return run_vt(args, capsys, monkeypatch)


def _drop(doc: dict, i: int, key: str) -> dict:
    doc["explorations"][i].pop(key)
    return doc


BAD_EXPLORATIONS = {
    "missing success": (lambda d: _drop(d, 1, "success"), "has no field 'success'"),
    "missing tactile for agn-t": (lambda d: _drop(d, 2, "tactile"), "needs ft [6] and tactile"),
    "point outside": (
        lambda d: {**d, "explorations": [dict(d["explorations"][0], point=[90, 3])]},
        "lies outside its image",
    ),
    "missing view": (
        lambda d: {**d, "explorations": [dict(d["explorations"][0], image="nope.png")]},
        "no such image",
    ),
    "misspelt field": (
        lambda d: {**d, "explorations": [dict(d["explorations"][0], sucess=True)]},
        "unknown field 'sucess'",
    ),
    "success not bool": (
        lambda d: {**d, "explorations": [dict(d["explorations"][0], success="yes")]},
        "expected true or false",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_EXPLORATIONS))
def test_bad_explorations_exit_2_one_line(run_dir, tmp_path, case, capsys, monkeypatch) -> None:
    edit, message = BAD_EXPLORATIONS[case]
    folder = tmp_path / "in"
    doc = edit(make_explorations(folder))
    (folder / "exp.json").write_text(json.dumps(doc))
    out = tmp_path / "out" / "map.png"
    code, stdout, err = _predict(run_dir, folder, out, capsys=capsys, monkeypatch=monkeypatch)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("vt: error: ")
    assert message in err
    assert stdout == "" and not (tmp_path / "out").exists()


def test_bad_image_affordance_checkpoint_exit_2_one_line(
    run_dir: Path, tmp_path: Path, capsys, monkeypatch
) -> None:
    folder = tmp_path / "in"
    make_explorations(folder)
    out = tmp_path / "out" / "map.png"
    not_a_run = tmp_path / "empty_run"
    not_a_run.mkdir()
    junk_run = tmp_path / "junk_run"
    junk_run.mkdir()
    (junk_run / "checkpoint.json").write_text("{not json")
    text_image = tmp_path / "text.png"
    text_image.write_text("not an image")
    cases = [
        (["--affordance", "lift"], run_dir, None, "affordance 'lift' is unknown"),
        ([], not_a_run, None, "holds no checkpoint.json"),
        ([], junk_run, None, "not readable JSON"),
        ([], run_dir, text_image, "not a readable query image"),
        ([], run_dir, tmp_path / "missing.png", "no such query image"),
        (["--device", "tpu"], run_dir, None, "expected cpu or cuda"),
        (["-o", str(tmp_path / "out" / "map.jpg")], run_dir, None, "must be a .png"),
    ]
    for extra, run, image, message in cases:
        args = ["predict", str(run), str(image or folder / "query.png")]
        args += ["--explorations", str(folder / "exp.json"), "-o", str(out), *extra]
        code, stdout, err = run_vt(args, capsys, monkeypatch)
        assert code == 2, (message, err)
        assert len(err.strip().splitlines()) == 1 and err.startswith("vt: error: "), err
        assert message in err, err
        assert stdout == "" and not (tmp_path / "out").exists()


def test_vt_explorations_from_a_dataset_predicts_what_scoring_sees(
    run_dir: Path, tmp_path: Path, capsys, monkeypatch
) -> None:
    ds = make_dataset()
    data = write_dataset(ds, tmp_path / "d.h5")
    folder = tmp_path / "ex"
    code, _, err = run_vt(
        ["explorations", str(data), "--config", "T/w2", "--k", str(K), "-o", str(folder)],
        capsys,
        monkeypatch,
    )
    assert code == 0, err
    doc = json.loads((folder / "exp.json").read_text())
    source = doc["source"]
    assert len(doc["explorations"]) == K
    for e, i in zip(doc["explorations"], source["exploration_samples"], strict=True):
        assert ds.config[i] == ds.config_names.index("T/w2") and ds.action[i] == 0  # grasps
        assert np.array_equal(rgb(folder / e["image"]), ds.image[i])
        assert np.array_equal(np.float32(e["point"]), ds.point[i])
        assert e["success"] == (ds.outcome[i] == 1)  # grasp: outcome 1 is a stable grasp
        assert np.array_equal(np.float32(e["ft"]), ds.ft[i])
        assert np.array_equal(np.float32(e["tactile"]), ds.tactile[i])
    assert np.array_equal(rgb(folder / "query.png"), ds.image[source["query_sample"]])

    out = tmp_path / "out" / "map.png"
    code, _, err = _predict(run_dir, folder, out, capsys=capsys, monkeypatch=monkeypatch)
    assert code == 0, err
    # The same episode assembled by the scoring path, straight from the dataset.
    meta = json.loads((run_dir / "checkpoint.json").read_text())
    episodes = EpisodeList(
        episodes=[
            {
                "query": source["query_sample"],
                "supports": source["exploration_samples"],
                "affordance": "grasp",
            }
        ],
        k=K,
    )
    scored = EpisodeDataset(
        ds,
        np.arange(ds.n_samples),
        k=K,
        modality="ft+tactile",
        stats=TouchStats.from_dict(meta["touch_stats"]),
        episodes=episodes,
    )
    batch = next(iter(episode_loader(scored, 1, False, 0)))
    # A map has no query angle of its own: its grasps close along the explorations' axis (one
    # image axis for every grasp on a robot; this test's data draws every angle at random).
    batch["query_angle"] = batch["support_angle"][:, 0].clone()
    expected = model_map(run_dir, batch)
    np.testing.assert_allclose(np.load(out.with_suffix(".npy")), expected, rtol=0, atol=1e-6)

    code, _, err = run_vt(
        ["explorations", str(data), "--config", "T/w2", "--k", "9", "-o", str(tmp_path / "x")],
        capsys,
        monkeypatch,
    )
    assert code == 2 and len(err.strip().splitlines()) == 1 and "choose a smaller k" in err
