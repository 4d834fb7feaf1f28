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
# # Forward simulations: the paper's figures on a laptop
#
# This notebook reruns, at small resolution and on a CPU, the forward simulations behind the
# figures of Das, Deshmukh & Thaokar, *Deformation of a biconcave-discoid capsule in
# extensional flow and electric field* (the paper in `../shared/paper`):
#
# 1. the discocyte (Evans–Fung rest shape, Skalak membrane with dilatation parameter C = 1,
#    bending κ̂_b = 10⁻³, viscosity ratio λ = 1) in uniaxial extensional flow at
#    **Ca_f = 0.1**, which opens into a stretched prolate shape (paper, fig. `fig:c1` g–i), and
#    at **Ca_f = 0.015**, below capjax's opening threshold on the time scale shown (`fig:c1` a–b);
# 2. D(t) and the area change against time;
# 3. the membrane tensions T_s, T_φ, T_m and the pressure inside and outside along the arc
#    length at t = 2, 7 and the last time (`fig:force` a–f);
# 4. streamlines and the speed of the flow in and around the capsule at the same times
#    (`fig:force` g–i), from the boundary-integral representation evaluated off the membrane;
# 5. the paper's red blood cell in an AC field (C = 1, Ca_e = 0.5, ω = 2.5 in the paper's unit,
#    periodic-state procedure): the shape and the amplitude of the transmembrane potential V_m
#    along the arc length (`fig:rbc` a, `fig:vmrbc` b).
#
# Everything goes through capjax's public API: the example scene files in `examples/` are
# read with `capjax.Scene.from_toml`, the resolution and end time are overridden, and
# `capjax.run.run_scene` integrates them (the Python side of `capjax run`).
#
# **Resolution and run length.** `CAPJAX_NOTEBOOK_N` sets the number of node intervals N
# (default 24, a laptop; CI uses 12). The discocyte's dimples need N ≥ 20 here: measured on
# the development machine, the Ca_f = 0.015 run loses its volume (the run stops with
# `volume_lost`) by t ≈ 19 at N = 12 and goes astray after t ≈ 30 at N = 16, while N = 20
# stays within 10⁻³ of the rest volume. So the discocyte scenes use max(N, 20).
# The runs are shortened to keep the notebook at a couple of minutes on two cores (compiling
# dominates at this size): Ca_f = 0.1 to t = 40 (the paper's "t = ∞"; capjax at N = 48
# reaches the steady state at t ≈ 62, `benchmarks/reports/convergence_discocyte.md`), Ca_f = 0.015 to t = 40
# (the paper's t = 10 and 40; at N = 32 capjax stays biconcave until t ≈ 450, then opens,
# `benchmarks/reports/paper_extensional.md`), and the AC scene to t = 20 (past the paper's t = 10 snapshot;
# the steady state comes at t ≈ 186, `benchmarks/reports/paper_electric.md`). Raise N and the end times to
# approach the paper's figures.
#
# Figures are written to `CAPJAX_NOTEBOOK_OUT` (default `notebooks/out`), and the key numbers
# to `forward_paper_figures.json` there.

# %%
import json
import os
import sys
import time
from pathlib import Path

import matplotlib

if "ipykernel" not in sys.modules:
    matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import capjax  # noqa: E402  (float64 is switched on by the import)
from capjax.io import figures, streamlines  # noqa: E402
from capjax.run import run_scene  # noqa: E402

T_START = time.perf_counter()
try:
    ROOT = Path(__file__).resolve().parents[1]
except NameError:  # in Jupyter: the working directory is notebooks/ (or the repository root)
    ROOT = Path.cwd().parent if (Path.cwd().parent / "examples").is_dir() else Path.cwd()
N = int(os.environ.get("CAPJAX_NOTEBOOK_N", "24"))
N_DISCOCYTE = max(N, 20)
OUT = Path(os.environ.get("CAPJAX_NOTEBOOK_OUT", ROOT / "notebooks" / "out"))
OUT.mkdir(parents=True, exist_ok=True)
EXAMPLES = ROOT / "examples"
RESULTS: dict = {"N": N, "N_discocyte": N_DISCOCYTE, "figures": [], "wall_s": {}}
print(f"capjax {capjax.__version__}; N = {N} (discocyte scenes: {N_DISCOCYTE}); figures -> {OUT}")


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


def scene(file: str, n: int, **run) -> capjax.Scene:
    """An example scene on `n` intervals with `[run]` keys overridden (t_end, save_every): a Scene's
    tables are frozen specs, and `Scene.replace` re-validates them (what `capjax run --n` does)."""
    return capjax.Scene.from_toml(EXAMPLES / file).replace(shape={"n": n}, run=run)


def dimple(r, y) -> float:
    """max(y) - y at the north pole: > 0 while the capsule is biconcave, 0 once it has opened."""
    return float(np.max(y) - y[0])


# %% [markdown]
# ## 1. Discocyte in extensional flow, Ca_f = 0.1 and 0.015
#
# Lengths are in the equivalent radius a, tensions in the Young modulus E_s, time in
# t_H = μa/E_s, and the capillary number Ca_f = μ e a / E_s is the strain rate e in these
# units. The far field is u = Ca_f (−r, 2y) with the axis of symmetry y along the stretching
# direction. `run_scene` integrates with Tsit5 in segments between save times and stops at
# the steady state or a named failure; `out=OUT` also writes the NetCDF result file
# (`xarray.open_dataset(OUT / "discocyte_extensional.nc")`).

# %%
t0 = time.perf_counter()
sc_open = scene("discocyte_extensional.toml", n=N_DISCOCYTE, t_end=40.0, save_every=1.0)
res_open = run_scene(sc_open, OUT)
ds_open = res_open.dataset
RESULTS["wall_s"]["Ca_f=0.1"] = time.perf_counter() - t0
print(
    f"Ca_f = 0.1:   {res_open.status} at t = {res_open.t_final:.3g}, {ds_open.attrs['num_steps']} steps, "
    f"{time.perf_counter() - t0:.1f} s (compiling {res_open.compile_time_s:.1f} s)"
)

t0 = time.perf_counter()
sc_sub = scene("discocyte_C1_Ca0.015.toml", n=N_DISCOCYTE, t_end=40.0, save_every=5.0)
res_sub = run_scene(sc_sub)  # no output folder: the dataset stays in memory
ds_sub = res_sub.dataset
RESULTS["wall_s"]["Ca_f=0.015"] = time.perf_counter() - t0
print(
    f"Ca_f = 0.015: {res_sub.status} at t = {res_sub.t_final:.3g}, {ds_sub.attrs['num_steps']} steps, "
    f"{time.perf_counter() - t0:.1f} s (compiling {res_sub.compile_time_s:.1f} s)"
)

for key, res, ds in (("extensional_Ca0.1", res_open, ds_open), ("extensional_Ca0.015", res_sub, ds_sub)):
    area = ds["area_change_percent"].values
    RESULTS[key] = {
        "status": res.status,
        "t_final": res.t_final,
        "D_rest": float(ds["deformation"].values[0]),
        "D_final": float(ds["deformation"].values[-1]),
        "area_change_percent_final": float(area[-1]),
        "area_change_percent_extreme": float(area[np.argmax(np.abs(area))]),  # the largest |change| on the way
        "volume_drift_max": float(np.max(np.abs(ds["volume_drift"].values))),
        "dimple_final": dimple(ds["r"].values[-1], ds["y"].values[-1]),
        "max_tension_final": float(ds["max_tension"].values[-1]),
    }
print(json.dumps({k: RESULTS[k] for k in ("extensional_Ca0.1", "extensional_Ca0.015")}, indent=1))

# %% [markdown]
# ### Shapes, mirrored about the axis
#
# The paper's line styles (solid black: rest, dashed red, dash-dotted green, ...). At
# Ca_f = 0.1 the dimples pop out within a few t_H and the cell becomes a pointed prolate
# body (D ≈ 0.5); at Ca_f = 0.015 it flattens its dimples slowly and is still biconcave at
# t = 40.

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
figures.plot_shapes(axes[0], ds_open, figures.time_indices(ds_open, [0, 2, 7, 40]))
axes[0].set_title("Ca_f = 0.1, C = 1 (paper fig:c1 g-i)")
figures.plot_shapes(axes[1], ds_sub, figures.time_indices(ds_sub, [0, 10, 40]))
axes[1].set_title("Ca_f = 0.015, C = 1 (paper fig:c1 a-b)")
show(fig, "shapes_extensional")

# %% [markdown]
# ### Deformation and area change against time
#
# D = (L − B)/(L + B) from the axial length L and the breadth B (negative for the oblate rest
# shape, D_rest ≈ −0.51). The area of the opening cell first *falls* (the paper's "about
# 13 % area change"; capjax finds −12.8 % at N = 32) and recovers partly at steady state.

# %%
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3.8))
for ds, label, style in ((ds_open, "Ca_f = 0.1", "-k"), (ds_sub, "Ca_f = 0.015", "--r")):
    ax1.plot(ds["time"], ds["deformation"], style, label=label)
    ax2.plot(ds["time"], ds["area_change_percent"], style, label=label)
ax1.set(xlabel="t / t_H", ylabel="D", title="Taylor deformation")
ax2.set(xlabel="t / t_H", ylabel="area change (%)", title="surface area change")
for ax in (ax1, ax2):
    ax.axhline(0.0, color="0.8", lw=0.6, zorder=0)
    ax.legend()
show(fig, "deformation_history")

# %% [markdown]
# ## 2. Tensions and pressure along the arc length (Ca_f = 0.1)
#
# The paper's `fig:force` a–f at t = 2, 7 and "∞" (here t = 40): meridional T_s (dashed red),
# azimuthal T_φ (dash-dotted blue) and mean T_m (solid black) elastic tensions in units of
# E_s, from the north pole (s = 0) to the south pole; and the fluid pressure just inside and
# just outside the membrane (units E_s/a), whose jump balances the membrane's normal load.
#
# Read the pressure qualitatively once the cell has opened: from the opening transition on,
# p_in and p_out (and, less, T_s) oscillate from node to node. The membrane load contains up
# to fourth derivatives of the shape (bending), which amplify its least-resolved modes. At
# t = 7 we measured the same oscillation at N = 32 (consecutive differences alternate in sign
# at 87 % of the nodes; shape spectral tail 8·10⁻⁴), while at t = 2 the pressure is smooth at
# both N. The paper's `fig:force` a–c is smooth.

# %%
idx = figures.time_indices(ds_open, [2, 7, 40])
fig, axes = plt.subplots(2, len(idx), figsize=(4.2 * len(idx), 7))
for j, i in enumerate(idx):
    figures.plot_tensions(axes[0, j], ds_open, i)
    figures.plot_pressure(axes[1, j], ds_open, i)
show(fig, "tensions_pressure")

# %% [markdown]
# ## 3. Flow field and streamlines around the capsule
#
# `capjax.io.streamlines.plot_flow_field` evaluates the velocity and pressure of the
# boundary-integral representation (`capjax.flow.field.flow_field`) on a grid of the
# meridional plane, inside and outside, and draws the streamlines with the speed as the
# background (points closer to the membrane than half a node spacing are left out). The
# lab-frame flow shows the extensional stagnation point at the centre; the membrane moves
# with the fluid, so streamlines cross it while the shape is still changing.

# %%
t0 = time.perf_counter()
model_open = sc_open.build()
fig, axes = plt.subplots(1, len(idx), figsize=(4.6 * len(idx), 4.2))
speeds = []
for ax, i in zip(np.atleast_1d(axes), idx):
    state = capjax.State(r=ds_open["r"].values[i], y=ds_open["y"].values[i])
    grid = streamlines.plot_flow_field(ax, model_open, state, shape=(61, 41), density=1.0)
    ax.set_title(f"t = {float(ds_open['time'].values[i]):.3g}", fontsize=9)
    speeds.append(np.hypot(grid.u_y, grid.u_r))
show(fig, "streamlines")
speed = np.concatenate([s.ravel() for s in speeds])
RESULTS["flow_field"] = {"finite_fraction": float(np.mean(np.isfinite(speed))), "max_speed": float(np.nanmax(speed))}
RESULTS["wall_s"]["flow_field"] = time.perf_counter() - t0
print(
    f"flow field on {speed.size} points ({100 * np.mean(np.isfinite(speed)):.0f} % off the membrane), "
    f"max |u| = {np.nanmax(speed):.3g}, {time.perf_counter() - t0:.1f} s"
)

# %% [markdown]
# ## 4. Red blood cell in an AC electric field: V_m along the arc length
#
# `examples/rbc_ac_C1_Ca0.5.toml`: the paper's RBC (section 3.3) with the groups of its table
# (ε_r = 0.6, σ_r = 1.054, Ĉ_m = 282, Ĝ_m = 6.75·10⁻⁷) in E₀ cos ωt with ω = 2.5/(Ĉ_m t_e),
# C = 1, electric capillary number Ca_e = 0.5. At every shape the membrane sits in its
# periodic state (phasors) and the shape moves under the cycle-averaged Maxwell stress; time
# is t_H. The potential is in units of E₀a; shown is the amplitude |V_m| of the periodic
# state, which is largest at the poles (facing the field) and vanishes at the equator, as in
# the paper's `fig:vmrbc` b. The field pulls the cell along its axis: D rises from −0.51
# toward the steady −0.32 (N = 24, `benchmarks/reports/paper_electric.md`), where the area has changed by
# −5.7 % (the paper: 4.7 %). The Ca_e = 1 scenes are not used here: at N = 24 their runs
# became unstable (see that document).

# %%
t0 = time.perf_counter()
sc_ac = scene("rbc_ac_C1_Ca0.5.toml", n=N_DISCOCYTE, t_end=20.0, save_every=5.0)
res_ac = run_scene(sc_ac)
ds_ac = res_ac.dataset
RESULTS["wall_s"]["ac_field"] = time.perf_counter() - t0
print(
    f"AC, Ca_e = 0.5: {res_ac.status} at t = {res_ac.t_final:.3g}, {time.perf_counter() - t0:.1f} s "
    f"(compiling {res_ac.compile_time_s:.1f} s)"
)
vm = ds_ac["transmembrane_potential"].values
RESULTS["ac_field"] = {
    "status": res_ac.status,
    "t_final": res_ac.t_final,
    "D_final": float(ds_ac["deformation"].values[-1]),
    "area_change_percent_final": float(ds_ac["area_change_percent"].values[-1]),
    "volume_drift_max": float(np.max(np.abs(ds_ac["volume_drift"].values))),
    "vm_amplitude_pole_final": float(vm[-1, 0]),
    "vm_amplitude_equator_final": float(vm[-1, vm.shape[1] // 2]),
    "vm_amplitude_max": float(np.max(vm)),
}
print(json.dumps(RESULTS["ac_field"], indent=1))

fig, axes = plt.subplots(1, 3, figsize=(14, 3.9))
figures.plot_shapes(axes[0], ds_ac, figures.time_indices(ds_ac, [0, 10, 20]))
axes[0].set_title("RBC, AC field, C = 1, Ca_e = 0.5 (fig:rbc a)")
styles = figures.PAPER_STYLES
for j, i in enumerate(figures.time_indices(ds_ac, [5, 10, 20])):
    ls, c = styles[(j + 1) % len(styles)]
    axes[1].plot(
        ds_ac["arc_length"].values[i], vm[i], linestyle=ls, color=c, label=f"t = {float(ds_ac['time'].values[i]):.3g}"
    )
axes[1].set(
    xlabel="arc length s / a", ylabel="amplitude |V_m| / (E_0 a)", title="transmembrane potential (fig:vmrbc b)"
)
axes[1].legend(fontsize=8)
figures.plot_tensions(axes[2], ds_ac, ds_ac.sizes["time"] - 1)
show(fig, "ac_field_vm")

# %% [markdown]
# ## Summary
#
# The same figures for any result file come from the command line:
# `capjax run examples/discocyte_extensional.toml --out out` and
# `capjax plot out/discocyte_extensional.nc --times 2,7,40`.

# %%
RESULTS["wall_s"]["total"] = time.perf_counter() - T_START
(OUT / "forward_paper_figures.json").write_text(json.dumps(RESULTS, indent=1))
print(f"figures: {', '.join(RESULTS['figures'])}")
print(f"NOTEBOOK OK forward_paper_figures ({RESULTS['wall_s']['total']:.0f} s)")
