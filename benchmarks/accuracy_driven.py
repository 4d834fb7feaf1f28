"""Accuracy-driven N (`run.accuracy`) against fixed N: the shape error each reaches and its cost.

    python benchmarks/accuracy_driven.py [--scene examples/discocyte_extensional.toml] [--accuracy 1e-4]
                                         [--fixed 48 64 96] [--reference 96]

For the scene (default: the main job), one run with `run.accuracy` (N chosen and refined by capjax,
`capjax.integrate.accuracy`) and one run per fixed N at the *same* tolerances (those the accuracy asks
for: rtol = a/100, atol = a/1e4, steady test a/20), all in this process one after the other (compile
time listed apart: the runs' `compile_time_s`). Errors against a reference trajectory at N =
`--reference` with rtol = 1e-8 (cached in benchmarks/results/accuracy_driven_reference_<scene>.json):
the largest node distance over the snapshots both have (after spectral resampling onto the
reference's nodes, as benchmarks/convergence_discocyte.py), and that of the final (steady) state.

Writes benchmarks/reports/accuracy_driven.md, benchmarks/results/accuracy_driven.json and
benchmarks/figures/accuracy_driven.png (error against run time)."""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from datetime import date
from pathlib import Path

import jax
import numpy as np

from capjax.geometry import spectral
from capjax.run import run_scene
from capjax.scene import Scene

ROOT = Path(__file__).resolve().parents[1]


def on_nodes(r, y, n_ref):
    th = spectral.nodes(n_ref)
    if len(r) - 1 == n_ref:
        return np.asarray(r), np.asarray(y)
    return (
        np.asarray(spectral.evaluate(np.asarray(r), spectral.ODD, th)),
        np.asarray(spectral.evaluate(np.asarray(y), spectral.EVEN, th)),
    )


def record(res) -> dict:
    ds = res.dataset
    a = ds.attrs
    return {
        "status": str(res.status),
        "t_final": float(res.t_final),
        "steps": int(a["num_steps"]),
        "run_s": float(res.run_time_s),
        "compile_s": float(res.compile_time_s),
        "wall_s": float(res.wall_time_s),
        "t": ds["time"].values.tolist(),
        "r": ds["r"].values.tolist(),
        "y": ds["y"].values.tolist(),
        "n_final": int(a.get("resolution_final", ds.sizes["node"] - 1)),
        "refinements": json.loads(a.get("refinements", "[]")),
        "estimate": a.get("accuracy_estimate"),
        "steps_discarded": int(a.get("steps_discarded", 0)),
        "D_final": float(ds["deformation"].values[-1]),
    }


def errors(run: dict, ref: dict) -> tuple[float, float, float]:
    """(largest error over the common snapshots, its time, error of the final state)."""
    n_ref = len(ref["r"][0]) - 1
    t_ref = np.asarray(ref["t"])
    worst, when = 0.0, 0.0
    for t, r, y in zip(run["t"], run["r"], run["y"]):
        j = int(np.argmin(np.abs(t_ref - t)))
        if abs(t_ref[j] - t) > 1e-9:
            continue
        rr, yy = on_nodes(r, y, n_ref)
        e = float(np.max(np.hypot(rr - np.asarray(ref["r"][j]), yy - np.asarray(ref["y"][j]))))
        if e > worst:
            worst, when = e, t
    rr, yy = on_nodes(run["r"][-1], run["y"][-1], n_ref)
    final = float(np.max(np.hypot(rr - np.asarray(ref["r"][-1]), yy - np.asarray(ref["y"][-1]))))
    return worst, when, final


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", default=str(ROOT / "examples" / "discocyte_extensional.toml"))
    p.add_argument("--accuracy", type=float, default=1e-4)
    p.add_argument("--fixed", type=int, nargs="*", default=[48, 64, 96])
    p.add_argument("--reference", type=int, default=96, help="N of the reference; 0: none (costs only)")
    p.add_argument("--tag", default="", help="suffix of the report, results and figure names")
    args = p.parse_args(argv)
    base = Scene.from_toml(args.scene)
    acc = base.replace(run={"accuracy": args.accuracy})
    opts = acc.run.accuracy_target().tolerances(acc.run.solve_options())
    tols = {"rtol": opts.rtol, "atol": opts.atol, "steady_tol": opts.steady_tol}
    results = ROOT / "benchmarks" / "results"
    results.mkdir(parents=True, exist_ok=True)
    ref_file = results / f"accuracy_driven_reference_{base.name}_N{args.reference}.json"
    if args.reference == 0:
        ref = None
    elif ref_file.exists():
        ref = json.loads(ref_file.read_text())
    else:
        print(f"reference: N = {args.reference}, rtol 1e-8 ...", flush=True)
        ref_scene = base.replace(
            shape={"n": args.reference}, run={"rtol": 1e-8, "atol": 1e-10, "steady_tol": min(tols["steady_tol"], 1e-6)}
        )
        ref = record(run_scene(ref_scene))
        ref_file.write_text(json.dumps(ref))
    rows = []
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    run = record(run_scene(acc))
    rows.append(("accuracy", run))
    print(f"accuracy {args.accuracy:g}: {run['status']} N -> {run['n_final']}, run {run['run_s']:.1f} s", flush=True)
    for n in args.fixed:
        r = record(run_scene(base.replace(shape={"n": n}, run=tols)))
        rows.append((f"N = {n}", r))
        print(f"N = {n}: {r['status']}, run {r['run_s']:.1f} s", flush=True)
    load1 = os.getloadavg()[0]
    table = []
    for name, r in rows:
        worst, when, final = errors(r, ref) if ref is not None else (math.nan, math.nan, math.nan)
        table.append(
            {
                "case": name,
                **{k: v for k, v in r.items() if k not in ("t", "r", "y")},
                "err_traj": worst,
                "err_traj_t": when,
                "err_final": final,
            }
        )
    (results / f"accuracy_driven{args.tag}.json").write_text(
        json.dumps({"scene": base.name, "accuracy": args.accuracy, "tolerances": tols, "rows": table}, indent=1)
    )
    lines = [
        "# Accuracy-driven N against fixed N",
        "",
        f"`python benchmarks/accuracy_driven.py`, {date.today()}, {platform.machine()} CPU, jax {jax.__version__}, "
        f"load {load0:.1f} -> {load1:.1f} (2 cores; {time.perf_counter() - t0:.0f} s for the runs below, one after "
        f"another in one process). Scene `{base.name}`; run.accuracy = {args.accuracy:g}; every run at rtol = "
        f"{tols['rtol']:g}, atol = {tols['atol']:g}, steady test {tols['steady_tol']:g} (what the accuracy asks for). "
        + (
            f"Errors: largest node distance against N = {args.reference} at rtol 1e-8, over the common snapshots "
            "(trajectory) and of the final state."
            if ref is not None
            else "No reference run (costs only: errors nan)."
        ),
        "",
        "| run | status | N at the end | refinements | steps (discarded) | run (s) | compile (s) | "
        "error, trajectory (at t) | error, final | estimate |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in table:
        path = " ".join(f"{x['from_n']}->{x['n']}@{x['t']:g}" for x in row["refinements"]) or "-"
        est = "-" if row["estimate"] is None else f"{row['estimate']:.1e}"
        lines.append(
            f"| {row['case']} | {row['status']} | {row['n_final']} | {path} "
            f"| {row['steps']} ({row['steps_discarded']}) "
            f"| {row['run_s']:.1f} | {row['compile_s']:.1f} | {row['err_traj']:.1e} ({row['err_traj_t']:g}) "
            f"| {row['err_final']:.1e} | {est} |"
        )
    report = ROOT / "benchmarks" / "reports" / f"accuracy_driven{args.tag}.md"
    report.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5.5, 4))
        for row in table:
            ax.loglog(row["run_s"], row["err_traj"], "o" if row["case"] == "accuracy" else "s", label=row["case"])
            ax.loglog(row["run_s"], row["err_final"], "x", color=ax.lines[-1].get_color())
        ax.axhline(args.accuracy, color="grey", ls="--", lw=0.8)
        ax.set_xlabel("run time (s, compile excluded)")
        ax.set_ylabel("shape error (o/s: trajectory, x: final)")
        ax.set_title(f"{base.name}: accuracy {args.accuracy:g}")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(ROOT / "benchmarks" / "figures" / f"accuracy_driven{args.tag}.png", dpi=120)
    except ImportError:
        pass


if __name__ == "__main__":
    main()
