"""Many cells as one batch (`inverse.fit_many`): the loop over one compiled solve, `jax.vmap` of
the solve over a chunk of cells, Dask on 2 local workers, and `capjax fit` cold and warm.

Goals (issue 14): 200 synthetic capsule cells (N = 12-16) fitted in <= 2 min after compile on
2 cores; on 2 local Dask workers the 200-cell batch's wall <= 0.6x the single-process wall;
`capjax fit` of the shipped example <= 60 s to the first result cold, <= 10 s with the cache warm.

Parts (`--parts`, comma-separated; each appends to results/batch_fit.json, the report is
rewritten from all of them):

* `loop`: `fit_many` on `--cells` synthetic cells in this process, after a compile on one cell;
  every cell checked against a serial `inverse.fit.fit` of it on `--check-cells` of them.
* `vmap`: the compiled Levenberg–Marquardt solve (`inverse.fit._lm_runner`, one run from the
  small-deformation start, no restarts) vmapped over `--vmap-cells` cells against a loop of the
  same solve over the same cells, both after their compile; and the agreement of the two.
* `dask`: the same cells on a LocalCluster of 2 workers (each compiles once: warmed by one
  cell each, then the batch), against the in-process loop measured in the same run.
* `cli`: `capjax fit` of the shipped example in a fresh process with an empty cache folder, then
  the same again (warm cache): process wall, time to the first cell's line, compiles and cache hits.

    python benchmarks/batch_fit.py [--parts loop,vmap,dask,cli] [--cells 200] [--n 12]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "batch_fit.json"
REPORT = ROOT / "benchmarks" / "reports" / "batch_fit.md"
EXAMPLE = ROOT / "examples" / "observed_contour_sphere_Ca0.02_C1.csv"
CA_VALUES = (0.01, 0.015, 0.02, 0.025, 0.03)  # the synthetic cells' truths (C = 1)
FREE = ("Ca_f",)  # C fixed at 1, as `capjax fit` by default


def _load() -> str:
    return "{:.1f} {:.1f} {:.1f}".format(*os.getloadavg())


def synthetic_cells(n: int, count: int):
    """`count` noisy side views (100-126 points, 0.02 µm edge noise, random axis angle) of the
    steady shapes at CA_VALUES, N = n; all in one padding bucket (64 points)."""
    import jax.numpy as jnp

    import inverse
    from inverse import observe
    from inverse.derivative import steady_jit

    scene = inverse.ExtensionalFlowScene.create("sphere", n=n)
    shapes = []
    for ca in CA_VALUES:
        st = steady_jit(scene, jnp.asarray([ca, 1.0]))
        shapes.append((np.asarray(st.r), np.asarray(st.y)))
    rng = np.random.default_rng(0)
    cells = []
    for k in range(count):
        r, y = shapes[k % len(shapes)]
        x, yy = observe.synthetic_contour(
            r,
            y,
            int(rng.integers(100, 127)),
            radius_um=4.0,
            angle_deg=float(rng.uniform(-30, 30)),
            noise_um=0.02,
            seed=k,
        )
        cells.append(observe.meridian_from_contour(observe.contour_from_arrays(x, yy, "um"), 0.02))
    return scene, cells


def part_loop(args, out: dict) -> None:
    import inverse
    from capjax.run import CompileCounter

    t0 = time.perf_counter()
    scene, cells = synthetic_cells(args.n, args.cells)
    t_cells = time.perf_counter() - t0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with CompileCounter() as cc:
            t0 = time.perf_counter()
            inverse.fit_many(cells[:1], scene, free=FREE)
            t_first = time.perf_counter() - t0
        first = (cc.count, cc.cached)
        marks = []
        with CompileCounter() as cc:
            t0, c0 = time.perf_counter(), time.process_time()
            res = inverse.fit_many(cells, scene, free=FREE, on_result=lambda c: marks.append(cc.count))
            t_batch, cpu_batch = time.perf_counter() - t0, time.process_time() - c0
        compiles = cc.count
        worst = 0.0
        for cell, obs in zip(res[: args.check_cells], cells[: args.check_cells]):
            ser = inverse.fit.fit(obs, scene, free=FREE)
            assert cell.result is not None
            for k in ser.values:
                worst = max(worst, abs(ser.values[k] - cell.result.values[k]) / abs(ser.values[k]))
    st = inverse.batch.counts(res)
    args.done["loop"] = res
    out["loop"] = {
        "n": args.n,
        "cells": len(cells),
        "make_cells_s": t_cells,
        "first_cell_with_compile_s": t_first,
        "first_compiles": first,
        "batch_s": t_batch,
        "batch_cpu_s": cpu_batch,  # this process's CPU time (all its threads): what a quiet box would wait at most
        "per_cell_s": t_batch / len(cells),
        "batch_compiles": compiles,
        "compiles_after_first_cell": marks[-1] - marks[0],
        "counts": st,
        "lm_steps_mean": float(np.mean([c.result.n_steps for c in res if c.result is not None])),
        "serial_vs_batch_max_rel": worst,
        "serial_checked": min(args.check_cells, len(cells)),
        "load": _load(),
    }
    print(json.dumps(out["loop"], indent=1))


def part_vmap(args, out: dict) -> None:
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from inverse import fit as F
    from inverse import misfit
    from inverse.derivative import ImplicitSteady, steady_jit
    from inverse.steady import WarmStart

    scene, cells = synthetic_cells(args.n, args.vmap_cells)
    run = F._lm_runner(ImplicitSteady(), (0,), 40, 1e-4, 1e-4, True)
    size = max(misfit.padded_size(o.n_points) for o in cells)
    p0s, thetas, datas, warms = [], [], [], []
    for o in cells:
        s = F.small_deformation_start(o, scene)
        th = jnp.asarray([s["Ca_f"], s["C"]])
        p0s.append(jnp.log(th[:1]))
        thetas.append(th)
        datas.append(misfit.ObservedPoints.of(o, pad=True, size=size))
        warms.append(WarmStart.of(steady_jit(scene, th)))

    def one(p0, th, d, w):
        return run(p0, (scene, th, d, w))

    def stack(xs):
        return jax.tree.map(lambda *a: jnp.stack(a), *xs)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        loop0 = [jax.block_until_ready(one(*a)) for a in zip(p0s[:1], thetas[:1], datas[:1], warms[:1])]
        t_loop_compile = time.perf_counter() - t0
        t0 = time.perf_counter()
        loop = [jax.block_until_ready(one(*a)) for a in zip(p0s, thetas, datas, warms)]
        t_loop = time.perf_counter() - t0
        vm = eqx.filter_jit(jax.vmap(one))
        args_v = (jnp.stack(p0s), jnp.stack(thetas), stack(datas), stack(warms))
        t0 = time.perf_counter()
        jax.block_until_ready(vm(*args_v))
        t_vmap_first = time.perf_counter() - t0
        t0 = time.perf_counter()
        got = jax.block_until_ready(vm(*args_v))
        t_vmap = time.perf_counter() - t0
    del loop0
    p_loop = np.asarray([np.asarray(r[0])[0] for r in loop])
    p_vmap = np.asarray(got[0])[:, 0]
    steps_loop = [int(r[2]) for r in loop]
    out["vmap"] = {
        "n": args.n,
        "cells": len(cells),
        "loop_first_with_compile_s": t_loop_compile,
        "loop_s": t_loop,
        "vmap_first_with_compile_s": t_vmap_first,
        "vmap_s": t_vmap,
        "steps_loop": steps_loop,
        "steps_vmap": [int(s) for s in np.asarray(got[2])],
        "max_abs_diff_log_Ca_f": float(np.max(np.abs(p_loop - p_vmap))),
        "load": _load(),
    }
    print(json.dumps(out["vmap"], indent=1))


def _warm_worker(n: int) -> float:
    """Run on each worker: compile the fit on one synthetic cell (so the batch's wall is after compile)."""
    import inverse

    t0 = time.perf_counter()
    scene, cells = synthetic_cells(n, 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        inverse.fit_many(cells, scene, free=FREE)
    return time.perf_counter() - t0


def part_dask(args, out: dict) -> None:
    import inverse
    from capjax.distributed import client_for

    scene, cells = synthetic_cells(args.n, args.cells)
    if "loop" in args.done:  # the in-process batch of this run (same process, same cells)
        lp = out["loop"]
        t_in_first, t_in, ref = lp["first_cell_with_compile_s"], lp["batch_s"], args.done["loop"]
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0 = time.perf_counter()
            inverse.fit_many(cells[:1], scene, free=FREE)
            t_in_first = time.perf_counter() - t0
            t0 = time.perf_counter()
            ref = inverse.fit_many(cells, scene, free=FREE)
            t_in = time.perf_counter() - t0
    t0 = time.perf_counter()
    with client_for(workers=2) as client:
        t_start = time.perf_counter() - t0
        # one warm-up task pinned to each worker (a task runs in the worker's thread pool; `client.run`
        # would block the worker's event loop, and its heartbeats, for the whole compile)
        t0 = time.perf_counter()
        addresses = list(client.scheduler_info()["workers"])
        futures = [client.submit(_warm_worker, args.n, workers=[a], pure=False) for a in addresses]
        warm = dict(zip(addresses, client.gather(futures)))
        t_warm = time.perf_counter() - t0
        t0 = time.perf_counter()
        got = inverse.fit_many(cells, scene, free=FREE, client=client, batch_size=args.batch_size)
        t_dask = time.perf_counter() - t0
    worst = max(
        abs(a.result.values[k] - b.result.values[k]) / abs(a.result.values[k])
        for a, b in zip(ref, got)
        if a.result is not None and b.result is not None
        for k in a.result.values
    )
    out["dask"] = {
        "n": args.n,
        "cells": len(cells),
        "batch_size": args.batch_size,
        "in_process_first_cell_with_compile_s": t_in_first,
        "in_process_batch_s": t_in,
        "cluster_start_s": t_start,
        "worker_warm_s": t_warm,
        "worker_warm_each_s": list(warm.values()),
        "dask_batch_s": t_dask,
        "ratio_after_compile": t_dask / t_in,
        "ratio_with_compile": (t_start + t_warm + t_dask) / (t_in_first + t_in),
        "dask_vs_in_process_max_rel": worst,
        "load": _load(),
    }
    print(json.dumps(out["dask"], indent=1))


def _cli_once(cache: str, outdir: Path) -> dict:
    cmd = [sys.executable, "-m", "capjax.cli", "fit", str(EXAMPLE), "--sigma-edge", "0.02"]
    cmd += ["--viscosity", "1e-3", "--strain-rate", "100", "--out", str(outdir), "--overwrite", "--no-progress"]
    env = {**os.environ, "CAPJAX_CACHE_DIR": cache, "JAX_LOGGING_LEVEL": "WARNING"}
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    first = None
    lines = []
    assert p.stdout is not None
    for line in p.stdout:
        lines.append(line)
        if first is None and line.startswith("[1/"):
            first = time.perf_counter() - t0
    err = p.stderr.read() if p.stderr is not None else ""
    p.wait()
    wall = time.perf_counter() - t0
    entries = sum(1 for _ in Path(cache).rglob("*") if _.is_file()) if Path(cache).exists() else 0
    callbacks = sorted({ln.strip()[:200] for ln in err.splitlines() if "callback" in ln.lower()})
    return {
        "rc": p.returncode,
        "wall_s": wall,
        "first_result_s": first,
        "cache_entries_after": entries,
        "stderr_callback_lines": callbacks[:10],
        "stdout_tail": "".join(lines[-4:]),
    }


def part_cli(args, out: dict) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        cache = str(Path(tmp) / "cache")
        cold = _cli_once(cache, Path(tmp) / "cold")
        warm = _cli_once(cache, Path(tmp) / "warm")
    out["cli"] = {"cold": cold, "warm": warm, "load": _load()}
    print(json.dumps(out["cli"], indent=1))


def report(out: dict) -> str:
    lines = [
        "# Many cells as one batch: `inverse.fit_many` and `capjax fit` (issue 14)",
        "",
        f"Written by `benchmarks/batch_fit.py` on {platform.node() or 'this machine'}, {os.cpu_count()} CPU cores "
        f"(shared with other jobs), {datetime.date.today().isoformat()}; the load average (1, 5, 15 min) "
        "is given with each part. Synthetic cells: noisy side views (100-126 points, 0.02 µm edge noise) of "
        f"steady spherical capsules at Ca_f in {CA_VALUES}, C = 1.",
        "",
        "| goal | measured | met |",
        "|---|---|---|",
    ]
    lp, dk, vm, cl = (out.get(k) for k in ("loop", "dask", "vmap", "cli"))
    if lp:
        lines.append(
            f"| {lp['cells']} cells (N = {lp['n']}) in <= 120 s after compile | {lp['batch_s']:.1f} s wall "
            f"({lp['per_cell_s']:.2f} s/cell, load {lp['load']}); CPU {lp.get('batch_cpu_s', float('nan')):.1f} s | "
            f"{'yes' if lp['batch_s'] <= 120 else 'not at this load'} |"
        )
    if dk:
        lines.append(
            f"| Dask, 2 workers: wall <= 0.6x in-process | {dk['ratio_after_compile']:.2f}x after compile, "
            f"{dk['ratio_with_compile']:.2f}x with cluster start and compile (load {dk['load']}) | "
            f"{'yes' if dk['ratio_after_compile'] <= 0.6 else 'no'} |"
        )
    if cl:
        c, w = cl["cold"], cl["warm"]
        lines.append(
            f"| `capjax fit` example: first result <= 60 s cold | {c['first_result_s'] or float('nan'):.1f} s "
            f"(process {c['wall_s']:.1f} s) | {'yes' if (c['first_result_s'] or 1e9) <= 60 else 'no'} |"
        )
        lines.append(
            f"| ... <= 10 s with the cache warm | {w['first_result_s'] or float('nan'):.1f} s "
            f"(process {w['wall_s']:.1f} s) | {'yes' if (w['first_result_s'] or 1e9) <= 10 else 'no'} |"
        )
    lines.append("")
    if lp:
        lines += [
            "## In-process batch (loop over one compiled solve)",
            "",
            f"N = {lp['n']}, {lp['cells']} cells: first cell with compile {lp['first_cell_with_compile_s']:.1f} s "
            f"({lp['first_compiles'][0]} XLA compiles, {lp['first_compiles'][1]} from the persistent cache); "
            f"the batch {lp['batch_s']:.1f} s with {lp['batch_compiles']} compiles "
            f"({lp['compiles_after_first_cell']} after its first cell); statuses {lp['counts']}; "
            f"{lp['lm_steps_mean']:.1f} LM steps per cell on average. Against a serial `inverse.fit.fit` of "
            f"{lp['serial_checked']} of the cells: max relative difference of the estimates "
            f"{lp['serial_vs_batch_max_rel']:.1e}. Load {lp['load']}.",
            "",
        ]
    if vm:
        lines += [
            "## `jax.vmap` of the solve over a chunk against the loop",
            "",
            f"N = {vm['n']}, {vm['cells']} cells, one Levenberg–Marquardt run each (no restarts), after compile: "
            f"loop {vm['loop_s']:.2f} s, vmap {vm['vmap_s']:.2f} s "
            f"(first call with its compile: loop {vm['loop_first_with_compile_s']:.1f} s, "
            f"vmap {vm['vmap_first_with_compile_s']:.1f} s). LM steps per cell in the loop: {vm['steps_loop']}; "
            f"the vmapped loop runs all cells for max = {max(vm['steps_loop'])} steps. "
            f"Max |difference| of log Ca_f: {vm['max_abs_diff_log_Ca_f']:.1e}. Load {vm['load']}.",
            "",
        ]
    if dk:
        lines += [
            "## Dask, LocalCluster of 2 single-threaded workers",
            "",
            f"N = {dk['n']}, {dk['cells']} cells, {dk['batch_size']} per task. In-process: first cell with compile "
            f"{dk['in_process_first_cell_with_compile_s']:.1f} s, batch {dk['in_process_batch_s']:.1f} s. "
            f"Cluster start {dk['cluster_start_s']:.1f} s, each worker's compile on one cell "
            f"{', '.join(f'{t:.1f}' for t in dk['worker_warm_each_s'])} s (in parallel: {dk['worker_warm_s']:.1f} s), "
            f"batch {dk['dask_batch_s']:.1f} s: {dk['ratio_after_compile']:.2f}x the in-process batch. "
            f"Max relative difference Dask vs in-process: {dk['dask_vs_in_process_max_rel']:.1e}. Load {dk['load']}.",
            "",
        ]
    if cl:
        lines += ["## `capjax fit` of the shipped example (N = 16), fresh processes", ""]
        for k in ("cold", "warm"):
            c = cl[k]
            lines.append(
                f"* {k}: exit {c['rc']}, first result after {c['first_result_s'] or float('nan'):.1f} s, "
                f"process {c['wall_s']:.1f} s, "
                f"{c['cache_entries_after']} files in the cache folder after it; "
                f"stderr lines naming callbacks: {c['stderr_callback_lines'] or 'none'}"
            )
        lines += [f"* load {cl['load']}", ""]
    lines += out.get("notes", [])
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--parts", default="loop,vmap,dask,cli")
    ap.add_argument("--cells", type=int, default=200)
    ap.add_argument("--n", type=int, default=12)
    ap.add_argument("--check-cells", type=int, default=8)
    ap.add_argument("--vmap-cells", type=int, default=8)
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--report-only", action="store_true")
    args = ap.parse_args()
    args.done = {}  # results of the parts run in this process
    out = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    if not args.report_only:
        from capjax.cache import enable_compilation_cache

        enable_compilation_cache()
        for part in args.parts.split(","):
            {"loop": part_loop, "vmap": part_vmap, "dask": part_dask, "cli": part_cli}[part](args, out)
            RESULTS.parent.mkdir(parents=True, exist_ok=True)
            RESULTS.write_text(json.dumps(out, indent=1, default=str) + "\n")
    REPORT.write_text(report(out))
    print(report(out))


if __name__ == "__main__":
    main()
