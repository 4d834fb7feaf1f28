"""A sweep of Ca_f values of the main job as one batch, against single runs (issue 14's goal:
"wall per case <= 1/4 of a single run's").

Runs, each as a fresh `capjax` process as a user would, with one compilation cache folder:

1. `capjax run SCENE` twice (the first fills the cache for the single run's programs; the
   second, warm, is the reference a user waits for on a later run);
2. `capjax sweep SCENE --vary Ca_f=LO:HI:CASES` in one process (one vmapped batch), twice:
   cold (the batch program compiled) and warm (loaded from the cache);
3. the same sweep on a LocalCluster of 2 Dask workers (`--workers 2`), one chunk each.

Prints the process walls, the wall per case against the single run's, the cases' steps and
statuses, and the largest difference between the in-process and the Dask results. Writes `benchmarks/reports/sweep.md`.

    python benchmarks/sweep.py [--t-end T] [--n N] [--cases 32] [--no-dask]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import xarray as xr

ROOT = Path(__file__).resolve().parents[1]
MAIN = ROOT / "examples" / "discocyte_extensional.toml"
REPORT = ROOT / "benchmarks" / "reports" / "sweep.md"
NOTES = """## Reading it

- *process wall*: the whole `capjax` process (import, model builds, compile or cache load,
  integration, output), as a user waits for it; *per case / single run*: the sweep's process wall
  over the number of cases, against the warm single run (the goal: <= 1/4).
- The batch's cost is one vmapped loop per segment, which runs as many steps as the case that
  needs most in that segment, each step doing every case's work (a finished case's lanes are
  carried along): it grows with the cases' largest step count, while a single run's wall on this
  box is mostly the fixed start (import, loading the compiled programs). A longer `t_end`
  therefore moves the ratio towards (batch step work) / (single step work), not towards 1/32.
- With Dask, each worker compiles (or loads) the batch program for its chunk shape (16 cases here,
  another program than the in-process 32), and the two workers share the box's 2 cores with
  everything else, so they cannot beat the in-process batch on this machine; they are for more
  machines (`--scheduler`).
"""


def capjax(cache: Path, *args: str) -> tuple[float, str]:
    """Run `python -m capjax.cli --cache-dir CACHE ARGS...`; (process wall, output)."""
    cmd = [sys.executable, "-m", "capjax.cli", "--cache-dir", str(cache), *args]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
    wall = time.perf_counter() - t0
    if p.returncode not in (0, 3):
        raise SystemExit(f"{' '.join(cmd)} exited {p.returncode}:\n{p.stdout}\n{p.stderr}")
    return wall, p.stdout


def scene_file(tmp: Path, t_end: float | None) -> Path:
    """The main job, with a shorter end time if asked (the [run] table's t_end replaced)."""
    if t_end is None:
        return MAIN
    text = re.sub(r"(?m)^t_end\s*=.*$", f"t_end = {t_end}", MAIN.read_text())
    path = tmp / MAIN.name
    path.write_text(text)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--t-end", type=float, default=None, help="shorter end time for both sides (default: 100)")
    ap.add_argument("--n", type=int, default=None, help="N for both sides (default: the scene's 32)")
    ap.add_argument("--cases", type=int, default=32)
    ap.add_argument("--lo", type=float, default=0.025)
    ap.add_argument("--hi", type=float, default=0.2)
    ap.add_argument("--no-dask", action="store_true")
    args = ap.parse_args()
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cache = tmp / "cache"
        scene = scene_file(tmp, args.t_end)
        n = [] if args.n is None else ["--n", str(args.n)]
        common = ["--no-progress", *n]
        single = []
        for i in range(2):
            wall, _ = capjax(cache, "run", str(scene), "--out", str(tmp / f"single{i}"), "--no-figure", *common)
            single.append(wall)
        (nc,) = (tmp / "single1").glob("*.nc")
        with xr.open_dataset(nc) as ds:
            ref = ds.load()
        vary = f"Ca_f={args.lo}:{args.hi}:{args.cases}"
        rows = []
        runs = [("batch, in-process, cold", []), ("batch, in-process, warm", [])]
        if not args.no_dask:
            runs.append(("batch, 2 Dask workers", ["--workers", "2"]))
        for k, (label, extra) in enumerate(runs):
            out = tmp / f"sweep{k}"
            wall, text = capjax(cache, "sweep", str(scene), "--vary", vary, "--out", str(out), *common, *extra)
            (snc,) = out.glob("*_sweep.nc")
            with xr.open_dataset(snc) as ds:
                sw = ds.load()
            rows.append((label, wall, sw))
    load1 = os.getloadavg()
    N = ref.sizes["node"] - 1
    lines = [
        f"scene {MAIN.name}, N = {N}, t_end = {args.t_end or 100:g}, {args.cases} cases Ca_f = {args.lo}..{args.hi}",
        f"load average (1, 5, 15 min) before {load0[0]:.1f} {load0[1]:.1f} {load0[2]:.1f}, "
        f"after {load1[0]:.1f} {load1[1]:.1f} {load1[2]:.1f}; {os.cpu_count()} CPUs",
        "",
        "| run | process wall s | wall per case s | per case / single run | compiles | failed cases |",
        "|---|---:|---:|---:|---:|---:|",
        f"| single `capjax run`, cold cache | {single[0]:.1f} | {single[0]:.1f} | {single[0] / single[1]:.2f} | | |",
        f"| single `capjax run`, warm cache | {single[1]:.1f} | {single[1]:.1f} | 1.00 | {ref.attrs['compiles']} | |",
    ]
    for label, wall, sw in rows:
        per = wall / args.cases
        lines.append(
            f"| `capjax sweep`, {label} | {wall:.1f} | {per:.2f} | {per / single[1]:.3f} | "
            f"{sw.attrs['compiles']} | {sw.attrs['cases_failed']} |"
        )
    lines.append("")
    lines.append(
        f"single run: {ref.attrs['num_steps']} steps to t = {float(ref.attrs['t_final']):.4g} ({ref.attrs['status']})"
    )
    for label, _, sw in rows:
        st = [str(s) for s in sw.status.values]
        lines.append(
            f"{label}: steps per case {int(sw.num_steps.min())}..{int(sw.num_steps.max())}, statuses "
            + ", ".join(f"{s} x{st.count(s)}" for s in sorted(set(st)))
            + f"; in-file wall {sw.attrs['wall_time_s']:.1f} s, compile {sw.attrs['compile_time_s']:.1f} s"
        )
    if len(rows) == 3:
        a, b = rows[1][2], rows[2][2]
        diff = max(float(np.nanmax(np.abs(a[k].values - b[k].values))) for k in ("r", "y", "deformation"))
        why = "bitwise" if diff == 0 else "two batch shapes are two programs, rounded apart in the last bits"
        lines.append(
            f"in-process against Dask: max |difference| in r, y, D = {diff:.1e} (chunks of {a.attrs['batch_size']} "
            f"against {b.attrs['batch_size']} cases; {why})"
        )
    text = "\n".join(lines)
    print(text)
    REPORT.write_text(
        "# Sweep: 32 Ca_f values of the main job as one batch\n\n"
        "`python benchmarks/sweep.py` (see its docstring): each line is a fresh `capjax` process sharing one\n"
        "compilation cache folder; the single run is measured twice (cold, then warm: the reference).\n\n"
        + text
        + "\n\n"
        + NOTES
    )
    print(f"wrote {REPORT}")


if __name__ == "__main__":
    main()
