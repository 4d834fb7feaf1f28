"""The stiff and extreme-case matrix: every case ends steady with a stated accuracy, or with a named stop.

    python benchmarks/stiff_matrix.py [--n 16] [names ...] [--list] [--write-only] [--companion 24]

One factor at a time around a base case (a sphere at N = 16, Skalak C = 1, kappa_b = 1e-3,
lambda = 1, uniaxial extensional flow Ca_f = 0.05, Tsit5 rtol = 1e-6, steady at
max |dx/dt| < 1e-5): the area-dilatation parameter C in {1, 10, 50, 100} (Tsit5 and the
implicit Kvaerno5), Ca_f up to 0.3, kappa_b in {0, 1e-4, 1e-3, 1e-2}, lambda in
{0.1, 1, 5, 10}, an oblate P2 spheroid epsilon = -0.5, the discocyte without bending, an AC
field (the periodic state, omega t_e from 0.01 to 100, and one time-integrated AC run at
omega t_e = 100), and the paper's collapsing DC case (`examples/dc_sigma0.1_Ca0.05.toml`).
Each case has a step budget (`max_steps`) that keeps it to about a minute on two cores.

A case passes when its status is one of ALLOWED and every reported number is finite. A case
that passes is further flagged `SUSPECT` (a possibly silent wrong shape) when it claims a
steady state but its spectral tail is above 1e-2 or its volume drift above 1e-2, or (with
`--companion N2`) when the steady D differs from a companion run at N2 by more than 10 x the
estimated error. The stated accuracy of a steady state: the spectral tail (shape truncation
estimate, `capjax.diagnostics.snapshot`), the volume drift (conserved by the physics), the
residual max |dx/dt| at the stop, and the companion difference when run.

Results are cached in `benchmarks/results/stiff_matrix_N{n}.json`; writes `benchmarks/reports/stiff_matrix.md`.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from datetime import datetime
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from capjax.geometry import meridian, spectral
from capjax.integrate import EVENTS, SolveOptions, Status, simulate, solver_from_name
from capjax.scene import Scene

ROOT = Path(__file__).resolve().parents[1]

# the stopping events and the step budget: every named way a run may end
ALLOWED = (*EVENTS, Status.max_steps)
FINDINGS = """
1. **No case returned NaN**, and every stiff case ended well: at C = 50 and 100 Tsit5 runs into its step
   budget (`max_steps`: stability-bound, the state kept is finite, resolved and within 1e-4 of the steady
   D), while Kvaerno5 reaches the steady state (165 steps, residual < 1e-6, D equal to Tsit5's last D to
   1e-4). kappa_b from 0 to 1e-2, lambda from 0.1 to 10 (the steady D is independent of lambda to 1e-4, as
   it must be: at steady state the membrane is at rest), the oblate P2 spheroid at Ca_f = 0.05, and the AC
   periodic state from omega t_e = 0.01 to 100 are steady with spectral tails <= 5e-4 and volume drifts <= 4e-4.
   The collapsing DC case ends as `poles_merging` at t = 24.7 t_e (25.0 at N = 24 in
   `benchmarks/reports/paper_electric.md`) with its trajectory kept; the time-integrated AC run (omega t_e = 100)
   uses its step budget on the periods.
2. **Found and fixed: large deformation at N = 16 returned a plausible but wrong shape without a failure
   stop.** With the old `volume_lost` limit (50 %) the sphere at Ca_f = 0.1 and the discocyte without bending
   at Ca_f = 0.05 ran to `end_time` with their volume drifted by +14 % and +38 %, and the oblate spheroid at
   Ca_f = 0.3 stopped by its step budget at +26 %. A companion run of the sphere at Ca_f = 0.1 at N = 24
   (`benchmarks/results/stiff_matrix_Ca0.1_companion.json`) is steady at t = 27.9 with D = 0.4692, volume drift
   2.4e-4, tail 1.8e-4; at N = 16 the same scene passes that shape and drifts on (D = 0.461 and volume +3.4 % at
   t = 200, D = 0.436 and +14 % at t = 1000). The spectral tail stays at 1e-3 and does not see this error. The
   volume rate at the N = 16 end state is +1.0e-4 V per unit time with the velocity filter (+1.8e-3 without),
   so the filter is not the cause: it is the quadrature error of the under-resolved elongated tips (the
   material nodes spread apart there). The limit is now 5 % by default (`events.VOLUME_LIMIT`; `simulate(...,
   volume_limit=)`, `[run] volume_limit`), between the drift of resolved runs (1e-5 to 1e-2) and that of these
   failures: the table above shows these cases stopped as `volume_lost`. Not done: a volume correction at
   lambda = 1 (remove the net normal flux) or node redistribution along the arc, which would let such runs go on.
3. Related (from `benchmarks/reports/error_vs_cost.md`): fixed-step Euler beyond its linear stability limit
   (dt = 0.15 at N = 24, limit 0.126) does not blow up: the unstable mode saturates into a ripple, and the run
   ends as `end_time` with D only 1.3e-3 off but a shape error of 4.8e-2. No event names this; the residual would.
4. Tsit5's `max_steps` stops at C >= 50 are the step-size controller's noise floor: residual 3-5e-5 above
   steady_tol = 1e-5 (the mechanism of `docs/method/forward_core.md`). Use `solver = "kvaerno5"` for C >= 10
   with tight steady tolerances.
"""
# end_time is allowed only where no steady state exists (a time-integrated AC field)
ALLOWED_END_TIME = ("ac_time_omega100",)

BASE = dict(
    name="base",
    shape="sphere",
    n=16,
    law="skalak",
    C=1.0,
    kappa_b=1e-3,
    flow="extensional",
    Ca_f=0.05,
    viscosity_ratio=1.0,
    t_end=1000.0,
    save_every=1000.0,
    solver="tsit5",
    rtol=1e-6,
    atol=1e-8,
    steady_tol=1e-5,
    max_steps=4000,
)
AC = dict(
    flow="quiescent",
    Ca_f=0.0,
    Ca_e=0.5,
    sigma_r=10.0,
    eps_r=1.0,
    Cm=50.0,
    Gm=0.0,
    charging="full",
    periodic=True,
    t_H=1.0,
)


def cases() -> dict[str, dict]:
    c = {"base": {}}
    for C in (10.0, 50.0, 100.0):
        c[f"C{C:g}_tsit5"] = dict(C=C)
    for C in (50.0, 100.0):  # the implicit solver where the explicit one is stability-bound
        c[f"C{C:g}_kvaerno5"] = dict(C=C, solver="kvaerno5", max_steps=400)
    for ca in (0.01, 0.1, 0.2, 0.3):
        c[f"Ca{ca:g}"] = dict(Ca_f=ca)
    for kb in (0.0, 1e-4, 1e-2):
        c[f"kb{kb:g}"] = dict(kappa_b=kb)
    for lam in (0.1, 5.0, 10.0):
        c[f"lambda{lam:g}"] = dict(viscosity_ratio=lam)
    c["p2_eps-0.5"] = dict(shape="legendre_p2", epsilon=-0.5)
    c["p2_eps-0.5_Ca0.3"] = dict(shape="legendre_p2", epsilon=-0.5, Ca_f=0.3)
    c["discocyte_kb0"] = dict(shape="evans_fung", kappa_b=0.0)
    for w in (0.01, 0.1, 1.0, 10.0, 100.0):
        c[f"ac_periodic_omega{w:g}"] = dict(AC, omega=w)
    c["ac_time_omega100"] = dict(AC, omega=100.0, periodic=False, t_end=20.0, save_every=20.0)
    c["dc_collapse"] = dict(toml="dc_sigma0.1_Ca0.05", t_end=500.0, save_every=500.0, max_steps=6000)
    return c


def scene_for(name: str, over: dict, n: int) -> Scene:
    """The case's scene: BASE (or an example file) with the case's keys, in the flat names of the
    result files' scene record (`Scene.resolved`)."""
    over = dict(over)
    if "toml" in over:
        d = Scene.from_toml(ROOT / "examples" / f"{over.pop('toml')}.toml").resolved()
        d["nondimensional"].update(over, n=n)
        return Scene.from_resolved(d)
    kw = dict(BASE, **over, name=name.replace("=", ""))
    kw["n"] = n
    return Scene.from_resolved({"nondimensional": kw, "physical": None})


def traced(model):
    """Python-float parameters as arrays, so cases that differ only in values share one compiled
    solve. Matched viscosities stay so (the model holds `viscosity_ratio=None`: no double layer)."""
    return jax.tree.map(
        lambda x: jnp.asarray(x, dtype=jnp.float64) if isinstance(x, float) and not isinstance(x, bool) else x, model
    )


def _solve(model, t_end, solver, rtol, atol, steady_tol, max_steps):
    options = SolveOptions(
        solver=solver_from_name(solver), rtol=rtol, atol=atol, steady_tol=steady_tol, max_steps=max_steps, dt0=1e-3
    )
    tr = simulate(model, t_end, jnp.asarray([t_end]), options=options)
    s = tr.state_final
    geo = meridian.geometry(s.r, s.y)
    rest = meridian.geometry(model.rest.r, model.rest.y)
    rate = model.vector_field(tr.t_final, s)
    diag = {
        "D": meridian.deformation(s.r, s.y),
        "area_change_percent": 100.0 * (meridian.area(geo) / meridian.area(rest) - 1.0),
        "volume_drift": meridian.volume(geo) / meridian.volume(rest) - 1.0,
        "spectral_tail": spectral.meridian_tail(s.r, s.y),
        "residual": jnp.max(jnp.stack([jnp.max(jnp.abs(a)) for a in jax.tree.leaves(rate)])),
        "pole_gap": s.y[0] - s.y[-1],
    }
    return tr, diag


_COMPILED: dict = {}


def run_case(name: str, sc: Scene) -> dict:
    model = traced(sc.build())
    params, static = eqx.partition(model, eqx.is_array)
    run = sc.run
    cfg = (run.t_end, run.solver, run.rtol, run.atol, run.steady_tol, run.max_steps)
    shapes = tuple((a.shape, str(a.dtype)) for a in jax.tree.leaves(params))
    key = (cfg, jax.tree.structure(params), shapes, static)
    try:
        hit = key in _COMPILED
    except TypeError:  # an unhashable static part: no sharing
        key, hit = None, False
    t0 = time.perf_counter()
    if hit:
        fn = _COMPILED[key]
    else:
        fn = eqx.filter_jit(lambda m: _solve(m, *cfg)).lower(model).compile()
        if key is not None:
            _COMPILED[key] = fn
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    tr, diag = jax.block_until_ready(fn(model))
    wall = time.perf_counter() - t0
    out = {
        "name": name,
        "n": sc.shape.n,
        "solver": run.solver,
        "status": tr.status(),
        "t_final": float(tr.t_final),
        "t_end": run.t_end,
        "max_steps": run.max_steps,
        "steps": int(tr.num_steps),
        "wall_s": wall,
        "compile_s": compile_s,
        "shared_compile": hit,
        "steady_tol": run.steady_tol,
        "r": np.asarray(tr.state_final.r).tolist(),
        "y": np.asarray(tr.state_final.y).tolist(),
        "load": os.getloadavg()[0],
    }
    out.update({k: float(v) for k, v in diag.items()})
    return out


def verdict(r: dict) -> str:
    nums = [r[k] for k in ("t_final", "D", "area_change_percent", "volume_drift", "spectral_tail")]
    if not all(np.isfinite(nums)) or not (np.all(np.isfinite(r["r"])) and np.all(np.isfinite(r["y"]))):
        return "FAIL (NaN in the outputs)"
    dv = abs(r["volume_drift"])
    if r["status"] == "end_time" and r["name"] not in ALLOWED_END_TIME:
        if dv > 1e-2:
            return f"WRONG SHAPE, not stopped (end_time, volume drift {dv:.0%})"
        return "FAIL (end_time: no steady state within t_end)"
    if r["status"] not in ALLOWED and r["status"] != "end_time":
        return f"FAIL (status {r['status']})"
    if r["status"] == "steady_state":
        if r["spectral_tail"] > 1e-2 or dv > 1e-2:
            return "SUSPECT (steady but under-resolved)"
        comp = r.get("companion")
        if comp is not None and comp["status"] == "steady_state":
            est = max(r["spectral_tail"], dv, 1e-6)
            if abs(comp["D"] - r["D"]) > 10 * est + 1e-3:
                return f"SUSPECT (companion N = {comp['n']} D differs by {abs(comp['D'] - r['D']):.1e})"
        return "ok"
    if dv > 1e-2:
        return f"named stop, late (the volume had drifted {dv:.0%} before it)"
    return "ok (named stop)"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("names", nargs="*")
    p.add_argument("--n", type=int, default=16)
    p.add_argument("--list", action="store_true")
    p.add_argument("--write-only", action="store_true")
    p.add_argument("--companion", type=int, default=None, help="rerun the steady cases at this N")
    args = p.parse_args(argv)
    cs = cases()
    if args.list:
        for k, v in cs.items():
            print(k, v)
        return
    path = ROOT / "benchmarks" / "results" / f"stiff_matrix_N{args.n}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    res = json.loads(path.read_text()) if path.exists() else {}
    meta = res.setdefault("meta", {})
    if not args.write_only:
        meta.update(
            {
                "machine": f"{platform.machine()} {platform.processor()}",
                "cpus": os.cpu_count(),
                "jax": jax.__version__,
                "date": datetime.now().isoformat(timespec="minutes"),
            }
        )
        meta.setdefault("load_start", os.getloadavg()[0])
        for name in args.names or list(cs):
            if name not in res:
                try:
                    res[name] = run_case(name, scene_for(name, cs[name], args.n))
                except Exception as e:  # an exception is itself a finding: record it
                    res[name] = {"name": name, "error": f"{type(e).__name__}: {e}"}
                path.write_text(json.dumps(res))
                show(res[name])
            r = res[name]
            if args.companion and "error" not in r and r["status"] == "steady_state" and "companion" not in r:
                c = run_case(name, scene_for(name, cs[name], args.companion))
                r["companion"] = {
                    k: c[k] for k in ("n", "status", "t_final", "steps", "D", "spectral_tail", "volume_drift", "wall_s")
                }
                path.write_text(json.dumps(res))
                print(f"   companion N={args.companion}: {c['status']} D={c['D']:.6f} (vs {r['D']:.6f})", flush=True)
        meta["load_end"] = os.getloadavg()[0]
        path.write_text(json.dumps(res))
    write(res, cs)


def show(r):
    if "error" in r:
        print(f"{r['name']:24s} ERROR {r['error']}", flush=True)
        return
    print(
        f"{r['name']:24s} {r['status']:15s} t={r['t_final']:8.2f} steps={r['steps']:6d} D={r['D']:+.5f} "
        f"dA={r['area_change_percent']:+.2f}% dV={r['volume_drift']:+.1e} tail={r['spectral_tail']:.1e} "
        f"res={r['residual']:.1e} wall={r['wall_s']:.1f}s compile={r['compile_s']:.1f}s load={r['load']:.1f} "
        f"-> {verdict(r)}",
        flush=True,
    )


def write(res, cs):
    meta = res.get("meta", {})
    lines = [
        "# Stiff and extreme cases: steady with a stated accuracy, or a named stop",
        "",
        f"`python benchmarks/stiff_matrix.py`, {meta.get('date')}, {meta.get('machine')} ({meta.get('cpus')} cores "
        f"shared with other jobs; load average {meta.get('load_start', float('nan')):.1f} at the start, "
        f"{meta.get('load_end', float('nan')):.1f} at the end; per-case load below), jax {meta.get('jax')}, cpu. Wall "
        "times exclude compilation and are upper bounds.",
        "",
        "One factor at a time around the base case: sphere, N = 16, Skalak C = 1, kappa_b = 1e-3, lambda = 1, "
        "extensional flow Ca_f = 0.05, Tsit5 rtol = 1e-6 / atol = 1e-8, steady at max |dx/dt| < 1e-5, t_end = 1000, "
        "max_steps = 4000 (Tsit5) or 400 (Kvaerno5): the step budget bounds each case. AC cases: quiescent fluid, "
        "Ca_e = 0.5, sigma_r = 10, eps_r = 1, C_m = 50, G_m = 0, full charging; `ac_periodic_*` in the periodic state "
        "(cycle-averaged traction, time in t_H), `ac_time_omega100` integrated in time (time in t_e, t_H = t_e, "
        "t_end = 20 t_e = 318 periods). `dc_collapse`: `examples/dc_sigma0.1_Ca0.05.toml` at N = 16.",
        "",
        f"Allowed outcomes: {', '.join(ALLOWED)} (end_time only for the time-integrated AC case, which has no steady "
        "state). Columns: tail = spectral tail of the final shape (relative truncation estimate), dV = volume drift "
        "(the physics conserves the volume), residual = max |dx/dt| at the stop, pole gap = y(north) - y(south).",
        "",
        "| case | changes | solver | status | t_final | steps | D | area change % | volume drift | spectral tail | "
        "residual | pole gap | wall (s) | compile (s) | load | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in cs:
        r = res.get(name)
        ch = ", ".join(f"{k}={v}" for k, v in cs[name].items()) or "-"
        if name.startswith("ac_"):
            ch = ", ".join(f"{k}={v}" for k, v in cs[name].items() if k in ("omega", "periodic", "t_end"))
        if r is None:
            lines.append(f"| {name} | {ch} | | not run | | | | | | | | | | | | |")
            continue
        if "error" in r:
            lines.append(f"| {name} | {ch} | | EXCEPTION | | | | | | | | | | | | FAIL: {r['error']} |")
            continue
        comp = r.get("companion")
        v = verdict(r) + ("" if comp is None else f"; N = {comp['n']}: {comp['status']}, D = {comp['D']:.5f}")
        lines.append(
            f"| {name} | {ch} | {r['solver']} | {r['status']} | {r['t_final']:.2f} | {r['steps']} | {r['D']:+.5f} | "
            f"{r['area_change_percent']:+.3f} | {r['volume_drift']:+.1e} | {r['spectral_tail']:.1e} | "
            f"{r['residual']:.1e} | {r['pole_gap']:.3f} | {r['wall_s']:.1f} | {r['compile_s']:.1f} | "
            f"{r['load']:.1f} | {v} |"
        )
    lines += ["", "## Findings", "", FINDINGS.strip()]
    path = ROOT / "benchmarks" / "reports" / "stiff_matrix.md"
    text = "\n".join(lines) + "\n"
    path.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
