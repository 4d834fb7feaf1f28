r"""Whether a fit's model is resolved finely enough for its data.

A discretisation error $\delta$ of the model's shape (in units of $a$) shifts each residual by at
most $\delta/\sigma$ ($\sigma$ the edge noise in $a$), so it moves a fitted log-parameter by at most
$$\frac{|j^T\delta|}{\sigma\,\lVert j\rVert}\le\frac{\delta\sqrt M}{\sigma}$$
of its standard errors ($j$ the parameter's column of the residuals' Jacobian, $M$ the number of
points; Cauchy–Schwarz). $\delta$ is estimated as for the accuracy-driven runs
(`capjax.integrate.accuracy`): `ERROR_PER_TAIL` times the spectral tail of the fitted shape. Where
the bound exceeds one standard error, the fit warns and names a finer $N$.
"""

from __future__ import annotations

import math

from capjax.integrate.accuracy import ERROR_PER_TAIL, LADDER, shape_tail

BIAS_LIMIT_SE = 1.0  # the discretisation's possible bias, in standard errors, above which a fit warns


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
    finer = next((k for k in LADDER if k > n), None)
    advice = f"refit at a larger N (--n {finer})" if finer is not None else "N is at its largest"
    return (
        f"the model may be under-resolved for these data at N = {n}: its shape error estimate {error:.2g} a "
        f"(4 x the spectral tail of the fitted shape) can bias the estimate by up to {bound:.2g} standard errors "
        f"(error x sqrt(M) / sigma, M = {m}, sigma = {sigma_a:.2g} a); {advice}"
    )


__all__ = ["BIAS_LIMIT_SE", "discretisation_bias_bound", "under_resolution_warning"]
