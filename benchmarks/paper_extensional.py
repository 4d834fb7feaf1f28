"""Reproduce the paper's extensional-flow results and its Pozrikidis validation.

    python benchmarks/paper_extensional.py [--n 32] [--only discocyte|pozrikidis] [--fresh]

Runs every case to its steady state (or a named stop), prints a table, writes
`benchmarks/reports/paper_extensional.md` (tables beside the paper's numbers) and
`benchmarks/figures/paper_extensional_*.png` (shapes). Results are cached in
`benchmarks/results/paper_extensional_N{n}.json`, so an interrupted run resumes.

Cases (Das, Deshmukh & Thaokar, sections 3.1 and the appendix):
- discocyte (Evans-Fung), Skalak, kappa_b = 1e-3, lambda = 1, k_f = 1:
  C = 1 at Ca_f = 0.015 (stays biconcave), 0.017 (opens into a prolate spheroid),
  0.1 (faster, more stretched, "about 13 % area change"); C = 10 at Ca_f = 0.015,
  0.03, 0.04, 0.05, 0.1 (threshold "near 0.04", "about 10 % area change");
- oblate P2 spheroids (Pozrikidis 1990), Skalak with C = 1, 10, 50, kappa_b = 0:
  epsilon = -0.3 with k_s = E_s/(mu e a) = 30 and 60, epsilon = -0.5 with k_s = 15
  (Ca_f = 1/k_s); the paper's tables give the percent area change.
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
from capjax.integrate import SolveOptions, simulate, solver_from_name

ROOT = Path(__file__).resolve().parents[1]
REPORTS = ROOT / "benchmarks" / "reports"
FIGURES = ROOT / "benchmarks" / "figures"
RESULTS = ROOT / "benchmarks" / "results"

DISCOCYTE = [
    # (C, Ca_f, paper's statement); the extra Ca_f values bracket capjax's own threshold
    (1.0, 0.005, "-"),
    (1.0, 0.01, "-"),
    (1.0, 0.0125, "-"),
    (1.0, 0.015, "stays biconcave"),
    (1.0, 0.017, "opens into a prolate spheroid (threshold)"),
    (1.0, 0.1, "opens faster, highly stretched, ~13 % area change"),
    (10.0, 0.015, "stays biconcave"),
    (10.0, 0.03, "below the threshold (~0.04)"),
    (10.0, 0.04, "threshold: opens, bulge at the equator"),
    (10.0, 0.05, "above the threshold"),
    (10.0, 0.1, "pointed tips, ~10 % area change"),
]
POZRIKIDIS = [
    # (epsilon, k_s, {C: paper's percent area change})
    (-0.3, 30.0, {1.0: 2.8, 10.0: 2.15, 50.0: 1.05}),
    (-0.3, 60.0, {1.0: 2.81, 10.0: 1.78, 50.0: 0.62}),
    (-0.5, 15.0, {1.0: 4.7, 10.0: 2.9, 50.0: 1.22}),
]


def concavity(r, y) -> float:
    """Depth of the polar dimple, max(y) - y(pole) on the upper half (> 0: biconcave)."""
    return float(np.max(y) - y[0])


def run_case(rest, C, ca, kappa_b, n, t_end, solver, max_steps=200000):
    r0, y0 = rest
    bending = capjax.Bending(kappa_b) if kappa_b > 0 else None
    model = capjax.CapsuleModel.create(
        r0, y0, capjax.Skalak.from_young(1.0, C), capjax.Extensional(ca), bending=bending
    )
    ts = np.linspace(0.0, t_end, 401)[1:]
    t0 = time.perf_counter()
    traj = eqx.filter_jit(simulate)(
        model,
        t_end,
        jnp.asarray(ts),
        options=SolveOptions(
            solver=solver_from_name(solver), rtol=1e-7, atol=1e-9, steady_tol=1e-4 * ca, max_steps=max_steps
        ),
    )
    traj = jax.block_until_ready(traj)
    wall = time.perf_counter() - t0
    valid = np.isfinite(np.asarray(traj.ts))
    states = jax.tree.map(lambda a: np.asarray(a)[valid], traj.states)
    geo0 = capjax.geometry(model.rest.r, model.rest.y)
    a0 = float(capjax.area(geo0))
    v0 = float(capjax.volume(geo0))
    areas = np.array(
        [float(capjax.area(capjax.geometry(jnp.asarray(r), jnp.asarray(y)))) for r, y in zip(states.r, states.y)]
    )
    rf, yf = np.asarray(traj.state_final.r), np.asarray(traj.state_final.y)
    gf = capjax.geometry(jnp.asarray(rf), jnp.asarray(yf))
    change = 100.0 * (areas / a0 - 1.0)
    k = int(np.argmax(np.abs(change)))
    t_saved = np.asarray(traj.ts)[valid]
    dimple = np.array([concavity(r, y) for r, y in zip(states.r, states.y)])
    opened = np.nonzero(dimple <= 0.0)[0]
    return {
        "status": traj.status(),
        "t_final": float(traj.t_final),
        "steps": int(traj.num_steps),
        "wall_s": wall,
        "deformation": float(capjax.deformation(jnp.asarray(rf), jnp.asarray(yf))),
        "area_change_percent": float(100.0 * (float(capjax.area(gf)) / a0 - 1.0)),
        "area_change_extreme_percent": float(change[k]),
        "t_area_extreme": float(np.asarray(traj.ts)[valid][k]),
        "volume_drift": float(float(capjax.volume(gf)) / v0 - 1.0),
        "concavity": concavity(rf, yf),
        "concavity_rest": concavity(np.asarray(r0), np.asarray(y0)),
        "t_open": float(t_saved[opened[0]]) if opened.size else None,
        "series": {
            "t": t_saved.tolist(),
            "dimple": dimple.tolist(),
            "area_change_percent": change.tolist(),
            "deformation": [
                float(capjax.deformation(jnp.asarray(r), jnp.asarray(y))) for r, y in zip(states.r, states.y)
            ],
        },
        "snapshots": {
            "t": np.asarray(traj.ts)[valid][:: max(1, valid.sum() // 8)].tolist(),
            "r": states.r[:: max(1, valid.sum() // 8)].tolist(),
            "y": states.y[:: max(1, valid.sum() // 8)].tolist(),
        },
        "final": {"r": rf.tolist(), "y": yf.tolist()},
    }


def figure(results, keys, title, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(keys), figsize=(2.6 * len(keys), 3.0), squeeze=False)
    for ax, key in zip(axes[0], keys):
        res = results[key]
        snaps = res["snapshots"]
        for i, (r, y) in enumerate(zip(snaps["r"], snaps["y"])):
            c = plt.cm.viridis(i / max(1, len(snaps["r"]) - 1))
            ax.plot(
                np.concatenate([r, -np.asarray(r)[::-1]]), np.concatenate([y, np.asarray(y)[::-1]]), color=c, lw=0.7
            )
        rf, yf = np.asarray(res["final"]["r"]), np.asarray(res["final"]["y"])
        ax.plot(np.concatenate([rf, -rf[::-1]]), np.concatenate([yf, yf[::-1]]), "k", lw=1.6)
        ax.set_aspect("equal")
        ax.set_title(key.replace("|", " "), fontsize=7)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, default=32)
    p.add_argument("--only", choices=["discocyte", "discocyte_c10", "pozrikidis"], default=None)
    p.add_argument("--fresh", action="store_true", help="ignore cached results")
    p.add_argument("--solver-c10", default="tsit5", help="solver for the stiff discocyte cases, C = 10")
    args = p.parse_args(argv)
    RESULTS.mkdir(parents=True, exist_ok=True)
    # one cache per (resolution, subset): runs of different subsets may go side by side
    cache = (
        RESULTS
        / f"paper_extensional_N{args.n}{'' if args.only in (None, 'discocyte', 'pozrikidis') else '_' + args.only}.json"
    )
    results = {} if args.fresh or not cache.exists() else json.loads(cache.read_text())

    def solve(key, rest, C, ca, kb, t_end, solver="tsit5", max_steps=200000):
        if key in results:
            return results[key]
        res = run_case(rest, C, ca, kb, args.n, t_end, solver, max_steps)
        res["solver"] = solver
        results[key] = res
        cache.write_text(json.dumps(results))
        print(
            f"{key:40s} {res['status']:13s} t={res['t_final']:8.2f} steps={res['steps']:6d} "
            f"wall={res['wall_s']:7.1f}s D={res['deformation']:.4f} dA={res['area_change_percent']:+.2f}% "
            f"(extreme {res['area_change_extreme_percent']:+.2f}% at t={res['t_area_extreme']:.1f}) "
            f"dV={res['volume_drift']:.1e} dimple={res['concavity']:+.3f}",
            flush=True,
        )
        return res

    if args.only in (None, "discocyte"):
        rest = capjax.evans_fung(args.n)
        for C, ca, _ in DISCOCYTE:
            solve(f"discocyte|C={C:g}|Ca_f={ca:g}", rest, C, ca, 1e-3, 3000.0 if ca < 0.05 else 300.0)
    if args.only == "discocyte_c10":
        # the stiff C = 10 threshold cases alone, with the implicit solver
        rest = capjax.evans_fung(args.n)
        for C, ca, _ in DISCOCYTE:
            if C == 10.0 and ca in (0.03, 0.05, 0.04):
                solve(f"discocyte|C={C:g}|Ca_f={ca:g}", rest, C, ca, 1e-3, 1000.0, args.solver_c10)
    if args.only in (None, "pozrikidis"):
        for eps, ks, table in POZRIKIDIS:
            rest = capjax.legendre_p2(args.n, eps)
            for C in table:
                # the paper's tables are the largest area change, reached at e t ~ 0.15 (t ~ 5):
                # t_end = 40 covers it and the approach to steady state; explicit Tsit5 copes with
                # the stiff C = 50 over that span (the implicit solver's Jacobians cost more here)
                # Pozrikidis had no bending; the paper says kappa_b = 1e-3 "for the analyses": run both
                for kb in (0.0, 1e-3):
                    solve(
                        f"P2|eps={eps:g}|k_s={ks:g}|C={C:g}" + (f"|kappa_b={kb:g}" if kb else ""),
                        rest,
                        C,
                        1.0 / ks,
                        kb,
                        40.0,
                        max_steps=20000,
                    )
    write_docs(results, args.n)


def write_docs(results, n):
    # merge every resolution's cache (e.g. the discocyte at N = 32, the smooth spheroids at N = 24)
    merged = {}
    for path in sorted(RESULTS.glob("paper_extensional_N*.json")):
        n_file = int(path.stem.split("_N")[-1].split("_")[0])
        for key, res in json.loads(path.read_text()).items():
            merged[key] = dict(res, n=n_file)
    for key, res in results.items():
        merged[key] = dict(res, n=n)
    results = merged
    (FIGURES).mkdir(parents=True, exist_ok=True)
    lines = [
        "# The paper's extensional-flow results, reproduced",
        "",
        f"Generated by `python benchmarks/paper_extensional.py` (N per case in the tables) on {date.today()} "
        f"({platform.machine()}, {jax.devices()[0].platform}, jax {jax.__version__}). "
        "Each case runs from rest to the steady state (max |dx/dt| < 1e-4 Ca_f), "
        "rtol = 1e-7; Tsit5 throughout.",
        "",
        "## Discocyte (Evans-Fung), Skalak, kappa_b = 1e-3, lambda = 1",
        "",
        "`dimple` is max(y) - y(pole) of the final shape (rest shape: "
        "positive, biconcave; negative: the poles have opened). Area change is at steady state; "
        "`extreme` is the largest |area change| on the way.",
        "",
        "| C | Ca_f | paper | N | status | t_final | t_open | steps | wall (s) | D | area change % | extreme % "
        "| volume drift | dimple | capjax says |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for C, ca, paper in DISCOCYTE:
        key = f"discocyte|C={C:g}|Ca_f={ca:g}"
        if key not in results:
            continue
        r = results[key]
        verdict = "biconcave" if r["concavity"] > 0 else "opened (prolate)"
        lines.append(
            f"| {C:g} | {ca:g} | {paper} | {r['n']} | {r['status']} | {r['t_final']:.1f} | "
            f"{'-' if r.get('t_open') is None else format(r['t_open'], '.0f')} | {r['steps']} | {r['wall_s']:.0f} | "
            f"{r['deformation']:.4f} | {r['area_change_percent']:+.2f} | {r['area_change_extreme_percent']:+.2f} | "
            f"{r['volume_drift']:.1e} | {r['concavity']:+.3f} | {verdict} |"
        )
    lines += [
        "",
        "## Oblate spheroids against Pozrikidis (1990), as in the paper's appendix",
        "",
        "Skalak law at fixed E_s (k_s = E_s/(mu e a) = 3k), lambda = 1, t in [0, 40], without bending "
        "(Pozrikidis) and with the paper's kappa_b = 1e-3.",
        "",
        "| epsilon | k_s | C | kappa_b | paper area change % | capjax at t_final % | capjax extreme % | D | N | solver "
        "| status | steps | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for eps, ks, table in POZRIKIDIS:
        for C, paper in table.items():
            for kb in (0.0, 1e-3):
                key = f"P2|eps={eps:g}|k_s={ks:g}|C={C:g}" + (f"|kappa_b={kb:g}" if kb else "")
                if key not in results:
                    continue
                r = results[key]
                lines.append(
                    f"| {eps:g} | {ks:g} | {C:g} | {kb:g} | {paper} | {r['area_change_percent']:+.2f} | "
                    f"{r['area_change_extreme_percent']:+.2f} | {r['deformation']:.4f} | {r['n']} | "
                    f"{r.get('solver', 'tsit5')} | "
                    f"{r['status']} | {r['steps']} | {r['wall_s']:.0f} |"
                )
    (REPORTS / "paper_extensional.md").write_text("\n".join(lines) + "\n" + NOTES)
    keys = [k for k in results if k.startswith("discocyte|C=1|")]
    if keys:
        figure(results, keys, "discocyte, C = 1", FIGURES / "paper_extensional_c1.png")
    keys = [k for k in results if k.startswith("discocyte|C=10|")]
    if keys:
        figure(results, keys, "discocyte, C = 10", FIGURES / "paper_extensional_c10.png")
    keys = [k for k in results if k.startswith("P2|")]
    if keys:
        figure(results, keys, "oblate spheroids (Pozrikidis 1990)", FIGURES / "paper_extensional_pozrikidis.png")


NOTES = """
## Reading the tables

**Oblate spheroids (Pozrikidis 1990).** The paper's tables match capjax's *largest* area
change during the run, which comes at t ≈ 3–5 (e·t ≈ 0.1–0.15) while the oblate shape turns
prolate. They do not match the area change at steady state, which is small and positive.
So the paper's "percent change in area" is the transient extreme. The shape compresses
(the area falls) on its way through the near-spherical shape. capjax agrees with the
paper's numbers to within the rounding of its tables (see `capjax extreme %`).

**Discocyte, C = 1: the threshold.** capjax's opening threshold lies between
Ca_f = 0.0125, which stays biconcave at steady state, and 0.015, which opens. The paper's
lies between 0.015 and 0.017, about 15 % higher. Near the threshold the motion is very slow:

- At Ca_f = 0.015 the capsule stays biconcave until t ≈ 450, creeping with node speeds
  down to 0.08 Ca_f, and only opens at t ≈ 495 (`t_open`).
- At 0.0125 the steady biconcave state itself is reached only at t ≈ 740.

The paper shows Ca_f = 0.015 at t = 10, 40 and "∞". A fixed-step Euler run, stopped by a
per-step change criterion, would stop on that slow biconcave plateau and call it steady.
That is our reading of the difference; with the paper's code unavailable, we cannot
confirm it. The opened shapes near the threshold are compressed strongly:

| Ca_f | D | steady area change | volume drift (N = 32) |
|---|---|---|---|
| 0.015 | 0.26 | −22 % | 3e-3 |
| 0.1 | 0.52 | −10 % | 1e-2 |

At Ca_f = 0.1 the area passes through −12.8 % on the way (t ≈ 14), the paper's "about 13 %".
N = 32 under-resolves the pointed steady shape at Ca_f = 0.1: with the tighter steady
tolerance used here, Tsit5 at N = 32 does not settle, and the volume drifts by 1e-2.
`benchmarks/reports/convergence_discocyte.md` gives the N-dependence; N = 48 reaches the steady state.

**Discocyte, C = 10.** The stiff area modulus, 5.5 E_s, makes Tsit5 step at its stability
limit, about 10 steps per unit time at N = 24 (17 at N = 32). The implicit Kvaerno5 was slower
still: its dense Jacobian costs about 50 vector-field evaluations per step. More important,
the C = 10 discocyte is compressed (its area decreases in this flow and the stiff area modulus
turns that into a large negative tension), and N = 24-32 under-resolve the buckling modes of the
compressed, weakly bending membrane: the runs end in a sudden snap that capjax stops as
`volume_lost` or `mesh_tangled`. `benchmarks/reports/discocyte_c10.md` has the resolution study and the
threshold at N = 64-96, where the buckling modes are resolved: Ca_f = 0.015, 0.03 and 0.04 stay
biconcave, 0.045, 0.05 and 0.1 open into prolate spheroids (0.1 through elongated shapes with
concave ends; steady area change -9.3 %, the paper's "~10 %"). capjax's C = 10 threshold lies
in (0.040, 0.045], about 10 % above the paper's 0.04 (which opens in its figure).

Figures: `benchmarks/figures/paper_extensional_c1.png`, `_c10.png`, `_pozrikidis.png`
(snapshots coloured by time, final shape in black, mirrored about the axis).
"""


if __name__ == "__main__":
    main()
