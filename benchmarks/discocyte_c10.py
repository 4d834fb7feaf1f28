"""The discocyte at C = 10 (paper section 3.1.2): resolution study of the compressed biconcave shape.

    capjax run examples/discocyte_C10_Ca0.03.toml --n 48 --out benchmarks/results/c10_N48
    capjax run examples/discocyte_C10_Ca0.05.toml --n 48 --out benchmarks/results/c10_N48
    python benchmarks/discocyte_c10.py          # tabulates every benchmarks/results/c10_N*/*.nc

(`--resume` continues an interrupted run; N = 32 comes from `paper_extensional.py --only
discocyte_c10 --n 32`, cached in benchmarks/results/paper_extensional_N32_discocyte_c10.json.)
Writes docs/discocyte_c10.md: per run the status, the time reached, D, the most negative area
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


def from_netcdf(path: Path) -> dict:
    ds = xr.open_dataset(path)
    ca = json.loads(ds.attrs["scene"])["nondimensional"]["Ca_f"]
    y = ds.y.values
    tail = ds.spectral_tail.values
    tm = ds.tension_mean.values
    ok = slice(0, max(1, len(ds.time) - 1))  # the states before the last (which may be the failed one)
    return {
        "n": int(ds.sizes["node"]) - 1,
        "Ca_f": float(ca),
        "name": path.stem,
        "status": ds.attrs["status"],
        "t_final": float(ds.time.values[-1]),
        "D": float(ds.deformation.values[-1]),
        "dA_min": float(ds.area_change_percent.values[ok].min()),
        "dA_final": float(ds.area_change_percent.values[-1]),
        "tension_min": float(tm[ok].min()),
        "dimple": float(y[-1].max() - y[-1, 0]),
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
            out.append({"n": 32, "Ca_f": float(key.split("Ca_f=")[1]), "name": key, "status": v["status"],
                        "t_final": v["t_final"], "D": v["deformation"],
                        "dA_min": float(np.min(s["area_change_percent"][:-1] or [np.nan])),
                        "dA_final": v["area_change_percent"], "tension_min": np.nan,
                        "dimple": v["concavity"], "tail_max": np.nan, "steps": v["steps"], "wall_s": v["wall_s"]})
    for path in sorted(RESULTS.glob("c10_N*/*.nc")):
        out.append(from_netcdf(path))
    return sorted(out, key=lambda r: (r["Ca_f"], r["n"]))


def main():
    rs = rows()
    lines = [
        "# The discocyte at C = 10: the compressed biconcave shape and resolution",
        "",
        f"`python benchmarks/discocyte_c10.py`, {date.today().isoformat()}, {platform.machine()}, 2 cores shared with "
        "other jobs (load 10-14: wall times are upper bounds, several times the unloaded cost). "
        "Scenes `examples/discocyte_C10_Ca*.toml` (Evans-Fung, Skalak C = 10, kappa_b = 1e-3, lambda = 1, "
        "Tsit5, rtol 1e-6), run with `--n`.",
        "",
        "| Ca_f | N | status | t reached | D | min area change % (before the end) | final area change % | "
        "min mean tension | polar dimple | max spectral tail | steps | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rs:
        lines.append(f"| {r['Ca_f']:g} | {r['n']} | {r['status']} | {r['t_final']:.1f} | {r['D']:+.3f} | "
                     f"{r['dA_min']:+.2f} | {r['dA_final']:+.2f} | {r['tension_min']:+.3f} | {r['dimple']:.3f} | "
                     f"{r['tail_max']:.1e} | {r['steps']} | {r['wall_s']:.0f} |")
    lines += [
        "",
        "**What happens.** In extensional flow along its axis the discocyte's volume (reduced volume 0.644) is "
        "pushed toward a more compact shape, so its area *decreases*: the membrane is compressed (negative "
        "mean tension, column 'min mean tension'). At C = 1 the area gives (-11 % to -22 %, "
        "docs/paper_extensional.md) at small tensions; at C = 10 the area modulus is ten times stiffer, the "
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
        "(tail about 4e-4) and is still biconcave at t = 400 (the N = 48 row: dimple 0.49, D creeping up by "
        "about 2e-5 per unit time (0.056 at t = 120), not steady to the scene's 1e-5), as the paper has it below its threshold "
        "near 0.04. At Ca_f = 0.05 (more compression) N = 48 snaps too; an N = 64 run reached t of about 10 "
        "in 25 minutes on the loaded cores and was stopped, so the opened side of the threshold is not "
        "established. A threshold study at C = 10 therefore needs N >= 64 at the larger Ca_f, about 10^4 "
        "Tsit5 steps per case: hours on two cores at the present vector-field cost (docs/vector_field_cost.md). "
        "The paper gives no resolution; its fixed-step Euler may damp or skip the buckling mode.",
        "",
        "**With the net-flux correction** (`conserve_volume=True`, not in these runs): the N = 32 run at "
        "Ca_f = 0.03 no longer snaps, but from t of about 43 it carries an under-resolved wrinkle (a second "
        "extremum of y along the meridian), spectral tail 8e-3, and at t = 88 D = -0.048 where N = 48 has "
        "+0.049: a wrong shape without a named stop. The volume drift that the correction removes is what "
        "named the failure, which is why the correction is off by default.",
        "",
    ]
    (ROOT / "docs" / "discocyte_c10.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
