r"""Fit membrane properties to a time series of shapes: the transient after the flow or the
field is switched on at $t=0$ on the capsule at rest.

The frames $k$ are observed at times $t_k$ (s, since the onset). The simulated shape at $t_k$ is
the trajectory from the rest shape at $\hat t_k=t_k/t_H$, $t_H=\mu a/E_s$. With the forcing's rate
$s$ (the strain rate $e$ in extensional flow; $\varepsilon_e\varepsilon_0E_0^2/\mu$ in a field)
the capillary number is $Ca=\mu s a/E_s$, so $\hat t_k=s\,t_k/Ca$: in the forcing's time
$T=s\,t$ the dynamics is $d\mathbf x/dT=\mathbf f(\mathbf x;\theta)/Ca$, and the frames sit at
fixed $T_k=s\,t_k$ whatever the trial parameters (the model's kinematic factor is divided by
$Ca$). Unlike a steady shape, a transient carries the time scale $t_H$, hence the viscosity
ratio $\lambda$ must be right (give it to the scene) and $E_s$ follows from $\mu$ and $s$ even in a
field.

Residuals: every frame's misfit of `inverse.misfit` (normal distances to the spectral
interpolant, arc-length weighted, in units of that frame's noise), concatenated; each frame is
centred on its own volume centroid (the simulation removes the drift of the centroid).
Derivative: forward mode through the diffrax trajectory (`diffrax.ForwardMode`, one pass for
the parameter tangents, whose Jacobian LM's `jax.linearize` keeps: `inverse.tangents`); the
solve stops on the same failure events as `capjax.simulate` and a failed trial step gets the
constant residual `FAILED_RESIDUAL`, so LM rejects it.

Scenes with a membrane charge state (non-periodic field scenes) are refused: their charging
runs on its own clock, which the rescaling would distort.

**Noise.** Without a given sigma_edge (`Observation.sigma_given` False for every frame) all frames
share one nominal edge noise, the median of their nominal ones (`inverse.noise.nominal_edge_noise_um`),
so that the residuals of every frame are in the same unit and the noise estimated from them,
$\hat\sigma=\sigma_0\sqrt{\chi^2/(M-k)}$, is the series' (the result's notes say so). The noise
options default to `noise.DEFAULT_NOISE`, those of the steady fit. A bending modulus given
physically is held so (`bending_modulus`, `inverse.held.fit_series_holding_bending`).
"""

from __future__ import annotations

import dataclasses
import functools
import time
import warnings
from collections.abc import Sequence

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from capjax.integrate import SolveOptions, simulate

from . import misfit as _misfit
from .derivative import FAILED_RESIDUAL
from .driver import checked_starts, lm_runner, multistart
from .fit import small_deformation_start
from .held import BENDING_NAME, add_physical_bending, fit_series_holding_bending
from .noise import DEFAULT_NOISE, normalisation_map
from .observe import Observation
from .problems import AbstractFitProblem
from .result import FitResult, fitted_shape
from .tangents import jacobian_in_primal
from .uncertainty import Uncertainty


class Frames(eqx.Module):
    """The observed frames as one pytree: points padded to a common size (zero weight), and the
    forcing's time $T_k=s\\,t_k$ of each frame (strictly increasing, > 0)."""

    points: _misfit.ObservedPoints  # leaves of shape (K, m)
    strain: jax.Array  # (K,)
    counts: tuple[int, ...] = eqx.field(static=True)  # real points per frame

    @classmethod
    def of(cls, observations: Sequence[Observation], times_s, forcing_rate: float) -> "Frames":
        counts = tuple(o.n_points for o in observations)
        m = _misfit.padded_size(max(counts))
        pts = [_misfit.ObservedPoints.of(o, pad=True, size=m) for o in observations]
        stacked = jax.tree.map(lambda *a: jnp.stack(a), *pts)
        return cls(points=stacked, strain=jnp.asarray(forcing_rate * np.asarray(times_s, float)), counts=counts)


def _check(observations, times_s, forcing_rate, scene):
    if not isinstance(scene, AbstractFitProblem):
        raise TypeError(f"scene: an ExtensionalFlowScene or FieldScene, got {type(scene).__name__}")
    if scene.base_model.initial_state().charge is not None:
        raise ValueError(
            "scene: a time-series fit needs a scene without a membrane charge state (flow, or a field "
            "with periodic=True / quasi-static charging); the charging clock would be rescaled"
        )
    obs = list(observations)
    if len(obs) < 1 or not all(isinstance(o, Observation) for o in obs):
        raise ValueError("observations: a non-empty list of inverse.observe.Observation (one per frame)")
    if times_s is None:
        times_s = [o.time_s for o in obs]
        if any(t is None for t in times_s):
            raise ValueError("times_s: not given and some frames have no time (give a time column, or times_s)")
    t = np.asarray(times_s, dtype=float)
    if t.shape != (len(obs),):
        raise ValueError(f"times_s: one time per frame ({len(obs)}), got shape {t.shape}")
    if not np.all(np.isfinite(t)) or np.any(t <= 0) or np.any(np.diff(t) <= 0):
        raise ValueError(f"times_s: must be finite, > 0 s (since the onset) and strictly increasing, got {t.tolist()}")
    if not (np.isfinite(forcing_rate) and forcing_rate > 0):
        raise ValueError(f"forcing_rate: must be finite and > 0 (1/s; valid range (0, inf)), got {forcing_rate!r}")
    return obs, t


def common_nominal_noise(observations: Sequence[Observation]) -> tuple[list[Observation], bool]:
    """The frames, and whether their sigma_edge was given: where none was (no frame's), every frame's
    noise is replaced by the median of their nominal ones (module doc); a mix of given and nominal
    noise is refused (ValueError)."""
    obs = list(observations)
    given = [bool(o.sigma_given) for o in obs]
    if all(given):
        return obs, True
    if any(given):
        raise ValueError("observations: give sigma_edge for every frame or for none (then it is estimated)")
    common = float(np.median([o.sigma_edge_um for o in obs]))
    # sigma is sigma_edge in units of a, reduced by the frame's averaging: it scales with sigma_edge
    return [dataclasses.replace(o, sigma=o.sigma * common / o.sigma_edge_um, sigma_edge_um=common) for o in obs], False


def transient_states(
    scene: AbstractFitProblem, theta, strain, rtol: float = 1e-7, atol: float = 1e-9, max_steps: int = 20000
):
    """The meridians at the forcing's times `strain` ($T_k=s\\,t_k$) from the rest shape, and
    whether the solve reached the last frame without a failure event. Differentiable in
    `theta` by forward mode."""
    model = scene.model(theta)
    model = eqx.tree_at(lambda m: m.kinematic_factor, model, model.kinematic_factor / theta[0])
    options = SolveOptions(solver=scene.options.solver, rtol=rtol, atol=atol, max_steps=max_steps, steady_tol=None)
    traj = simulate(model, strain[-1], strain, options=options, adjoint=diffrax.ForwardMode())
    k = strain.shape[0]
    r, y = traj.states.r[:k], traj.states.y[:k]
    ok = (traj.result == diffrax.RESULTS.successful) & ~jnp.any(traj.event_mask)
    ok = ok & jnp.all(jnp.isfinite(r)) & jnp.all(jnp.isfinite(y))
    return r, y, ok


def _frames_normalisation(observations) -> tuple[np.ndarray, np.ndarray]:
    """`noise.normalisation_map` of each frame (each is scaled and centred by its own outline), as the
    blocks of one map of the frames' residuals in order."""
    maps = [normalisation_map(o.r, o.y, o.weights) for o in observations]
    rows, k = sum(u.shape[0] for u, _ in maps), 2 * len(maps)
    big_u, big_v = np.zeros((rows, k)), np.zeros((rows, k))
    at = 0
    for i, (u, v) in enumerate(maps):
        big_u[at : at + u.shape[0], 2 * i : 2 * i + 2] = u
        big_v[at : at + u.shape[0], 2 * i : 2 * i + 2] = v
        at += u.shape[0]
    return big_u, big_v


def series_residuals(scene: AbstractFitProblem, frames: Frames, theta, **solver):
    """(residuals of all frames, flattened (K m), the simulated meridians, ok)."""
    r, y, ok = transient_states(scene, theta, frames.strain, **solver)
    rest_r, rest_y = jnp.asarray(scene.rest_r), jnp.asarray(scene.rest_y)
    r = jnp.where(ok, r, rest_r)
    y = jnp.where(ok, y, rest_y)
    rho = jax.vmap(_misfit.observation_residuals)(r, y, frames.points).reshape(-1)
    rho = jnp.where(ok & jnp.all(jnp.isfinite(rho)), rho, FAILED_RESIDUAL)
    return rho, (r, y, ok)


@functools.lru_cache(maxsize=None)
def _series_runner(idx: tuple[int, ...], max_steps: int, rtol: float, atol: float, solver_rtol: float):
    """The compiled LM solve of a time series (one per set of free parameters and tolerances; jit
    then caches per scene structure, frame count and padded frame size)."""

    def fn(p, args):
        sc, fixed_theta, fr = args
        rho, (r, y, ok) = series_residuals(
            sc, fr, fixed_theta.at[jnp.asarray(idx)].set(jnp.exp(p)), rtol=solver_rtol, atol=solver_rtol * 1e-2
        )
        return rho, (ok, r[-1], y[-1])

    # the free parameters' tangents in one pass, the Jacobian kept by LM's jax.linearize
    return lm_runner(jacobian_in_primal(fn), rtol, atol, max_steps)


def fit_series(
    observations: Sequence[Observation],
    scene: AbstractFitProblem,
    forcing_rate: float,
    *,
    times_s=None,
    starts: list[dict] | None = None,
    free: tuple[str, ...] | None = None,
    viscosity: float | None = None,
    max_steps: int = 40,
    rtol: float = 1e-4,
    atol: float = 1e-4,
    solver_rtol: float = 1e-7,
    scale_by_residuals: bool | None = DEFAULT_NOISE.scale_by_residuals,
    correlated_noise: bool | None = DEFAULT_NOISE.correlated_noise,
    restarts: int = 2,
    bending_modulus: float | None = None,
) -> FitResult:
    """Levenberg–Marquardt fit of the transient of `scene` to the frames `observations`.

    - `forcing_rate` s (1/s): the strain rate e (extensional flow) or eps_e eps0 E0^2 / mu (field).
    - `times_s`: time of each frame since the onset (default: the frames' `time_s`).
    - `starts`, `free`, `scale_by_residuals`, `correlated_noise`, `restarts`: as in `inverse.fit.fit`
      (default start: the small-deformation estimate from the last frame, at C = 1).
    - `viscosity` (Pa s): gives E_s = mu s a / Ca and G.
    - `bending_modulus` (J): hold the bending modulus physically (`inverse.held`; needs `viscosity`
      and a scene with bending).
    Without a given sigma_edge the frames share one nominal noise and the noise is estimated from the
    residuals (module doc). The result's `n_steps` counts LM steps; its shape fields hold the last
    frame's fit."""
    obs, t = _check(observations, times_s, forcing_rate, scene)
    if bending_modulus is not None:
        return fit_series_holding_bending(
            fit_series,
            obs,
            scene,
            bending_modulus,
            forcing_rate,
            viscosity,
            times_s=t,
            starts=starts,
            free=free,
            max_steps=max_steps,
            rtol=rtol,
            atol=atol,
            solver_rtol=solver_rtol,
            scale_by_residuals=scale_by_residuals,
            correlated_noise=correlated_noise,
            restarts=restarts,
        )
    obs, sigma_given = common_nominal_noise(obs)
    names = scene.names
    free, starts = checked_starts(names, free, starts, small_deformation_start(obs[-1], scene))
    frames = Frames.of(obs, t, forcing_rate)
    idx = tuple(names.index(k) for k in free)
    keep = np.concatenate([np.arange(c) + i * int(frames.points.r.shape[1]) for i, c in enumerate(frames.counts)])

    run = _series_runner(idx, int(max_steps), float(rtol), float(atol), float(solver_rtol))

    t0 = time.perf_counter()
    # a fresh trust region while short of the minimum, as in `fit`; a failed solve is not restarted
    best, outcomes = multistart(
        run,
        starts,
        names,
        free,
        lambda fixed_theta: (scene, fixed_theta, frames),
        restarts=restarts,
        ok_of=lambda aux: aux[0],
        trim=lambda rho, jac: (np.asarray(rho)[keep], np.asarray(jac)[keep]),
        retry_failed=False,
    )
    wall = time.perf_counter() - t0
    _, r_last, y_last = best.aux
    ok = best.ok
    theta = best.theta(idx)
    values = {k: float(theta[i]) for i, k in enumerate(names)}
    norm = _frames_normalisation(obs)
    unc = Uncertainty.at_estimate(
        best,
        free,
        names,
        obs[-1].sigma_edge_um,
        scale_by_residuals,
        correlated_noise,
        restarts,
        what="transient up to the last frame",
        sigma_given=sigma_given,
        normalisation=norm,
        # a below is the frames' mean radius: each frame's log radius map (its block's first column of
        # V, times its sigma), over the frames' number
        radius_map=norm[1][:, 0::2] @ np.array([o.sigma for o in obs]) / len(obs),
    )
    for w in unc.warnings:
        warnings.warn(w, stacklevel=2)
    # a: the frames' mean equivalent radius (each frame is scaled by its own; a silhouette's by the ratio
    # of its view at the last frame's fitted shape, the cell's volume being the same in every frame)
    ratio = obs[-1].view.radius_ratio(r_last, y_last) if ok else 1.0
    a_um = float(np.mean([o.radius_um for o in obs])) * ratio
    # a fitted bending modulus: `Uncertainty.physical` knows Ca and C only (`held.add_physical_bending`)
    free_bending = BENDING_NAME in free
    phys = unc.physical(values, names, a_um, viscosity, forcing_rate) if ok and not free_bending else {}
    result = FitResult.from_best(
        best,
        unc,
        sigma_um=float(np.mean([o.sigma * o.radius_um for o in obs])),
        ok=ok,
        shape=fitted_shape(r_last, y_last, obs[-1], ok),
        names=tuple(names),
        values=values,
        free=free,
        wall_s=wall,
        n_nodes=scene.n,
        method="forward (transient)",
        physical=phys,
        radius_um=a_um,
        starts_tried=[o.record() for o in outcomes],
    )
    return add_physical_bending(result, viscosity, forcing_rate) if ok and free_bending else result
