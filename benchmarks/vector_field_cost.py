"""Cost of one vector-field evaluation against N, and what each physics option adds.

    python benchmarks/vector_field_cost.py [--ns 16 24 32 48 64] [--repeat 20]

Part 1: the discocyte in extensional flow (Skalak C = 1, kappa_b = 1e-3, lambda = 1).
For each N it records the compile time, the median wall time of one compiled evaluation,
the jaxpr size, and XLA's temporary memory. It then fits time ~ N^p over the larger N.
Part 2 (lean scenes): at one N, the same numbers for scene variants, showing that a scene
compiles only the physics it uses:
- no bending (kappa_b = 0);
- lambda = 1 (no double layer);
- no electric field (no Laplace operators or charge).
Writes `benchmarks/reports/vector_field_cost.md` and `benchmarks/figures/vector_field_cost.png`.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from datetime import date
from pathlib import Path

import equinox as eqx
import jax
import numpy as np

import capjax
from capjax.electrostatics.applied import ElectricField
from capjax.electrostatics.charging import FullCharging, MembraneElectrics, SimplifiedCharging

ROOT = Path(__file__).resolve().parents[1]


def make(n, kappa_b=1e-3, lam=1.0, electric=None, flow=0.1):
    r, y = capjax.evans_fung(n)
    return capjax.CapsuleModel.create(
        r,
        y,
        capjax.Skalak.from_young(1.0, 1.0),
        capjax.Extensional(flow) if flow else capjax.Quiescent(),
        bending=capjax.Bending(kappa_b) if kappa_b else None,
        viscosity_ratio=lam,
        electric=electric,
    )


def measure(model, repeat):
    state = model.initial_state()
    f = eqx.filter_jit(lambda m, s: m.vector_field(0.0, s))
    jaxpr = jax.make_jaxpr(lambda s: model.vector_field(0.0, s))(state)
    eqns = len(jaxpr.jaxpr.eqns)
    t0 = time.perf_counter()
    compiled = f.lower(model, state).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(model, state))
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(model, state))
        times.append(time.perf_counter() - t0)
    mem = None
    try:
        ma = compiled.compiled.memory_analysis() if hasattr(compiled, "compiled") else None
        mem = None if ma is None else ma.temp_size_in_bytes
    except Exception:
        mem = None
    return {"eqns": eqns, "compile_s": compile_s, "eval_ms": 1e3 * float(np.median(times)), "temp_bytes": mem}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ns", type=int, nargs="+", default=[16, 24, 32, 48, 64])
    p.add_argument("--repeat", type=int, default=20)
    p.add_argument("--lean-n", type=int, default=32)
    args = p.parse_args(argv)
    load = os.getloadavg()[0]
    rows = []
    for n in args.ns:
        m = measure(make(n), args.repeat)
        rows.append((n, m))
        print(
            f"N={n:4d} eval {m['eval_ms']:8.2f} ms  compile {m['compile_s']:6.1f} s  jaxpr {m['eqns']} eqns", flush=True
        )
    ns = np.array([r[0] for r in rows], float)
    ts = np.array([r[1]["eval_ms"] for r in rows])
    big = ns >= 24
    slope = float(np.polyfit(np.log(ns[big]), np.log(ts[big]), 1)[0]) if big.sum() >= 2 else float("nan")

    dc = ElectricField(0.3, MembraneElectrics(10.0, 50.0, 1.0, 0.0), charging=FullCharging())
    ac = ElectricField(
        0.5,
        MembraneElectrics(1.054, 282.0, 0.6, 6.75e-7),
        omega=2.5 / 282.0,
        charging=SimplifiedCharging(),
        periodic=True,
    )
    variants = [
        ("flow, kappa_b = 0, lambda = 1", dict(kappa_b=0.0)),
        ("flow, kappa_b = 1e-3, lambda = 1 (the main job)", dict()),
        ("flow, kappa_b = 1e-3, lambda = 5 (double layer)", dict(lam=5.0)),
        ("DC field (full charging), no flow, kappa_b = 1e-3", dict(electric=dc, flow=0.0)),
        ("AC periodic state (phasors), no flow, kappa_b = 1e-3", dict(electric=ac, flow=0.0)),
    ]
    lean = []
    for name, kw in variants:
        m = measure(make(args.lean_n, **kw), args.repeat)
        lean.append((name, m))
        print(f"{name:55s} eval {m['eval_ms']:8.2f} ms compile {m['compile_s']:6.1f} s jaxpr {m['eqns']}", flush=True)

    lines = [
        "# Vector-field cost against N, and lean scenes",
        "",
        f"`python benchmarks/vector_field_cost.py`, {date.today()}, {platform.machine()} "
        f"({os.cpu_count()} cores, load average {load:.1f} at the start: other jobs shared the cores, "
        f"so times are upper bounds), jax {jax.__version__}, {jax.devices()[0].platform}.",
        "",
        "## One evaluation of the discocyte's vector field (flow, kappa_b = 1e-3, lambda = 1)",
        "",
        "| N | eval (ms, median) | compile (s) | jaxpr equations | XLA temp memory (MB) |",
        "|---|---|---|---|---|",
    ]
    for n, m in rows:
        mem = "-" if m["temp_bytes"] is None else f"{m['temp_bytes'] / 1e6:.1f}"
        lines.append(f"| {n} | {m['eval_ms']:.2f} | {m['compile_s']:.1f} | {m['eqns']} | {mem} |")
    lines += [
        "",
        f"Fitted growth over N >= 24: time ~ N^{slope:.2f}. The kernel evaluation is O(N · Q) with "
        "Q = O(N) quadrature points per target, i.e. O(N^2). Carrying the meridian and the traction to "
        "the quadrature points contracts the (N+1) x Q x (N+1) difference matrices (`kernels.quadrature`): "
        "O(N^3) flops but memory-bound (the two matrices are 2 x 8 (N+1)^2 Q bytes, 54 MB at N = 96), "
        "so it is done in one pass per parity for all fields (`QuadraturePlan.differences`). It takes "
        "over from the kernels near N = 96, where the local exponent rises toward 3; the dense solve "
        "at lambda != 1 is O(N^3) with a small constant at these N. (Before the one-pass contraction "
        "and an elementwise single-layer sum, which XLA:CPU runs 2-3 times faster than the equivalent "
        "einsum, one evaluation took 2.4, 8.3 and 25.5 ms at N = 32, 64, 96 on the same machine.)",
        "",
        f"## Lean scenes (N = {args.lean_n})",
        "",
        "| scene | eval (ms) | compile (s) | jaxpr equations |",
        "|---|---|---|---|",
    ]
    for name, m in lean:
        lines.append(f"| {name} | {m['eval_ms']:.2f} | {m['compile_s']:.1f} | {m['eqns']} |")
    lines += [
        "",
        "Each option appears in the compiled program only when the scene uses it: κ_b = 0 drops the "
        "bending terms, λ = 1 the double layer and its dense solve, and a scene without a field "
        "has no Laplace operators and no charge in its state (tested in "
        "`tests/test_electric_capsule.py`).",
    ]
    (ROOT / "benchmarks" / "reports" / "vector_field_cost.md").write_text("\n".join(lines) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4, 3))
    ax.loglog(ns, ts, "o-", label="measured")
    ax.loglog(ns, ts[-1] * (ns / ns[-1]) ** 2, "k--", lw=0.8, label="N^2")
    ax.set_xlabel("N")
    ax.set_ylabel("one evaluation (ms)")
    ax.legend()
    fig.tight_layout()
    (ROOT / "benchmarks" / "figures").mkdir(parents=True, exist_ok=True)
    fig.savefig(ROOT / "benchmarks" / "figures" / "vector_field_cost.png", dpi=130)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
