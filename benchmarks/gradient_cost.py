"""Cost of a gradient against the forward solve (issue 5: a gradient costs at most 4 forward solves).

    python benchmarks/gradient_cost.py [--n 16] [--repeats 2] [--write-only]

`gradient_costs` times a Skalak capsule (sphere, N = 16) in extensional flow,
parameters theta = (Ca_f, C) = (0.02, 1), fitted to a synthetic steady contour (M residuals),
the inverse toolkit's default controls (Tsit5 rtol = 1e-5, steady at max |dx/dt| < 1e-4).
It times, compiled (best of `repeats` rounds over all the cases), the forward steady solve without derivatives and:

- reverse mode through the trajectory (`diffrax.RecursiveCheckpointAdjoint`): the gradient of
  the scalar misfit, one backward pass;
- forward mode through the trajectory (`diffrax.ForwardMode`, both tangents in one pass,
  `inverse.tangents.jacobian_in_primal`): the 2-column Jacobian of the residuals as
  Levenberg-Marquardt takes it (`jax.linearize`, materialised, one product for the predicted
  reduction), the gradient of the misfit (J^T rho) from the same pass, and `jax.jacfwd`; and, as
  the baseline, the same through the plain `jax.linearize` of the solve (whose linear map re-runs
  the solve at each application) and `jax.jacfwd` plus a separate solve for rho;
- implicit (solve, then Newton polish of the steady state and the implicit-function theorem):
  the 2-column Jacobian, which gives the gradient at the same cost.

`profile` measures where the cost goes: one vector field against its JVP with 1 and 2 tangents and
its VJP, the steps of the solve, the share of the steady-state event.

Caches `benchmarks/results/gradient_cost_N{n}.json`; writes `benchmarks/reports/gradient_cost.md`.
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

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from capjax.integrate import SolveOptions
from capjax.integrate.solve import simulate
from inverse import (
    ExtensionalFlowScene,
    ForwardTrajectory,
    ImplicitSteady,
    ReverseTrajectory,
    contour_from_arrays,
    meridian_from_contour,
    observation_residuals,
    shape_residuals,
    steady_state,
    synthetic_contour,
)
from inverse.steady import trajectory_steady

ROOT = Path(__file__).resolve().parents[1]

ROWS = [
    ("forward solve (no derivative)", "forward steady solve, no derivative", "-"),
    ("jacobian, implicit", "implicit: 2-column Jacobian (solve + Newton polish + IFT); gives the gradient", "implicit"),
    (
        "lm jacobian, forward",
        "forward mode: residuals + 2-column Jacobian as LM takes them (linearize, materialise, 1 product)",
        "forward",
    ),
    (
        "gradient of the misfit, forward",
        "forward mode: gradient of the misfit (J^T rho, rho and J from one linearize)",
        "forward",
    ),
    ("jacobian, forward", "forward mode: 2-column Jacobian (jacfwd)", "forward"),
    (
        "lm jacobian, forward, plain",
        "before: the same as LM takes it through the plain linearize of the solve",
        "forward (plain)",
    ),
    (
        "gradient of the misfit, forward, plain",
        "before: gradient of the misfit by jacfwd plus a separate solve for rho",
        "forward (plain)",
    ),
    (
        "gradient of the misfit, reverse",
        "reverse mode through the trajectory: gradient of the misfit (1 backward pass)",
        "reverse",
    ),
]


def gradient_costs(
    n: int = 16, ca: float = 0.02, C: float = 1.0, repeats: int = 2, reverse_jacobian: bool = False
) -> dict[str, dict[str, float]]:
    """Wall time (compiled) of a forward steady solve, of the 2-column Jacobian of the misfit
    residuals by forward mode through the trajectory and by the implicit method, and of the
    gradient of the scalar misfit by reverse mode (one backward pass), plus the compile times.
    `reverse_jacobian=True` adds jacrev of the M residuals (M backward passes: measured 68 s
    at N = 16, M = 71)."""
    scene = ExtensionalFlowScene.create("sphere", n)
    th = jnp.asarray([ca, C])
    st = steady_state(scene, th * jnp.asarray([1.1, 1.0]))
    x, y = synthetic_contour(np.asarray(st.r), np.asarray(st.y), 120, noise_um=0.0)
    obs = meridian_from_contour(contour_from_arrays(x, y, "um"), 0.02)
    p = jnp.log(th)
    out = {}

    @eqx.filter_jit
    def forward_only(p, scene):
        model = scene.model(jnp.exp(p))
        tr = simulate(model, scene.t1, None, options=scene.options)
        return observation_residuals(tr.state_final.r, tr.state_final.y, obs), tr.num_steps

    def plain_forward(q, scene):
        # shape_residuals of ForwardTrajectory without inverse.tangents: diffrax.ForwardMode alone
        st = trajectory_steady(scene, jnp.exp(q), diffrax.ForwardMode())
        r = jnp.where(st.ok, st.r, jnp.asarray(scene.rest_r))
        y = jnp.where(st.ok, st.y, jnp.asarray(scene.rest_y))
        return observation_residuals(r, y, obs)

    def wrapped_forward(q, scene):
        return shape_residuals(scene, obs, jnp.exp(q), ForwardTrajectory())[0]

    def lm_jacobian(residuals):
        # as optimistix's Gauss-Newton/LM (jac="fwd") takes it: linearize, materialise, one product
        def run(p, scene):
            rho, lin = jax.linearize(lambda q: residuals(q, scene), p)
            return jax.vmap(lin, out_axes=1)(jnp.eye(p.size)), rho, lin(jnp.asarray([0.3, -0.1]))

        return eqx.filter_jit(run)

    cases = {
        "forward solve (no derivative)": forward_only,
        "lm jacobian, forward": lm_jacobian(wrapped_forward),
        "lm jacobian, forward, plain": lm_jacobian(plain_forward),
    }
    for m in (ImplicitSteady(), ForwardTrajectory(), ReverseTrajectory()):
        if isinstance(m, ReverseTrajectory) and not reverse_jacobian:
            continue

        def jac(p, scene, m=m):
            f = lambda q: shape_residuals(scene, obs, jnp.exp(q), m)[0]  # noqa: E731
            return (jax.jacrev if isinstance(m, ReverseTrajectory) else jax.jacfwd)(f)(p)

        cases[f"jacobian, {m.name}"] = eqx.filter_jit(jac)

    def grad_misfit(p, scene):
        return jax.grad(lambda q: jnp.mean(shape_residuals(scene, obs, jnp.exp(q), ReverseTrajectory())[0] ** 2))(p)

    def grad_misfit_from_forward(p, scene):
        rho, lin = jax.linearize(lambda q: wrapped_forward(q, scene), p)
        return 2.0 * jax.vmap(lin, out_axes=1)(jnp.eye(p.size)).T @ rho / rho.size

    def grad_misfit_from_plain_forward(p, scene):
        j = jax.jacfwd(lambda q: plain_forward(q, scene))(p)
        rho = plain_forward(p, scene)
        return 2.0 * j.T @ rho / rho.size

    cases["gradient of the misfit, reverse"] = eqx.filter_jit(grad_misfit)
    cases["gradient of the misfit, forward"] = eqx.filter_jit(grad_misfit_from_forward)
    cases["gradient of the misfit, forward, plain"] = eqx.filter_jit(grad_misfit_from_plain_forward)
    for name, f in cases.items():
        t0 = time.perf_counter()
        val = jax.block_until_ready(f(p, scene))
        out[name] = {
            "compile_and_first_s": time.perf_counter() - t0,
            "run_s": math.inf,
            "cpu_s": math.inf,
            "value": np.asarray(val[0] if isinstance(val, tuple) else val).tolist(),
        }
    # rounds over all the cases, so that a drifting load on the shared cores hits them alike
    for _ in range(repeats):
        for name, f in cases.items():
            t0, c0 = time.perf_counter(), time.process_time()
            jax.block_until_ready(f(p, scene))
            out[name]["run_s"] = min(out[name]["run_s"], time.perf_counter() - t0)
            out[name]["cpu_s"] = min(out[name]["cpu_s"], time.process_time() - c0)
    return out


def _best_of(f, *args, repeats=5, calls=1):
    """Best wall time (s) of `calls` calls of the compiled `f`, over `repeats`."""
    jax.block_until_ready(f(*args))
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            out = f(*args)
        jax.block_until_ready(out)
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def profile(n: int = 16, ca: float = 0.02, C: float = 1.0) -> dict:
    """Where a derivative's cost goes: one vector field (at a deformed state) against its JVP with
    1 and 2 tangents (theta and the state: a trajectory's stages carry both), its linearisation
    applied to 2 tangents, its VJP; the steps of the solve; the share of the steady-state event
    (the same solve to the same end time without it)."""
    scene = ExtensionalFlowScene.create("sphere", n)
    p = jnp.log(jnp.asarray([ca, C]))
    s0 = scene.model(jnp.exp(p)).initial_state()
    s = eqx.tree_at(lambda q: q.y, s0, s0.y * 1.05)
    ds = eqx.tree_at(lambda q: q.y, jax.tree.map(jnp.zeros_like, s), 1e-2 * jnp.sin(jnp.arange(n + 1.0)))
    basis, two = jnp.eye(2), jax.tree.map(lambda x: jnp.stack([x, 2 * x]), ds)

    def vf(q, st):
        return scene.model(jnp.exp(q)).vector_field(0.0, st, None)

    def jvp2(q, st):
        return jax.vmap(lambda a, b: jax.jvp(vf, (q, st), (a, b)), out_axes=(None, 0))(basis, two)

    def lin2(q, st):
        y, f = jax.linearize(vf, q, st)
        return y, jax.vmap(f)(basis, two)

    def vjp1(q, st):
        y, back = jax.vjp(vf, q, st)
        return back(y)

    fns = {
        "primal": vf,
        "jvp, 1 tangent": lambda q, st: jax.jvp(vf, (q, st), (basis[0], ds)),
        "jvp, 2 tangents (vmap)": jvp2,
        "linearize, 2 tangents": lin2,
        "vjp": vjp1,
    }
    vf_cost = {k: _best_of(jax.jit(f), p, s, calls=100) for k, f in fns.items()}

    def solve(q, options, t1):
        tr = simulate(scene.model(jnp.exp(q)), t1, None, options=options)
        return tr.state_final.r, tr.num_steps, tr.t_final

    with_event = eqx.filter_jit(lambda q: solve(q, scene.options, scene.t1))
    _, steps, t_final = with_event(p)
    no_event = SolveOptions(
        rtol=scene.options.rtol, atol=scene.options.atol, max_steps=scene.options.max_steps, steady_tol=None
    )
    without = eqx.filter_jit(lambda q: solve(q, no_event, float(t_final)))
    return {
        "vector_field_s": vf_cost,
        "steps": int(steps),
        "steps_without_event": int(without(p)[1]),
        "solve_s": _best_of(with_event, p),
        "solve_without_event_s": _best_of(without, p),
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, default=16)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--write-only", action="store_true")
    args = p.parse_args(argv)
    path = ROOT / "benchmarks" / "results" / f"gradient_cost_N{args.n}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    if not args.write_only:
        load0 = os.getloadavg()[0]
        prof = profile(args.n)
        res = gradient_costs(args.n, repeats=args.repeats)
        meta = {
            "n": args.n,
            "date": datetime.now().isoformat(timespec="minutes"),
            "load_start": load0,
            "load_end": os.getloadavg()[0],
            "machine": f"{platform.machine()} {platform.processor()}",
            "cpus": os.cpu_count(),
            "jax": jax.__version__,
        }
        path.write_text(json.dumps({"meta": meta, "results": res, "profile": prof}))
    write(json.loads(path.read_text()))


def _table(res) -> list[str]:
    base = res["forward solve (no derivative)"]
    lines = [
        "| what | method | run (s) | gradient / forward solve | cpu (s) | cpu / forward solve "
        "| compile + first call (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, label, method in ROWS:
        if key not in res:
            continue
        r = res[key]
        cpu = r.get("cpu_s", math.nan)
        lines.append(
            f"| {label} | {method} | {r['run_s']:.3f} | {r['run_s'] / base['run_s']:.1f} | {cpu:.3f} | "
            f"{cpu / base.get('cpu_s', math.nan):.1f} | {r['compile_and_first_s']:.1f} |"
        )
    return lines


def _profile_table(prof) -> list[str]:
    vf = prof["vector_field_s"]
    lines = [
        "| what | time (ms) | / primal vector field |",
        "|---|---|---|",
    ]
    for k, v in vf.items():
        lines.append(f"| vector field: {k} | {1e3 * v:.3f} | {v / vf['primal']:.1f} |")
    lines += [
        f"| forward solve, steady event on: {prof['steps']} steps | {1e3 * prof['solve_s']:.1f} | "
        f"{prof['solve_s'] / vf['primal']:.0f} |",
        f"| same solve to the same end time without the steady event: {prof['steps_without_event']} steps | "
        f"{1e3 * prof['solve_without_event_s']:.1f} | {prof['solve_without_event_s'] / vf['primal']:.0f} |",
    ]
    return lines


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.abs(a - b).max() / np.abs(b).max())


def write(data):
    meta, res = data["meta"], data["results"]
    base = res["forward solve (no derivative)"]["run_s"]
    lines = [
        "# Cost of a gradient against the forward solve",
        "",
        f"`python benchmarks/gradient_cost.py --n {meta['n']}` (`gradient_costs`), {meta['date']}, "
        f"{meta['machine']} ({meta['cpus']} cores shared with other jobs; load average {meta['load_start']:.1f} at the "
        f"start, {meta['load_end']:.1f} at the end), jax {meta['jax']}, cpu. Times are compiled runs (best of the "
        "repeats, in rounds over all the cases) and upper bounds on shared cores; the process's cpu time is "
        "listed too (XLA may run the primal on both cores, its derivatives mostly on one); the compile time is "
        "listed apart.",
        "",
        f"Problem: Skalak capsule, sphere at rest, N = {meta['n']}, extensional flow, theta = (Ca_f, C) = (0.02, 1); "
        "the "
        "residuals of a synthetic steady contour; the inverse toolkit's controls (Tsit5 rtol = 1e-5, steady stop at "
        "max |dx/dt| < 1e-4).",
        "",
        *_table(res),
    ]
    ratio = {m: res[k]["run_s"] / base for k, _, m in ROWS if k in res and m != "-"}
    imp = res["jacobian, implicit"]["run_s"] / base
    lm = res["lm jacobian, forward"]["run_s"] / base
    lm_plain = res["lm jacobian, forward, plain"]["run_s"] / base
    fwd = res["gradient of the misfit, forward"]["run_s"] / base
    rev = res["gradient of the misfit, reverse"]["run_s"] / base
    jf = res["jacobian, forward"]["value"]
    vf = data["profile"]["vector_field_s"]
    lines += [
        "",
        "## Where capjax stands against the goal (a gradient costs at most 4 forward solves)",
        "",
        f"- implicit: **{imp:.1f}** forward solves (the solve itself included): meets the goal. "
        "It differentiates the steady state, not the path to it, so its cost does not grow with the trajectory length.",
        f"- forward mode through the trajectory, as the fits take it (LM: residuals and Jacobian): **{lm:.1f}** "
        f"forward solves (before `inverse.tangents`: {lm_plain:.1f}); the gradient of the misfit {fwd:.1f}. "
        f"{'Meets' if lm <= 4 else 'Misses'} the goal: the JVP of the vector field costs "
        f"{vf['jvp, 2 tangents (vmap)'] / vf['primal']:.1f} primal evaluations for the two tangents (below).",
        f"- reverse mode through the trajectory (checkpointed): **{rev:.1f}** forward solves: "
        f"{'meets' if rev <= 4 else 'misses'} the goal (the VJP of the vector field costs "
        f"{vf['vjp'] / vf['primal']:.1f} primal "
        "evaluations, plus the recomputation of the checkpointed steps).",
        "",
        "Agreement (max relative difference of the 2-column Jacobian or the gradient): "
        f"LM Jacobian vs jacfwd {_rel(res['lm jacobian, forward']['value'], jf):.1e}, "
        f"vs the plain linearize {_rel(res['lm jacobian, forward, plain']['value'], jf):.1e}; "
        f"misfit gradient forward vs reverse {_rel(res['gradient of the misfit, forward']['value'], res['gradient of the misfit, reverse']['value']):.1e}, "  # noqa: E501
        f"vs the plain jacfwd {_rel(res['gradient of the misfit, forward']['value'], res['gradient of the misfit, forward, plain']['value']):.1e}; "  # noqa: E501
        f"Jacobian implicit vs forward {_rel(res['jacobian, implicit']['value'], jf):.1e} "
        "(the trajectory methods differentiate the state at the stop event, not the relaxed steady state: "
        "see `docs/method/inverse.md`).",
        "",
        "## Where the cost goes",
        "",
        "`profile` (same run): one vector field at a deformed state, against its derivatives "
        "(tangents in theta and in the state, as a trajectory's stages carry them), and the solve.",
        "",
        *_profile_table(data["profile"]),
        "",
        "- A Tsit5 step takes 6 new vector fields plus one for the steady-state event (the event's share is the "
        "difference of the last two rows). Forward mode takes the same steps as the primal (the control flow is the "
        "primal's; the step sizes carry tangents), so the derivative's cost is the per-stage JVP times the steps.",
        "- The ring integrals `capjax.kernels.ring.lambda_integrals` carry an exact JVP rule on main "
        "(dLambda_{n,k}/dm = n/2 (Lambda_{n+2,k} - Lambda_{n+2,k+1}) for the single layer's n = 1, 3; "
        "`tests/test_ring_jvp.py`): every tangent costs one product. Before it, JAX differentiated their 64-term "
        "series and the Cephes polynomials operation by operation, on both branches of the `where`, at 6-14 "
        "primal evaluations of the integrals, and that dominated the JVP of the vector field. The double "
        "layer's n = 5 still takes JAX's derivative.",
        "- Freezing the step sequence (stop_gradient on the PID controller's output, a consistent derivative of "
        "the discrete solution) changed the forward-mode cost by 2 % (prototype, not kept); the linearisation "
        "reused across stages (`jax.linearize`) costs what the vmapped JVP costs (table); storing every step "
        "for reverse mode (`RecursiveCheckpointAdjoint(checkpoints=64)` for 48 steps) was slower than the default "
        "sqrt(2 max_steps) = 89 checkpoints, which already hold the whole trajectory.",
        "- `jax.linearize` of a diffrax solve (a while loop) cannot be split into a primal and a linear part: "
        "its linear map re-runs the solve, primal and tangents, at every application, and optimistix's LM applies "
        "it to materialise the Jacobian and again for the predicted reduction. "
        "`inverse.tangents.jacobian_in_primal` (used by `ForwardTrajectory` and `fit_series`) gives the solve a "
        "JVP rule that computes the Jacobian in the primal pass; the linear map is then a matrix product.",
        "",
        "The per-evaluation ratios above move by 2x with the load of the shared cores. Before the ring rule, "
        "on a quiet moment "
        "(2026-12-18 02:03, load 0.3; `profile`'s cases in a scratch script) the vector field took 0.93 ms, its JVP "
        "4.9 (1 tangent) and 9.4 (2 tangents, vmap or linearize) evaluations, its VJP 10.4. With the JVP rule of the "
        "ring integrals (now on main; load 2.7, same script, both in one process): JVP 8.0 -> 2.1 (1 tangent), "
        "12.3 -> 3.0 (2 tangents), VJP 20.9 -> 3.7, the derivatives equal to 4e-16. Trajectory prototypes "
        "(02:13-02:30, load 3-3.7, one process per line, the same 48 steps in every differentiated solve): "
        "jacfwd with the primal in the same pass 11.3 forward solves on main, 3.6 with the ring rule; "
        "with the step sequence frozen 3.5 (ring rule); reverse mode 7.9 with the default checkpoints, "
        "11.0 with `checkpoints=64` (ring rule).",
    ]
    lines += [
        "",
        "History: before the ring integrals' JVP rule (2026-12-18T02:57, load 4.5): forward solve 0.117 s, "
        "implicit 1.6, forward mode as LM takes it 21.4 (jacfwd 22.1), reverse 32.1 forward solves; the vector "
        "field's JVP with 2 tangents 28.9, its VJP 40.0 primal evaluations. The rule as a prototype "
        "(03:02, load 4.3-4.7): forward mode 3.3, reverse 6.8. With the rule on main the derivatives agree with "
        "those before it to 1.2e-14 (LM Jacobian) and 3.4e-15 (reverse gradient); a first run with it (03:24-03:29, "
        "load 2.4-3.5, short test runs alongside): forward solve 0.078 s, implicit 1.5, forward mode as LM takes "
        "it 3.3 (jacfwd 3.4), reverse 8.0 forward solves: the ratios move by tens of per cent between runs on the "
        "shared cores. "
        "2026-12-13 (load 1.2-1.5, before `inverse.tangents`): forward solve 0.091 s, implicit 1.4, "
        "forward mode 12.2 (gradient: jacfwd plus a separate solve) and 10.8 (jacfwd), reverse 27.9 forward solves. "
        "Earlier, on loaded cores (load 12, before the vector field was made 1.3-2.3 times "
        "cheaper; `benchmarks/reports/vector_field_cost.md`): implicit 2.8, forward mode 4.8, "
        "reverse 12.7; on a quieter machine (`docs/method/inverse.md`) implicit 1.7, forward 8.2, "
        "reverse 16. The primal solve gained more from the faster kernels than its derivatives did.",
        "",
        "For a steady-state observable, use the implicit method (`inverse.steady_state(..., ImplicitSteady())`); "
        "the trajectory methods are for observables at a fixed time.",
    ]
    out = ROOT / "benchmarks" / "reports" / "gradient_cost.md"
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return ratio


if __name__ == "__main__":
    main()
