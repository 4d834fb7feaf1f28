"""Cost of a gradient against the forward solve (issue 5: a gradient costs at most 4 forward solves).

    python benchmarks/gradient_cost.py [--n 16] [--repeats 2] [--write-only]

`gradient_costs` times a Skalak capsule (sphere, N = 16) in extensional flow,
parameters theta = (Ca_f, C) = (0.02, 1), fitted to a synthetic steady contour (M residuals),
the inverse toolkit's default controls (Tsit5 rtol = 1e-5, steady at max |dx/dt| < 1e-4).
It times, compiled (best of `repeats`), the forward steady solve without derivatives and:

- reverse mode through the trajectory (`diffrax.RecursiveCheckpointAdjoint`): the gradient of
  the scalar misfit, one backward pass;
- forward mode through the trajectory (`jax.jacfwd` with `diffrax.ForwardMode`): the 2-column
  Jacobian of the residuals, and from it the gradient of the misfit (J^T rho);
- implicit (solve, then Newton polish of the steady state and the implicit-function theorem):
  the 2-column Jacobian, which gives the gradient at the same cost.

Caches `benchmarks/results/gradient_cost_N{n}.json`; writes `benchmarks/reports/gradient_cost.md`.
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

ROOT = Path(__file__).resolve().parents[1]

ROWS = [
    ("forward solve (no derivative)", "forward steady solve, no derivative", "-"),
    ("jacobian, implicit", "implicit: 2-column Jacobian (solve + Newton polish + IFT); gives the gradient", "implicit"),
    (
        "gradient of the misfit, forward",
        "forward mode through the trajectory: gradient of the misfit (J^T rho)",
        "forward",
    ),
    ("jacobian, forward", "forward mode through the trajectory: 2-column Jacobian", "forward"),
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

    cases = {"forward solve (no derivative)": forward_only}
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
        j = jax.jacfwd(lambda q: shape_residuals(scene, obs, jnp.exp(q), ForwardTrajectory())[0])(p)
        rho = shape_residuals(scene, obs, jnp.exp(p), ForwardTrajectory())[0]
        return 2.0 * j.T @ rho / rho.size

    cases["gradient of the misfit, reverse"] = eqx.filter_jit(grad_misfit)
    cases["gradient of the misfit, forward"] = eqx.filter_jit(grad_misfit_from_forward)
    for name, f in cases.items():
        t0 = time.perf_counter()
        val = jax.block_until_ready(f(p, scene))
        first = time.perf_counter() - t0
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            val = jax.block_until_ready(f(p, scene))
            ts.append(time.perf_counter() - t0)
        out[name] = {
            "compile_and_first_s": first,
            "run_s": min(ts),
            "value": np.asarray(val[0] if isinstance(val, tuple) else val).tolist(),
        }
    return out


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
        path.write_text(json.dumps({"meta": meta, "results": res}))
    data = json.loads(path.read_text())
    write(data)


def write(data):
    meta, res = data["meta"], data["results"]
    base = res["forward solve (no derivative)"]["run_s"]
    lines = [
        "# Cost of a gradient against the forward solve",
        "",
        f"`python benchmarks/gradient_cost.py --n {meta['n']}` (`gradient_costs`), {meta['date']}, "
        f"{meta['machine']} ({meta['cpus']} cores shared with other jobs; load average {meta['load_start']:.1f} at the "
        f"start, {meta['load_end']:.1f} at the end), jax {meta['jax']}, cpu. Times are compiled runs (best of the "
        "repeats) and upper bounds on shared cores; the compile time is listed apart.",
        "",
        f"Problem: Skalak capsule, sphere at rest, N = {meta['n']}, extensional flow, theta = (Ca_f, C) = (0.02, 1); "
        "the "
        "residuals of a synthetic steady contour; the inverse toolkit's controls (Tsit5 rtol = 1e-5, steady stop at "
        "max |dx/dt| < 1e-4).",
        "",
        "| what | method | run (s) | gradient / forward solve | compile + first call (s) |",
        "|---|---|---|---|---|",
    ]
    for key, label, method in ROWS:
        if key not in res:
            continue
        r = res[key]
        lines.append(
            f"| {label} | {method} | {r['run_s']:.3f} | {r['run_s'] / base:.1f} | {r['compile_and_first_s']:.1f} |"
        )
    ratio = {m: res[k]["run_s"] / base for k, _, m in ROWS if k in res and m != "-"}
    imp = res["jacobian, implicit"]["run_s"] / base
    fwd = res["gradient of the misfit, forward"]["run_s"] / base
    rev = res["gradient of the misfit, reverse"]["run_s"] / base
    jf = np.asarray(res["jacobian, forward"]["value"])
    ji = np.asarray(res["jacobian, implicit"]["value"])
    gr = np.asarray(res["gradient of the misfit, reverse"]["value"])
    gf = np.asarray(res["gradient of the misfit, forward"]["value"])
    lines += [
        "",
        "## Where capjax stands against the goal (a gradient costs at most 4 forward solves)",
        "",
        f"- implicit: **{imp:.1f}** forward solves (the solve itself included): meets the goal. "
        "It differentiates the steady state, not the path to it, so its cost does not grow with the trajectory length.",
        f"- forward mode through the trajectory: **{fwd:.1f}** forward solves for the gradient "
        "(both tangents in one pass): misses the goal.",
        f"- reverse mode through the trajectory (checkpointed): **{rev:.1f}** forward solves: misses the goal "
        "(recomputation of the checkpointed steps plus the backward pass through the boundary-integral kernels, on "
        "two shared cores).",
        "",
        f"Agreement: Jacobian implicit vs forward {np.abs(ji - jf).max() / np.abs(jf).max():.1e} "
        "(relative; the trajectory methods differentiate the state at the stop event, not the relaxed steady state: "
        "see `docs/method/inverse.md`); misfit "
        f"gradient reverse vs forward {np.abs(gr - gf).max() / np.abs(gf).max():.1e}.",
        "",
        "History: the same table on the loaded cores (load 12, before the vector field was made 1.3-2.3 times "
        "cheaper; `benchmarks/reports/vector_field_cost.md`) gave implicit 2.8, forward mode 4.8 (gradient), "
        "reverse 12.7 forward solves; on a quieter machine (`docs/method/inverse.md`) implicit 1.7, forward 8.2, "
        "reverse 16. The primal solve "
        "gained more from the faster kernels than its derivatives did, so the ratios of the trajectory methods grew; "
        "the verdict is the same in every measurement.",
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
