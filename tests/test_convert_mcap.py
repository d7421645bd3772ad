"""``vt convert mcap``: hand-built logs with values worked out by hand, the round trip through
vt's own log writer, and every bad input of issue 4 (the fast decoders and encoders against
mcap-ros2-support's are in ``test_convert_mcap_decoders.py``)."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import IndexType
from mcap.writer import Writer as McapWriter

from tests.conftest import make_dataset
from tests.convert_support import (
    NS,
    T0,
    LogBuilder,
    Trial,
    assert_bad_input,
    run_vt,
    square_camera_image,
    write_trial,
)
from vtdata.convert.calibration import load_calibration
from vtdata.convert.ros2 import LogLayout, convert_mcap, write_mcap_logs
from vtdata.errors import VtDataError
from vtdata.sim import simulate
from vtdata.store import file_sha256, load_dataset

CPN = {"x": 500.0, "y": 250.0, "z": 100.0}


def calibration_file(tmp_path: Path) -> Path:
    p = tmp_path / "cal.json"
    p.write_text(json.dumps({"counts_per_newton": CPN, "sensor": "test"}))
    return p


def expected_tactile(trial: Trial) -> np.ndarray:
    per_value = np.tile([CPN["x"], CPN["y"], CPN["z"]], 16)
    return (trial.counts_key - trial.counts_pre_mean) / per_value


def build(tmp_path: Path, n: int = 3, name: str = "log.mcap", **kw: object) -> tuple[Path, list]:
    b = LogBuilder(tmp_path / name)
    trials = [write_trial(b, k, **kw) for k in range(n)]  # type: ignore[arg-type]
    return b.close(), trials


def test_hand_built_log_gives_the_values_worked_out_by_hand(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    log, trials = build(tmp_path)
    seen: list[tuple[int, int]] = []
    with caplog.at_level(logging.INFO, logger="vtdata.convert.ros2"):
        report = convert_mcap(
            log,
            tmp_path / "out.h5",
            calibration=calibration_file(tmp_path),
            progress=lambda d, t: seen.append((d, t)),
        )
    # this writer puts each trial's tactile messages after its later wrenches, inside
    # chunks that follow each other in time: read in file order first, then merged
    assert "not in log-time order within its chunks" in caplog.text
    ds = load_dataset(tmp_path / "out.h5")
    assert report.n_samples == 3 and ds.source == "mcap" and ds.name == "log"
    assert ds.object_names == ["T", "L"] and ds.config_names == ["T/w1", "L/w0"]
    assert ds.action.tolist() == [0, 1, 0] and ds.outcome.tolist() == [1, 3, 1]
    for k, tr in enumerate(trials):
        np.testing.assert_allclose(ds.ft[k], tr.ft, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(ds.tactile[k], expected_tactile(tr), rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(ds.image[k], tr.image)  # the red bands are cropped off
        assert ds.angle[k] == pytest.approx(0.25 * k)
    # (320, 200) in the 640x480 frame: crop x0 = 80, then 480 -> 88 px
    want = ((320 - 80 + 0.5) * 88 / 480 - 0.5, (200 + 0.5) * 88 / 480 - 0.5)
    np.testing.assert_allclose(ds.point, np.tile(want, (3, 1)), atol=1e-4)
    # progress: planned from the summary, ends at the total
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert seen[-1] == (summary.statistics.message_count, summary.statistics.message_count)
    prov = ds.provenance
    assert prov["inputs_sha256"] == {"log.mcap": file_sha256(log)}
    assert prov["calibration"]["counts_per_newton"] == [500.0, 250.0, 100.0]
    assert prov["schemas_used"]["events"] == "std_msgs/msg/String"
    # --no-tactile on a log that has the topic: not read, NaN, everything else the same
    convert_mcap(log, tmp_path / "nt.h5", no_tactile=True)
    nt = load_dataset(tmp_path / "nt.h5")
    assert np.isnan(nt.tactile).all() and nt.provenance["calibration"] is None
    np.testing.assert_array_equal(nt.ft, ds.ft)
    np.testing.assert_array_equal(nt.image, ds.image)


def test_default_calibration_is_documented_and_loaded() -> None:
    cal = load_calibration(None)
    assert cal.counts_per_newton == (1000.0, 1000.0, 1000.0)
    assert cal.baseline_counts == 32768 and "nominal" in cal.raw["note"].lower()
    # 1500 counts above the baseline on x of taxel 0 = 1.5 N
    counts = np.full(48, 32768.0)
    counts[0] += 1500
    np.testing.assert_allclose(cal.to_newtons(counts, 32768.0)[:3], [1.5, 0.0, 0.0])


def test_streams_continue_across_files_of_one_recording(tmp_path: Path) -> None:
    """A rosbag2 split can fall inside a trial: the tare window in one file, the rest in the
    next. The converter carries its buffers across."""
    b1 = LogBuilder(tmp_path / "a_0.mcap")
    b2 = LogBuilder(tmp_path / "a_1.mcap")
    tc, tm, te = T0 + NS, T0 + 2 * NS, T0 + 3 * NS
    b1.image(T0, square_camera_image((50, 60, 70), (0, 0, 0)))
    for j, v in enumerate((1.0, 3.0)):
        b1.wrench(tc - (j + 1) * 50_000_000, np.full(6, v))
        b1.tactile(tc - (j + 1) * 50_000_000, np.full(48, 32768 + 10 * j))
    b2.wrench(tm, np.full(6, 12.0))
    for t, c in ((tc, 32800), (tm, 32900), (te, 33000)):
        b2.tactile(t, np.full(48, c))
    event = {
        "object": "X",
        "config": "X/w0",
        "action": "push",
        "point": [320, 240],
        "angle": 0.0,
        "outcome": "translate",
        "t_contact": tc,
        "t_mid": tm,
        "t_end": te,
    }
    b2.event(te + 1000, event)
    b1.close()
    b2.close()
    convert_mcap(tmp_path, tmp_path / "out.h5", calibration=calibration_file(tmp_path))
    ds = load_dataset(tmp_path / "out.h5")
    np.testing.assert_allclose(ds.ft[0], np.full(6, 10.0))  # 12 - mean(1, 3)
    per_value = np.tile([500.0, 250.0, 100.0], 16)
    base = 32768 + 5
    want = np.stack([np.full(48, c - base) / per_value for c in (32800, 32900, 33000)])
    np.testing.assert_allclose(ds.tactile[0], want, rtol=1e-6)


def test_round_trip_through_vts_log_writer(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """sim-vtgp -> MCAP logs (3 files) -> convert equals the simulator's dataset within the
    sensors' quantisation: tactile within half a count (0.5 mN at the default 1000 counts/N),
    F/T to float32 rounding, points to 1e-4 px; images exact except where the area preimage
    clips (at most 0.5 % of pixel values, by at most 16 levels)."""
    sim = simulate("sim-vtgp", seed=0, scale=0.05)
    sim = sim.subset(np.arange(0, sim.n_samples, 4))  # every 4th trial: both actions, all configs
    files = write_mcap_logs(sim, tmp_path / "logs", seed=3, trials_per_file=30)
    assert [f.name for f in files] == [f"sim-vtgp_{k:04d}.mcap" for k in range(3)]
    with caplog.at_level(logging.INFO, logger="vtdata.convert.ros2"):
        convert_mcap(tmp_path / "logs", tmp_path / "back.h5")
    assert "log-time order" not in caplog.text  # written in order: read in file order
    back = load_dataset(tmp_path / "back.h5")
    assert back.n_samples == sim.n_samples
    names = np.array(sim.config_names)[sim.config]
    assert (np.array(back.config_names)[back.config] == names).all()
    np.testing.assert_array_equal(back.action, sim.action)
    np.testing.assert_array_equal(back.outcome, sim.outcome)
    np.testing.assert_allclose(back.point, sim.point, atol=1e-4)
    np.testing.assert_allclose(back.angle, sim.angle, atol=1e-6)
    np.testing.assert_allclose(back.ft, sim.ft, atol=1e-5)
    np.testing.assert_allclose(back.tactile, sim.tactile, atol=0.5 / 1000 + 1e-6)
    err = np.abs(back.image.astype(int) - sim.image.astype(int))
    assert (err > 0).mean() <= 5e-3 and err.max() <= 16
    # same seed, same bytes
    again = write_mcap_logs(sim, tmp_path / "again", seed=3, trials_per_file=30)
    assert [file_sha256(f) for f in again] == [file_sha256(f) for f in files]
    # worker threads and uncompressed chunks change nothing in the result
    convert_mcap(tmp_path / "logs", tmp_path / "jobs.h5", jobs=3)
    write_mcap_logs(sim, tmp_path / "plain", seed=3, trials_per_file=30, compression="none")
    convert_mcap(tmp_path / "plain", tmp_path / "plain.h5", jobs=2)
    for other in (load_dataset(tmp_path / "jobs.h5"), load_dataset(tmp_path / "plain.h5")):
        for name in ("image", "ft", "tactile", "point", "angle", "config", "outcome", "pose"):
            np.testing.assert_array_equal(getattr(other, name), getattr(back, name))


def test_topic_map_and_image_encodings(tmp_path: Path) -> None:
    b = LogBuilder(tmp_path / "log.mcap", image_topic="/cam", ft_topic="/ft")
    tr = write_trial(b, 0)
    b.close()
    toml = tmp_path / "topics.toml"
    toml.write_text('[topics]\nimage = "/cam"\nft = "/ft"\n[image]\ncrop = [80, 0, 480]\n')
    convert_mcap(b.path, tmp_path / "out.h5", topics=LogLayout.from_toml(toml))
    ds = load_dataset(tmp_path / "out.h5")
    np.testing.assert_allclose(ds.ft[0], tr.ft, atol=1e-5)
    toml.write_text('[topics]\nimage = "/cam"\nwrench = "/ft"\n')
    with pytest.raises(VtDataError, match="unknown key 'wrench' in \\[topics\\]"):
        LogLayout.from_toml(toml)


@pytest.mark.parametrize("encoding", ["bgr8", "mono8"])
def test_bgr8_and_mono8_images(tmp_path: Path, encoding: str) -> None:
    b = LogBuilder(tmp_path / "log.mcap")
    tc = T0 + NS
    rgb = square_camera_image((30, 60, 90), (0, 0, 0))
    b.image(T0, rgb, encoding=encoding)
    for t in (tc - 50_000_000, tc, tc + NS):
        b.wrench(t, np.zeros(6))
    event = {
        "object": "I",
        "config": "I/w0",
        "action": "grasp",
        "point": [320, 240],
        "angle": 0.0,
        "outcome": "fail",
        "t_contact": tc,
        "t_mid": tc,
        "t_end": tc + NS,
    }
    b.event(tc + 2 * NS, event)
    b.close()
    convert_mcap(b.path, tmp_path / "out.h5", no_tactile=True)
    ds = load_dataset(tmp_path / "out.h5")
    want = (30, 60, 90) if encoding == "bgr8" else (30, 30, 30)
    np.testing.assert_array_equal(ds.image[0, 40, 40], want)


# -- bad input through the CLI: exit 2, one line, no file at the output path


def _convert(
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    log: Path,
    out: Path,
    *extra: str,
) -> tuple[int, str, str]:
    return run_vt(capsys, monkeypatch, "convert", "mcap", str(log), "-o", str(out), *extra)


def test_truncated_mcap(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    log, _ = build(tmp_path)
    data = log.read_bytes()
    log.write_bytes(data[: len(data) // 2])
    out = tmp_path / "out.h5"
    code, _, err = _convert(capsys, monkeypatch, log, out)
    assert_bad_input(code, err, out, "log.mcap", "truncated MCAP file", "mcap recover")


def test_log_without_tactile_topic_needs_no_tactile(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    log, trials = build(tmp_path, tactile=False)
    out = tmp_path / "out.h5"
    code, _, err = _convert(capsys, monkeypatch, log, out)
    assert_bad_input(code, err, out, "/xServTopic", "--no-tactile")
    code, _, err = _convert(capsys, monkeypatch, log, out, "--no-tactile")
    assert code == 0, err
    ds = load_dataset(out)
    assert ds.n_samples == 3 and np.isnan(ds.tactile).all()
    np.testing.assert_allclose(ds.ft[2], trials[2].ft, atol=1e-5)


def test_event_with_no_camera_frame_before_contact(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    b = LogBuilder(tmp_path / "log.mcap")
    write_trial(b, 0)
    write_trial(b, 1, image_before_contact=False)  # its only frame comes after contact
    b.close()
    out = tmp_path / "out.h5"
    code, _, err = _convert(capsys, monkeypatch, b.path, out)
    assert_bad_input(code, err, out, "(trial 1)", "no camera frame", "before contact")
    code, _, err = _convert(capsys, monkeypatch, b.path, out, "--skip-bad")
    assert code == 0 and "skipped 1 bad records" in err
    assert load_dataset(out).n_samples == 1


@pytest.mark.parametrize(
    ("times", "fragment"),
    [((1.5, 1.0, 2.0), "t_contact"), ((1.0, 2.0, 1.5), "t_mid")],
)
def test_event_times_out_of_order(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    times: tuple[float, float, float],
    fragment: str,
) -> None:
    b = LogBuilder(tmp_path / "log.mcap")
    write_trial(b, 0, times=times)
    b.close()
    out = tmp_path / "out.h5"
    code, _, err = _convert(capsys, monkeypatch, b.path, out)
    assert_bad_input(code, err, out, "times out of order", f"{fragment} ")


def test_point_outside_the_crop_and_late_events(tmp_path: Path) -> None:
    b = LogBuilder(tmp_path / "log.mcap")
    write_trial(b, 0, point=(20.0, 200.0))  # in the left band, outside the 480 px square
    b.close()
    with pytest.raises(VtDataError, match="outside the camera crop"):
        convert_mcap(b.path, tmp_path / "out.h5", calibration=calibration_file(tmp_path))
    # an event logged long after its contact finds its messages gone: bounded memory
    log, _ = build(tmp_path, n=1, name="late.mcap")
    with pytest.raises(VtDataError, match=r"logged 1\.1 s after its contact.*raise --history"):
        convert_mcap(log, tmp_path / "out.h5", history_s=0.5)
    assert not (tmp_path / "out.h5").exists()


def test_stretch_keeps_the_whole_frame_and_scales_each_axis(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    log, trials = build(tmp_path)
    b = LogBuilder(tmp_path / "band.mcap")
    write_trial(b, 0, point=(20.0, 200.0))  # in the left band, outside the centred square
    b.close()
    out = tmp_path / "out.h5"
    calib = str(calibration_file(tmp_path))
    code, _, err = _convert(
        capsys, monkeypatch, log, out, "--image-fit", "stretch", "--calibration", calib
    )
    assert code == 0, err
    ds = load_dataset(out)
    # 640x480 -> 88x88: x scales by 88 / 640, y by 88 / 480
    want = ((320 + 0.5) * 88 / 640 - 0.5, (200 + 0.5) * 88 / 480 - 0.5)  # (43.5688, 36.2583)
    np.testing.assert_allclose(ds.point, np.tile(want, (3, 1)), atol=1e-4)
    for k, tr in enumerate(trials):
        a = 0.25 * k
        assert ds.angle[k] == pytest.approx(np.arctan2(88 / 480 * np.sin(a), 88 / 640 * np.cos(a)))
        # the 80-px red bands become exactly 80 * 88 / 640 = 11 columns each side
        np.testing.assert_array_equal(
            ds.image[k, :, :11], np.broadcast_to((255, 0, 0), (88, 11, 3))
        )
        np.testing.assert_array_equal(ds.image[k, :, 11:77], tr.image[:, 11:77])
        np.testing.assert_array_equal(
            ds.image[k, :, 77:], np.broadcast_to((255, 0, 0), (88, 11, 3))
        )
    assert ds.provenance["args"]["topics"]["fit"] == "stretch"
    # a point in the band: refused under the default crop, kept when stretched
    with pytest.raises(VtDataError, match=r"outside the camera crop.*--image-fit stretch"):
        convert_mcap(b.path, out, calibration=calibration_file(tmp_path))
    convert_mcap(
        b.path, out, topics=LogLayout(fit="stretch"), calibration=calibration_file(tmp_path)
    )
    np.testing.assert_allclose(
        load_dataset(out).point[0], [20.5 * 88 / 640 - 0.5, want[1]], atol=1e-4
    )
    code, _, err = _convert(capsys, monkeypatch, log, out, "--image-fit", "fill")
    assert code == 2 and "image fit 'fill' is unknown: expected crop or stretch" in err


def test_an_event_logged_seconds_after_its_trial_still_finds_its_messages(tmp_path: Path) -> None:
    b = LogBuilder(tmp_path / "log.mcap")
    tr = write_trial(b, 0, event_delay_s=6.0)  # 7 s after contact: within the 10 s kept
    b.close()
    convert_mcap(b.path, tmp_path / "out.h5", calibration=calibration_file(tmp_path))
    ds = load_dataset(tmp_path / "out.h5")
    np.testing.assert_allclose(ds.ft[0], tr.ft, atol=1e-5)
    np.testing.assert_allclose(ds.tactile[0], expected_tactile(tr), atol=1e-6)


def test_writer_refuses_partial_tactile(tmp_path: Path) -> None:
    ds = make_dataset(2)
    ds.tactile[3] = np.nan
    with pytest.raises(VtDataError, match="only some samples have tactile"):
        write_mcap_logs(ds, tmp_path / "logs")
    ds.tactile[:] = np.nan  # no tactile at all: no tactile topic
    files = write_mcap_logs(ds, tmp_path / "logs2")
    with open(files[0], "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    assert "/xServTopic" not in {c.topic for c in summary.channels.values()}


def rewrite_unindexed(src: Path, dst: Path, delay_first_wrench_by: int = 0) -> Path:
    """The messages of ``src`` in log-time order, re-written without chunks, indexes or
    statistics (what a minimal recorder writes); optionally the first wrench written
    ``delay_first_wrench_by`` messages late."""
    with open(src, "rb") as f:
        items = list(make_reader(f).iter_messages(log_time_order=True))
    if delay_first_wrench_by:
        j = next(i for i, (_, c, _) in enumerate(items) if c.topic == "/robotiq_ft_wrench")
        items.insert(j + delay_first_wrench_by, items.pop(j))
    with open(dst, "wb") as g:
        w = McapWriter(
            g,
            use_chunking=False,
            use_statistics=False,
            index_types=IndexType.NONE,
            repeat_channels=False,
            repeat_schemas=False,
        )
        w.start(profile="ros2", library="test")
        ids: dict[int, int] = {}
        for schema, channel, message in items:
            if channel.id not in ids:
                assert schema is not None
                sid = w.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = w.register_channel(channel.topic, channel.message_encoding, sid)
            w.add_message(ids[channel.id], message.log_time, message.data, message.publish_time)
        w.finish()
    return dst


def test_log_without_index_or_statistics_streams_in_file_order(tmp_path: Path) -> None:
    """The same messages re-written without chunks, indexes or statistics (what a minimal
    recorder writes) convert to the same samples; progress then counts bytes."""
    log, _ = build(tmp_path)
    plain = rewrite_unindexed(log, tmp_path / "plain.mcap")
    with open(plain, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is None or (summary.statistics is None and not summary.chunk_indexes)
    seen: list[tuple[int, int]] = []
    convert_mcap(log, tmp_path / "a.h5")
    convert_mcap(plain, tmp_path / "b.h5", progress=lambda d, t: seen.append((d, t)))
    a, b = load_dataset(tmp_path / "a.h5"), load_dataset(tmp_path / "b.h5")
    for field in ("image", "point", "angle", "ft", "tactile", "outcome", "action"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert seen[-1] == (plain.stat().st_size, plain.stat().st_size)


def test_no_sensor_message_near_an_event_time(tmp_path: Path) -> None:
    b = LogBuilder(tmp_path / "log.mcap")
    write_trial(b, 0, times=(1.0, 1.5, 2.0))
    b.close()
    # the trial's mid wrench is 3 ms after t_mid: a 2 ms tolerance misses it
    with pytest.raises(VtDataError, match=r"no message on /robotiq_ft_wrench within 2 ms of t_mid"):
        convert_mcap(b.path, tmp_path / "out.h5", tolerance_s=0.002)
    assert not (tmp_path / "out.h5").exists()


def test_out_of_order_messages_in_an_unindexed_file(tmp_path: Path) -> None:
    """Without chunk indexes the file is read in order; a wrench written 2 s late is reported."""
    log, _ = build(tmp_path)
    plain = rewrite_unindexed(log, tmp_path / "plain.mcap", delay_first_wrench_by=400)
    with pytest.raises(VtDataError, match=r"/robotiq_ft_wrench .*out of order by more than 0\.5 s"):
        convert_mcap(plain, tmp_path / "out.h5")
    report = convert_mcap(plain, tmp_path / "out.h5", skip_bad=True)
    assert report.n_skipped == 1 and "out of order" in report.skipped[0]


def _chunk_offsets(log: Path) -> list[tuple[int, int]]:
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return sorted((c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes)


@pytest.mark.parametrize("writer", ["hand-built, merged by log time", "vt's, file order"])
def test_damaged_chunk_is_named_and_skips_exactly_the_trials_it_touched(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    writer: str,
) -> None:
    if writer.startswith("hand"):
        log, _ = build(tmp_path, n=6)
    else:
        sim = simulate("sim-vtgp", seed=1, scale=0.05)
        (log,) = write_mcap_logs(sim.subset(np.arange(10)), tmp_path / "logs", seed=1)
    clean_out = tmp_path / "clean.h5"
    code, _, err = _convert(capsys, monkeypatch, log, clean_out)
    assert code == 0, err
    clean = load_dataset(clean_out)
    chunks = _chunk_offsets(log)
    assert len(chunks) >= 3
    offset, length = chunks[len(chunks) // 2]
    data = bytearray(log.read_bytes())
    data[offset + length - 100] ^= 0x10  # inside the chunk's compressed records
    log.write_bytes(bytes(data))

    out = tmp_path / "out.h5"
    code, _, err = _convert(capsys, monkeypatch, log, out)
    assert_bad_input(code, err, out, str(log), f"chunk at offset {offset}:", "--skip-bad")

    code, _, err = _convert(capsys, monkeypatch, log, out, "--skip-bad")
    assert code == 0, err
    kept = load_dataset(out)
    assert 0 < kept.n_samples < clean.n_samples
    assert f"chunk at offset {offset}" in err and "skipped" in err
    prov = kept.provenance
    assert prov["n_skipped"] >= 1 and any(f"chunk at offset {offset}" in r for r in prov["skipped"])
    # every sample kept is exactly the clean conversion's sample of the same trial
    by_trial = {(float(clean.angle[i]), tuple(clean.point[i])): i for i in range(clean.n_samples)}
    for j in range(kept.n_samples):
        i = by_trial[(float(kept.angle[j]), tuple(kept.point[j]))]
        np.testing.assert_array_equal(kept.image[j], clean.image[i])
        np.testing.assert_array_equal(kept.ft[j], clean.ft[i])
        np.testing.assert_array_equal(kept.tactile[j], clean.tactile[i])


def test_damaged_summary_is_an_error_or_set_aside(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    sim = simulate("sim-vtgp", seed=1, scale=0.05)
    (log,) = write_mcap_logs(sim.subset(np.arange(4)), tmp_path / "logs", seed=1)
    clean_out = tmp_path / "clean.h5"
    assert _convert(capsys, monkeypatch, log, clean_out)[0] == 0
    data = bytearray(log.read_bytes())
    data[-60] ^= 0x01  # in the summary offsets, just before the footer
    log.write_bytes(bytes(data))
    out = tmp_path / "out.h5"
    code, _, err = _convert(capsys, monkeypatch, log, out)
    assert_bad_input(code, err, out, str(log), "summary CRC mismatch")
    code, _, err = _convert(capsys, monkeypatch, log, out, "--skip-bad")
    assert code == 0 and "summary CRC mismatch" in err
    a, b = load_dataset(clean_out), load_dataset(out)
    for name in ("image", "ft", "tactile", "point", "angle", "config", "outcome"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
