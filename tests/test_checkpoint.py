"""Checkpoints: safetensors + JSON, readable without vt or torch, refused with one line when bad."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from tests.test_models import make_batch, one_torch_thread
from tests.test_train import learnable_dataset, tiny_cfg, two_fold
from vtdata.errors import VtError
from vtdata.splits import make_splits, write_splits
from vtdata.store import file_sha256, write_dataset
from vtmodels.checkpoint import bytes_sha256, load_checkpoint, save_checkpoint
from vtmodels.registry import AffordanceModel, build_tiny, config_to_dict
from vtmodels.training.train import train

pytestmark = pytest.mark.usefixtures(one_torch_thread.__name__)
ONE_THREAD = {**os.environ, "OMP_NUM_THREADS": "1"}  # for the vt processes the tests start


def saved_tiny(folder: Path, name: str = "agn-t") -> tuple[AffordanceModel, Path]:
    model = build_tiny(name, seed=5)
    meta = {"model": name, "config": config_to_dict(model.config), "epoch": 0}
    return model, save_checkpoint(folder, model, meta)


def rewrite_meta(folder: Path, **changes) -> None:
    path = folder / "checkpoint.json"
    meta = json.loads(path.read_text())
    meta.update(changes)
    path.write_text(json.dumps(meta))


def test_round_trip_gives_the_same_model(tmp_path: Path) -> None:
    model, folder = saved_tiny(tmp_path / "ck")
    assert sorted(p.name for p in folder.iterdir()) == ["checkpoint.json", "model.safetensors"]
    loaded, meta = load_checkpoint(folder)
    assert meta["model"] == "agn-t" and meta["vt_checkpoint"] == 1
    assert meta["weights_sha256"] == bytes_sha256(folder / "model.safetensors")
    batch = make_batch(touch_dim=54)
    with torch.no_grad():
        assert torch.equal(model.eval()(batch)["map"], loaded(batch)["map"])


def test_checkpoint_reads_with_only_safetensors_and_json(tmp_path: Path) -> None:
    model, folder = saved_tiny(tmp_path / "ck")
    expected = {k: list(v.shape) for k, v in model.state_dict().items()}
    # A fresh interpreter that imports neither vt nor torch: the files are plain data.
    script = (
        "import json, sys\n"
        "from safetensors.numpy import load_file\n"
        f"folder = {str(folder)!r}\n"
        "meta = json.load(open(folder + '/checkpoint.json'))\n"
        "tensors = load_file(folder + '/model.safetensors')\n"
        "assert not any(m == 'torch' or m.startswith(('vt', 'torch.')) for m in sys.modules)\n"
        "print(json.dumps({'model': meta['model'], 'config': meta['config'],\n"
        "    'shapes': {k: list(v.shape) for k, v in tensors.items()},\n"
        "    'dtypes': sorted({str(v.dtype) for v in tensors.values()}),\n"
        "    'first': float(tensors['query_fc.weight'].ravel()[0])}))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout)
    assert got["model"] == "agn-t" and got["config"] == config_to_dict(model.config)
    assert got["shapes"] == expected and got["dtypes"] == ["float32"]
    assert got["first"] == pytest.approx(float(model.state_dict()["query_fc.weight"][0, 0]))


def test_bad_checkpoints_raise_vt_errors(tmp_path: Path) -> None:
    _, folder = saved_tiny(tmp_path / "a")
    rewrite_meta(folder, model="agn-zzz")
    with pytest.raises(VtError, match=r"checkpoint.json: unknown model 'agn-zzz'; known models"):
        load_checkpoint(folder)

    _, folder = saved_tiny(tmp_path / "b")
    meta = json.loads((folder / "checkpoint.json").read_text())
    rewrite_meta(folder, config={**meta["config"], "feature_dim": 32})
    with pytest.raises(VtError, match=r"tensor 'query_cnn.layers.5.weight' is torch.float32"):
        load_checkpoint(folder)

    _, folder = saved_tiny(tmp_path / "c")
    rewrite_meta(folder, config={**meta["config"], "colour": "red"})
    with pytest.raises(VtError, match="no field colour"):
        load_checkpoint(folder)

    _, folder = saved_tiny(tmp_path / "d")
    (folder / "model.safetensors").write_bytes(b"\x00" * 10)
    with pytest.raises(VtError, match="sha256 differs"):
        load_checkpoint(folder)

    with pytest.raises(VtError, match="no such checkpoint folder"):
        load_checkpoint(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(VtError, match=r"holds no checkpoint\.json"):
        load_checkpoint(tmp_path / "empty")


def test_missing_or_extra_tensor_is_named(tmp_path: Path) -> None:
    _, folder = saved_tiny(tmp_path / "ck")
    tensors = load_file(str(folder / "model.safetensors"))
    del tensors["usb.layers.0.bias"]
    save_file(tensors, str(folder / "model.safetensors"))
    rewrite_meta(folder, weights_sha256=bytes_sha256(folder / "model.safetensors"))
    with pytest.raises(VtError, match=r"lacks tensor 'usb\.layers\.0\.bias'"):
        load_checkpoint(folder)


def test_a_run_folder_loads_its_newest_checkpoint(tmp_path: Path) -> None:
    ds = learnable_dataset()
    run = train(ds, two_fold(ds), tiny_cfg(epochs=2), tmp_path / "run")
    _, meta_run = load_checkpoint(run)
    _, meta_epoch = load_checkpoint(run / "checkpoints" / "epoch_0002")
    assert meta_run == meta_epoch and meta_run["epoch"] == 2
    (run / "checkpoint.json").unlink()  # without the published copy: the newest epoch folder
    assert load_checkpoint(run)[1]["epoch"] == 2


@pytest.mark.parametrize("damage", ["unknown model", "tensor shape"])
def test_cli_refuses_a_bad_checkpoint_with_one_line(tmp_path: Path, damage: str) -> None:
    ds = learnable_dataset()
    data = write_dataset(ds, tmp_path / "tiny.h5")
    doc = make_splits(ds, n_folds=2, seed=0, dataset_sha256=file_sha256(data))
    split_file = write_splits(doc, tmp_path / "splits.json")
    from vtdata.splits import splits_from_dict

    run = train(ds, splits_from_dict(doc), tiny_cfg(epochs=1), tmp_path / "run")
    folder = run / "checkpoints" / "epoch_0001"
    if damage == "unknown model":
        rewrite_meta(folder, model="agn-zzz")
        expected = "unknown model 'agn-zzz'"
    else:
        tensors = load_file(str(folder / "model.safetensors"))
        tensors["query_fc.weight"] = torch.zeros(3, 3)
        save_file(tensors, str(folder / "model.safetensors"))
        rewrite_meta(folder, weights_sha256=bytes_sha256(folder / "model.safetensors"))
        expected = "tensor 'query_fc.weight' is torch.float32 (3, 3)"
    argv = [
        sys.executable, "-m", "vtcli.app", "train", "agn-t", str(data), "--splits",
        str(split_file), "--k", "3", "--epochs", "2", "--resume", "-o", str(run),
    ]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300, env=ONE_THREAD)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and done.stderr.startswith("vt: error: ")
    assert expected in done.stderr and "Traceback" not in done.stderr
    assert np.all([p.name != "epoch_0002" for p in (run / "checkpoints").iterdir()])
