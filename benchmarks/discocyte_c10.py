"""The discocyte at C = 10 (paper section 3.1.2): resolution study of the compressed biconcave shape.

    capjax run examples/discocyte_C10_Ca0.03.toml --n 48 --out benchmarks/results/c10_N48   # and --n 64
    capjax run examples/discocyte_C10_Ca0.05.toml --n 48 --out benchmarks/results/c10_N48   # and --n 64, 96
    capjax run benchmarks/scenes/discocyte_C10_Ca0.04.toml --out benchmarks/results/c10_N64  # N = 64 scenes:
    #   Ca0.015, Ca0.04, Ca0.04_conserve_volume, Ca0.045_conserve_volume (Ca0.1: N = 96, into c10_N96)
    python benchmarks/discocyte_c10.py          # tabulates every benchmarks/results/c10_N*/*.nc
                                                # (summary kept in benchmarks/results/discocyte_c10.json)

(`--resume` continues an interrupted run; N = 32 comes from `paper_extensional.py --only
discocyte_c10 --n 32`, cached in benchmarks/results/paper_extensional_N32_discocyte_c10.json.)
Writes benchmarks/reports/discocyte_c10.md: per run the status, the time reached, D, the most negative area
change and mean tension (the membrane is compressed), the polar dimple and the largest
spectral tail before the end (the a-posteriori resolution estimate).
"""

from __future__ import annotations

import json
import platform
from datetime import date
from pathlib import Path

import numpy as np
import xarray as xr

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def _t_open(t, y, tol=1e-3):
    """First saved time at which the polar dimple max(y) - y(pole) has closed (NaN if never)."""
    closed = np.nonzero(y.max(axis=1) - y[:, 0] < tol)[0]
    return float(t[closed[0]]) if closed.size else float("nan")


def from_netcdf(path: Path) -> dict:
    ds = xr.open_dataset(path)
    nd = json.loads(ds.attrs["scene"])["nondimensional"]
    ca = nd["Ca_f"]
    y = ds.y.values
    tail = ds.spectral_tail.values
    tm = ds.tension_mean.values
    ok = slice(0, max(1, len(ds.time) - 1))  # the states before the last (which may be the failed one)
    return {
        "n": int(ds.sizes["node"]) - 1,
        "conserve_volume": bool(nd.get("conserve_volume", False)),
        "volume_drift": float(ds.volume_drift.values[-1]),
        "Ca_f": float(ca),
        "name": path.stem,
        "status": ds.attrs["status"],
        "t_final": float(ds.time.values[-1]),
        "D": float(ds.deformation.values[-1]),
        "dA_min": float(ds.area_change_percent.values[ok].min()),
        "dA_final": float(ds.area_change_percent.values[-1]),
        "tension_min": float(tm[ok].min()),
        "dimple": float(y[-1].max() - y[-1, 0]),
        "t_open": _t_open(ds.time.values, y),
        "tail_max": float(tail[ok].max()),
        "steps": int(ds.attrs["num_steps"]),
        "wall_s": float(ds.attrs["wall_time_s"]),
    }


def rows() -> list[dict]:
    out = []
    cache = RESULTS / "paper_extensional_N32_discocyte_c10.json"
    if cache.exists():
        for key, v in json.loads(cache.read_text()).items():
            s = v["series"]
            out.append(
                {
                    "n": 32,
                    "Ca_f": float(key.split("Ca_f=")[1]),
                    "name": key,
                    "status": v["status"],
                    "t_final": v["t_final"],
                    "D": v["deformation"],
                    "dA_min": float(np.min(s["area_change_percent"][:-1] or [np.nan])),
                    "dA_final": v["area_change_percent"],
                    "tension_min": np.nan,
                    "dimple": v["concavity"],
                    "tail_max": np.nan,
                    "steps": v["steps"],
                    "wall_s": v["wall_s"],
                    "t_open": v.get("t_open") or np.nan,
                    "conserve_volume": False,
                    "volume_drift": v["volume_drift"],
                }
            )
    # the NetCDF files (not in git: too large) when present, else the summary written from them
    runs = {f"{p.parent.name}/{p.stem}": from_netcdf(p) for p in sorted(RESULTS.glob("c10_N*/*.nc"))}
    summary = RESULTS / "discocyte_c10.json"
    stored = json.loads(summary.read_text()) if summary.exists() else {}
    stored.update(runs)
    summary.write_text(json.dumps(stored, indent=1, sort_keys=True) + "\n")
    out += list(stored.values())
    return sorted(out, key=lambda r: (r["Ca_f"], r["n"], r["conserve_volume"]))


def main():
    rs = rows()
    lines = [
        "# The discocyte at C = 10: the compressed biconcave shape and resolution",
        "",
        f"`python benchmarks/discocyte_c10.py`, {date.today().isoformat()}, {platform.machine()}, 2 cores shared with "
        "other jobs (the N = 32-48 runs at load 10-14, the N = 64-96 runs at load 1-7: wall times are upper "
        "bounds; the first N = 64 run, Ca_f = 0.05 on a quiet machine, took 115 s for 2373 steps). "
        "Scenes `examples/discocyte_C10_Ca*.toml` and `benchmarks/scenes/discocyte_C10_*.toml` (Evans-Fung, "
        "Skalak C = 10, kappa_b = 1e-3, lambda = 1, Tsit5, rtol 1e-6, steady at max |dx/dt| < 1e-5). "
        "'t open': first saved time with no polar dimple.",
        "",
        "| Ca_f | N | status | t reached | t open | D | min area change % (before the end) | final area change % | "
        "volume drift | min mean tension | polar dimple | max spectral tail | steps | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rs:
        ok = r["status"] in ("steady_state", "end_time") and np.isfinite(r["t_open"])
        t_open = f"{r['t_open']:.0f}" if ok else "-"  # a failed run's last state is the snap, not an opening
        n = f"{r['n']}" + (" (conserve_volume)" if r["conserve_volume"] else "")
        lines.append(
            f"| {r['Ca_f']:g} | {n} | {r['status']} | {r['t_final']:.1f} | {t_open} | {r['D']:+.3f} | "
            f"{r['dA_min']:+.2f} | {r['dA_final']:+.2f} | {r['volume_drift']:+.1e} | {r['tension_min']:+.3f} | "
            f"{r['dimple']:.3f} | "
            f"{r['tail_max']:.1e} | {r['steps']} | {r['wall_s']:.0f} |"
        )
    lines += [
        "",
        "**What happens.** In extensional flow along its axis the discocyte's volume (reduced volume 0.644) is "
        "pushed toward a more compact shape, so its area *decreases*: the membrane is compressed (negative "
        "mean tension, column 'min mean tension'). At C = 1 the area gives (-11 % to -22 %, "
        "benchmarks/reports/paper_extensional.md) at small tensions; at C = 10 the area modulus is ten times "
        "stiffer, the "
        "area change stays at a few percent and the compressive tension is large. A compressed membrane with "
        "the weak bending rigidity kappa_b = 1e-3 buckles at wavelengths longer than 2 pi sqrt(kappa_b / |T|) "
        "(bending holds the shorter ones; at |T| = 0.4 the cut-off is 0.3 a and the fastest mode, sqrt 3 "
        "times longer, 0.5 a): a few node spacings at N = 32-48 (pole-to-pole arc length about 4.4 a). Where "
        "these modes are under-resolved, the run ends in a sudden snap: the area jumps by tens to hundreds "
        "of percent within one time unit, the tensions by orders of magnitude, and capjax stops it as "
        "`volume_lost` or `mesh_tangled` (never a silent wrong shape).",
        "",
        "**Resolution.** At Ca_f = 0.03 the N = 32 run snaps at t of about 45 while the spectral tail, "
        "3e-6 at the start, grows steadily to 8e-3 before it; at N = 48 the same scene evolves smoothly "
        "(tail about 4e-4) but its volume leaks (+6.5e-3 by t = 400) and D creeps (0.061 at t = 400); at "
        "N = 64 it is steady and biconcave at t = 164 (D = 0.048, volume drift -3e-5). At Ca_f = 0.05 "
        "N = 48 snaps, N = 64 and 96 open smoothly to the same prolate steady state (D = 0.466 and 0.468, "
        "area change -13.3 % and -13.5 %: converged to 2e-3 in D), and Ca_f = 0.1 snaps at N = 64 "
        "(t = 22, `volume_lost`) but not at N = 96. So N = 64 resolves the buckling-prone compressed "
        "membrane up to Ca_f of about 0.05, N = 96 beyond it: the stronger the flow, the larger the "
        "compressive tension and the shorter the buckling wavelength 2 pi sqrt(kappa_b / |T|). "
        "The paper gives no resolution; its fixed-step Euler may damp or skip the buckling mode.",
        "",
        "**The threshold.** With N = 64-96:",
        "",
        "- Ca_f = 0.015 and 0.03 stay biconcave (steady at t = 139 and 164; dimple 0.49 and 0.50), as the "
        "paper's Ca_f = 0.015 (fig:c10 a-c).",
        "- Ca_f = 0.04 stays biconcave: steady at t = 202, D = 0.211, dimple 0.43, with the net-flux "
        "correction (`conserve_volume = true`, volume drift 6e-6). Without it, the N = 64 run sits on the "
        "same plateau (D = 0.212 at t = 200) while its volume leaks (+1.2 % by t = 400); the inflated "
        "capsule then slides to a second, biconcave state (D = 0.2505, dimple 0.39, steady at t = 527, "
        "+1.6 % volume): an artefact of the leak, not a physical path. At this resolution (tail 5e-4) "
        "the correction only removes the leak, which is why it is used here (docs/method/numerical_method.md).",
        "- Ca_f = 0.045 (corrected) opens: the dimple closes at t of about 180 and the capsule becomes a "
        "prolate spheroid with the bulge at the equator that the paper describes for its Ca_f = 0.04 "
        "(fig:c10 d-f: no cylindrical stage).",
        "- Ca_f = 0.05 opens at t of about 110 (N = 64; 't open' column), Ca_f = 0.1 (N = 96) at t of "
        "about 35 through elongated shapes with concave ends (t = 10-20: D = 0.26-0.42, dimple 0.60-0.34, "
        "the paper's intermediate cylinders, fig:c10 g-h) to a stretched spheroid, D = 0.539, area change "
        "-9.3 % (the paper's '~10 % change in surface area' at C = 10).",
        "",
        "capjax's threshold at C = 10 therefore lies in (0.040, 0.045]; the paper's Ca_f = 0.04 opens, so "
        "its threshold is at or below 0.04. The two agree to about 10 %, capjax's a little higher. At C = 1 "
        "(benchmarks/reports/paper_extensional.md) capjax's threshold, in (0.0125, 0.015], is about 15 % *below* the "
        "paper's (0.015, 0.017]; near a threshold the motion is slow (the 0.045 run needs t of about 180 to "
        "open, 0.05 about 110) and depends on how long a run is carried and how it is stopped, so a "
        "difference of this size in either direction is what we expect from a code we cannot compare "
        "step by step.",
        "",
        "**The net-flux correction at N = 32** (`conserve_volume=True`): the N = 32 run at "
        "Ca_f = 0.03 no longer snaps, but from t of about 43 it carries an under-resolved wrinkle (a second "
        "extremum of y along the meridian), spectral tail 8e-3, and at t = 88 D = -0.048 where N = 48 has "
        "+0.049: a wrong shape without a named stop. The volume drift that the correction removes is what "
        "named the failure, which is why the correction is off by default.",
        "",
    ]
    (ROOT / "benchmarks" / "reports" / "discocyte_c10.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
