"""Converter throughput and memory: ``python bench/convert.py [--scale S] [--trials N]``.

Prints, for ``vt convert ycbusr`` (sim-ycbusr written in the raw layout) and ``vt convert mcap``
(sim-vtgp written as ROS 2 logs, 640x480 rgb8 camera at 30 Hz, F/T and tactile at 100 Hz):

* samples per second and input MB per second, each next to the sha256 throughput over the same
  files measured in the same run (reading and hashing the bytes: a floor no converter beats).
  MCAP is measured on three logs: zstd chunks (the simulated frames compress about 20x, far
  more than a real camera's), uncompressed chunks (what ``ros2 bag record`` writes by default;
  an hour of 640x480 rgb8 at 15 Hz is about 50 GB), and zstd chunks whose frames carry a real
  sensor's noise (Gaussian, ``--camera-noise`` grey levels: zstd then reaches about 1.5x) and
  only the chunks' CRCs, as ``ros2 bag record`` writes them (no data-section CRC: every chunk's
  CRC is checked over its decompressed bytes), each with ``jobs`` 1 and 2 (``--jobs``: worker
  threads). MCAP rates are given in file bytes and in decompressed chunk bytes (the records
  the chunks hold, from the chunk index), with the compression ratio;
* the peak resident memory of a fresh process converting a log of N trials and the same trials
  with the arm idling at its viewpoint between them, camera streaming, so that the log is 4x as
  long (with ``--jobs 2``), and its rate (the idle log is what a camera streaming at 30 Hz
  throughout gives). The converter streams, so the two peaks should match (ratio near 1).

Machines here are shared and noisy: compare the ratios, not the absolute figures.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from vtdata.convert.ros2 import convert_mcap, write_mcap_logs
from vtdata.convert.ros2_writer import APPROACH_S, END_AFTER_MID_S, RETREAT_S, VIEW_S
from vtdata.convert.ycbusr import convert_ycbusr, write_raw_ycbusr
from vtdata.sim import simulate
from vtdata.store import file_sha256

# The child reads its own peak RSS from /proc (VmHWM): getrusage's ru_maxrss survives exec
# on Linux and would report the parent's peak.
_CHILD = """
import json, sys, time
def hwm_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
from vtdata.convert.ros2 import convert_mcap
before = hwm_mb()
t = time.perf_counter()
r = convert_mcap(sys.argv[1], sys.argv[2], jobs=int(sys.argv[3]))
print(json.dumps({"seconds": time.perf_counter() - t, "n_samples": r.n_samples,
                  "rss_before_mb": before, "peak_rss_mb": hwm_mb()}))
"""


def _files(root: Path) -> list[Path]:
    return [p for p in sorted(root.rglob("*")) if p.is_file()]


def _hash_rate(files: list[Path]) -> float:
    """MB/s of sha256 over ``files`` (warm page cache, like the converter's own read)."""
    t = time.perf_counter()
    n = 0
    for f in files:
        file_sha256(f)
        n += f.stat().st_size
    return n / 1e6 / (time.perf_counter() - t)


def _throughput(label: str, n_samples: int, n_bytes: int, seconds: float, ref: float) -> None:
    mb_s = n_bytes / 1e6 / seconds
    print(
        f"{label}: {n_samples} samples, {n_bytes / 1e6:.1f} MB in {seconds:.2f} s ="
        f" {n_samples / seconds:.0f} samples/s, {mb_s:.1f} MB/s"
        f" (sha256 over the same files: {ref:.0f} MB/s; ratio {mb_s / ref:.3f})"
    )


def _decompressed_bytes(files: list[Path]) -> int:
    """Bytes of the records inside the files' chunks, uncompressed (from the chunk index)."""
    n = 0
    for f in files:
        with open(f, "rb") as fh:
            summary = make_reader(fh).get_summary()
        assert summary is not None
        n += sum(ci.uncompressed_size for ci in summary.chunk_indexes)
    return n


def _duration_s(files: list[Path]) -> float:
    """Seconds of log time the files span (from their summaries)."""
    start, end = None, None
    for f in files:
        with open(f, "rb") as fh:
            summary = make_reader(fh).get_summary()
        assert summary is not None and summary.statistics is not None
        st = summary.statistics
        start = st.message_start_time if start is None else min(start, st.message_start_time)
        end = st.message_end_time if end is None else max(end, st.message_end_time)
    return 0.0 if start is None or end is None else (end - start) / 1e9


def _peak_rss(log_dir: Path, out: Path, jobs: int) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(Path(__file__).resolve().parents[1]), env.get("PYTHONPATH", "")]
    )
    res = subprocess.run(
        [sys.executable, "-c", _CHILD, str(log_dir), str(out), str(jobs)],
        capture_output=True,
        text=True,
        check=True,
        env=env,
    )
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=0.1, help="simulator scale (default 0.1)")
    ap.add_argument(
        "--trials", type=int, default=30, help="trials in the 1x memory log (default 30)"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--trials-per-file", type=int, default=100, help="MCAP trials per file (default 100)"
    )
    ap.add_argument(
        "--plain-trials",
        type=int,
        default=200,
        help="trials in the uncompressed MCAP log (default 200, about 0.6 GB)",
    )
    ap.add_argument(
        "--noise-trials",
        type=int,
        default=100,
        help="trials in the MCAP log with camera noise (default 100, about 0.2 GB)",
    )
    ap.add_argument(
        "--camera-noise",
        type=float,
        default=2.0,
        help="grey levels of camera noise in that log (standard deviation, default 2)",
    )
    ap.add_argument("--jobs", type=int, default=2, help="--jobs for the memory runs (default 2)")
    args = ap.parse_args()
    # other jobs on the machine slow every figure: say how busy it was
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))

    with tempfile.TemporaryDirectory(prefix="vt-bench-convert-") as tmp_name:
        tmp = Path(tmp_name)

        sim = simulate("sim-ycbusr", seed=args.seed, scale=args.scale)
        raw = write_raw_ycbusr(sim, tmp / "raw")
        ref = _hash_rate(_files(raw))
        t = time.perf_counter()
        r = convert_ycbusr(raw, tmp / "ycbusr.h5")
        _throughput("convert ycbusr", r.n_samples, r.n_input_bytes, time.perf_counter() - t, ref)

        sim = simulate("sim-vtgp", seed=args.seed, scale=args.scale)
        logs = tmp / "logs"
        t = time.perf_counter()
        write_mcap_logs(sim, logs, seed=args.seed, trials_per_file=args.trials_per_file)
        write_s = time.perf_counter() - t
        print(f"write_mcap_logs: {sim.n_samples} trials in {write_s:.2f} s")
        plain = tmp / "plain"
        part = sim.subset(np.arange(min(sim.n_samples, args.plain_trials)))
        write_mcap_logs(
            part, plain, seed=args.seed, trials_per_file=args.trials_per_file, compression="none"
        )
        noisy = tmp / "noisy"
        write_mcap_logs(
            sim.subset(np.arange(min(sim.n_samples, args.noise_trials))),
            noisy,
            seed=args.seed,
            trials_per_file=args.trials_per_file,
            camera_noise=args.camera_noise,
            data_crc=False,
        )
        for label, d in (
            ("zstd chunks", logs),
            ("uncompressed chunks", plain),
            (f"zstd chunks, camera noise {args.camera_noise:g}, chunk CRCs only", noisy),
        ):
            files = _files(d)
            ref = _hash_rate(files)
            records = _decompressed_bytes(files)
            for jobs in (1, 2):
                t, cpu = time.perf_counter(), time.process_time()
                r = convert_mcap(d, tmp / "mcap.h5", jobs=jobs)
                seconds, cpu = time.perf_counter() - t, time.process_time() - cpu
                name = f"convert mcap, {label}, --jobs {jobs}"
                _throughput(name, r.n_samples, r.n_input_bytes, seconds, ref)
                # CPU time, all threads: what other jobs on the machine change least
                print(
                    f"  decompressed: {records / 1e6:.1f} MB ({records / r.n_input_bytes:.2f}x the"
                    f" file bytes) = {records / 1e6 / seconds:.1f} MB/s; CPU {cpu:.2f} s ="
                    f" {r.n_input_bytes / 1e6 / cpu:.1f} MB of file per CPU-second"
                )
        shutil.rmtree(plain)
        shutil.rmtree(noisy)

        # Memory, two ways of making a log 4x as long: 4x the trials (the output grows by
        # one 88x88 image and a few numbers per trial), and the same trials with the arm
        # idling at its viewpoint between them, camera streaming (same output).
        mean_mid = 0.5 * (1.0 + 0.5)  # grasps and pushes
        trial_s = VIEW_S + APPROACH_S + mean_mid + END_AFTER_MID_S + RETREAT_S
        n = min(args.trials, sim.n_samples // 4)
        cases = {
            "trials 1x": (sim.subset(np.arange(n)), 0.0),
            "trials 4x": (sim.subset(np.arange(4 * n)), 0.0),
            "idle 1x": (sim.subset(np.arange(n)), 0.0),
            "idle 4x": (sim.subset(np.arange(n)), 3 * trial_s),
        }
        peaks = {}
        for label, (part, idle) in cases.items():
            d = tmp / label.replace(" ", "_")
            if label == "idle 1x":
                d = tmp / "trials_1x"  # the same log
            else:
                write_mcap_logs(part, d, seed=args.seed, idle_s=idle)
            files = sorted(d.glob("*.mcap"))
            size = sum(f.stat().st_size for f in files)
            res = _peak_rss(d, tmp / (d.name + ".h5"), args.jobs)
            peaks[label] = res
            mb_s = size / 1e6 / res["seconds"]
            print(
                f"{label}: {part.n_samples} trials, {_duration_s(files):.0f} s of log,"
                f" {size / 1e6:.1f} MB: peak RSS {res['peak_rss_mb']:.0f} MB (after imports"
                f" {res['rss_before_mb']:.0f} MB), {res['seconds']:.1f} s = {mb_s:.1f} MB/s"
                f" (sha256: {_hash_rate(files):.0f} MB/s)"
            )
        for kind in ("trials", "idle"):
            r1, r4 = peaks[f"{kind} 1x"], peaks[f"{kind} 4x"]
            print(
                f"{kind} 4x / 1x: peak RSS {r4['peak_rss_mb'] / r1['peak_rss_mb']:.2f}x (growth"
                f" during conversion {r1['peak_rss_mb'] - r1['rss_before_mb']:.0f} MB ->"
                f" {r4['peak_rss_mb'] - r4['rss_before_mb']:.0f} MB)"
            )

    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))


if __name__ == "__main__":
    main()
