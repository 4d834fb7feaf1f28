"""The discocyte's opening thresholds in extensional flow, located by continuation (issue 14).

    python benchmarks/continuation_thresholds.py                  # C = 10 and C = 1 at N = 64, then N = 48
    python benchmarks/continuation_thresholds.py --only C10_N64   # one case (results kept per case)
    python benchmarks/continuation_thresholds.py --report         # the report from the stored cases

The scene is benchmarks/scenes/discocyte_C10_Ca0.04_conserve_volume.toml (Evans-Fung discocyte,
Skalak, kappa_b = 1e-3, lambda = 1, the net-flux correction on, as in the C = 10 brackets of
benchmarks/reports/discocyte_c10.md), with C = 1 or 10 and N = 48 or 64. The biconcave branch is
continued in Ca_f by pseudo-arclength (`inverse.continuation.steady_branch`) from Ca_f = 0.001
(Newton from the rest shape) until it folds, with the stability of each state by symmetry class.

**Criterion.** The time integrations call a run "opened" when the steady state they reach has no
polar dimple (max(y) - y(pole) < 1e-3): started from the rest shape, a run stays biconcave as long
as a *stable* biconcave steady state exists on the branch it follows. Those runs start up-down
symmetric and their dynamics keep that symmetry to round-off, so what they see is the stability
in the symmetric class: the threshold is the end of the symmetric-stable biconcave branch, its
first fold (the branch turns back, the states past it are unstable), its first loss of stability
in the symmetric class, or the Ca_f at which its dimple closes, whichever comes first. Where the
antisymmetric (cup-like) modes turn unstable is reported apart: a symmetric run cannot show it.

Writes benchmarks/results/continuation_thresholds.json (per case) and
benchmarks/reports/continuation_thresholds.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import time
from datetime import date
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "benchmarks" / "scenes" / "discocyte_C10_Ca0.04_conserve_volume.toml"
RESULTS = ROOT / "benchmarks" / "results" / "continuation_thresholds.json"
REPORT = ROOT / "benchmarks" / "reports" / "continuation_thresholds.md"
# case: (C, N, start, stop, the time integrations' bracket, the paper's)
CASES = {
    "C10_N64": (10.0, 64, 0.001, 0.08, (0.040, 0.045), "at or below 0.04"),
    "C1_N64": (1.0, 64, 0.001, 0.04, (0.0125, 0.015), "(0.015, 0.017]"),
    "C10_N48": (10.0, 48, 0.001, 0.08, (0.040, 0.045), "at or below 0.04"),
    "C1_N48": (1.0, 48, 0.001, 0.04, (0.0125, 0.015), "(0.015, 0.017]"),
}


def load() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip().split("load average:")[-1].strip()


def threshold(r: dict) -> dict:
    """The end of the stable biconcave branch in the up-down symmetric class (module docstring)
    from a stored case: the first fold, the first loss of symmetric stability, or the closing of
    the dimple, whichever has the smallest Ca_f (before the first fold Ca_f grows along the
    branch); and, apart, where the antisymmetric modes first turn unstable."""
    b = r["branch"]
    ca, sym, anti, dim = (np.asarray(b[k]) for k in ("Ca_f", "symmetric", "antisymmetric", "dimple"))
    cands = [(f["Ca_f"], "fold", f["located"]) for f in r["folds"][:1]]
    k_sym = np.nonzero((sym[:-1] < 0) & (sym[1:] >= 0))[0]
    for e in r["bifurcations"]:
        if e["class"] == "symmetric" and k_sym.size and e["Ca_f"] >= ca[k_sym[0]] - 1e-12:
            cands.append((e["Ca_f"], "loss of stability (symmetric)", e["located"]))
            break
    k_dim = np.nonzero((dim[:-1] > 1e-3) & (dim[1:] <= 1e-3))[0]
    if k_dim.size:  # linear interpolation of the dimple's closing between two points (not located further)
        k = k_dim[0]
        t = (dim[k] - 1e-3) / (dim[k] - dim[k + 1])
        cands.append((float(ca[k] + t * (ca[k + 1] - ca[k])), "dimple closes", False))
    anti_onset = next((e["Ca_f"] for e in r["bifurcations"] if e["class"] == "antisymmetric"), float("nan"))
    if not cands:
        return {"threshold": float("nan"), "kind": "none found", "located": False, "antisymmetric": anti_onset}
    p, kind, located = min(cands)
    return {"threshold": float(p), "kind": kind, "located": bool(located), "antisymmetric": anti_onset}


def run_case(key: str, control=None) -> dict:
    import inverse
    from capjax.scene import Scene

    c, n, start, stop, bracket, paper = CASES[key]
    scene = Scene.from_toml(SCENE).replace(shape={"n": n}, membrane={"C": c})
    problem, theta = inverse.continuation.problem_from_scene(scene)
    load0 = load()
    t0 = time.perf_counter()
    branch = inverse.continuation.steady_branch(
        problem,
        "Ca_f",
        start,
        stop,
        theta=theta,
        max_points=120,
        **({} if control is None else {"control": control}),
        end_at_fold=True,
        locate_rtol=1e-4,
        on_point=lambda line: print(f"  [{key} {time.perf_counter() - t0:6.0f} s] {line}", flush=True),
    )
    wall = time.perf_counter() - t0
    out = {
        "C": c,
        "N": n,
        "bracket": bracket,
        "paper": paper,
        "wall_s": wall,
        "load_start": load0,
        "load_end": load(),
        "cpus": os.cpu_count(),
        "points": len(branch),
        "status": branch.status,
        "folds": [
            {"Ca_f": e.parameter, "D": e.deformation, "located": e.located, "dimple": float(e.y.max() - e.y[0])}
            for e in branch.folds
        ],
        "bifurcations": [
            {"Ca_f": e.parameter, "class": e.symmetry, "D": e.deformation, "located": e.located}
            for e in branch.bifurcations
        ],
        "branch": {
            "Ca_f": branch.parameter.tolist(),
            "D": branch.deformation.tolist(),
            "dimple": branch.dimple.tolist(),
            "symmetric": np.real(branch.symmetric).tolist(),
            "antisymmetric": np.real(branch.antisymmetric).tolist(),
            "dp_ds": branch.dp_ds.tolist(),
            "max_rate": branch.rate.tolist(),
            "coupling": branch.coupling.tolist(),
        },
    }
    print(json.dumps({k: v for k, v in out.items() if k != "branch"}, indent=1), flush=True)
    return out


def stored() -> dict:
    """Every stored case: the merged file, then the per-case files (newer)."""
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    for key in CASES:
        f = RESULTS.with_name(f"{RESULTS.stem}_{key}.json")
        if f.exists():
            results[key] = json.loads(f.read_text())
    return results


def report(results: dict) -> str:
    lines = [
        "# The discocyte's opening thresholds by continuation",
        "",
        f"`python benchmarks/continuation_thresholds.py`, {date.today().isoformat()}, {platform.machine()}, "
        f"{os.cpu_count()} cores shared with other jobs (load average at the start and end of each case in the "
        "table: wall times are upper bounds). Scene benchmarks/scenes/discocyte_C10_Ca0.04_conserve_volume.toml "
        "(Evans-Fung, Skalak, kappa_b = 1e-3, lambda = 1, net-flux correction on) with C and N as given; "
        "pseudo-arclength in Ca_f from 0.001 (Newton from the rest shape), `inverse.continuation.steady_branch`, "
        "folds and stability changes located to 1e-4 relative in Ca_f; first arclength step 0.05 "
        "(C = 10, N = 64: the defaults) or 0.1 (`--ds 0.1`, the others).",
        "",
        "**Criterion** (the time integrations' one): a run started from the rest shape opens (ends with no polar "
        "dimple) where no stable biconcave steady state is left. Those runs start up-down symmetric and keep "
        "the symmetry to round-off, so the threshold is the end of the biconcave branch that is stable in the "
        "symmetric class: its first fold, its first loss of symmetric stability, or where its dimple closes, "
        "whichever comes first. Where the antisymmetric modes turn unstable (column 'antisymmetric onset') is "
        "reported apart: a symmetric run cannot show it (its seed is round-off).",
        "",
        "| C | N | threshold Ca_f | what ends the branch | time integrations (N = 64) | paper | inside? | "
        "antisymmetric onset | points | wall (s) | load (start / end) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key in CASES:
        if key not in results:
            continue
        r = {**results[key], **threshold(results[key])}
        lo, hi = r["bracket"]
        end = lo if r["threshold"] <= lo else hi  # the nearer end of the bracket
        inside = "yes" if lo < r["threshold"] <= hi else f"no ({(r['threshold'] / end - 1) * 100:+.1f} % from {end})"
        lines.append(
            f"| {r['C']:g} | {r['N']} | {r['threshold']:.5f} | {r['kind']}{'' if r['located'] else ' (not located)'} | "
            f"({lo}, {hi}] | {r['paper']} | {inside} | {r['antisymmetric']:.5f} | {r['points']} | {r['wall_s']:.0f} | "
            f"{r['load_start'].split(',')[0]} / {r['load_end'].split(',')[0]} |"
        )
    lines += [
        "",
        "**What the branches show.** At both C the opening is a fold (saddle-node) of the biconcave branch: "
        "Ca_f grows along it to a largest value and turns back, and past the turn the leading symmetric "
        "eigenvalue is positive. Below the fold a stable biconcave state exists and a symmetric run from rest "
        "settles on it; above it none does and the run opens to the prolate branch. The slow openings of "
        "the time integrations just above their brackets (t of about 180 at C = 10, Ca_f = 0.045; about "
        "495 at C = 1, Ca_f = 0.015) are the passage past this saddle-node's ghost. The dimple is still "
        "open at the fold (0.31 at C = 1, 0.42 at C = 10): the shape does not flatten continuously; it "
        "jumps. At C = 1, N = 48 and N = 64 agree to 8e-5 relative; at C = 10 the N = 48 branch folds "
        "early (Ca_f = 0.0345, 15 % below N = 64): the compressed C = 10 membrane's buckling modes are "
        "under-resolved at N <= 48 (benchmarks/reports/discocyte_c10.md, where N = 48 runs snap or leak "
        "volume), so N = 64 is the resolved value there (no N = 96 branch was run to confirm it).",
        "",
        "**Antisymmetric modes.** Along both branches the leading antisymmetric eigenvalue (an up-down "
        "asymmetric, cup-like deformation) crosses zero at Ca_f of about 0.007, far below the opening, "
        "at the same Ca_f at N = 48 and 64 (resolved in N). The symmetric time integrations cannot show "
        "this (their antisymmetric part is round-off, and it grows at a few 1e-2/t_H at most); whether it is "
        "physical (a compressed discocyte buckling into a cup) is not checked here: a time integration "
        "seeded with an antisymmetric perturbation would tell.",
        "",
        "**Cost.** A point costs one Jacobian (2(m+1)+1 = 233 vector-field evaluations at N = 64, one "
        "`vmap`) and a few chord iterations; the wall times above were measured with the 2 cores shared "
        "by 8-18 runnable jobs (load column), so they are upper bounds, several times what a quiet 2-core "
        "box takes; the issue's goal (<= 10 min each on 2 cores) is met at N = 48 (306 s and 532 s) even "
        "so, and is not shown at N = 64 on this loaded box (1552 s and 2507 s).",
    ]
    lines += ["", "## The branches", ""]
    for key in CASES:
        if key not in results:
            continue
        r = results[key]
        b = r["branch"]
        lines += [
            f"### C = {r['C']:g}, N = {r['N']}: {r['status']}",
            "",
            "folds: "
            + (
                ", ".join(f"Ca_f = {f['Ca_f']:.6g} (D = {f['D']:.4f}, dimple {f['dimple']:.3f})" for f in r["folds"])
                or "none"
            )
            + "; bifurcations: "
            + (", ".join(f"Ca_f = {f['Ca_f']:.6g} ({f['class']})" for f in r["bifurcations"]) or "none"),
            "",
            "| Ca_f | D | dimple | leading symmetric (1/t_H) | leading antisymmetric | dCa_f/ds | max abs dx/dt |",
            "|---|---|---|---|---|---|---|",
        ]
        for i in range(len(b["Ca_f"])):
            lines.append(
                f"| {b['Ca_f'][i]:.6g} | {b['D'][i]:.6f} | {b['dimple'][i]:.4f} | {b['symmetric'][i]:+.3e} | "
                f"{b['antisymmetric'][i]:+.3e} | {b['dp_ds'][i]:+.3e} | {b['max_rate'][i]:.1e} |"
            )
        lines.append("")
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", action="append", choices=sorted(CASES))
    ap.add_argument("--report", action="store_true", help="only write the report from the stored cases")
    ap.add_argument("--ds", type=float, default=None, help="first arclength step (default StepControl's)")
    args = ap.parse_args()
    control = None
    if args.ds is not None:
        from inverse.continuation import StepControl

        control = StepControl(ds=args.ds, ds_max=max(0.25, 2 * args.ds))
    if not args.report:
        for key in args.only or list(CASES):
            res = run_case(key, control)
            # one file per case: cases may run side by side in separate processes
            RESULTS.with_name(f"{RESULTS.stem}_{key}.json").write_text(json.dumps(res, indent=1) + "\n")
            REPORT.write_text(report(stored()))
    results = stored()
    RESULTS.write_text(json.dumps(results, indent=1) + "\n")
    text = report(results)
    REPORT.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
