"""The persistent compilation cache: a scene run in a fresh process, cold (empty cache) then warm.

Runs `capjax run SCENE` as a user would, three times in new processes: with the cache off, into
an empty cache folder, and again with that folder filled. Prints the wall time of each whole
process, the run's own wall time and compile counts, and checks that the three results are
bitwise equal (every data variable but `wall_time`).

    python benchmarks/compile_cache.py [SCENE] [--n N]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import xarray as xr

ROOT = Path(__file__).resolve().parents[1]


def run(scene: Path, out: Path, cache: str, n: int | None) -> tuple[float, xr.Dataset]:
    cmd = [sys.executable, "-m", "capjax.cli", "--cache-dir", cache, "run", str(scene), "--out", str(out)]
    cmd += ["--no-figure", "--no-progress"] + ([] if n is None else ["--n", str(n)])
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(p.stdout + p.stderr)
    (nc,) = out.glob("*.nc")
    with xr.open_dataset(nc) as ds:
        return wall, ds.load()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default=str(ROOT / "examples" / "discocyte_extensional.toml"))
    ap.add_argument("--n", type=int, default=None)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        rows = []
        for label, cache in (("cache off", "off"), ("cold cache", str(tmp / "c")), ("warm cache", str(tmp / "c"))):
            wall, ds = run(Path(args.scene), tmp / label.replace(" ", "_"), cache, args.n)
            rows.append((label, wall, ds))
        ref = rows[0][2]
        print(f"scene {args.scene}, N = {ref.sizes['node'] - 1}, load {os.getloadavg()[0]:.1f}")
        print(f"{'':12} {'process wall s':>15} {'run wall s':>11} {'compiles':>9} {'from cache':>11} {'bitwise':>8}")
        for label, wall, ds in rows:
            variables = [k for k in ref.data_vars if k != "wall_time"]
            same = all(np.array_equal(ds[k].values, ref[k].values, equal_nan=True) for k in variables)
            a = ds.attrs
            print(
                f"{label:12} {wall:15.1f} {a['wall_time_s']:11.1f} {a['compiles']:9d} "
                f"{a.get('compiles_from_cache', 0):11d} {str(same):>8}"
            )


if __name__ == "__main__":
    main()
