r"""Noise statistics of the residuals at an estimate: their correlation along the contour and
the Gauss–Newton step that tells whether a fit has reached its minimum.

The residuals $\rho_i$ are normal distances in units of the edge noise $\sigma$, so with
independent noise $(J^TJ)^{-1}$ is the covariance of the log-parameters; edges extracted from
images have noise correlated over a few pixels, which `residual_correlation_factor` measures.
"""

from __future__ import annotations

import math

import numpy as np

GN_STEP_LIMIT = 0.1  # a converged fit's Gauss-Newton step, in standard errors of each parameter
CORRELATION_FACTOR_LIMIT = 1.3  # warn when correlated residuals make the standard errors this much too small


def residual_correlation_factor(rho: np.ndarray, max_lag: int = 25) -> float:
    r"""Variance inflation of a least-squares estimate by residuals correlated along the meridian,
    $f=\sqrt{1+2\sum_{k\ge1}\hat\rho_k}$: the integrated autocorrelation, as in an effective sample
    size, summed while positive (Geyer 1992's initial positive sequence), at most `max_lag`.
    About 1 for independent edge noise; 1.2-2.2 for edges extracted from images, whose noise is
    correlated over a few pixels (benchmarks/reports/inverse_recovery.md), where the nominal
    standard errors are too small by about f."""
    x = np.asarray(rho, float) - np.mean(rho)
    c0 = float(np.dot(x, x))
    if c0 == 0.0:
        return 1.0
    tot = 1.0
    for k in range(1, min(max_lag, x.size - 1) + 1):
        ck = float(np.dot(x[:-k], x[k:])) / c0
        if ck <= 0:
            break
        tot += 2.0 * ck
    return math.sqrt(tot)


def gauss_newton_step_in_se(jac: np.ndarray, rho: np.ndarray) -> float:
    """max_i |dp_i| / se_i of the Gauss–Newton step dp = -(J^T J)^-1 J^T rho (0 at a minimum)."""
    jtj = jac.T @ jac
    try:
        cov = np.linalg.inv(jtj)
    except np.linalg.LinAlgError:
        return math.inf
    dp = -cov @ (jac.T @ rho)
    se = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    return float(np.max(np.abs(dp) / se))


__all__ = ["CORRELATION_FACTOR_LIMIT", "GN_STEP_LIMIT", "gauss_newton_step_in_se", "residual_correlation_factor"]
