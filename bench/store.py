"""What the dataset checksums cost: ``python bench/store.py [--scale S]``.

Writes sim-vtgp (``--scale 1``: the built-in dataset, 5676 samples) and prints, each as a median
of a few runs in this process:

* ``open_dataset`` (what ``vt info``, ``vt card`` and ``vt split`` open with) and
  ``load_dataset`` (what training and evaluation load with), each beside the time its checksum
  checks take (sha256 of the fields it reads and of the attributes), so the share is measured
  in the same run;
* ``vt info FILE`` in a fresh process (start-up and imports included), beside the same
  checksums.

Machines here are shared and noisy: compare the shares, not the absolute figures.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import h5py

from vtdata import schema as S
from vtdata.sim import simulate
from vtdata.store import _attr, _check_sums, load_dataset, open_dataset, write_dataset


def _median_s(fn: Callable[[], object], n: int) -> float:
    times = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=1.0, help="simulator scale (default 1)")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="vt-bench-store-") as tmp:
        path = Path(tmp) / "sim-vtgp.h5"
        write_dataset(simulate("sim-vtgp", seed=0, scale=args.scale), path)
        size_mb = path.stat().st_size / 1e6
        with h5py.File(path) as h:
            attrs = {k: _attr(v) for k, v in h.attrs.items()}
            cells_attr = h[S.OBJECT_NAME.path].attrs.get(S.OBJECTS_CELLS_ATTR)
            cells = None if cells_attr is None else str(_attr(cells_attr))
            arrays = {f.path: h[f.path][()] for f in S.FIELDS if f.path in h}
        large = (S.IMAGE.path, S.MASK.path)
        small = {k: v for k, v in arrays.items() if k not in large}
        n = arrays[S.IMAGE.path].shape[0]
        print(f"{path.name}: {n} samples, {size_mb:.1f} MB on disk")

        def sums(which: dict) -> Callable[[], None]:
            return lambda: _check_sums(path, attrs, cells, which)

        for label, read, fields in (
            ("open_dataset", lambda: open_dataset(path), small),
            ("load_dataset", lambda: load_dataset(path), arrays),
        ):
            total = _median_s(read, args.repeat)
            check = _median_s(sums(fields), args.repeat)
            print(
                f"{label}: {total * 1e3:.0f} ms, of which checksums {check * 1e3:.0f} ms"
                f" ({100 * check / total:.1f} %)"
            )
        cmd = [sys.executable, "-m", "vtcli.app", "info", str(path)]
        info = _median_s(lambda: subprocess.run(cmd, capture_output=True, check=True), 3)
        check = _median_s(sums(small), args.repeat) + _median_s(sums(arrays), args.repeat)
        print(
            f"vt info (fresh process): {info:.2f} s, of which checksums {check * 1e3:.0f} ms"
            f" ({100 * check / info:.1f} %)"
        )


if __name__ == "__main__":
    main()
