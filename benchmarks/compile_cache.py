"""Time to answer of `capjax run` in a fresh process: cache off, cold, warm, warm with stored exports.

Runs `capjax run SCENE` as a user would, in new processes, for each scene (default: the main job
`examples/discocyte_extensional.toml` and the drop scene `examples/drop_taylor.toml`):

- `cache off`: no persistent compilation cache, nothing stored (`--cache-dir off`);
- `cold`: an empty cache folder (compiles, stores the programs and the exports);
- `warm, no exports`: the compiled programs cached, the stored exports deleted (traces the solve
  again, as every warm start did before `capjax.cache.StoredFunction`);
- `warm`: programs and stored exports (traces nothing of the solve).

For each it prints the process wall and CPU time (user + sys of the child, as `/usr/bin/time`
reports), the run's own wall time, its compile time split into trace / lower / XLA, the run time
(wall less compile), the compile counts, and whether the result equals the first row's bit for bit
(every data variable but `wall_time`). `--convergence` also runs the drop scene at several N in
one process and reports the relative error of D against N = 64. Writes
benchmarks/reports/compile_cache.md.

    python benchmarks/compile_cache.py [SCENE ...] [--n N] [--convergence]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import xarray as xr

ROOT = Path(__file__).resolve().parents[1]
REPORT = ROOT / "benchmarks" / "reports" / "compile_cache.md"
SCENES = [ROOT / "examples" / "discocyte_extensional.toml", ROOT / "examples" / "drop_taylor.toml"]
MODES = ("cache off", "cold", "warm, no exports", "warm")
TARGET = 2.4e-4  # relative error in D of the C++ code's n = 100 mesh (issue 14)
CPP_CPU_S = 240.0  # that code's CPU time at n = 100, as the issue reports it (the code is not available here)
NOTES = """## What a run compiles, and what is left of the wait

- With nothing cached a run compiles: about 31-36 small eager operations of the model's build (the
  rest shape's geometry, the quadrature plan's arrays: 20-60 ms each), the snapshot and the
  segment function (traced once each into a `jax.export`, stored in `CACHE/exports/`), and two
  scalar operations (`convert_element_type` of a bool, `bitwise_or`) that diffrax evaluates on
  concrete values while its solve is traced. None after the first segment.
- Warm, with the stored exports, nothing of the solve is traced (the two programs are read in a
  few ms each) and every compile, the small ones included, is loaded from the cache (the cache now
  stores programs of any compile time: `enable_compilation_cache(min_compile_time_s=0)`); of the two
  scalar operations `bitwise_or` is gone with the trace, `convert_element_type` stays (the status
  decode after a segment compiles it too): 39 compiles.
- What is left: importing JAX, capjax and xarray (2-3 s on a quiet box, much more under load),
  lowering and loading the ~36 small build operations, and the integration itself (the main job's
  N = 32 solve is several seconds of CPU on its own).
"""


def run(scene: Path, out: Path, cache: str, n: int | None) -> tuple[float, float, xr.Dataset, str]:
    """(process wall s, process CPU s, result, stdout) of one `capjax run` in a new process."""
    cmd = [sys.executable, "-m", "capjax.cli", "--cache-dir", cache, "run", str(scene), "--out", str(out)]
    cmd += ["--no-figure", "--no-progress"] + ([] if n is None else ["--n", str(n)])
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if p.returncode != 0:
        raise SystemExit(p.stdout + p.stderr)
    (nc,) = out.glob("*.nc")
    with xr.open_dataset(nc) as ds:
        return wall, cpu, ds.load(), p.stdout


def modes(scene: Path, tmp: Path, n: int | None) -> list[tuple[str, float, float, xr.Dataset]]:
    folder = tmp / f"cache_{scene.stem}"
    rows = []
    for mode in MODES:
        if mode == "warm, no exports":
            shutil.rmtree(folder / "exports", ignore_errors=True)
        wall, cpu, ds, _ = run(scene, tmp / f"{scene.stem}_{mode.replace(', ', '_').replace(' ', '_')}",
                               "off" if mode == "cache off" else str(folder), n)  # fmt: skip
        rows.append((mode, wall, cpu, ds))
    return rows


def table(scene: Path, rows) -> list[str]:
    ref = rows[0][3]
    variables = [k for k in ref.data_vars if k != "wall_time"]
    lines = [
        f"**{scene.name}**, N = {ref.sizes['node'] - 1}, final D = {float(ref.deformation[-1]):.7g}",
        "",
        "| | process wall s | process CPU s | run_scene wall s | compile s | trace | lower | XLA | run s "
        "| compiles | from cache | exports loaded | bitwise |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for mode, wall, cpu, ds in rows:
        a = ds.attrs
        same = all(np.array_equal(ds[k].values, ref[k].values, equal_nan=True) for k in variables)
        lines.append(
            f"| {mode} | {wall:.1f} | {cpu:.1f} | {a['wall_time_s']:.1f} | {a['compile_time_s']:.1f} "
            f"| {a['compile_trace_s']:.1f} | {a['compile_lower_s']:.1f} | {a['compile_xla_s']:.1f} "
            f"| {a['run_time_s']:.1f} | {a['compiles']} | {a['compiles_from_cache']} | {a['exports_loaded']} | {same} |"
        )
    return lines


def convergence(scene: Path, ns: list[int]) -> tuple[list[str], int | None]:
    """D at each N (one process, cache on), its relative error against the largest N; the smallest
    N within `TARGET`."""
    code = (
        "import sys; from capjax.cache import enable_compilation_cache; enable_compilation_cache()\n"
        "from capjax.scene import Scene; from capjax.run import run_scene\n"
        f"sc = Scene.from_toml({str(scene)!r})\n"
        "for n in map(int, sys.argv[1:]):\n"
        "    d = run_scene(sc.replace(shape={'n': n})).dataset\n"
        "    print(n, repr(float(d.deformation[-1])), float(d.time[-1]), d.attrs['num_steps'], flush=True)\n"
    )
    p = subprocess.run([sys.executable, "-c", code, *map(str, ns)], capture_output=True, text=True, check=True)
    rows = [line.split() for line in p.stdout.splitlines()]
    d = {int(r[0]): float(r[1]) for r in rows}
    ref = d[max(d)]
    lines = [f"| N | D at t_end | relative error vs N = {max(d)} | steps |", "|---|---|---|---|"]
    best = None
    for r in rows:
        err = abs(d[int(r[0])] - ref) / abs(ref)
        if int(r[0]) != max(d) and err <= TARGET and best is None:
            best = int(r[0])
        lines.append(f"| {r[0]} | {d[int(r[0])]:.9f} | {err:.2e} | {r[3]} |")
    return lines, best


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("scenes", nargs="*", default=[str(s) for s in SCENES])
    ap.add_argument("--n", type=int, default=None)
    ap.add_argument("--convergence", action="store_true", help="also the drop scene's D against N")
    args = ap.parse_args()
    load = os.getloadavg()
    report = [
        "# Time to answer of `capjax run` in a fresh process (benchmarks/compile_cache.py)",
        "",
        f"{os.cpu_count()} cores, load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} at the start. "
        "Each row is a new process; process wall and CPU (user + sys) include importing JAX and capjax. "
        "`compile` = trace (or loading the stored exports) + lower + XLA (overlaps counted once), "
        "`run` = run_scene's wall less compile.",
        "",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        for scene in map(Path, args.scenes):
            rows = modes(scene, Path(tmp), args.n)
            lines = table(scene, rows)
            print("\n".join(lines) + "\n", flush=True)
            report += lines + [""]
    if args.convergence:
        lines, best = convergence(SCENES[1], [8, 10, 12, 14, 16, 20, 24, 32, 64])
        print("\n".join(lines), f"\nsmallest N within {TARGET:g}: {best}", flush=True)
        report += ["## Drop scene: D against N", "", *lines, "", f"Smallest N within {TARGET:g} relative: {best}."]
    report += ["", NOTES]
    report += [
        "",
        f"Load at the end: {os.getloadavg()[0]:.1f}. The C++ code's {CPP_CPU_S:.0f} s CPU at n = 100 is the "
        "issue's number; that code is not available here to rerun.",
    ]
    REPORT.write_text("\n".join(report) + "\n")
    print(f"wrote {REPORT}")


if __name__ == "__main__":
    main()
