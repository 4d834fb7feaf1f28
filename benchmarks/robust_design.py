"""Robust stiffness design over a range of strain rates (`inverse.robust_design`, issue 15 item 4).

    python benchmarks/robust_design.py [--n 12]

A spherical Skalak capsule (C = 1) in water (1 mPa s), a = 4 um, in uniaxial extensional flow whose
strain rate spans a device's range; the design is E_s (as Ca_f at the reference rate, the nodes'
weighted geometric mean) for a mean steady D of 0.1, with and without a lysis limit:

- `uniform`: e uniform on [50, 150]/s, 3 Gauss-Legendre nodes, limit 10 uN/m (not binding);
- `uniform, binding`: the same with a limit of 2.8 uN/m exceeded with probability <= 0.25: the
  limit wins over the mean-D target (the design is stiffer and its mean D below 0.1);
- `lognormal`: log e ~ N(log 100, 0.3^2), 5 Gauss-Hermite nodes, limit 10 uN/m.

Prints a table (optimum, mean D, exceedance smoothed and interpolated, the forward checks' largest
|D - D_quadrature|, L-BFGS steps, wall time: the first case of each node count includes compilation) and
writes `benchmarks/results/robust_design_N{n}.json`.
"""

from __future__ import annotations

import argparse
import json
import os
import time
import warnings
from pathlib import Path

import numpy as np

import inverse
from inverse import robust_design as R
from inverse.conditions import FlowConditions

HERE = Path(__file__).parent


def _reference(dist: R.AbstractConditionDistribution) -> float:
    v, w = dist.nodes()
    return float(np.exp(np.sum(w * np.log(v))))


def cases():
    uni, ln = R.UniformRange(50.0, 150.0, 3), R.LogNormalRange(100.0, 0.3, 5)
    return [
        ("uniform", uni, R.RobustObjective(0.1, 10e-6, 0.05)),
        ("uniform, binding", uni, R.RobustObjective(0.1, 2.8e-6, 0.25)),
        ("lognormal", ln, R.RobustObjective(0.1, 10e-6, 0.05)),
    ]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=12)
    a = ap.parse_args()
    scene = inverse.ExtensionalFlowScene.create("sphere", n=a.n, viscosity_ratio=1.0, bending=None)
    rows = []
    for name, dist, obj in cases():
        cond = FlowConditions(1e-3, _reference(dist), 4.0)
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            r = R.design_robust(scene, dist, obj, conditions=cond)
        wall = time.perf_counter() - t0
        err = max(abs(fc["deformation"] - fc["quadrature_deformation"]) for fc in r.forward_checks)
        rows.append(
            {
                "case": name,
                "nodes": len(r.nodes),
                "rule": r.distribution["rule"],
                "lysis_uN_per_m": obj.lysis_tension * 1e6,
                "p": obj.exceed_probability,
                "Ca_f_ref": r.values["Ca_f"],
                "E_s_uN_per_m": r.physical["E_s"]["value"],
                "mean_D": r.mean_deformation,
                "exceed_smoothed": r.exceed_probability_smoothed,
                "exceed_interpolated": r.exceed_probability,
                "max_forward_D_error": err,
                "steps": r.n_steps,
                "design_s": r.wall_s,
                "total_s": wall,
                "success": r.success,
                "warnings": [str(w.message) for w in caught],
            }
        )
    cols = "case|nodes|limit (uN/m), p|Ca_f(ref)|E_s (uN/m)|mean D|P~|P interp|fwd dD|steps|design s|total s"
    print("| " + " | ".join(cols.split("|")) + " |")
    print("|" + "---|" * 12)
    for x in rows:
        pi = "n/a" if x["exceed_interpolated"] is None else f"{x['exceed_interpolated']:.3f}"
        print(
            f"| {x['case']} | {x['nodes']} | {x['lysis_uN_per_m']:.3g}, {x['p']:g} | {x['Ca_f_ref']:.6g} | "
            f"{x['E_s_uN_per_m']:.4g} | {x['mean_D']:.5f} | {x['exceed_smoothed']:.3f} | {pi} | "
            f"{x['max_forward_D_error']:.1e} | {x['steps']} | {x['design_s']:.0f} | {x['total_s']:.0f} |"
        )
    out = HERE / "results" / f"robust_design_N{a.n}.json"
    out.write_text(json.dumps({"n": a.n, "load": os.getloadavg(), "rows": rows}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
