r"""Whether a fit's model is resolved finely enough for its data.

A discretisation error $\delta$ of the model's shape (in units of $a$) shifts each residual by at
most $\delta/\sigma$ ($\sigma$ the edge noise in $a$), so it moves a fitted log-parameter by at most
$$\frac{|j^T\delta|}{\sigma\,\lVert j\rVert}\le\frac{\delta\sqrt M}{\sigma}$$
of its standard errors ($j$ the parameter's column of the residuals' Jacobian, $M$ the number of
points; Cauchy–Schwarz). $\delta$ is estimated as for the accuracy-driven runs
(`capjax.integrate.accuracy`): `ERROR_PER_TAIL` times the spectral tail of the fitted shape.

The bound is loose (the shape error need not lie along $j$), and the tail misses the errors of the
quadrature and of the solve (a capsule's steady shape in flow at N = 12: the bound below 1 se,
chi2/(M-k) = 8.7 against the N = 32 shape). So where the bound exceeds `BIAS_LIMIT_SE`, or the
residuals are structured (`noise.residual_correlation_factor` above its limit: a smooth misfit along
the whole contour, which noise does not make), the fit measures the bias (`measured_bias`): the
steady state at the estimate on the next rung of `LADDER` (Newton from the fitted state, resampled)
gives the residuals $\rho'$ of the finer model, and the estimate would move by the Gauss–Newton step
$$\Delta p=(J^TJ)^{-1}J^T(\rho-\rho')$$
to first order (tests/test_inverse_resolution.py: predicted -2.85 se against the -2.74 se that
fits at N = 12 and 16 differ by). Where $|\Delta p_i|$ exceeds `RESOLVED_SE` of its standard error, the fit is redone
on the finer rung (`inverse.fit`), up to its `max_n`; a fit still under-resolved there is reported
as not converged, with the reason.
"""

from __future__ import annotations

import math

import numpy as np

from capjax.integrate.accuracy import ERROR_PER_TAIL, LADDER, shape_tail

BIAS_LIMIT_SE = 1.0  # the bound on the discretisation's bias (standard errors) above which it is measured
RESOLVED_SE = 0.3  # the largest measured bias (standard errors) of a resolved fit: issue 15's bias goal


def discretisation_bias_bound(r, y, sigma_a: float, m: int) -> tuple[float, float]:
    """(shape error estimate in units of a, the bias it can cause in standard errors)."""
    error = ERROR_PER_TAIL * shape_tail(r, y)
    return error, error * math.sqrt(m) / sigma_a if sigma_a > 0 else math.inf


def under_resolution_warning(r, y, n: int, sigma_a: float, m: int) -> str | None:
    """The warning for a fitted shape on `n` intervals whose discretisation error could bias the
    estimate by more than `BIAS_LIMIT_SE` standard errors (`sigma_a`: edge noise in units of a,
    `m`: points), or None."""
    error, bound = discretisation_bias_bound(r, y, sigma_a, m)
    if not bound > BIAS_LIMIT_SE:
        return None
    finer = finer_rung(n)
    advice = f"refit at a larger N (--n {finer})" if finer is not None else "N is at its largest"
    return (
        f"the model may be under-resolved for these data at N = {n}: its shape error estimate {error:.2g} a "
        f"(4 x the spectral tail of the fitted shape) can bias the estimate by up to {bound:.2g} standard errors "
        f"(error x sqrt(M) / sigma, M = {m}, sigma = {sigma_a:.2g} a); {advice}"
    )


def finer_rung(n: int) -> int | None:
    """The next N of `LADDER` above `n`, or None."""
    return next((k for k in LADDER if k > n), None)


def measured_bias(scene, theta, steady, data, jac, covariance, m: int, n_fine: int):
    r"""The first-order move $\Delta p$ of the free log-parameters (module doc), in their standard
    errors, if the model were on `n_fine` intervals: `scene` at its estimate `theta` with its steady
    state `steady`, the observed points `data` (`misfit.ObservedPoints`, padded; the first `m` are
    real), the Jacobian `jac` (m x k) of the residuals in the free log-parameters and their
    `covariance`. Returns (the bias in se, k values, and the finer model's steady state at `theta`: the
    warm start of a refit there), or (None, None) where the finer steady state failed."""
    import jax.numpy as jnp

    from capjax.capsule import resample_state

    from . import misfit
    from .derivative import steady_jit
    from .steady import WarmStart

    fine = scene.at_resolution(n_fine)
    warm = WarmStart(state=resample_state(steady.state, n_fine), valid=jnp.asarray(True))
    st = steady_jit(fine, jnp.asarray(theta), warm)
    if not bool(st.ok):
        return None, None
    rho = np.asarray(misfit.observation_residuals(steady.r, steady.y, data))[:m]
    rho_fine = np.asarray(misfit.observation_residuals(st.r, st.y, data))[:m]
    jac = np.asarray(jac)
    step = np.linalg.lstsq(jac, rho - rho_fine, rcond=None)[0]
    return step / np.sqrt(np.diag(np.asarray(covariance))), st


__all__ = [
    "BIAS_LIMIT_SE",
    "RESOLVED_SE",
    "discretisation_bias_bound",
    "finer_rung",
    "measured_bias",
    "under_resolution_warning",
]
