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
# # The modulus distribution of a small population of cells, from their side-view images
#
# An experiment images many cells, one image each, and asks for the distribution of their
# membrane's Young modulus E_s, not one value. Here eight synthetic capsules (spherical rest
# shape, Skalak membrane, C = 1) sit in a uniaxial extensional flow of water (μ = 1 mPa s) at
# e = 100 s⁻¹. Their moduli are drawn from a lognormal (median 20 µN/m, σ_ln = 0.25), their
# equivalent radii uniformly in 3.6–4.4 µm. Each cell's steady shape is simulated at a finer
# resolution (N_truth = 2N) than the fit's (N), and rendered as a camera would record it, by the
# independent renderer of `examples/make_rbc_examples.py` (trigonometric meridian, silhouette,
# 8 × 8 area coverage, 0.15 µm Gaussian PSF, 1 % pixel noise, 8-bit): 0.1 µm pixels, the flow axis
# tilted by a few degrees, a random sub-pixel centre.
#
# The images are outlined (`inverse.observe.observation_from_image`: marching squares, the
# silhouette view, no edge noise given: it is estimated from each fit's residuals) and fitted as
# one batch (`inverse.fit_many`: one compile for all cells), Ca_f free and C held at 1. Each
# cell's E_s = μ e a / Ca_f comes with its standard error; the population's median and spread
# are estimated from the fitted values, the spread with the measurement errors taken out.
#
# The cells are capsules in flow at small N, not the RBC in the AC field: one RBC fit at the
# default N = 32 takes minutes on a laptop's CPU (`examples/images/rbc_ac_side_view.png` in the README),
# eight of them too long for a notebook. `CAPJAX_NOTEBOOK_N` sets N (default 12; CI uses 12),
# figures and `fit_population.json` go to `CAPJAX_NOTEBOOK_OUT` (default `notebooks/out`).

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
import jax.numpy as jnp  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

T_START = time.perf_counter()
try:
    ROOT = Path(__file__).resolve().parents[1]
except NameError:  # in Jupyter: the working directory is notebooks/ (or the repository root)
    ROOT = Path.cwd().parent if (Path.cwd().parent / "examples").is_dir() else Path.cwd()
sys.path.insert(0, str(ROOT / "examples"))
import make_rbc_examples as render  # noqa: E402  (the independent side-view renderer)

import inverse  # noqa: E402  (imports capjax: float64)
from inverse.derivative import steady_jit  # noqa: E402  (the steady state, compiled once per structure)

N = int(os.environ.get("CAPJAX_NOTEBOOK_N", "12"))
OUT = Path(os.environ.get("CAPJAX_NOTEBOOK_OUT", ROOT / "notebooks" / "out"))
OUT.mkdir(parents=True, exist_ok=True)
RESULTS: dict = {"N": N, "N_truth": 2 * N, "figures": [], "wall_s": {}}

VISCOSITY, STRAIN_RATE = 1e-3, 100.0  # Pa s, 1/s
MEDIAN_UN, SIGMA_LN, CELLS = 20.0, 0.25, 8
CAMERA = {**render.CAMERA}  # 0.1 um pixels, 0.15 um PSF, 1 % noise, 8-bit
rng = np.random.default_rng(2026)
e_true = MEDIAN_UN * np.exp(SIGMA_LN * rng.standard_normal(CELLS))  # uN/m
a_true = rng.uniform(3.6, 4.4, CELLS)  # um
ca_true = VISCOSITY * STRAIN_RATE * a_true * 1e-6 / (e_true * 1e-6)
angles = rng.uniform(-8.0, 8.0, CELLS)
print(f"N = {N}; {CELLS} cells, E_s = {np.round(e_true, 1)} uN/m; figures -> {OUT}")


def show(fig, name: str) -> Path:
    """Save `fig` as OUT/name.png (and display it when run in Jupyter)."""
    path = OUT / f"{name}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    RESULTS["figures"].append(path.name)
    if "ipykernel" in sys.modules:
        plt.show()
    plt.close(fig)
    return path


# %% [markdown]
# ## The cells: truths at N_truth = 2N, rendered as a camera records them

# %%
t0 = time.perf_counter()
truth_problem = inverse.ExtensionalFlowScene.create("sphere", 2 * N)
images = []
for k in range(CELLS):
    st = steady_jit(truth_problem, jnp.asarray([ca_true[k], 1.0]))
    assert bool(st.ok), f"cell {k}: the truth's steady state was not reached"
    images.append(
        render.render_side_view(
            np.asarray(st.r),
            np.asarray(st.y),
            a_true[k],
            angle_deg=angles[k],
            offset_px=tuple(rng.uniform(-0.5, 0.5, 2)),
            seed=100 + k,
            **CAMERA,
        )
    )
RESULTS["wall_s"]["truths_and_images"] = time.perf_counter() - t0
fig, axes = plt.subplots(2, CELLS // 2, figsize=(2.2 * CELLS // 2, 4.6))
for k, ax in enumerate(axes.ravel()):
    ax.imshow(images[k], cmap="gray", vmin=0, vmax=255)
    ax.set_title(f"cell {k}: {e_true[k]:.1f} µN/m", fontsize=8)
    ax.set_axis_off()
show(fig, "population_images")

# %% [markdown]
# ## Outlines and one batch fit
#
# `observation_from_image` refuses an image that is not one cell (none, two, touching, cut by the
# border); the meridian's axis is the major one (the flow stretches the cells along it).

# %%
t0 = time.perf_counter()
obs = [
    inverse.observe.observation_from_image(img.astype(float), CAMERA["pixel_size_um"], None, axis="major")
    for img in images
]
problem = inverse.ExtensionalFlowScene.create("sphere", N)
with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # each cell's warnings are kept in its CellResult
    cells = inverse.fit_many(
        obs,
        problem,
        free=("Ca_f",),
        starts=[{"Ca_f": 0.02, "C": 1.0}],
        viscosity=VISCOSITY,
        strain_rate=STRAIN_RATE,
    )
RESULTS["wall_s"]["fits"] = time.perf_counter() - t0
print(inverse.batch.summary_line(cells))
e_fit = np.array([c.result.physical["E_s"]["value"] if c.result is not None else np.nan for c in cells])
se_rel = np.array([c.result.physical["E_s"]["rel_stderr"] if c.result is not None else np.nan for c in cells])
ok = np.array([c.status == inverse.batch.CellStatus.converged for c in cells])
z = np.log(e_fit / e_true) / se_rel  # the error in standard errors
for k in range(CELLS):
    print(f"cell {k}: E_s = {e_fit[k]:.3f} +/- {100 * se_rel[k]:.2g} % uN/m (truth {e_true[k]:.3f}; {z[k]:+.1f} se)")

# %% [markdown]
# ## The modulus distribution
#
# Each cell's estimate with its 95 % interval against its truth, and the population: the median
# exp(mean ln E_s) and the spread σ_ln from the fitted values, whose variance is the population's
# plus the mean measurement variance (so σ_ln² ≈ var(ln E_fit) − mean(se²)).

# %%
lf = np.log(e_fit[ok])
median_fit = float(np.exp(lf.mean()))
median_se = float(lf.std(ddof=1) / np.sqrt(ok.sum()))
sigma_ln_fit = float(np.sqrt(max(lf.var(ddof=1) - np.mean(se_rel[ok] ** 2), 0.0)))
print(
    f"population: median {median_fit:.2f} uN/m +/- {100 * median_se:.2g} % (truth {MEDIAN_UN}), "
    f"sigma_ln {sigma_ln_fit:.3f} (truth {SIGMA_LN}; sample of the drawn truths {np.log(e_true).std(ddof=1):.3f})"
)

fig, (ax0, ax1, ax2) = plt.subplots(1, 3, figsize=(14, 4))
order = np.argsort(e_true)
ax0.plot(np.arange(CELLS), e_true[order], "kx", label="truth")
ax0.plot(np.arange(CELLS), e_fit[order], "o", mfc="none", label="fitted")
ax0.set_xlabel("cell (by true E_s)")
ax0.set_ylabel("E_s (µN/m)")
ax0.legend()
ax0.set_title(f"{CELLS} cells, N = {N} (truth N = {2 * N})")
rel = 100.0 * (e_fit / e_true - 1.0)
ax1.errorbar(np.arange(CELLS), rel[order], yerr=196.0 * se_rel[order], fmt="o", capsize=3, label="95 % interval")
ax1.axhline(0.0, color="k", lw=0.8)
ax1.set_xlabel("cell (by true E_s)")
ax1.set_ylabel("E_s fitted / true - 1 (%)")
ax1.legend()
grid = np.linspace(0.5 * e_true.min(), 1.6 * e_true.max(), 300)


def lognormal(x, med, s):
    return np.exp(-0.5 * (np.log(x / med) / s) ** 2) / (x * s * np.sqrt(2 * np.pi))


ax2.hist(e_fit[ok], bins=6, density=True, alpha=0.4, label="fitted E_s")
ax2.errorbar(e_fit[ok], np.full(ok.sum(), 0.002), xerr=1.96 * se_rel[ok] * e_fit[ok], fmt="|", color="C0")
ax2.plot(grid, lognormal(grid, MEDIAN_UN, SIGMA_LN), "k-", label=f"drawn from: {MEDIAN_UN:g}, σ_ln {SIGMA_LN}")
ax2.plot(grid, lognormal(grid, median_fit, max(sigma_ln_fit, 1e-3)), "C1--", label="estimated lognormal")
ax2.set_xlabel("E_s (µN/m)")
ax2.set_ylabel("density")
ax2.legend(fontsize=8)
show(fig, "modulus_distribution")

# %% [markdown]
# Measured at N = 12: all eight estimates are high, by 0.1–0.4 % (up to 3.5 standard errors). The
# likely cause is the image, not the model: the 50 % edge of a blurred image lies s²κ/2 inside the
# true edge (s the PSF's width, κ the curvature), most at the cells' poles, so the observed cells
# are a little too short, read as a stiffer membrane (the RBC example in extensional flow,
# `examples/images/rbc_extensional_side_view.png`, gives +0.26 % both at N = 32 and at N = 48).
# The population's median and spread are not affected at this sample size (8.8 % standard error).

# %%
RESULTS.update(
    {
        "E_s_true_uN_per_m": e_true.tolist(),
        "E_s_fit_uN_per_m": e_fit.tolist(),
        "E_s_rel_stderr": se_rel.tolist(),
        "error_in_se": z.tolist(),
        "converged": int(ok.sum()),
        "median_fit_uN_per_m": median_fit,
        "median_rel_stderr": median_se,
        "sigma_ln_fit": sigma_ln_fit,
        "sigma_ln_truth": SIGMA_LN,
        "median_truth_uN_per_m": MEDIAN_UN,
    }
)
RESULTS["wall_s"]["total"] = time.perf_counter() - T_START
(OUT / "fit_population.json").write_text(json.dumps(RESULTS, indent=1))
print(f"NOTEBOOK OK fit_population ({RESULTS['wall_s']['total']:.0f} s)")
