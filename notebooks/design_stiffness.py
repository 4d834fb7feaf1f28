# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Gradient-based stiffness design
#
# The inverse of a fit: instead of measuring E_s from a shape, choose E_s so that a capsule does
# what we want in a given flow. A Skalak capsule of radius a in a uniaxial extensional flow of
# strain rate e and viscosity μ settles into a steady shape fixed by the capillary number
# Ca_f = μ e a / E_s and the dilatation parameter C. So for a given flow the stiffness *is*
# Ca_f: E_s = μ e a / Ca_f.
#
# Two design questions (`inverse/design.py`, see `docs/method/inverse.md`, "Design"):
#
# 1. **Target deformation.** Which E_s gives a steady Taylor deformation D* = (L − B)/(L + B)?
#    Solve D(Ca_f) = D* by Levenberg–Marquardt in log Ca_f. D(Ca_f) is the Newton-polished
#    steady state of capjax, and dD/dCa_f comes exactly from the implicit-function theorem
#    (no differentiation through the time integration).
# 2. **Tension limit.** Red blood cells lyse when the membrane tension exceeds about 10 mN/m.
#    Capjax's tensions are in units of E_s, so the physical maximum tension is
#    E_s T̂_max = μ e a · T̂_max / Ca_f. A softer membrane deforms more and carries more tension
#    in the same flow; the softest admissible membrane is the E_s at which the maximum tension
#    equals the limit.
#
# Every design is verified by a **forward check**: an independent plain capjax simulation
# (`capjax.integrate.solve.simulate`, no Newton polish) at the designed stiffness.
#
# `CAPJAX_NOTEBOOK_N` sets the resolution (default 16; CI uses 12). Figures go to
# `CAPJAX_NOTEBOOK_OUT` (default `notebooks/out`), the key numbers to `design_stiffness.json`.

# %%
import json
import os
import sys
import time
import warnings
from pathlib import Path

import matplotlib

if "ipykernel" not in sys.modules:
    matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402

T_START = time.perf_counter()
try:
    ROOT = Path(__file__).resolve().parents[1]
except NameError:  # in Jupyter: the working directory is notebooks/ (or the repository root)
    ROOT = Path.cwd().parent if (Path.cwd().parent / "examples").is_dir() else Path.cwd()
import inverse  # noqa: E402  (imports capjax: float64; installed with capjax, see pyproject.toml)
from inverse import design  # noqa: E402

N = int(os.environ.get("CAPJAX_NOTEBOOK_N", "16"))
OUT = Path(os.environ.get("CAPJAX_NOTEBOOK_OUT", ROOT / "notebooks" / "out"))
OUT.mkdir(parents=True, exist_ok=True)
RESULTS: dict = {"N": N, "figures": [], "wall_s": {}}
print(f"N = {N}; figures -> {OUT}")


def show(fig, name: str) -> Path:
    """Save `fig` as OUT/name.png (and display it when run in Jupyter)."""
    path = OUT / f"{name}.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    RESULTS["figures"].append(path.name)
    if "ipykernel" in sys.modules:
        from IPython.display import Image, display

        display(Image(filename=str(path)))
    return path


# %% [markdown]
# ## 1. Design for a target deformation
#
# The capsule: spherical at rest, Skalak membrane with C = 1, radius 4 µm, in a flow of
# μ = 1 mPa s and e = 100 s⁻¹ (tension scale μ e a = 0.4 µN/m). Target D* = 0.15. The start is
# the small-deformation law D = (15/2)(2 + ν) Ca_f (Barthès-Biesel & Rallison 1981), which
# underestimates Ca_f at this deformation; LM corrects it in a few steps. The first call
# compiles the LM solve (its Jacobian through the implicit derivative) and the forward check:
# that dominates the time.

# %%
scene = inverse.ExtensionalFlowScene.create("sphere", n=N)
flow = design.FlowConditions(viscosity=1e-3, strain_rate=100.0, radius_um=4.0)
TARGET_D = 0.15
t0 = time.perf_counter()
res_d = design.design_for_deformation(scene, TARGET_D, conditions=flow)
RESULTS["wall_s"]["design_deformation_first_call"] = time.perf_counter() - t0
print(res_d.summary())
fc = res_d.forward_check
print(
    f"\nforward check: D = {fc.deformation:.5f} against the target {TARGET_D} "
    f"(relative error {fc.relative_error:+.1e}); E_s = {res_d.physical['E_s']['value']:.2f} uN/m"
)
RESULTS["design_deformation"] = {
    "target_D": TARGET_D,
    "Ca_f": res_d.values["Ca_f"],
    "E_s_uN_per_m": res_d.physical["E_s"]["value"],
    "lm_steps": res_d.n_steps,
    "achieved_D": res_d.achieved["deformation"],
    "forward_check_D": fc.deformation,
    "dD_dlogCa": res_d.sensitivity["Ca_f"],
    "success": res_d.success,
}
(OUT / "design_deformation.json").write_text(res_d.to_json())

# %% [markdown]
# Once compiled, another target costs a few LM steps (each a steady solve and its implicit
# derivative, well under a second at N = 16):

# %%
t0 = time.perf_counter()
others = {d: design.design_for_deformation(scene, d, conditions=flow) for d in (0.05, 0.1, 0.2)}
RESULTS["wall_s"]["three_more_designs"] = time.perf_counter() - t0
for d, r in others.items():
    print(
        f"D* = {d:4.2f}: Ca_f = {r.values['Ca_f']:.5f}, E_s = {r.physical['E_s']['value']:7.2f} uN/m, "
        f"{r.n_steps} LM steps, forward check D = {r.forward_check.deformation:.5f}"
    )
print(f"three designs: {RESULTS['wall_s']['three_more_designs']:.1f} s (with their forward checks)")

# %% [markdown]
# ### The design on the D(Ca_f) curve
#
# For context, D and the maximum tension along Ca_f from plain forward simulations (the
# compiled forward check, reused), the designs on it, and the slope dD/d log Ca_f that LM used
# at the optimum (the tangent), against the small-deformation law.

# %%
cas = np.geomspace(0.002, 0.03, 8)
sweep = [design.forward_check(scene, [ca, 1.0], conditions=flow) for ca in cas]
d_sweep = np.array([s.deformation for s in sweep])
g_sweep = np.array([s.max_tension_scaled for s in sweep])
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
ax1.plot(cas, d_sweep, "o-", color="0.4", label="forward simulations")
ax1.plot(cas, 7.5 * 2.5 * cas, ":", color="0.6", label="small deformation, 15/2 (2 + ν) Ca_f")
for r in {**others, TARGET_D: res_d}.values():
    ax1.plot(r.values["Ca_f"], r.forward_check.deformation, "s", color="C3")
ca0 = res_d.values["Ca_f"]
tang = TARGET_D + res_d.sensitivity["Ca_f"] * np.log(cas / ca0)
ax1.plot(cas, tang, "--", color="C3", lw=0.8, label="dD/dlog Ca_f at the design")
ax1.axhline(TARGET_D, color="C3", lw=0.5)
ax1.set(xscale="log", xlabel="Ca_f = μ e a / E_s", ylabel="D", ylim=(0, 0.35), title="designs (squares)")
ax1.legend(fontsize=8)
for ax in (ax1, ax2):
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
ax2.plot(cas, g_sweep, "o-", color="0.4")
ax2.axhline(design.RIGID_SPHERE_TENSION, color="0.6", ls=":", label="rigid sphere: 5 μ e a")
ax2.set(xscale="log", xlabel="Ca_f", ylabel="max tension / (μ e a)", title="maximum tension in flow units")
ax2.legend(fontsize=8)
show(fig, "design_deformation")
RESULTS["sweep"] = {"Ca_f": cas.tolist(), "D": d_sweep.tolist(), "max_tension_over_mu_e_a": g_sweep.tolist()}

# %% [markdown]
# ## 2. Keeping the membrane below the lysis tension
#
# A red-blood-cell-sized capsule (a = 4 µm) in a viscous medium (μ = 0.1 Pa s, as with
# dextran solutions) at strain rates of a few thousand per second. The maximum tension in flow
# units, g = T̂_max / Ca_f, rises from the rigid-sphere value 5 (right panel above): at a
# strain rate where 5 μ e a already exceeds 10 mN/m no membrane survives; below it the design
# gives the smallest E_s that keeps the maximum tension at 10 mN/m. (At much lower strain
# rates the limit would only bind at shapes beyond the steady states trusted at this
# resolution; the design then reports that it did not converge.)

# %%
LIMIT = 10e-3  # N/m
MU, A_UM = 0.1, 4.0
e_rigid = LIMIT / (design.RIGID_SPHERE_TENSION * MU * A_UM * 1e-6)
print(f"a rigid sphere reaches {LIMIT * 1e3:g} mN/m at e = {e_rigid:.0f} 1/s")
rates = np.array([3000.0, 3500.0, 4000.0, 4500.0])
t0 = time.perf_counter()
tension_designs = []
for e in rates:
    cond = design.FlowConditions(viscosity=MU, strain_rate=float(e), radius_um=A_UM)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = design.design_for_max_tension(scene, LIMIT, conditions=cond)
    tension_designs.append(r)
    print(
        f"e = {e:6.0f} 1/s: E_s >= {r.physical['E_s']['value'] / 1e3:7.3f} mN/m (Ca_f = {r.values['Ca_f']:.4f}, "
        f"D = {r.achieved['deformation']:.3f}); forward check: max tension "
        f"{r.forward_check.max_tension_mN_per_m:.3f} mN/m, {r.n_steps} LM steps"
    )
RESULTS["wall_s"]["tension_designs"] = time.perf_counter() - t0
es_min = np.array([r.physical["E_s"]["value"] for r in tension_designs]) / 1e3  # mN/m
RESULTS["tension_designs"] = {
    "strain_rate_per_s": rates.tolist(),
    "E_s_min_mN_per_m": es_min.tolist(),
    "forward_check_max_tension_mN_per_m": [r.forward_check.max_tension_mN_per_m for r in tension_designs],
    "rigid_sphere_limit_rate_per_s": e_rigid,
}

# %% [markdown]
# Near the rigid limit the required stiffness diverges: the flow's own stress, 5 μ e a,
# leaves no room for deformation. For comparison, a healthy RBC has E_s ≈ 6–20 µN/m
# (Ca_f ≫ 1 in these flows: it has no steady shape at all and keeps stretching); the designs
# say how stiff a capsule of this size must be to survive such a flow at steady state.

# %%
fig, ax = plt.subplots(figsize=(5.5, 4))
ax.plot(rates, es_min, "o-", label="smallest E_s with T_max ≤ 10 mN/m")
ax.axvline(e_rigid, color="0.5", ls=":", label="rigid sphere reaches the limit")
ax.set(
    xlabel="strain rate e (1/s)",
    ylabel="E_s (mN/m)",
    yscale="log",
    title=f"lysis-safe stiffness, μ = {MU} Pa s, a = {A_UM} µm",
)
ax.legend(fontsize=8)
show(fig, "design_tension")

# %%
RESULTS["wall_s"]["total"] = time.perf_counter() - T_START
(OUT / "design_stiffness.json").write_text(json.dumps(RESULTS, indent=2))
print(f"wrote {OUT / 'design_stiffness.json'}")
print(f"NOTEBOOK OK design_stiffness ({RESULTS['wall_s']['total']:.0f} s)")
