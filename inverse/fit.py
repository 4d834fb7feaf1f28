r"""Fit membrane properties to an observed steady shape by differentiating through the simulation.

Parameters are fitted in logarithms, $p=(\log Ca_f,\log C)$ for a capsule in uniaxial
extensional flow (`ExtensionalFlowScene`) or $(\log Ca_e,\log C)$ in an electric field
(`FieldScene`, same interface); see `inverse.problems`. The forward model is the steady state
of `inverse.steady`, differentiated by the method object of `inverse.derivative`
(`ImplicitSteady()`, the default, with continuation).

**Fit.** `fit(obs, scene, ...)` runs `optimistix.LevenbergMarquardt` (its steps in one compiled
loop that also moves the warm state to each accepted iterate) on the residual vector
of `inverse.misfit` from one or several starts (`small_deformation_start` for a spherical
rest shape uses Barthès-Biesel's slope $D=\frac{15}{2}(2+\nu)Ca_f$, $\nu=C/(1+C)$), keeps the best
(`inverse.driver`), and reports standard errors from $(J^TJ)^{-1}$ (residuals are already
divided by $\sigma$), their correlation, what the data determine, a score test of the
parameters held fixed, and warnings when the data cannot separate the parameters
(`inverse.uncertainty`); without a given sigma_edge the edge noise is estimated from the
residuals (`inverse.noise`). A forward solve that fails at a trial step gives a large
constant residual there, so Levenberg–Marquardt rejects the step and shrinks its trust region
instead of crashing.
"""

from __future__ import annotations

import functools
import math
import time
import warnings
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from capjax import theory
from capjax.cache import StoredFunction

from . import misfit as _misfit
from .derivative import (
    STORED_SOURCES,
    AbstractDerivative,
    ImplicitSteady,
    checked_derivative,
    shape_residuals,
    steady_jit,
)
from .driver import checked_starts, lm_runner, multistart
from .held import add_physical_bending, fit_holding_bending
from .noise import CORRELATION_FACTOR_LIMIT, DEFAULT_NOISE, normalisation_map, residual_correlation_factor
from .observe import Observation
from .problems import AbstractFitProblem
from .resolution import RESOLVED_SE, finer_rung, measured_bias, under_resolution_warning
from .result import FitResult, fitted_shape
from .steady import UNSTABLE_RATE, Steady, WarmStart, implicit_steady, steady_growth_rate
from .uncertainty import Uncertainty

STRUCTURED_CHI2 = 2.0  # with a given sigma_edge, a chi2/(M-k) above this is a misfit the noise does not explain


def small_deformation_start(obs: Observation, scene: AbstractFitProblem, C: float = 1.0) -> dict[str, float]:
    r"""Start from the first-order theory of a spherical capsule (Barthès-Biesel & Rallison 1981):
    $D=\frac{15}{2}(2+\nu)Ca_f$ with $\nu=C/(1+C)$, using the observed minus the rest deformation.
    For an electric scene, $D=\frac{9}{64}(5+\nu)Ca_e$ (`theory.capsule_dc_steady_deformation_slope`)."""
    nu = float(theory.skalak_poisson(C))
    dd = abs(obs.deformation() - scene.rest_deformation())
    slope = 7.5 * (2.0 + nu) if scene.names[0] == "Ca_f" else theory.capsule_dc_steady_deformation_slope(nu)
    # positive: the capillary number is fitted in its logarithm (a cell less deformed than its rest
    # shape starts at the smallest deformation, and the fit's residuals say how well it matches)
    return {scene.names[0]: max(dd, 1e-3) / slope, scene.names[1]: C}


def _follow_steady(args, steady: Steady):
    """Continuation: the warm state of the LM arguments becomes the accepted iterate's steady state."""
    sc, fixed_theta, data, warm = args
    good = steady.ok
    state = jax.tree.map(lambda a, b: jnp.where(good, a, b), jax.lax.stop_gradient(steady.state), warm.state)
    return sc, fixed_theta, data, WarmStart(state=state, valid=warm.valid | good)


def _restart_warm(args, steady: Steady):
    """The warm state of a restart: the steady state at the estimate (after a successful solve)."""
    sc, fixed_theta, data, _ = args
    return sc, fixed_theta, data, WarmStart.of(steady)


@functools.lru_cache(maxsize=None)
def _lm_runner(
    method: AbstractDerivative, idx: tuple[int, ...], max_steps: int, rtol: float, atol: float, continuation: bool
):
    """The compiled Levenberg–Marquardt solve (one per method and set of free parameters; jit
    then caches per scene structure and padded observation size, `misfit.padded_size`)."""

    def fn(p, args):
        sc, fixed_theta, data, warm = args
        rho, st = shape_residuals(sc, data, fixed_theta.at[jnp.asarray(idx)].set(jnp.exp(p)), method, warm)
        return rho, st

    run = lm_runner(fn, rtol, atol, max_steps, method.lm_jacobian, _follow_steady if continuation else None)
    # kept across processes: everything the closure holds is in the name (the scene, the data and the
    # warm state are its arguments)
    name = f"inverse.fit.lm[{method.name} free={idx} steps={max_steps} rtol={rtol} atol={atol} follow={continuation}]"
    return StoredFunction(run, name, sources=STORED_SOURCES)


class _NewtonAtEstimate(AbstractDerivative):
    """Newton from the estimate's own steady state only (`implicit_steady(fallback=False)`): the
    derivative of the residuals there without compiling the trajectory."""

    name: ClassVar[str] = "implicit (Newton at the estimate)"
    lm_jacobian: ClassVar[str] = "fwd"

    def steady(self, scene: AbstractFitProblem, theta, warm: WarmStart | None = None) -> Steady:
        return implicit_steady(scene, theta, warm, fallback=False)


def _log_jacobian(scene: AbstractFitProblem, theta, data, warm: WarmStart):
    """The residuals at `theta`, their Jacobian in the log of every parameter (forward mode through
    `shape_residuals`, Newton from `warm`), and whether that solve succeeded."""

    def res(p):
        rho, st = shape_residuals(scene, data, jnp.exp(p), _NewtonAtEstimate(), warm)
        return rho, (rho, st.ok)

    jac, (rho, ok) = jax.jacfwd(res, has_aux=True)(jnp.log(jnp.asarray(theta, dtype=jnp.float64)))
    return rho, jac, ok


# one compile per scene structure and padded size, kept across processes (as the LM solve)
log_jacobian = StoredFunction(_log_jacobian, "inverse.fit.log_jacobian", sources=STORED_SOURCES)


def _fixed_columns(scene, names, free, theta, data, steady: Steady, m_obs: int):
    """`(values, jac, wall_s)` of the parameters held fixed at the estimate `theta` (their values and
    the residuals' derivative in their logs, padding dropped) for the score test; None where there
    are none or Newton from the estimate's steady state fails."""
    fixed = [k for k in names if k not in free]
    if not fixed:
        return None
    t0 = time.perf_counter()
    _, jac, ok = jax.block_until_ready(log_jacobian(scene, jnp.asarray(theta), data, WarmStart.of(steady)))
    if not bool(ok):
        return None
    cols = np.asarray(jac)[:m_obs][:, [names.index(k) for k in fixed]]
    return {k: float(theta[names.index(k)]) for k in fixed}, cols, time.perf_counter() - t0


def fit(
    obs: Observation,
    scene: AbstractFitProblem,
    *,
    starts: list[dict] | None = None,
    free: tuple[str, ...] | None = None,
    method: AbstractDerivative = ImplicitSteady(),
    max_steps: int = 40,
    rtol: float = 1e-4,
    atol: float = 1e-4,
    viscosity: float | None = None,
    strain_rate: float | None = None,
    scale_by_residuals: bool | None = DEFAULT_NOISE.scale_by_residuals,
    correlated_noise: bool | None = DEFAULT_NOISE.correlated_noise,
    restarts: int = 3,
    continuation: bool = True,
    pad_to: int | None = None,
    bending_modulus: float | None = None,
    max_n: int = 96,
    warm: Steady | None = None,
    check_resolution: bool = True,
) -> FitResult:
    """Levenberg–Marquardt fit of the steady shape of `scene` to `obs`.

    - `starts`: list of dicts {name: value} (physical values; missing names default to the
      small-deformation start); the fit with the smallest chi2 is kept. Default: one
      small-deformation start at C = 1.
    - `free`: names fitted (others fixed at their start value). Default: all.
    - `method`: derivative of the steady state, an `inverse.derivative` object
      (`ImplicitSteady()`, `ForwardTrajectory()`, `ReverseTrajectory()`).
    - `viscosity` (Pa s) and `strain_rate` (1/s): give E_s and G in physical units (field scene:
      `strain_rate` = eps_e eps0 E0^2 / viscosity, so that viscosity x rate is the Maxwell stress).
    - `bending_modulus` (J): hold the bending modulus physically, so that kappa_b / (a^2 E_s) follows
      the trial E_s (`inverse.held`; needs `viscosity`, `strain_rate` and a scene with bending).
    - `scale_by_residuals`: multiply the covariance by chi2/(M-k), i.e. estimate sigma
      from the residuals instead of trusting sigma_edge. Default (None): exactly when the
      observation has no given sigma_edge (`Observation.sigma_given`; the fit then starts from
      the nominal `noise.nominal_edge_noise_um` and reports the estimate).
    - `correlated_noise`: multiply the covariance by f^2, f = `residual_correlation_factor` of
      the residuals at the estimate. Default (None): where f > CORRELATION_FACTOR_LIMIT (f is
      always reported). The defaults are `noise.DEFAULT_NOISE`'s, shared with `capjax fit`.
    - Parameters not in `free` are score-tested at the estimate where the residuals are structured
      (correlation factor above `CORRELATION_FACTOR_LIMIT`, or chi2/(M-k) > `STRUCTURED_CHI2` with a
      given sigma_edge; `noise.ScoreTest`, one extra forward-mode Jacobian); a fixed value the data
      contradict is named in a warning.
    - `restarts`: LM is restarted from where it stopped (fresh trust region) while the
      Gauss–Newton step there exceeds `GN_STEP_LIMIT` standard errors; the result is
      flagged not converged if it still does.
    - `continuation` (`ImplicitSteady`): each start's steady state is found once by a
      trajectory; every trial step of LM then starts Newton from the last accepted steady
      state (`steady_state(warm=...)`), falling back to the trajectory where Newton fails.
      The warm state follows LM's accepted iterate, step by step (`lm_runner(follow=...)`).
      The estimate's steady state is checked for stability (`steady_growth_rate`).
    - `pad_to`: pad the observed points to this many (at least their count) instead of their
      bucket `misfit.padded_size`; cells padded alike share one compiled solve (`inverse.batch`).
    - `max_n`: where the model's discretisation could bias the estimate by more than a standard
      error (`resolution.discretisation_bias_bound`), or the residuals are structured, the bias is
      measured on the next N of the ladder (`resolution.measured_bias`); above `resolution.RESOLVED_SE`
      the fit is redone there, from the estimate, up to N = `max_n`; still under-resolved there, it is
      not converged, and its message says why. `max_n` = the scene's N turns the refinement off (the
      bias is still measured).
    - `warm`: a steady state of `scene` near the starts (`continuation`): Newton starts from it instead
      of the trajectory from the rest shape. The refit on a finer N starts from the coarser fit's
      steady state, resampled and polished there (`resolution.measured_bias`): a trajectory from rest
      on the finer mesh can fail where the coarse one reached the state (the AC example at N = 48).
    - `check_resolution`: False skips the resolution check above (held bending's later rounds, whose
      model differs from the checked one's by a few per cent of kappa-hat: `inverse.held`)."""
    if not (isinstance(max_n, int) and max_n >= scene.n):
        raise ValueError(f"max_n: must be an integer >= the scene's N = {scene.n}, got {max_n!r}")
    if bending_modulus is not None:
        return fit_holding_bending(
            fit,
            obs,
            scene,
            bending_modulus,
            viscosity,
            strain_rate,
            starts=starts,
            free=free,
            method=method,
            max_steps=max_steps,
            rtol=rtol,
            atol=atol,
            scale_by_residuals=scale_by_residuals,
            correlated_noise=correlated_noise,
            restarts=restarts,
            continuation=continuation,
            pad_to=pad_to,
            max_n=max_n,
            warm=warm,
            check_resolution=check_resolution,
        )
    method = checked_derivative(method)
    names = scene.names
    free, starts = checked_starts(names, free, starts, small_deformation_start(obs, scene))
    idx = tuple(names.index(k) for k in free)
    data = _misfit.ObservedPoints.of(obs, pad=True, size=pad_to)
    m_obs = int(np.asarray(obs.r).size)

    t0 = time.perf_counter()
    implicit = isinstance(method, ImplicitSteady)
    warm_start = continuation and implicit
    run = _lm_runner(method, idx, int(max_steps), float(rtol), float(atol), warm_start)

    def args_of(fixed_theta):
        if not warm_start:
            return scene, fixed_theta, data, None
        return scene, fixed_theta, data, WarmStart.of(steady_jit(scene, fixed_theta, warm_of))

    warm_of = None if warm is None else WarmStart.of(warm)

    best, outcomes = multistart(
        run,
        starts,
        names,
        free,
        args_of,
        restarts=restarts,
        ok_of=lambda st: st.ok,
        # drop the padding (zero rows), on the host: an eager slice of a jax array would compile
        # once per point count, so every cell of a batch would compile a few small programs
        trim=lambda rho, jac: (np.asarray(rho)[:m_obs], np.asarray(jac)[:m_obs]),
        update=_restart_warm if warm_start else None,
    )
    tried = [
        {**o.record(), "restarts": o.restarts, "gauss_newton_step_in_se": o.gauss_newton_step_in_se} for o in outcomes
    ]
    st_fit, ok = best.aux, best.ok
    theta = best.theta(idx)
    growth = steady_growth_rate(scene, theta, st_fit.state) if implicit and ok else math.nan
    wall = time.perf_counter() - t0
    values = {k: float(theta[i]) for i, k in enumerate(names)}
    # the score test where the residuals are structured (f above its limit, or a chi2 the given noise
    # does not explain): a wrong fixed parameter leaves a smooth misfit along the whole contour, and
    # with independent residuals there is no structure for a freed parameter to remove
    rho_fit = np.asarray(best.rho)[:m_obs]
    chi2_r = float(np.sum(rho_fit**2)) / max(m_obs - len(free), 1)
    structured = residual_correlation_factor(rho_fit) > CORRELATION_FACTOR_LIMIT or (
        obs.sigma_given and chi2_r > STRUCTURED_CHI2
    )
    fixed = _fixed_columns(scene, names, free, theta, data, st_fit, m_obs) if ok and structured else None
    norm = normalisation_map(obs.r, obs.y, obs.weights)
    unc = Uncertainty.at_estimate(
        best,
        free,
        names,
        obs.sigma_edge_um,
        scale_by_residuals,
        correlated_noise,
        restarts,
        sigma_given=obs.sigma_given,
        fixed=None if fixed is None else fixed[:2],
        normalisation=norm,
        radius_map=obs.sigma * norm[1][:, 0],
        halves=None if obs.halves is None else np.sqrt(obs.weights) * obs.halves / obs.sigma,
    )
    if fixed is not None:
        unc.score_test["wall_s"] = fixed[2]
    elif ok and len(free) < len(names) and not structured:
        unc.notes.append(
            "no score test of the fixed parameters: the residuals are not structured (correlation factor "
            f"<= {CORRELATION_FACTOR_LIMIT:g}), nothing for a freed parameter to remove"
        )
    elif ok and len(free) < len(names):
        unc.notes.append("no score test of the fixed parameters: Newton from the estimate's steady state failed")
    if ok and not obs.view.describes(st_fit.r, st_fit.y):
        unc.warnings.append(
            f"the fitted shape is outside the {obs.view.name} model's assumptions (its height is not monotone "
            "between its highest and lowest points: a fold hides part of it in a side view); check the fit"
        )
    sigma_fit_um = obs.sigma_edge_um if obs.sigma_given else unc.noise.get("sigma_edge_from_residuals_um", math.nan)
    coarse = (
        under_resolution_warning(st_fit.r, st_fit.y, scene.n, sigma_fit_um / obs.radius_um, m_obs)
        if check_resolution and ok and math.isfinite(sigma_fit_um) and unc.covariance is not None
        else None
    )
    finer = finer_rung(scene.n)
    # the bound is loose, and the tail does not see every discretisation error (the quadrature's, the
    # solve's): where it or the residuals' structure says the model may be too coarse, measure the bias
    suspect = check_resolution and (coarse is not None or (structured and ok and unc.covariance is not None))
    if suspect and finer is not None:
        bias, st_finer = measured_bias(scene, theta, st_fit, data, best.jac, unc.covariance, m_obs, finer)
        worst = math.inf if bias is None else float(np.max(np.abs(bias)))
        moved = "its steady state failed" if bias is None else f"the estimate moves by {worst:.2g} se"
        if worst <= RESOLVED_SE:
            unc.notes.append(
                f"resolution checked at N = {finer}: {moved} (at most {RESOLVED_SE:g}): "
                f"N = {scene.n} resolves these data"
            )
            coarse = None
        elif finer <= max_n:
            refined = fit(
                obs,
                scene.at_resolution(finer),
                starts=[values],
                free=free,
                method=method,
                max_steps=max_steps,
                rtol=rtol,
                atol=atol,
                viscosity=viscosity,
                strain_rate=strain_rate,
                scale_by_residuals=scale_by_residuals,
                correlated_noise=correlated_noise,
                restarts=restarts,
                continuation=continuation,
                pad_to=pad_to,
                max_n=max_n,
                warm=st_finer,
            )
            why = f"at N = {finer} {moved} (> {RESOLVED_SE:g})"
            refined.notes.insert(0, f"refined from N = {scene.n} to {finer}: {why}")
            return refined
        else:
            coarse = (
                f"under-resolved at N = {scene.n}, the largest allowed (max_n = {max_n}): at N = {finer} {moved} "
                f"(> {RESOLVED_SE:g}); no modulus is reported as converged from this model"
            )
            unc.success = False
            unc.message = coarse
    if coarse is not None:
        unc.warnings.append(coarse)
    if growth > UNSTABLE_RATE:
        unc.warnings.append(
            f"the fitted steady state is unstable (growth rate {growth:.3g}/t_H > {UNSTABLE_RATE:g}): "
            f"no trajectory reaches it; at N = {scene.n} the shape is probably under-resolved "
            "(raise n)"
        )
    for w in unc.warnings:
        warnings.warn(w, stacklevel=2)
    # the cell's equivalent radius: the observation's, times its view's ratio at the estimate (a
    # silhouette hides the dimples, so its solid is larger than the cell: `inverse.views`)
    radius_um = obs.radius_um * obs.view.radius_ratio(st_fit.r, st_fit.y) if ok else obs.radius_um
    phys = unc.physical(values, names, radius_um, viscosity, strain_rate) if ok else {}
    result = FitResult.from_best(
        best,
        unc,
        sigma_um=obs.sigma * obs.radius_um,
        ok=ok,
        shape=fitted_shape(st_fit.r, st_fit.y, obs, ok),
        names=tuple(names),
        values=values,
        free=free,
        wall_s=wall,
        n_nodes=scene.n,
        method=method.name,
        physical=phys,
        radius_um=radius_um,
        starts_tried=tried,
        growth_rate=growth,
        steady=st_fit if ok else None,
        problem=scene,
    )
    # a fitted bending modulus in J, with E_s and G (`inverse.held`)
    return add_physical_bending(result, viscosity, strain_rate) if ok and viscosity and strain_rate else result


__all__ = ["fit", "small_deformation_start"]
