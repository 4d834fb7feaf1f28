"""Accuracy against N and run time for the main job's scene (discocyte, extensional flow).

    python benchmarks/convergence_discocyte.py [--ns 16 24 32 48 64] [--reference 96]

The scene is `examples/discocyte_extensional.toml` (Skalak C = 1, kappa_b = 1e-3,
Ca_f = 0.1, lambda = 1). For each N it records the shape and D at a fixed time in
the transient (t = 5: the biconcave cavities are opening, the hardest part) and at
the steady state, the wall time (compile excluded, measured separately), the number
of steps, and the error against the reference resolution. Writes
`benchmarks/reports/convergence_discocyte.md` and `benchmarks/figures/convergence_discocyte.png`.
Time-integration error is kept below the spatial error by rtol = 1e-8, and the
steady state is declared at max |dx/dt| < 1e-6, so D at steady state carries an
error of about 1e-6 / (slowest relaxation rate ~ 0.3) ~ 3e-6.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from datetime import date
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import capjax
from capjax.geometry import spectral
from capjax.integrate import SolveOptions, simulate

ROOT = Path(__file__).resolve().parents[1]
T_TRANSIENT = 5.0


def model_for(n):
    r0, y0 = capjax.evans_fung(n)
    return capjax.CapsuleModel.create(
        r0, y0, capjax.Skalak.from_young(1.0, 1.0), capjax.Extensional(0.1), bending=capjax.Bending(1e-3)
    )


def shape_at(r, y, n_ref):
    """Resample a meridian onto the reference nodes (spectral interpolation in theta)."""
    th = spectral.nodes(n_ref)
    n = len(r) - 1
    return (
        (
            np.asarray(spectral.evaluate(jnp.asarray(r), spectral.ODD, jnp.asarray(th))),
            np.asarray(spectral.evaluate(jnp.asarray(y), spectral.EVEN, jnp.asarray(th))),
        )
        if n != n_ref
        else (np.asarray(r), np.asarray(y))
    )


def run(n):
    model = model_for(n)
    solve = eqx.filter_jit(
        lambda m: simulate(
            m,
            200.0,
            jnp.asarray([T_TRANSIENT]),
            options=SolveOptions(rtol=1e-8, atol=1e-10, steady_tol=1e-6, max_steps=400000),
        )
    )
    t0 = time.perf_counter()
    solve = solve.lower(model).compile() if hasattr(solve, "lower") else solve
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    traj = jax.block_until_ready(solve(model))
    wall = time.perf_counter() - t0
    tr = jax.tree.map(lambda a: np.asarray(a[0]), traj.states)
    fin = traj.state_final
    return {
        "n": n,
        "status": traj.status(),
        "t_final": float(traj.t_final),
        "steps": int(traj.num_steps),
        "wall_s": wall,
        "compile_s": compile_s,
        "D_transient": float(capjax.deformation(jnp.asarray(tr.r), jnp.asarray(tr.y))),
        "D_steady": float(capjax.deformation(fin.r, fin.y)),
        "r_transient": tr.r.tolist(),
        "y_transient": tr.y.tolist(),
        "r_steady": np.asarray(fin.r).tolist(),
        "y_steady": np.asarray(fin.y).tolist(),
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ns", type=int, nargs="+", default=[16, 24, 32, 40])
    p.add_argument("--reference", type=int, default=48)
    args = p.parse_args(argv)
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    cache = out / "convergence_discocyte.json"
    res = json.loads(cache.read_text()) if cache.exists() else {}
    for n in sorted(set(args.ns + [args.reference])):
        if str(n) in res:
            continue
        res[str(n)] = run(n)
        cache.write_text(json.dumps(res))
        r = res[str(n)]
        print(
            f"N={n:4d} {r['status']:13s} t={r['t_final']:7.2f} steps={r['steps']:6d} wall={r['wall_s']:7.1f}s "
            f"compile={r['compile_s']:5.1f}s D(5)={r['D_transient']:.8f} D(inf)={r['D_steady']:.8f}",
            flush=True,
        )
    write(res, args.reference)


def write(res, n_ref):
    ref = res[str(n_ref)]
    rows = []
    for key in sorted(res, key=int):
        r = res[key]
        n = r["n"]
        errs = {}
        for phase in ("transient", "steady"):
            rr, yy = shape_at(np.array(r[f"r_{phase}"]), np.array(r[f"y_{phase}"]), n_ref)
            errs[phase] = float(np.max(np.hypot(rr - np.array(ref[f"r_{phase}"]), yy - np.array(ref[f"y_{phase}"]))))
        rows.append(
            (
                n,
                r,
                abs(r["D_transient"] - ref["D_transient"]),
                abs(r["D_steady"] - ref["D_steady"]),
                errs["transient"],
                errs["steady"],
            )
        )
    lines = [
        "# Convergence of the main job's scene with N",
        "",
        f"`python benchmarks/convergence_discocyte.py`, {date.today()}, {platform.machine()} CPU "
        f"({jax.devices()[0].platform}), jax {jax.__version__}. Discocyte, Skalak C = 1, kappa_b = 1e-3, "
        f"Ca_f = 0.1; Tsit5 rtol = 1e-8; steady at max |dx/dt| < 1e-6. Errors against N = {n_ref}. "
        "Shape error: max node distance after spectral resampling onto the reference nodes. "
        "Wall time excludes compilation (listed separately).",
        "",
        "| N | status | t_steady | steps | wall (s) | compile (s) | D(t=5) | err D(5) | err shape(5) | D(steady) "
        "| err D(steady) | err shape(steady) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n, r, ed5, eds, es5, ess in rows:
        lines.append(
            f"| {n} | {r['status']} | {r['t_final']:.2f} | {r['steps']} | {r['wall_s']:.1f} | {r['compile_s']:.1f} | "
            f"{r['D_transient']:.8f} | {ed5:.1e} | {es5:.1e} | {r['D_steady']:.8f} | {eds:.1e} | {ess:.1e} |"
        )
    # observed order between successive resolutions (algebraic fit of the shape error)
    lines += ["", "Observed convergence (shape error at t = 5, successive N): "]
    pairs = [(a, b) for a, b in zip(rows[:-1], rows[1:]) if b[0] != n_ref and a[4] > 0 and b[4] > 0]
    for a, b in pairs:
        lines.append(
            f"- N {a[0]} -> {b[0]}: error ratio {a[4] / b[4]:.1f}, algebraic order "
            f"{np.log(a[4] / b[4]) / np.log(b[0] / a[0]):.1f}, "
            f"exponential rate {np.log(a[4] / b[4]) / (b[0] - a[0]):.3f} per node"
        )
    path = ROOT / "benchmarks" / "reports" / "convergence_discocyte.md"
    path.write_text("\n".join(lines) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(8, 3.2))
    rows_ = [x for x in rows if x[0] != n_ref]
    ax[0].semilogy([x[0] for x in rows_], [x[4] for x in rows_], "o-", label="shape, t = 5")
    ax[0].semilogy([x[0] for x in rows_], [x[5] for x in rows_], "s-", label="shape, steady")
    ax[0].semilogy([x[0] for x in rows_], [max(x[3], 1e-16) for x in rows_], "^-", label="D, steady")
    ax[0].set_xlabel("N")
    ax[0].set_ylabel(f"error vs N = {n_ref}")
    ax[0].legend(fontsize=7)
    ax[1].loglog([x[1]["wall_s"] for x in rows_], [x[5] for x in rows_], "s-")
    for x in rows_:
        ax[1].annotate(str(x[0]), (x[1]["wall_s"], x[5]), fontsize=7)
    ax[1].set_xlabel("wall time to steady state (s)")
    ax[1].set_ylabel("steady shape error")
    fig.tight_layout()
    (ROOT / "benchmarks" / "figures").mkdir(exist_ok=True, parents=True)
    fig.savefig(ROOT / "benchmarks" / "figures" / "convergence_discocyte.png", dpi=130)
    print(path.read_text())


if __name__ == "__main__":
    main()
