"""Transmembrane potential against frequency (the paper's figure fig:vmvsw), and where V_m peaks.

    python benchmarks/vm_frequency.py [--n 32]

The periodic state of V_m in the field E0 cos(omega t) (`electrostatics.periodic_state`,
exact in the frequency domain) on three shapes: a unit sphere (checked against Schwan's
closed form, `theory.schwan_ac_amplitude`), the red blood cell's Evans-Fung rest shape, and,
if `benchmarks/paper_electric.py` has run it, the RBC's steady shape in the paper's AC
field (Ca_e = 0.5, C = 1). The RBC's electrical groups are the paper's table
(sigma_r = 1.054, eps_r = 0.6, Cm = 282, Gm = 6.75e-7, docs/method/rbc_parameters.md). Both
membrane laws: the full current continuity (charge relaxation of the fluids, which adds the
Maxwell-Wagner time t_MW) and the paper's simplified RBC form. Frequencies are printed in
capjax's unit 1/t_e and in the paper's 1/(Cm t_e) (its omega = 2.5); 1/t_cap and 1/t_MW are
marked. Writes benchmarks/reports/vm_frequency.md and benchmarks/figures/vm_frequency.png.
"""

from __future__ import annotations

import argparse
import json
import platform
from datetime import date
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import capjax
from capjax import theory
from capjax.electrostatics import (
    MembraneElectrics,
    charging_time,
    laplace_operators,
    maxwell_wagner_time,
    periodic_state,
)
from capjax.geometry.meridian import arc_length, geometry
from capjax.kernels.quadrature import build_plan

ROOT = Path(__file__).resolve().parents[1]
REPORTS = ROOT / "benchmarks" / "reports"
FIGURES = ROOT / "benchmarks" / "figures"
RBC = MembraneElectrics(conductivity_ratio=1.054, capacitance=282.0, permittivity_ratio=0.6, conductance=6.75e-7)
OMEGA_PAPER = 2.5  # in 1/(Cm t_e)


def sweep(r, y, omegas, params, relaxation):
    """|V_m| (complex amplitude) at every node for each omega: shape (len(omegas), n + 1)."""
    n = len(r) - 1
    ops = laplace_operators(build_plan(n), geometry(jnp.asarray(r), jnp.asarray(y)))
    f = jax.jit(jax.vmap(lambda w: periodic_state(ops, w, params, relaxation=relaxation).transmembrane_potential))
    return np.asarray(f(jnp.asarray(omegas)))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, default=32)
    args = p.parse_args(argv)
    n = args.n
    omegas = np.logspace(-5, 3, 161)  # 1/t_e
    t_cap, t_mw = float(charging_time(RBC)), float(maxwell_wagner_time(RBC))
    w_run = OMEGA_PAPER / RBC.capacitance

    shapes = {"sphere": capjax.sphere(n), "RBC rest (Evans-Fung)": capjax.evans_fung(n)}
    nc = ROOT / "benchmarks" / "results" / "electric" / "N24" / "rbc_ac_C1_Ca0.5.nc"
    if nc.exists():
        import xarray as xr

        from capjax.geometry import spectral

        ds = xr.open_dataset(nc)
        r24, y24 = ds.r.values[-1], ds.y.values[-1]
        # the stored N = 24 shape, interpolated spectrally to N
        th = jnp.asarray(spectral.nodes(n))
        shapes["RBC steady, AC Ca_e = 0.5, C = 1"] = tuple(
            np.asarray(spectral.evaluate(jnp.asarray(v), par, th))
            for v, par in ((r24, spectral.ODD), (y24, spectral.EVEN))
        )
    results = {}
    for name, (r, y) in shapes.items():
        r, y = np.asarray(r), np.asarray(y)
        s = np.asarray(arc_length(geometry(jnp.asarray(r), jnp.asarray(y))))
        s = s / s[-1]
        row = {}
        for law, relax in (("full", True), ("simplified", False)):
            vm = np.abs(sweep(r, y, omegas, RBC, relax))
            vr = np.abs(sweep(r, y, np.array([w_run]), RBC, relax))[0]
            row[law] = {
                "max": vm.max(axis=1).tolist(),
                "pole": vm[:, 0].tolist(),
                "at_run": {
                    "vm": vr.tolist(),
                    "s_over_L": s.tolist(),
                    "peak_s_over_L": float(s[np.argmax(vr[: n // 2 + 1])]),
                    "peak": float(vr.max()),
                    "pole": float(vr[0]),
                },
            }
        if name == "sphere":
            for law, eps in (("full", RBC.permittivity_ratio), ("simplified", None)):
                exact = np.abs(
                    theory.schwan_ac_amplitude(
                        omegas, RBC.capacitance, RBC.conductivity_ratio, RBC.conductance, eps_r=eps
                    )
                )
                row[law]["schwan_max_rel_error"] = float(np.max(np.abs(np.asarray(row[law]["pole"]) - exact) / exact))
                row[law]["schwan"] = exact.tolist()
        results[name] = row

    meta = {
        "date": date.today().isoformat(),
        "machine": f"{platform.machine()}, {jax.device_count()} {jax.default_backend()}",
        "n": n,
        "t_cap": t_cap,
        "t_mw": t_mw,
        "omega_run_te": w_run,
    }
    out = ROOT / "benchmarks" / "results" / f"vm_frequency_N{n}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"meta": meta, "omegas": omegas.tolist(), "results": results}))
    write_docs(omegas, results, meta)


def write_docs(omegas, results, meta):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cm = RBC.capacitance
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    colours = {"sphere": "0.5", "RBC rest (Evans-Fung)": "C0", "RBC steady, AC Ca_e = 0.5, C = 1": "C3"}
    for name, row in results.items():
        ax.loglog(omegas * cm, row["full"]["max"], color=colours[name], label=f"{name}, full")
        ax.loglog(omegas * cm, row["simplified"]["max"], color=colours[name], ls="--", label=f"{name}, simplified")
        if "schwan" in row["full"]:
            ax.loglog(omegas[::8] * cm, np.asarray(row["full"]["schwan"])[::8], "k+", label="Schwan (sphere), full")
        a = row["full"]["at_run"]
        ax2.plot(a["s_over_L"], a["vm"], color=colours[name], label=name)
    for t, mk, lab in ((meta["t_cap"], "o", "1/t_cap"), (meta["t_mw"], "^", "1/t_MW")):
        ax.plot([cm / t], [1.0], mk, mfc="none", mec="r" if mk == "o" else "b", ms=10, label=lab)
    ax.axvline(OMEGA_PAPER, color="k", lw=0.6, ls=":")
    ax.set_xlabel(r"$\omega$ in $1/(\hat C_m t_e)$ (the paper's unit; $\omega=2.5$ dotted)")
    ax.set_ylabel(r"max $|V_m|$ along the membrane ($E_0a$)")
    ax.legend(fontsize=6.5)
    ax2.set_xlabel("arc length from the north pole / total")
    ax2.set_ylabel(r"$|V_m|$ at $\omega=2.5$ (full law)")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    (FIGURES).mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURES / "vm_frequency.png", dpi=130)

    def at(row, w):
        return float(np.interp(np.log(w), np.log(omegas), row))

    lines = [
        "# Transmembrane potential against frequency (paper, figure fig:vmvsw)",
        "",
        f"`python benchmarks/vm_frequency.py --n {meta['n']}`, {meta['date']}, {meta['machine']}. "
        "Periodic state of V_m in E0 cos(omega t), computed exactly in the frequency domain "
        "(`electrostatics.periodic_state`), for the paper's RBC groups (sigma_r = 1.054, eps_r = 0.6, "
        "Cm = 282, Gm = 6.75e-7). Figure: `benchmarks/figures/vm_frequency.png`.",
        "",
        f"t_cap = Cm (1/2 + 1/sigma_r) = {meta['t_cap']:.1f} t_e, t_MW = (2 + eps_r)/(2 + sigma_r) = "
        f"{meta['t_mw']:.3f} t_e. In the paper's frequency unit 1/(Cm t_e): 1/t_cap = {cm / meta['t_cap']:.3f}, "
        f"1/t_MW = {cm / meta['t_mw']:.0f}; its omega = 2.5 is {meta['omega_run_te']:.3e} / t_e.",
        "",
        "| shape | law | max V_m, omega -> 0 | at 1/t_cap | at omega = 2.5 | at 1/t_MW | omega = 2.5: V_m at pole "
        "| peak at s/L |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, row in results.items():
        for law in ("full", "simplified"):
            d = row[law]
            lines.append(
                f"| {name} | {law} | {d['max'][0]:.3f} | {at(d['max'], 1 / meta['t_cap']):.3f} | "
                f"{d['at_run']['peak']:.3f} | {at(d['max'], 1 / meta['t_mw']):.2e} | {d['at_run']['pole']:.3f} | "
                f"{d['at_run']['peak_s_over_L']:.2f} |"
            )
    sph = results["sphere"]
    lines += [
        "",
        f"**Check.** On the sphere the pole amplitude agrees with Schwan's closed form to "
        f"{sph['full']['schwan_max_rel_error']:.1e} (full law, with the fluids' charge relaxation) and "
        f"{sph['simplified']['schwan_max_rel_error']:.1e} (simplified) over the whole sweep.",
        "",
        "**Reading.** Below 1/t_cap the membrane charges fully and V_m takes its DC value (1.5 E0 a cos theta on "
        f"the sphere; {results['RBC rest (Evans-Fung)']['full']['max'][0]:.3f} E0 a at most on the RBC's rest shape). "
        "Above 1/t_cap it falls as 1/omega; the paper's omega = 2.5 lies above 1/t_cap, so the membrane is only "
        "partly charged there (docs/method/rbc_parameters.md). Above 1/t_MW the fluids act as dielectrics, and with "
        "their charge relaxation (full law) V_m levels off at the capacitive-divider value, "
        f"1.5/(1 + Cm (1/2 + 1/eps_r)) = {1.5 / (1 + RBC.capacitance * (0.5 + 1 / RBC.permittivity_ratio)):.2e} on "
        "the sphere; the simplified law, which the paper uses for the RBC, keeps falling as 1/omega there, but "
        f"at omega = 2.5 (omega t_MW = {meta['omega_run_te'] * meta['t_mw']:.3f}) the two agree to "
        f"{max(abs(r['full']['at_run']['peak'] / r['simplified']['at_run']['peak'] - 1) for r in results.values()):.1e}"
        ".",
        "",
        "**Where V_m peaks (omega = 2.5, full law).** s/L is the arc length from the north pole over the "
        "pole-to-pole length (0.5 = equator); 'shoulder' is the largest V_m away from the pole.",
        "",
        "| shape | V_m at the pole | shoulder maximum | at s/L | peak |",
        "|---|---|---|---|---|",
    ]
    for name, row in results.items():
        a = row["full"]["at_run"]
        vm, s = np.asarray(a["vm"]), np.asarray(a["s_over_L"])
        half = vm[: len(vm) // 2 + 1]
        interior = np.nonzero((half[1:-1] >= half[:-2]) & (half[1:-1] >= half[2:]))[0] + 1
        if interior.size:
            k = interior[np.argmax(half[interior])]
            lines.append(
                f"| {name} | {a['pole']:.4f} | {half[k]:.4f} | {s[k]:.2f} | "
                f"{'shoulder' if half[k] > a['pole'] else 'pole'} |"
            )
        else:
            lines.append(f"| {name} | {a['pole']:.4f} | none (monotone from the pole) | - | pole |")
    lines += [
        "",
        "The paper (figure fig:vmrbc b, Ca_e = 0.5) finds the maximum at the shoulders. On the biconcave "
        "rest shape capjax agrees. On capjax's own steady shape for that scene (N = 24 run of "
        "benchmarks/reports/paper_electric.md, interpolated) the shoulder keeps a local maximum but the pole is a few "
        "percent higher: the two are nearly equal, V_m being almost uniform over the dimple, so which one "
        "wins is a fine detail of the steady shape (the paper shows V_m 'at the end of the cycle', not the "
        "amplitude).",
        "",
    ]
    (REPORTS / "vm_frequency.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
