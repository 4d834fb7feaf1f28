r"""The uncertainty of a Levenberg–Marquardt estimate: covariance, standard errors, correlation,
the convergence test and the warnings (shared by the steady and the time-series fit).

The residuals are already divided by the edge noise $\sigma$, so the covariance of the fitted
log-parameters is $(J^TJ)^{-1}$ at the estimate, optionally scaled by $\chi^2/(M-k)$
(`scale_by_residuals`: estimate $\sigma$ from the residuals) or by $f^2$, the residual
correlation factor (`correlated_noise`). A fit counts as converged when the Gauss–Newton step
from the estimate is below `GN_STEP_LIMIT` standard errors, whatever LM's own stopping test said.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .noise import CORRELATION_FACTOR_LIMIT, GN_STEP_LIMIT, gauss_newton_step_in_se, residual_correlation_factor
from .result import result_message

CORRELATION_LIMIT = 0.95
C_REL_ERROR_LIMIT = 0.5


@dataclasses.dataclass
class Uncertainty:
    """What the residuals and their Jacobian at an estimate say about it (`at_estimate`)."""

    free: tuple[str, ...]
    reduced_chi2: float
    covariance: np.ndarray | None  # of the free log-parameters; None where the solve failed
    rel_stderr: dict[str, float]  # standard error of log(value) = relative standard error
    correlation: list[list[float]]
    correlation_factor: float  # `residual_correlation_factor` of the residuals (nan where the solve failed)
    warnings: list[str]
    success: bool  # the solve succeeded and the estimate is at the minimum (Gauss–Newton step)
    gauss_newton_step_in_se: float
    message: str

    @classmethod
    def at_estimate(
        cls,
        best,
        free,
        names,
        sigma_edge_um,
        scale_by_residuals,
        correlated_noise,
        restarts,
        what="steady state",
    ) -> "Uncertainty":
        """Covariance, standard errors, correlation, convergence checks and warnings at the LM
        estimate `best` (a `driver.StartOutcome`: its residuals `rho`, Jacobian `jac`, `chi2`, `ok`
        the forward solve succeeded, `result` LM's result code; `what`: the name of the forward
        solve in the warnings)."""
        chi2, rho, jac, ok, result = best.chi2, best.rho, best.jac, best.ok, best.result
        m, k = int(rho.size), len(free)
        red = chi2 / max(m - k, 1)
        jac = np.asarray(jac)
        warn = []
        cov = None
        fcorr = math.nan
        rel: dict[str, float] = {}
        corr = [[math.nan] * k for _ in range(k)]
        if bool(ok):
            jtj = jac.T @ jac
            try:
                cov = np.linalg.inv(jtj)
            except np.linalg.LinAlgError:
                cov = np.linalg.pinv(jtj)
                warn.append("J^T J is singular: the parameters are not identifiable from this data")
            if scale_by_residuals:
                cov = cov * red
            fcorr = residual_correlation_factor(np.asarray(rho))
            if correlated_noise:
                cov = cov * fcorr**2
            elif fcorr > CORRELATION_FACTOR_LIMIT:
                warn.append(
                    f"the residuals are correlated along the contour (f = {fcorr:.2f}): the standard errors "
                    "are too small by about f (image edge noise?); try correlated_noise=True"
                )
            sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
            rel = {name: float(sd[i]) for i, name in enumerate(free)}
            cm = cov / np.outer(sd, sd)
            corr = cm.tolist()
            if k == 2 and abs(cm[0, 1]) > CORRELATION_LIMIT:
                warn.append(
                    f"{free[0]} and {free[1]} are correlated (rho = {cm[0, 1]:+.3f} > {CORRELATION_LIMIT}): "
                    "the data cannot tell them apart; consider fixing one"
                )
            cname = names[1]
            if cname in rel and rel[cname] > C_REL_ERROR_LIMIT:
                warn.append(
                    f"{cname} is not identifiable from this data (relative standard error "
                    f"{100 * rel[cname]:.0f} % > {100 * C_REL_ERROR_LIMIT:.0f} %)"
                )
            if not scale_by_residuals and (red > 3.0 or red < 0.2):
                warn.append(
                    f"chi2/(M-k) = {red:.3g}: the noise model (sigma_edge = {sigma_edge_um:g} um) does not "
                    "match the residuals; standard errors are unreliable (try scale_by_residuals=True)"
                )
        else:
            warn.append(f"the forward solve failed at the final parameters (no {what}); no estimate")
        # converged = at the minimum to a fraction of the standard error (the Gauss–Newton step there),
        # whatever LM's own stopping test said (it can run out of steps on round-off-sized steps)
        gn = gauss_newton_step_in_se(jac, np.asarray(rho)) if bool(ok) else math.inf
        success = bool(ok) and gn < GN_STEP_LIMIT
        if bool(ok) and gn >= GN_STEP_LIMIT:
            warn.append(
                f"not at the minimum: the Gauss–Newton step from the estimate is {gn:.2g} standard errors "
                f"(after {restarts} restarts; Levenberg–Marquardt: {result_message(result)}); try other "
                "starts or more max_steps"
            )
        msg = result_message(result)
        if success and msg != "converged":
            msg = f"at the minimum (Gauss–Newton step {gn:.1e} se; LM stopped on: {msg})"
        return cls(
            free=tuple(free),
            reduced_chi2=red,
            covariance=cov,
            rel_stderr=rel,
            correlation=corr,
            correlation_factor=fcorr,
            warnings=warn,
            success=success,
            gauss_newton_step_in_se=gn,
            message=msg,
        )

    def physical(self, values, names, radius_um, viscosity, strain_rate) -> dict:
        r"""$E_s=\mu s a/Ca$ and $G$ with standard errors; $s$ is the strain rate $e$ (flow) or, for a
        field scene, $\varepsilon_e\varepsilon_0E_0^2/\mu$ (then $\mu s=\varepsilon_e\varepsilon_0E_0^2$)."""
        out = {}
        if viscosity is None or strain_rate is None:
            return out
        a = radius_um * 1e-6
        ca, c = values[names[0]], values["C"]
        es = viscosity * strain_rate * a / ca  # N/m
        se_ca = self.rel_stderr.get(names[0], 0.0) or 0.0
        out["E_s"] = {"value": es * 1e6, "units": "uN/m", "rel_stderr": se_ca}
        g = es * (1.0 + c) / (2.0 * (1.0 + 2.0 * c))
        # log G = log E_s + log(1+C) - log(1+2C): gradient in (log Ca, log C)
        dlc = c / (1.0 + c) - 2.0 * c / (1.0 + 2.0 * c)
        grad = {names[0]: -1.0, "C": dlc}
        gv = np.array([grad[k] for k in self.free])
        cov = self.covariance
        var = float(gv @ cov @ gv) if cov is not None and cov.size else 0.0
        out["G"] = {"value": g * 1e6, "units": "uN/m", "rel_stderr": math.sqrt(max(var, 0.0))}
        out["a"] = {"value": radius_um, "units": "um", "rel_stderr": 0.0}
        return out

    def result_fields(self) -> dict:
        """The fields of a `FitResult` that this uncertainty fills."""
        return {
            "rel_stderr": self.rel_stderr,
            "correlation": self.correlation,
            "reduced_chi2": self.reduced_chi2,
            "success": self.success,
            "message": self.message,
            "warnings": self.warnings,
            "residual_correlation_factor": self.correlation_factor,
            "gauss_newton_step_in_se": self.gauss_newton_step_in_se,
        }


__all__ = ["CORRELATION_LIMIT", "C_REL_ERROR_LIMIT", "Uncertainty"]
