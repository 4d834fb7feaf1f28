"""The stiff solver against the explicit one, and the rule that chooses between them (issue 16).

    python benchmarks/stiff_solver.py [names ...] [--list] [--write-only] [--solvers tsit5,ros34pw2]

Each case is an example scene with keys changed (N, C, ...), run as `capjax run` runs it (its save
times, steady tolerance and step budget) by each solver: Tsit5 (explicit), Ros34PW2 (the Rosenbrock-W
solver, `capjax.integrate.rosenbrock`) and, where asked, Kvaerno5. Per case and solver: the status, the
steps, the Jacobians formed (Ros34PW2), the final D and the largest node difference from the other
solver's final shape, the compile and run times (run time excludes compiling), and the load. Per case:
the power-iteration estimate of the Jacobian's spectral radius at the rest shape
(`capjax.integrate.spectral_radius`), rho h_acc (`StiffnessRule.stiffness`) and the solver the rule
picks, and which solver was faster. Cases are run one after another in this process; times are upper
bounds on two shared cores.

Results are cached in `benchmarks/results/stiff_solver.json` (a case already there is not rerun);
writes `benchmarks/reports/stiff_solver.md` and `benchmarks/figures/stiff_solver.png`.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from datetime import datetime
from pathlib import Path

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from stiff_matrix import traced  # benchmarks/ is on sys.path when the script runs

from capjax.geometry import meridian
from capjax.integrate import StiffnessRule, solver_from_name, solver_name, spectral_radius
from capjax.integrate.solve import solve_with_events
from capjax.scene import Scene

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "stiff_solver.json"
REPORT = ROOT / "benchmarks" / "reports" / "stiff_solver.md"
FIGURE = ROOT / "benchmarks" / "figures" / "stiff_solver.png"

# name: (example scene, keys changed, solvers, a note)
CASES = {
    "main_N24": (
        "discocyte_extensional",
        dict(n=24),
        ("tsit5", "ros34pw2"),
        "the main job at N = 24 (goal: <= 3x Tsit5)",
    ),
    "main_N32": ("discocyte_extensional", dict(), ("tsit5", "ros34pw2"), "the main job as shipped (N = 32)"),
    "sphere_C10_N16": (
        "discocyte_extensional",
        dict(shape="sphere", n=16, C=10.0, Ca_f=0.05, max_steps=4000),
        ("tsit5", "ros34pw2"),
        "",
    ),
    "sphere_C100_N16": (
        "discocyte_extensional",
        dict(
            shape="sphere", n=16, C=100.0, Ca_f=0.05, max_steps=4000, t_end=1000.0, save_every=1000.0, steady_tol=1e-5
        ),
        ("tsit5", "ros34pw2"),
        "the stiff matrix's case",
    ),
    "disc_C10_Ca0.05_N32": (
        "discocyte_C10_Ca0.05",
        dict(),
        ("tsit5", "ros34pw2"),
        "the paper's C = 10 above its threshold",
    ),
    "disc_C100_N48": (
        "discocyte_C10_Ca0.05",
        dict(n=48, C=100.0, max_steps=20000),
        ("tsit5", "ros34pw2"),
        "goal: steady in <= 120 s",
    ),
    "disc_C1000_N48": (
        "discocyte_C10_Ca0.05",
        dict(n=48, C=1000.0, max_steps=20000),
        ("tsit5", "ros34pw2"),
        "goal: steady in <= 120 s",
    ),
    "rbc_ac_C100_N48": (
        "rbc_ac_C10_Ca1",
        dict(n=48, C=100.0, max_steps=6000),
        ("tsit5", "ros34pw2"),
        "goal: steady in <= 120 s",
    ),
    "rbc_ac_C1000_N48": (
        "rbc_ac_C10_Ca1",
        dict(n=48, C=1000.0, max_steps=20000),
        ("tsit5", "ros34pw2"),
        "goal: steady in <= 120 s",
    ),
    "dc_kf0.01_N24": (
        "dc_sigma10_Ca0.4_kf0.01",
        dict(n=24, max_steps=20000),
        ("ros34pw2_charge", "ros34pw2"),
        "goal: <= 120 s (Tsit5: 46 051 steps, 2205 s, issue 16)",
    ),
    "dc_kf0.01_N24_t1000": (
        "dc_sigma10_Ca0.4_kf0.01",
        dict(n=24, t_end=1000.0, max_steps=20000),
        ("tsit5", "ros34pw2_charge", "ros34pw2"),
        "the same to t = 1000 t_e (all three solvers; Tsit5's cost scales with the end time)",
    ),
    "dc_kf1_N24": (
        "dc_sigma10_Ca0.4_kf1",
        dict(n=24),
        ("tsit5",),
        "k_f = 1: the same end shape, the reference of dc_kf0.01_N24",
    ),
}

# a case whose end shape is compared with another case's (the paper: the same final shape by other paths)
REFERENCE = {"dc_kf0.01_N24": "dc_kf1_N24"}


# run without names; the others (minutes each, ending in a named stop at N = 48: see the report) when named
DEFAULT = ("main_N24", "main_N32", "sphere_C10_N16", "sphere_C100_N16", "disc_C10_Ca0.05_N32", "rbc_ac_C100_N48")


FINDINGS = """## Findings (2026-12-18, load 3.5-4.5)

1. Where the start is stiff (rho h_acc > 3) the W-solver reaches the steady state and Tsit5 does not, within
   budgets 40x larger: the sphere at C = 100 (87 steps, 0.4 s against 4000 steps and a max_steps stop; the
   stiff matrix's Kvaerno5 took 165 steps and 98 s at load 14), the RBC in the AC field at C = 100, N = 48
   (394 steps, 32.5 s run + 49.5 s compile = 82 s wall, against 6000 steps to t = 40 of 123 in 556 s).
2. Where it is not (the main job, rho h_acc 0.5-0.75; the sphere at C = 10, 1.4) the two cost about the same:
   Ros34PW2 0.75x (N = 24) and 1.2x (N = 32) Tsit5's run time, the same final shape to 2.6e-5 and 1.3e-4 (the
   steady tolerance 1e-4 over the slowest rate); the issue measured Kvaerno5 at 90x on the main job at N = 24.
   The rule picks Tsit5 there.
3. Not reached (the named cases, run by name or by a scratch script with the same solver and max_steps = 3000,
   2026-12-18 02:40-03:11): the discocyte in flow at C = 100 and 1000, N = 48, ends as volume_lost (t = 24.3,
   1324 steps, 46 s) and poles_merging (t = 12.2, 63 s); at N = 32 Tsit5 ends as volume_lost at the same time as
   Ros34PW2 (C = 100, t = 14.0), with conserve_volume as mesh_tangled: the shape buckles below the node spacing,
   as the C = 10 threshold scenes do at N <= 48 - a resolution limit, not the solver's. The RBC at C = 1000 ends
   as volume_lost at t = 70 (1523 steps, 145 s), with conserve_volume at max_steps (3000) at t = 70. The DC scene
   with k_f = 0.01 at N = 24 takes 2.76 t_e a step against Tsit5's 0.87 (5000 steps to t = 13 787 of 40 000, 127 s
   run, 116 s compile): the third-order method is accuracy-bound at rtol = 1e-6, so the goal (120 s) is missed.
"""

FINDINGS_CHARGE = """## The DC scene at k_f = 0.01: the charge-implicit W-solver (2026-12-18, load 3.7-6.7)

4. What held Ros34PW2's step on `dc_kf0.01_N24` (short runs at N = 12, 3000-step budget, load 4-5): the
   stale Jacobian's *charge rows*. Ros34PW2 as shipped (refresh 50) reached t = 2382 in 3000 steps (dt 2.7 t_e
   at t = 1000); the Jacobian formed every step: 882 steps to t = 3372 (dt 10.6 at t = 1000); only the charge
   block dq'/dq exact every step: 1981 steps to t = 3368 (dt 2.8); both charge rows [dq'/dx, dq'/dq] exact every
   step: 1096 steps (dt 5.9 at t = 1000, 8.6 at t = 3000). (All three stop as volume_lost at t ~ 3370: N = 12 is
   under-resolved for this shape; N = 24 is not.) The embedded error estimate of one step from the state at
   t = 1002 (N = 12, scaled RMS per component, 1 = the tolerance) with the Jacobian formed at t = 900, fresh, and
   with only the charge rows fresh: h = 3: free charge q 29.5 / 0.52 / 0.51, outer charge q_e 0.007 / 0.002 /
   0.002, shape r, y <= 0.01 in all three; h = 10: q 95 / 0.89 / 2.2, shape <= 0.36. The free charge's error
   from the stale rows is what the controller answers. Jacobian at the rest shape, N = 12 (forward mode): the charge
   block's eigenvalues are real, -8.17 ... -0.021 (the Maxwell-Wagner relaxation down to the membrane charging,
   t_cap = 30 t_e) and two zero modes (the conserved charges); the shape block's |lambda| <= 0.022; the
   couplings |dx'/dq| <= 2.6e-4, |dq'/dx| <= 41. The charge is slaved to the shape (a singular perturbation):
   a W-stage's charge rows are the linearised constraint, and with stale rows the stage leaves the charge off
   its slow manifold by ~M^-1 (A - J) k, which the error estimate sees. On the closed-form slaved pair of
   tests/test_imex.py the stale rows cost an order in the fast component (2.0 instead of 3).
5. `ChargeImplicitRos34PW2` (`solver = "ros34pw2_charge"`) forms the charge rows by forward mode of the charging
   law alone every `rows_every` accepted steps and on a retry. The rows cost ~95 ms at N = 24 (load 6; a vector
   field 4.7 ms; forward mode through the Laplace operators), so how often matters (full runs at N = 24,
   load 5-7): every step 1708 steps, 327 s; every 5 steps 2468 steps, 82 s; every 10 (the default) 3181
   steps, 54 s (the table's row). Ros34PW2 itself, given the steps (20 000 budget instead of the 5000 of
   finding 3), also reaches the steady state: 5655 steps, 60 s run + 21 s compile; at t <= 1000 the
   per-step cost favours it (994 steps, 11.6 s, against 458 steps, 49 s for the solver with the rows every
   step, that row measured before the default became 10) and Tsit5 takes 2947 steps, 68 s.
   Goal (<= 120 s): met by both W-solvers at load ~5 (54 + 33 s and 60 + 21 s with compiling); the new one
   takes 44 % fewer steps and 10 % less run time, more compile. Same end shape: both are 1.1e-3 (largest node
   distance) from the k_f = 1 end shape (`dc_kf1_N24`, the paper's claim; the N = 24 discretisation error, as
   for Tsit5 in docs/paper_electric.md) and 8.2e-5 from each other. Tsit5 for the whole run: 46 051 steps,
   2205 s (issue 16, not rerun; its first 1000 t_e alone take 2947 steps, 68 s here).
6. The rule: h_acc now scales with 1/k_f (the shape moves with k_f u), so this scene's rho = 8.2 per t_e gives
   rho h_acc = 82 and the rule takes the W-solver, the charge-implicit one for a state with a charge; at
   k_f = 1 (rho h_acc = 0.8) it keeps Tsit5 (760 steps, 16.9 s). The margin over plain Ros34PW2 is small on
   this scene; the rows' cost (forward mode through the Laplace operators, ~20 vector fields) is what to cut
   next.
7. The earlier IMEX trial (diffrax KenCarp4, charge implicit): reproduced at N = 12 (step size to 1e-6, t = 0.002
   after 1500 steps), with the frozen-shape implicit term *and* with the exact one: not a divergence of
   Newton's method. diffrax's `VeryChord` stops a root find only when the scaled correction is below 1e-13,
   or contracting (rate < 1 with rate/(1-rate) d < 1e-2). On this stage, linear in the charge, the first
   correction already sits on the rounding floor and the second equals it (measured: 4.8e-12 twice, rate
   exactly 1, at h = 1e-4; 6.2e-14 at h = 1e-6, the floor ~ h): 12 orders below the tolerance, yet "not
   converged", so the stage fails, the step is rejected, and h falls until the floor is below 1e-13, at
   h ~ 1e-6. The same stages with `optimistix.Chord(rtol, atol)` (a test against the tolerance) succeed.
"""


def scene_of(name: str) -> Scene:
    toml, over, _, _ = CASES[name]
    d = Scene.from_toml(ROOT / "examples" / f"{toml}.toml").resolved()
    d["nondimensional"].update(over, name=name)
    return Scene.from_resolved(d)


def _solve(model, options, t_end, ts):
    save = diffrax.SaveAt(ts=ts, t1=True, solver_state=True)
    sol = solve_with_events(model, model.initial_state(), 0.0, t_end, 1e-3, save, options)
    return sol


def run_case(name: str, solvers=None) -> dict:
    sc = scene_of(name)
    model = traced(sc.build())
    rho = spectral_radius(model)
    rule = StiffnessRule()
    out = {
        "name": name,
        "note": CASES[name][3],
        "n": sc.shape.n,
        "rho": rho,
        "stiffness": rule.stiffness(rho, sc.run.rtol, float(model.kinematic_factor)),
        "rule_picks": solver_name(
            rule.choose(rho, sc.run.rtol, float(model.kinematic_factor), model.initial_state().charge is not None)
        ),
        "runs": {},
    }
    ts = jnp.asarray(sc.run.save_times())
    for solver in solvers or CASES[name][2]:
        options = sc.run.solve_options()
        options = eqx.tree_at(lambda o: o.solver, options, solver_from_name(solver))
        t0 = time.perf_counter()
        fn = eqx.filter_jit(lambda m, o=options: _solve(m, o, sc.run.t_end, ts)).lower(model).compile()
        compile_s = time.perf_counter() - t0
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        sol = jax.block_until_ready(fn(model))
        wall = time.perf_counter() - t0
        from capjax.integrate.status import Status, stack_mask

        status = Status.decode(stack_mask(sol.event_mask), sol.result)
        last = int(np.argmax(np.where(np.isfinite(np.asarray(sol.ts)), np.asarray(sol.ts), -np.inf)))
        r, y = np.asarray(sol.ys.r[last]), np.asarray(sol.ys.y[last])
        st = sol.solver_state
        out["runs"][solver] = {
            "status": str(status),
            "t_final": float(sol.ts[last]),
            "steps": int(sol.stats["num_steps"]),
            "accepted": int(sol.stats["num_accepted_steps"]),
            "jacobians": int(st.formed) if hasattr(st, "formed") else None,
            "D": float(meridian.deformation(jnp.asarray(r), jnp.asarray(y))),
            "r": r.tolist(),
            "y": y.tolist(),
            "compile_s": compile_s,
            "run_s": wall,
            "load": [load0, os.getloadavg()[0]],
        }
        print(
            f"{name} {solver}: {status} t={float(sol.ts[last]):.2f} steps={int(sol.stats['num_steps'])} "
            f"run {wall:.1f} s, compile {compile_s:.1f} s",
            flush=True,
        )
    return out


def _diff(a: dict, b: dict) -> float:
    return float(max(np.max(np.abs(np.subtract(a["r"], b["r"]))), np.max(np.abs(np.subtract(a["y"], b["y"])))))


def write_report(results: dict) -> None:
    lines = [
        "# The stiff solver (Ros34PW2) against the explicit one (Tsit5), and the automatic choice",
        "",
        f"`python benchmarks/stiff_solver.py`, {datetime.now().isoformat(timespec='minutes')}, {platform.machine()}, "
        f"jax {jax.__version__}, cpu (2 cores shared; the load average at the start and end of each run is listed). "
        "Run times exclude compiling.",
        "",
        "rho: the power-iteration estimate of the spectral radius of df/dy at the rest shape (per scene time unit); "
        "rho h_acc: `StiffnessRule.stiffness` (h_acc = 0.1 (rtol/1e-6)^(1/5) / k_f); the rule picks Ros34PW2 "
        "(ros34pw2_charge, `ChargeImplicitRos34PW2`, for a state with a membrane charge) where it "
        f"exceeds {StiffnessRule().threshold:g}. |dx| is the largest node difference between the two solvers' final "
        "shapes.",
        "",
        "| case | N | rho | rho h_acc | rule picks | solver | status | t_final | steps (accepted) | Jacobians | D "
        "| \\|dx\\| | run (s) | compile (s) | load | faster (run) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in CASES:
        res = results.get(name)
        if res is None:
            continue
        runs = res["runs"]
        ok = {k: v for k, v in runs.items() if v["status"] in ("steady_state", "steady_at_floor")}
        # by run time (a compiled solve is kept in the persistent cache; its compile is paid once per machine)
        faster = min(ok, key=lambda k: ok[k]["run_s"]) if ok else "-"
        names = list(runs)
        for k, v in runs.items():
            other = [runs[o] for o in names if o != k]
            dx = f"{_diff(v, other[0]):.1e}" if other else "-"
            jac = "-" if v["jacobians"] is None else str(v["jacobians"])
            lines.append(
                f"| {name} | {res['n']} | {res['rho']:.3g} | {res['stiffness']:.3g} | {res['rule_picks']} | {k} "
                f"| {v['status']} | {v['t_final']:.2f} | {v['steps']} ({v['accepted']}) | {jac} | {v['D']:+.5f} | {dx} "
                f"| {v['run_s']:.1f} | {v['compile_s']:.1f} | {v['load'][0]:.1f}-{v['load'][1]:.1f} | {faster} |"
            )
    for name, ref in REFERENCE.items():
        if name in results and ref in results:
            base = next(iter(results[ref]["runs"].values()))
            diffs = ", ".join(f"{k} {_diff(v, base):.1e}" for k, v in results[name]["runs"].items())
            lines += ["", f"End shape of `{name}` against `{ref}` (largest node difference): {diffs}."]
    lines += ["", "Cases: " + "; ".join(f"`{k}`: {v[3]}" for k, v in CASES.items() if v[3]), "", FINDINGS]
    lines += [FINDINGS_CHARGE]
    REPORT.write_text("\n".join(lines) + "\n")
    print(f"wrote {REPORT}")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        for solver, marker, color in (("tsit5", "o", "C0"), ("ros34pw2", "s", "C1"), ("ros34pw2_charge", "D", "C2")):
            for steady in (True, False):
                xs, ys = [], []
                for res in results.values():
                    v = res["runs"].get(solver)
                    if v is not None and (v["status"] in ("steady_state", "steady_at_floor")) == steady:
                        xs.append(res["stiffness"])
                        ys.append(v["run_s"])
                label = solver if steady else f"{solver}: stopped before the steady state"
                ax.loglog(xs, ys, marker if steady else "x", color=color, label=label, ms=7)
        ax.axvline(StiffnessRule().threshold, color="k", lw=0.8, ls="--", label="rule threshold")
        ax.set_xlabel("rho h_acc (stiffness at the start)")
        ax.set_ylabel("run time to the steady state (s)")
        ax.legend()
        fig.tight_layout()
        FIGURE.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(FIGURE, dpi=120)
        print(f"wrote {FIGURE}")
    except ImportError:
        pass


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("names", nargs="*")
    p.add_argument("--list", action="store_true")
    p.add_argument("--write-only", action="store_true")
    p.add_argument("--solvers", default=None, help="comma-separated, instead of each case's own")
    args = p.parse_args(argv)
    if args.list:
        for k, v in CASES.items():
            print(k, v)
        return
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    if not args.write_only:
        for name in args.names or DEFAULT:
            if name in results and not args.names:
                continue
            results[name] = run_case(name, None if args.solvers is None else args.solvers.split(","))
            RESULTS.parent.mkdir(parents=True, exist_ok=True)
            RESULTS.write_text(json.dumps(results, indent=1))
    write_report(results)


if __name__ == "__main__":
    jax.config.update("jax_enable_x64", True)
    main()
