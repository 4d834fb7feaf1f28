"""Time-integration error against cost (vector-field evaluations, wall time), across solvers.

    python benchmarks/error_vs_cost.py [--n 24] [--t-end 40] [--only tsit5 euler kvaerno5 ros34pw2] [--write-only]

Scene: the main job (`examples/discocyte_extensional.toml`): Evans-Fung discocyte, Skalak
C = 1, kappa_b = 1e-3, Ca_f = 0.1, lambda = 1, at a fixed N (default 24). Every run integrates
to the same end time T (default 40, on the plateau of D(t): see below) with the steady-state
stop switched off (`steady_tol=None`), so all solvers are compared on the same quantity and no
solver profits from a looser stopping test. The error of a run is its distance from a
reference run at the same N (Tsit5, rtol = 1e-12): it is the time-integration error alone (the
spatial error of N = 24 is listed separately in the doc, from `benchmarks/reports/convergence_discocyte.md`).

Measured quantities per run: D(T) and its relative error; the shape error at T (max node
distance); the largest D error over the saved trajectory (every 1 time unit, the transient
included); steps; vector-field evaluations; wall time (compile excluded, measured apart).
Evaluations: Euler 1 per step; Tsit5 6 per step (accepted or rejected; FSAL) + 1; Kvaerno5:
its nominal count (5 stages per step) hides the Newton iterations and Jacobians, so the doc
also gives "evaluation equivalents" = wall time / (wall time of one evaluation, measured in the
same process) for every run.

Euler's linear stability limit is computed from the eigenvalues of the Jacobian of the vector
field along the reference trajectory (dt < min over eigenvalues of -2 Re(l) / |l|^2).

Results are cached in `benchmarks/results/error_vs_cost_N{n}.json` (a run is skipped when its
key is there); writes `benchmarks/reports/error_vs_cost.md` and `benchmarks/figures/error_vs_cost.png`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from datetime import datetime
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

import capjax
from capjax.integrate import SolveOptions, simulate, solver_from_name
from capjax.integrate.options import stages
from capjax.scene import Scene

ROOT = Path(__file__).resolve().parents[1]
REF = ("tsit5", 1e-12)

TSIT5_RTOLS = [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9]
KVAERNO5_RTOLS = [1e-4]
ROS34PW2_RTOLS = [1e-4, 1e-5, 1e-6, 1e-7, 1e-8]
EULER_DTS = {
    "discocyte": [0.2, 0.15, 0.13, 0.125, 0.12, 0.1, 0.05, 0.02, 0.01, 0.005, 0.002],
    "dc": [0.3, 0.2, 0.15, 0.13, 0.1, 0.05, 0.02, 0.01],
}


SCENES = {"discocyte": "discocyte_extensional", "dc": "dc_sigma10_Ca0.5"}
TITLES = {
    "discocyte": "the main job (discocyte, Skalak C = 1, kappa_b = 1e-3, Ca_f = 0.1, lambda = 1)",
    "dc": "the DC scene `examples/dc_sigma10_Ca0.5.toml` (discocyte, Skalak C = 1, kappa_b = 1e-3, no flow, "
    "sigma_r = 10, Ca_e = 0.5, C_m = 50, G_m = 0, full charging with charge relaxation, k_f = 1; "
    "time in t_e; the state holds the membrane charge)",
}


def model_for(n, scene="discocyte"):
    sc = Scene.from_toml(ROOT / "examples" / f"{SCENES[scene]}.toml")
    return sc.replace(shape={"n": n}).build()


def key_of(solver, p):
    return f"{solver}|{'dt' if solver == 'euler' else 'rtol'}={p:g}"


def evaluations(solver, stats):
    steps = int(stats["num_steps"])
    return stages(solver_from_name(solver)) * steps + (solver == "tsit5")  # Tsit5's first step adds one evaluation


def one_eval_ms(model, repeat=30):
    s = model.initial_state()
    f = eqx.filter_jit(lambda m, s: m.vector_field(0.0, s)).lower(model, s).compile()
    jax.block_until_ready(f(model, s))
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(f(model, s))
        ts.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(ts))


def run(model, solver, p, t_end, save):
    if solver == "euler":
        kw = dict(dt0=p, max_steps=int(math.ceil(t_end / p)) + 10)
    else:
        kw = dict(rtol=p, atol=1e-2 * p, max_steps=1000 if solver == "kvaerno5" else 200000, dt0=1e-3)
    options = SolveOptions(solver=solver_from_name(solver), steady_tol=None, **kw)
    fn = eqx.filter_jit(lambda m: simulate(m, t_end, save, options=options))
    t0 = time.perf_counter()
    fn = fn.lower(model).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    tr = jax.block_until_ready(fn(model))
    wall = time.perf_counter() - t0
    k = int(np.sum(np.isfinite(np.asarray(tr.ts))))
    rs, ys = np.asarray(tr.states.r)[:k], np.asarray(tr.states.y)[:k]
    D = [float(capjax.deformation(jnp.asarray(a), jnp.asarray(b))) for a, b in zip(rs, ys)]
    stats = {"num_steps": int(tr.num_steps)}
    return {
        "solver": solver,
        "param": p,
        "status": tr.status(),
        "t_final": float(tr.t_final),
        "steps": stats["num_steps"],
        "evaluations": evaluations(solver, stats),
        "wall_s": wall,
        "compile_s": compile_s,
        "ts": np.asarray(tr.ts)[:k].tolist(),
        "D": D,
        "r_final": rs[-1].tolist(),
        "y_final": ys[-1].tolist(),
        "finite": bool(np.all(np.isfinite(rs)) and np.all(np.isfinite(ys))),
    }


def euler_limit(model, ref, times=(0.0, 5.0, 10.0, 20.0, 40.0)):
    """Euler's linear stability limit from the Jacobian's eigenvalues at reference states."""
    x0, unravel = ravel_pytree(model.initial_state())

    def g(x):
        return ravel_pytree(model.vector_field(0.0, unravel(x)))[0]

    jac = jax.jit(jax.jacfwd(g))
    out = []
    ts = np.asarray(ref["ts"])
    for t in times:
        if t == 0.0:
            x = x0
        else:
            i = int(np.argmin(np.abs(ts - t)))
            x = jnp.asarray(ref["states"][i])
            t = float(ts[i])
        ev = np.linalg.eigvals(np.asarray(jac(x)))
        neg = ev[ev.real < -1e-6]
        out.append(
            {
                "t": t,
                "max_abs_eig": float(np.abs(ev).max()),
                "max_real": float(ev.real.max()),
                "euler_dt_max": float(np.min(-2 * neg.real / np.abs(neg) ** 2)),
            }
        )
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, default=24)
    p.add_argument("--scene", choices=sorted(SCENES), default="discocyte")
    p.add_argument("--t-end", type=float, default=40.0)
    p.add_argument("--only", nargs="*", default=["tsit5", "euler", "kvaerno5", "ros34pw2"])
    p.add_argument("--write-only", action="store_true")
    args = p.parse_args(argv)
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    tag = "" if args.scene == "discocyte" else f"_{args.scene}"
    cache_path = out / f"error_vs_cost{tag}_N{args.n}.json"
    cache = json.loads(cache_path.read_text()) if cache_path.exists() else {}
    save = jnp.arange(1.0, args.t_end + 1e-9, 1.0)
    model = model_for(args.n, args.scene)

    def store():
        cache_path.write_text(json.dumps(cache))

    if not args.write_only:
        cache.setdefault("meta", {}).setdefault("load_start", os.getloadavg())
        cache["meta"].update(
            {
                "n": args.n,
                "t_end": args.t_end,
                "machine": f"{platform.machine()} {platform.processor()}",
                "cpus": os.cpu_count(),
                "jax": jax.__version__,
                "date": datetime.now().isoformat(timespec="minutes"),
            }
        )
        if "eval_ms" not in cache["meta"]:
            cache["meta"]["eval_ms"] = one_eval_ms(model)
            store()
        plan = (
            [REF]
            + [("tsit5", r) for r in TSIT5_RTOLS] * ("tsit5" in args.only)
            + [("euler", d) for d in EULER_DTS[args.scene]] * ("euler" in args.only)
            + [("kvaerno5", r) for r in KVAERNO5_RTOLS] * ("kvaerno5" in args.only)
            + [("ros34pw2", r) for r in ROS34PW2_RTOLS] * ("ros34pw2" in args.only)
        )
        for solver, prm in plan:
            key = key_of(solver, prm)
            if key in cache:
                continue
            res = run(model, solver, prm, args.t_end, save)
            res["load"] = os.getloadavg()[0]
            cache[key] = res
            store()
            print(
                f"{key:22s} {res['status']:10s} t={res['t_final']:6.2f} steps={res['steps']:6d} "
                f"evals={res['evaluations']:7d} wall={res['wall_s']:7.2f}s compile={res['compile_s']:5.1f}s "
                f"D(T)={res['D'][-1] if res['D'] else float('nan'):.10f} load={res['load']:.1f}",
                flush=True,
            )
        if "euler_limit" not in cache["meta"]:
            # reference states along the trajectory, for the Jacobian's eigenvalues
            fn = eqx.filter_jit(
                lambda m: simulate(m, args.t_end, save, options=SolveOptions(rtol=1e-8, atol=1e-10, steady_tol=None))
            )
            tr = fn(model)
            k = int(np.sum(np.isfinite(np.asarray(tr.ts))))
            flat = [ravel_pytree(jax.tree.map(lambda a, i=i: a[i], tr.states))[0] for i in range(k)]
            ref = {"ts": np.asarray(tr.ts)[:k], "states": flat}
            cache["meta"]["euler_limit"] = euler_limit(
                model, ref, tuple(args.t_end * f for f in (0, 0.125, 0.25, 0.5, 1.0))
            )
            store()
        cache["meta"]["load_end"] = os.getloadavg()
        store()
    write(cache, args)


def table_rows(cache):
    ref = cache[key_of(*REF)]
    d_ref = np.asarray(ref["D"])
    r_ref, y_ref = np.asarray(ref["r_final"]), np.asarray(ref["y_final"])
    rows = []
    for key, r in cache.items():
        if key == "meta" or key == key_of(*REF):
            continue
        ok = r["finite"] and r["status"] == "end_time" and len(r["D"]) == len(d_ref)
        if ok:
            d = np.asarray(r["D"])
            e_d = abs(d[-1] - d_ref[-1]) / abs(d_ref[-1])
            e_traj = float(np.max(np.abs(d - d_ref)))
            e_shape = float(np.max(np.hypot(np.asarray(r["r_final"]) - r_ref, np.asarray(r["y_final"]) - y_ref)))
            ok = np.isfinite(e_d) and e_shape < 0.5
        lim = cache["meta"].get("euler_limit")
        unstable = r["solver"] == "euler" and lim is not None and r["param"] > min(e["euler_dt_max"] for e in lim)
        ok = ok and not unstable
        if not ok and not (r["finite"] and r["status"] == "end_time"):
            e_d = e_traj = e_shape = float("nan")
        rows.append(
            dict(
                key=key,
                r=r,
                ok=bool(ok),
                unstable=bool(unstable),
                e_d=e_d,
                e_traj=e_traj,
                e_shape=e_shape,
                equiv=r["wall_s"] / (1e-3 * cache["meta"]["eval_ms"]),
            )
        )
    order = {"tsit5": 0, "ros34pw2": 1, "kvaerno5": 2, "euler": 3}
    rows.sort(key=lambda x: (order[x["r"]["solver"]], -x["r"]["param"]))
    return rows


def cheapest(rows, solver, target, what="evaluations"):
    """The cheapest measured run of `solver` whose error in D(T) is at most `target` (None if none)."""
    pts = [x for x in rows if x["r"]["solver"] == solver and x["ok"] and x["e_d"] <= target]
    return min(pts, key=lambda x: x["r"][what] if what != "equiv" else x["equiv"]) if pts else None


def euler_fit(rows, t_end):
    """First-order fit e = a dt over the accurate Euler runs (e < 1e-2): returns a (None if < 2 runs)."""
    pts = [(x["r"]["param"], x["e_d"]) for x in rows if x["r"]["solver"] == "euler" and x["ok"] and 0 < x["e_d"] < 1e-2]
    if len(pts) < 2:
        return None
    dt, e = np.array(pts).T
    slope = np.polyfit(np.log(dt), np.log(e), 1)[0]
    return float(np.exp(np.mean(np.log(e) - np.log(dt)))), float(slope)


def interpolated(rows, solver, target, what="evaluations"):
    """Cost at error `target` by log-log interpolation between the two runs bracketing it
    (for a solver whose error falls monotonically with cost: Euler); None if not bracketed."""
    pts = sorted(
        [
            (x["r"][what] if what != "equiv" else x["equiv"], x["e_d"])
            for x in rows
            if x["r"]["solver"] == solver and x["ok"] and x["e_d"] > 0
        ],
        key=lambda t: t[0],
    )
    for (c0, e0), (c1, e1) in zip(pts[:-1], pts[1:]):
        if (e0 - target) * (e1 - target) <= 0 and e0 != e1:
            s = (math.log(target) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return math.exp(math.log(c0) + s * (math.log(c1) - math.log(c0)))
    return None


def reading_from_numbers(rows, meta, fit, ratio_1e4) -> list[str]:
    """The reading of a scene's table in numbers computed from it (used for the DC scene)."""
    lim = meta.get("euler_limit") or [{"max_abs_eig": float("nan"), "euler_dt_max": float("nan")}]
    lam = max(e["max_abs_eig"] for e in lim)
    dt_max = min(e["euler_dt_max"] for e in lim)
    tsr = [x for x in rows if x["r"]["solver"] == "tsit5" and x["ok"] and x["r"]["param"] >= 1e-7]
    t_end = meta["t_end"]
    out = [
        "- Tsit5 is **stability-bound**: "
        f"{min(x['r']['steps'] for x in tsr)}-{max(x['r']['steps'] for x in tsr)} steps "
        f"to T = {t_end:g} from rtol = 1e-3 to 1e-7, close to T |l|max / 3.3 = {t_end * lam / 3.3:.0f} "
        f"(|l|max = {lam:.1f}); at rtol = 1e-3 its error in D(T) is already "
        f"{min(x['e_d'] for x in tsr if x['r']['param'] == 1e-3):.1e}.",
    ]
    if fit is not None:
        dt4 = 1e-4 / fit[0]
        out.append(
            f"- Euler is **accuracy-bound**: first order (e = {fit[0]:.3g} dt), so 1e-4 needs dt = {dt4:.3g}, "
            f"{dt_max / dt4:.0f} times below its stability limit dt_max = {dt_max:.3g}."
        )
    try:
        r = float(ratio_1e4)
        out.append(
            f"- At 1e-4 Euler needs {r:.1f} times Tsit5's evaluations (goal >= 20); the ratio grows as "
            f"1/target, so 20 is reached near a target of {1e-4 * r / 20:.0e}."
        )
    except (TypeError, ValueError):
        pass
    out.append(
        "- Wall times: the cores were shared with up to five other jobs during these runs (per-run load "
        "in the table), so the evaluation counts, not the wall times, are the comparison."
    )
    return out


def write(cache, args):
    meta = cache["meta"]
    rows = table_rows(cache)
    ref = cache[key_of(*REF)]
    chk = cache.get(key_of("tsit5", 1e-9))
    lines = [
        "# Time-integration error against cost: Tsit5, Ros34PW2, Kvaerno5 and the paper's fixed-step Euler",
        "",
        f"`python benchmarks/error_vs_cost.py`, {meta['date']}, {meta['machine']} ({meta['cpus']} cores shared with "
        f"other jobs; load average {meta['load_start'][0]:.1f} at the start, "
        f"{meta.get('load_end', [float('nan')])[0]:.1f} at the end, "
        "per-run load in the JSON), jax " + meta["jax"] + ", cpu. Wall times are upper bounds (shared cores); "
        "compile time excluded.",
        "",
        f"Scene: {TITLES[args.scene]} at N = {meta['n']}. "
        f"Every run goes to the same end time T = {meta['t_end']:g} with the steady-state stop off. "
        f"Reference: Tsit5 at rtol = 1e-12, {ref['steps']} steps, D(T) = {ref['D'][-1]:.10f}"
        + (
            f" (Tsit5 rtol = 1e-9 differs from it by {abs(chk['D'][-1] - ref['D'][-1]) / ref['D'][-1]:.1e})."
            if chk
            else "."
        )
        + f" One vector-field evaluation: {meta['eval_ms']:.2f} ms (median, this process).",
        "",
    ]
    disco = args.scene == "discocyte"
    lines += (
        [
            "## Why a fixed end time, and why T = " + f"{meta['t_end']:g}",
            "",
            "At N = 24 the discocyte has no exact steady state: after the plateau (D = 0.5180 at t = 36) D falls "
            "slowly and linearly, dD/dt = -4.6e-5 (0.5153 at t = 100), the signature of the slow volume leak of the "
            "under-resolved rim (volume drift 4e-4 over t in [0, 5] at N = 24, `docs/method/forward_core.md`; the "
            "Jacobian's least stable eigenvalue is +1e-4). A steady-state stop max|dx/dt| < tol then fires at a time "
            "that depends on the solver's noise (Tsit5's step-size controller leaves velocity noise of about atol x "
            "stiff rate, Euler none), so the stopped D would measure the stopping test rather than the integrator. "
            "All runs therefore stop at the same T, on the plateau, and are compared there against the reference at "
            "the same T: the error is the time-integration error alone. An explicit one-step method's fixed points "
            "are exactly the zeros of the vector field, so for a true steady state the Euler error itself would "
            "vanish as t -> inf at any stable dt; what Euler loses is accuracy in the transient, which the plateau "
            "value inherits.",
            "",
        ]
        if disco
        else [
            "## Why a fixed end time, and why T = " + f"{meta['t_end']:g}",
            "",
            "The shape relaxes slowly after the charging transient (D = 0.393 at t = 40, 0.241 at 100, 0.2261 at 150, "
            "0.2239 at 200, 0.22366 at 300 in the N = 24 run of `benchmarks/reports/paper_electric.md`), so all runs "
            "stop at the same T, where D is within 3e-4 of its steady value, with the steady-state stop off, and are "
            "compared there against the reference at the same T: the error is the time-integration error alone, "
            "transient included.",
            "",
        ]
    )
    lines += [
        "## Euler's stability limit",
        "",
        "From the eigenvalues l of the Jacobian of the vector field (dt_max = min -2 Re l / |l|^2 over the stable "
        "modes):",
        "",
        "| t | max abs eigenvalue | max Re | Euler dt_max |",
        "|---|---|---|---|",
    ]
    for e in meta.get("euler_limit", []):
        lines.append(f"| {e['t']:g} | {e['max_abs_eig']:.2f} | {e['max_real']:+.1e} | {e['euler_dt_max']:.4f} |")
    lines += [
        "",
    ]
    lines += [
        "Measured: dt = 0.13, just above the plateau limit, still reaches T with the expected first-order error "
        "(the unstable mode grows by only 1.06 per step from a tiny seed); dt = 0.15 reaches T with D only 1.3e-3 "
        "off but a rippled shape (shape error 4.8e-2, D error up to 1e-2 on the way): beyond the stability limit Euler "
        "can return a plausible wrong shape with status end_time; dt = 0.2 blows up and is stopped by the "
        "poles_merging event at t = 14.4. Runs beyond the linear limit are left out of the cost comparison.",
        "",
        "The stiffest mode is real (bending and elastic relaxation of the highest retained mode; the velocity filter "
        "removes the top of the spectrum), and it stiffens as the cell opens: dt_max falls from 0.38 at rest to about "
        "0.126 on the plateau.",
        "",
    ] * disco
    lines += [
        "## Runs",
        "",
        "| solver | rtol / dt | status | steps | evaluations | eval. equivalents (wall / one eval) | wall (s) | "
        "compile (s) | load | rel. error D(T) | max abs D error over [0, T] | shape error at T |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for x in rows:
        r = x["r"]
        st = r["status"] if r["finite"] else r["status"] + " (non-finite)"
        st += " (dt beyond the linear stability limit)" if x["unstable"] else ""
        lines.append(
            f"| {r['solver']} | {r['param']:g} | {st} | "
            f"{r['steps']} | {r['evaluations']} | {x['equiv']:.0f} | {r['wall_s']:.2f} | {r['compile_s']:.1f} | "
            f"{r.get('load', float('nan')):.1f} | {x['e_d']:.1e} | {x['e_traj']:.1e} | {x['e_shape']:.1e} |"
        )
    lines += [
        "",
        "## At equal error in D(T)",
        "",
        "Tsit5 and Kvaerno5: the cheapest measured run whose error is at most the target (their cost is not "
        "monotone in rtol: see below). Euler: log-log interpolation between the two dt that bracket the target, "
        "and, beyond the smallest dt run, the first-order fit e = a dt (marked 'fit').",
        "",
        "| target rel. error in D(T) | Tsit5: evaluations (rtol) | Kvaerno5: nominal evaluations / eval. equivalents "
        "(rtol) | Euler: evaluations (dt) | Euler / Tsit5, evaluations | Euler / Tsit5, wall |",
        "|---|---|---|---|---|---|",
    ]
    fit = euler_fit(rows, meta["t_end"])
    summary = {}
    for target in (1e-3, 1e-4, 1e-5, 1e-6):
        ts_, kv = cheapest(rows, "tsit5", target), cheapest(rows, "kvaerno5", target, "equiv")
        ee = interpolated(rows, "euler", target)
        ew = interpolated(rows, "euler", target, "wall_s")
        how = "interpolated"
        if ee is None and fit is not None:
            dt = target / fit[0]
            ee, how = meta["t_end"] / dt, f"fit, dt = {dt:.1e}"
            eu = [x["r"] for x in rows if x["r"]["solver"] == "euler" and x["ok"]]
            last = min(eu, key=lambda r: r["param"])  # wall per step of the smallest-dt run
            ew = ee * last["wall_s"] / last["steps"]
        e_txt = "-" if ee is None else f"{ee:.0f} ({how})"
        t_txt = "-" if ts_ is None else f"{ts_['r']['evaluations']} ({ts_['r']['param']:g})"
        k_txt = "-" if kv is None else f"{kv['r']['evaluations']} / {kv['equiv']:.0f} ({kv['r']['param']:g})"
        ratio = "-" if (ee is None or ts_ is None) else f"{ee / ts_['r']['evaluations']:.1f}"
        wratio = "-" if (ew is None or ts_ is None) else f"{ew / ts_['r']['wall_s']:.1f}"
        summary[target] = ratio
        lines.append(f"| {target:.0e} | {t_txt} | {k_txt} | {e_txt} | {ratio} | {wratio} |")
    if fit is not None:
        lines += [
            "",
            f"Euler's error fit: e = {fit[0]:.3g} dt (observed order {fit[1]:.2f} over the runs with e < 1e-2).",
        ]
    lines += ["", f"**At 1e-4 the ratio of evaluations Euler / Tsit5 is {summary[1e-4]}** (goal >= 20)."]
    lim = meta.get("euler_limit") or [{"max_abs_eig": float("nan")}]
    lam = max(e["max_abs_eig"] for e in lim)
    tsr = [x for x in rows if x["r"]["solver"] == "tsit5" and x["ok"]]
    if not disco:
        lines += (
            ["", "## Reading", ""]
            + reading_from_numbers(rows, meta, fit, summary[1e-4])
            + ["", f"![error against cost](../figures/error_vs_cost_{args.scene}.png)"]
        )
    lines += [
        "",
        "## Reading",
        "",
        f"- Tsit5 is **stability-bound**, not accuracy-bound, at this N: from rtol = 1e-3 to 1e-7 it takes "
        f"{min(x['r']['steps'] for x in tsr)}-{max(x['r']['steps'] for x in tsr)} steps to T = {meta['t_end']:g}, "
        "close to "
        f"T |l|max / 3.3 = {meta['t_end'] * lam / 3.3:.0f} (|l|max = {lam:.1f}, Tsit5's stability interval on the "
        "negative real axis is about 3.3). Its error falls by orders of magnitude at nearly constant cost, so its "
        "cost at 1e-3, 1e-4, 1e-5 is the same ~1260 evaluations.",
        "- Euler is **accuracy-bound**: its stability limit (dt ~ 0.126) is 25 times larger than the dt = 0.005 that "
        "1e-4 needs, and its error is first order (e ~ 0.019 dt). So the ratio Euler / Tsit5 grows as 1/target: "
        "about 0.6 at 1e-3, 6 at 1e-4, 60 at 1e-5 (Euler extrapolated by its measured first-order fit), 600 at 1e-6. "
        "The goal (>= 20 at 1e-4) is not met at N = 24 on this scene: the issue's factor 20 is reached at an error of "
        "about 3e-5. Per evaluation, Euler's stability interval (2 per evaluation) beats Tsit5's (3.3 per 6 "
        "evaluations), so an explicit adaptive method cannot gain more than the accuracy it buys in the transient.",
        "- What would change it: a stiffer scene (larger N, C or kappa_b) lowers Euler's stability limit toward the "
        "accuracy-bound dt and raises Tsit5's cost in proportion; an implicit or IMEX solver removes the stability "
        "bound for both. Not at this N: Kvaerno5 (rtol = 1e-4, the only tolerance run: its compile alone took 107 s) "
        "takes 390 steps, more than Tsit5, because the transient limits its steps by accuracy, and each implicit "
        "step pays Newton iterations and a dense Jacobian of the 2(N+1)-dimensional state: ~90 times Tsit5's wall "
        "time (its nominal 5 evaluations per step hide all of this; see the evaluation equivalents). The implicit "
        "solver pays off only where the explicit one is stability-bound by orders of magnitude (C >= 50: "
        "`benchmarks/reports/stiff_matrix.md`).",
        "- The Rosenbrock-W Ros34PW2 (2026-12-18, load 3-4, `capjax.integrate.rosenbrock`: 4 evaluations a step, "
        "no Newton, its finite-difference Jacobian kept across steps) costs what Tsit5 costs on this non-stiff "
        "job: 3.3 s at rtol = 1e-6 (398 steps, error 3.9e-7; Tsit5's rows were measured another day at load "
        "8-10: 3.9 s; side by side, `benchmarks/reports/stiff_solver.md` gives 0.75x Tsit5's run time at this "
        "N); its order 3 needs more steps at tight tolerances (1282 at 1e-8), and it reaches an error of 1e-4 "
        "with the fewest evaluations (408 at rtol 1e-4). Its evaluation count is of the stages only: each "
        "Jacobian it forms (8 in a run here) adds 2(N+1) + 2 = 52 evaluations in one batch, in the wall time.",
        "- Wall time follows evaluations for the explicit solvers (Euler's per-step overhead is lower: compare the "
        "evaluation equivalents), but the cores were shared (load 8-13), so wall ratios are only indicative.",
    ] * disco
    lines += (
        [
            "",
            "## Spatial error at this N, for comparison",
            "",
            "From `benchmarks/reports/convergence_discocyte.md` (Tsit5 rtol = 1e-8, against N = 96): at N = 24 the "
            "error in D is 6.6e-4 (absolute) at t = 5 and 9.8e-3 at the end of the run, the shape error 7.0e-3 and "
            "1.7e-2. The time-integration errors in the table are to be read against these: an error in D(T) of 1e-4 "
            "relative (5e-5 absolute) is far below the N = 24 spatial error, so at N = 24 a loose tolerance is enough "
            "for the physics; the 1e-4 target is the issue's comparison point.",
            "",
            "![error against cost](../figures/error_vs_cost.png)",
        ]
        if disco
        else []
    )
    tag = "" if disco else f"_{args.scene}"
    path = ROOT / "benchmarks" / "reports" / f"error_vs_cost{tag}.md"
    path.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    style = {"tsit5": ("o-", "C0"), "ros34pw2": ("D-", "C1"), "kvaerno5": ("s-", "C2"), "euler": ("^-", "C3")}
    for solver, (mk, c) in style.items():
        pts = [x for x in rows if x["r"]["solver"] == solver and x["ok"]]
        if not pts:
            continue
        ax[0].loglog(
            [x["r"]["evaluations"] for x in pts], [max(x["e_d"], 1e-16) for x in pts], mk, color=c, label=solver
        )
        ax[1].loglog([x["r"]["wall_s"] for x in pts], [max(x["e_d"], 1e-16) for x in pts], mk, color=c, label=solver)
    for a in ax:
        a.axhline(1e-4, color="0.6", lw=0.8, ls="--")
        a.set_ylabel("relative error in D(T)")
        a.legend(fontsize=7)
    ax[0].set_xlabel("vector-field evaluations (Kvaerno5: nominal; Ros34PW2: stages)")
    ax[1].set_xlabel("wall time (s, compile excluded)")
    fig.suptitle(f"{SCENES[args.scene]}, N = {meta['n']}, T = {meta['t_end']:g}", fontsize=9)
    fig.tight_layout()
    (ROOT / "benchmarks" / "figures").mkdir(exist_ok=True, parents=True)
    fig.savefig(ROOT / "benchmarks" / "figures" / f"error_vs_cost{tag}.png", dpi=130)


if __name__ == "__main__":
    main()
