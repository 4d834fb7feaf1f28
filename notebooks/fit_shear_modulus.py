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
# # Fitting a capsule's shear modulus from its shape
#
# A capsule held in a uniaxial extensional flow of strain rate e, in a fluid of viscosity μ,
# settles into a steady prolate shape. For a Skalak membrane that shape depends only on two
# numbers: the capillary number Ca_f = μ e a / E_s (viscous stress against the membrane's
# Young modulus E_s, a the equivalent radius) and the dilatation parameter C. Knowing μ and e
# from the experiment and measuring a from the image, a fitted Ca_f *is* a measurement of
# E_s = μ e a / Ca_f, and of the shear modulus G = E_s (1 + C) / (2 (1 + 2C)).
#
# `inverse` (see `docs/guide/inverse.md`) fits the steady shape computed by capjax to an observed
# side-view contour by Levenberg–Marquardt. It needs the derivative of the *steady state* with
# respect to (Ca_f, C), which it gets from the implicit-function theorem at the Newton-polished
# steady state (about 0.7 of a forward solve on top of it), and reports standard errors from
# (JᵀJ)⁻¹ with the residuals in units of the edge noise.
#
# The data: `examples/observed_contour_sphere_Ca0.02_C1.csv`, a synthetic side view (140
# points, edge noise 0.02 µm, axis tilted by 20°) of a spherical Skalak capsule of radius
# 4 µm at Ca_f = 0.02, C = 1, computed at N = 16 by `inverse/make_example.py`; the experiment
# it stands for has μ = 1 mPa s and e = 100 s⁻¹, so the true E_s is 20 µN/m.
#
# `CAPJAX_NOTEBOOK_N` sets the resolution of the fit (default 16; CI uses 12: the misfit is
# measured against the spectral interpolant of the simulated meridian, so it hardly depends
# on N for this smooth shape). Figures go to `CAPJAX_NOTEBOOK_OUT` (default `notebooks/out`),
# the key numbers to `fit_shear_modulus.json` there.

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
import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

T_START = time.perf_counter()
try:
    ROOT = Path(__file__).resolve().parents[1]
except NameError:  # in Jupyter: the working directory is notebooks/ (or the repository root)
    ROOT = Path.cwd().parent if (Path.cwd().parent / "examples").is_dir() else Path.cwd()
import capjax  # noqa: E402
import inverse  # noqa: E402  (imports capjax: float64; installed with capjax, see pyproject.toml)
from capjax.geometry import spectral  # noqa: E402

N = int(os.environ.get("CAPJAX_NOTEBOOK_N", "16"))
OUT = Path(os.environ.get("CAPJAX_NOTEBOOK_OUT", ROOT / "notebooks" / "out"))
OUT.mkdir(parents=True, exist_ok=True)
RESULTS: dict = {"N": N, "figures": [], "wall_s": {}}

VISCOSITY = 1e-3  # Pa s, outer fluid
STRAIN_RATE = 100.0  # 1/s
SIGMA_EDGE = 0.02  # um, standard deviation of an edge point normal to the contour
print(f"N = {N}; figures -> {OUT}")


def show(fig, name: str) -> Path:
    """Save `fig` as OUT/name.png (and display it when run in Jupyter)."""
    path = OUT / f"{name}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    RESULTS["figures"].append(path.name)
    if "ipykernel" in sys.modules:
        from IPython.display import Image, display

        display(Image(filename=str(path)))
    return path


# %% [markdown]
# ## 1. The observed contour
#
# `read_contour` reads the CSV (the unit comes from its `# units: um` comment; pixel data need
# a pixel size, see `examples/observed_contour_sphere_pixels.csv`) and checks that the curve is
# closed and simple. `read_observation` finds the centroid and the principal axes from the
# polygon's area moments, takes the symmetry axis along the major axis (the flow direction),
# splits the curve at its two crossings with the axis, averages the two halves into one
# meridian (so each point's noise is σ_edge/√2) and scales it by its own equivalent radius a.
# The rms difference between the halves checks the axis and the axisymmetry.

# %%
path = ROOT / "examples" / "observed_contour_sphere_Ca0.02_C1.csv"
contour = inverse.read_contour(path)
obs = inverse.read_observation(contour, sigma_edge=SIGMA_EDGE)
print(
    f"{contour.n_points} contour points -> {obs.n_points} meridian points; a = {obs.radius_um:.4f} um, "
    f"axis at {obs.axis_angle_deg:.2f} deg, centre ({obs.centre_um[0]:.2f}, {obs.centre_um[1]:.2f}) um, "
    f"half-to-half rms {1e3 * obs.asymmetry_um:.1f} nm, D = {obs.deformation():.4f}"
)
RESULTS["observation"] = {
    "radius_um": obs.radius_um,
    "axis_angle_deg": obs.axis_angle_deg,
    "deformation": obs.deformation(),
    "n_points": obs.n_points,
    "asymmetry_um": obs.asymmetry_um,
}

fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
ax1.plot(contour.x_um, contour.y_um, ".", ms=3)
ax1.set(xlabel="x (um)", ylabel="y (um)", title="side view as read (lab frame)", aspect="equal")
ro, yo = obs.points_um()
ax2.plot(yo, ro, ".k", ms=3, label="averaged meridian")
ax2.plot(yo, -ro, ".k", ms=3)
ax2.set(xlabel="y (um, along the axis)", ylabel="r (um)", title="in the capsule frame", aspect="equal")
ax2.legend(fontsize=8)
show(fig, "observed_contour")

# %% [markdown]
# ## 2. Fit Ca_f with C fixed: E_s with its standard error
#
# With one steady shape at D ≈ 0.2 the deformation is governed by Ca_f (2 + ν), ν = C/(1 + C)
# at small deformation (Barthès-Biesel & Rallison 1981), so we first fix C = 1 and fit Ca_f
# alone. The start comes from that small-deformation law. The scene is a spherical rest shape
# at N nodes; a failed trial solve is rejected by LM rather than crashing the fit.

# %%
t0 = time.perf_counter()
scene = inverse.ExtensionalFlowScene.create("sphere", n=N)
fit_es = inverse.fit.fit(obs, scene, free=("Ca_f",), starts=[{"C": 1.0}], viscosity=VISCOSITY, strain_rate=STRAIN_RATE)
RESULTS["wall_s"]["fit_Ca_f"] = time.perf_counter() - t0
print(fit_es.summary())
es = fit_es.physical["E_s"]
es_se = es["value"] * es["rel_stderr"]
print(
    f"\nE_s = {es['value']:.3f} +/- {es_se:.3f} {es['units']}   (truth 20 uN/m; "
    f"{(es['value'] - 20.0) / es_se:+.1f} standard errors)"
)
g = fit_es.physical["G"]
print(f"G   = {g['value']:.3f} +/- {g['value'] * g['rel_stderr']:.3f} {g['units']}   (C fixed at 1)")
print(f"fit: {time.perf_counter() - t0:.1f} s including compilation")
RESULTS["fit_Ca_f"] = {
    "success": fit_es.success,
    "Ca_f": fit_es.values["Ca_f"],
    "Ca_f_rel_stderr": fit_es.rel_stderr["Ca_f"],
    "E_s_uN_per_m": es["value"],
    "E_s_stderr_uN_per_m": es_se,
    "G_uN_per_m": g["value"],
    "reduced_chi2": fit_es.reduced_chi2,
    "rms_distance_um": fit_es.rms_distance_um,
    "lm_steps": fit_es.n_steps,
    "warnings": fit_es.warnings,
}
(OUT / "fit_Ca_f.json").write_text(fit_es.to_json())  # the whole result, with units

# %% [markdown]
# ### Observed against fitted
#
# The fitted steady shape: `capjax.simulate` of the scene's model at the estimate, run to the
# steady-state event (max |dx/dt| < 10⁻⁵). The fit's own forward model, `inverse.steady_state`,
# polishes that state by Newton to the exact root; the difference, ~10⁻⁵ a, is invisible
# here and the plain run compiles faster. The residuals are the signed normal distances from
# the observed points to the simulated meridian, divided by the noise: for a correct model
# they scatter around 0 with unit variance and no trend along the arc.

# %%
t0 = time.perf_counter()
theta = jnp.asarray([fit_es.values["Ca_f"], fit_es.values["C"]])
traj = eqx.filter_jit(capjax.simulate)(scene.model(theta), 400.0, options=capjax.SolveOptions(steady_tol=1e-5))
steady = traj.state_final
rho = np.asarray(inverse.observation_residuals(steady.r, steady.y, obs))
D_fit = float(capjax.deformation(steady.r, steady.y))
print(
    f"steady shape at the estimate: {traj.status()} at t = {float(traj.t_final):.1f}, D = {D_fit:.4f} "
    f"(observed {obs.deformation():.4f}), {time.perf_counter() - t0:.1f} s"
)
RESULTS["fitted_shape"] = {"status": traj.status(), "D": D_fit}
# the fitted meridian drawn smoothly: its spectral interpolant (r odd, y even in theta)
th = np.linspace(0.0, np.pi, 400)
rf = np.asarray(spectral.evaluate(steady.r, spectral.ODD, th))
yf = np.asarray(spectral.evaluate(steady.y, spectral.EVEN, th))
a = obs.radius_um
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
ax1.plot(yo, ro, ".k", ms=3, label="observed")
ax1.plot(yo, -ro, ".k", ms=3)
ax1.plot(a * yf, a * rf, "-r", lw=1.2, label=f"fitted, Ca_f = {fit_es.values['Ca_f']:.4g}")
ax1.plot(a * yf, -a * rf, "-r", lw=1.2)
ax1.set(xlabel="y (um)", ylabel="r (um)", aspect="equal", title=f"E_s = {es['value']:.2f} ± {es_se:.2f} uN/m")
ax1.legend(fontsize=8)
s = np.linspace(0.0, 1.0, rho.size)
ax2.plot(s, rho, "o-", ms=3)
ax2.axhline(0.0, color="0.6", lw=0.8)
ax2.set(
    xlabel="position along the meridian (pole to pole)",
    ylabel="residual / sigma",
    title=f"residuals: chi2/(M-k) = {fit_es.reduced_chi2:.2f}",
)
show(fig, "observed_vs_fitted")
RESULTS["residual_rms"] = float(np.sqrt(np.mean(rho**2)))

# %% [markdown]
# ## 3. Fitting C as well: an identifiability warning
#
# Free both Ca_f and C. The small-deformation shape depends on the combination Ca_f (2 + ν),
# so Ca_f and C trade off along a valley of almost equal misfit; only the weak nonlinear part
# of the shape carries information about C. The fit says so: it warns when the two estimates
# are correlated beyond |ρ| = 0.95, and when C's relative standard error exceeds 50 % ("C is
# not identifiable"). To pin C, fix it (above) or fit several shapes at different strain
# rates together.

# %%
t0 = time.perf_counter()
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    fit_both = inverse.fit.fit(obs, scene, viscosity=VISCOSITY, strain_rate=STRAIN_RATE)
RESULTS["wall_s"]["fit_Ca_f_C"] = time.perf_counter() - t0
print(fit_both.summary())
print(f"fit: {time.perf_counter() - t0:.1f} s including compilation")
print("\nwarnings raised:")
for w in caught:
    print(f"  {w.category.__name__}: {w.message}")
corr = fit_both.correlation[0][1]
RESULTS["fit_Ca_f_C"] = {
    "success": fit_both.success,
    "Ca_f": fit_both.values["Ca_f"],
    "C": fit_both.values["C"],
    "Ca_f_rel_stderr": fit_both.rel_stderr.get("Ca_f"),
    "C_rel_stderr": fit_both.rel_stderr.get("C"),
    "correlation": corr,
    "E_s_uN_per_m": fit_both.physical.get("E_s", {}).get("value"),
    "warnings": [str(w.message) for w in caught],
}

# the valley: the error ellipse of (log Ca_f, log C) from the covariance
cov = np.outer(
    [fit_both.rel_stderr["Ca_f"], fit_both.rel_stderr["C"]], [fit_both.rel_stderr["Ca_f"], fit_both.rel_stderr["C"]]
) * np.asarray(fit_both.correlation)
w_, v_ = np.linalg.eigh(cov)
phi = np.linspace(0, 2 * np.pi, 200)
ell = v_ @ (np.sqrt(np.maximum(w_, 0))[:, None] * np.stack([np.cos(phi), np.sin(phi)]))
fig, ax = plt.subplots(figsize=(5, 4))
for k, ls in ((1, "-"), (2, "--")):
    ax.plot(
        fit_both.values["Ca_f"] * np.exp(k * ell[0]),
        fit_both.values["C"] * np.exp(k * ell[1]),
        ls,
        color="C0",
        label=f"{k} sigma",
    )
ax.plot(fit_both.values["Ca_f"], fit_both.values["C"], "o", color="C0")
ax.plot(0.02, 1.0, "*r", ms=12, label="truth")
ax.set(xlabel="Ca_f", ylabel="C", yscale="log", title=f"(Ca_f, C) correlation {corr:+.3f}")
ax.legend(fontsize=8)
show(fig, "ca_c_correlation")

# %%
RESULTS["wall_s"]["total"] = time.perf_counter() - T_START
(OUT / "fit_shear_modulus.json").write_text(json.dumps(RESULTS, indent=1))
print(f"figures: {', '.join(RESULTS['figures'])}")
print(f"NOTEBOOK OK fit_shear_modulus ({RESULTS['wall_s']['total']:.0f} s)")
