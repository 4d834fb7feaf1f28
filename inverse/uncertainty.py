r"""The uncertainty of a Levenberg–Marquardt estimate: covariance, standard errors, correlation,
the convergence test, the edge noise, the identifiability, a score test of the parameters held
fixed, and the warnings (shared by the steady and the time-series fit).

The residuals are already divided by the edge noise $\sigma$, so the covariance of the fitted
log-parameters is $(J^TJ)^{-1}$ at the estimate, scaled by $\chi^2/(M-k)$ (`scale_by_residuals`:
estimate $\sigma$ from the residuals; by default exactly when no sigma_edge was given) and by
$f^2$, the residual correlation factor (`correlated_noise`; by default where
$f>$ `CORRELATION_FACTOR_LIMIT`): `inverse.noise.NoiseModel`. A fit counts as converged when the
Gauss–Newton step from the estimate is below `GN_STEP_LIMIT` standard errors, whatever LM's own
stopping test said. What the data determine comes from the eigen-directions of $J^TJ$
(`inverse.noise.Identifiability`); a parameter they do not determine is kept with its reason and
not reported. Parameters held fixed are tested by a score test (`inverse.noise.ScoreTest`): a
fixed value the data contradict is named, instead of blaming the edge noise for the misfit.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .noise import (
    CORRELATION_FACTOR_LIMIT,
    GN_STEP_LIMIT,
    LOG_STDERR_LIMIT,
    SIGMA_MISMATCH_FACTOR,
    Identifiability,
    NoiseModel,
    ScoreTest,
    edge_noise_from_residuals,
    gauss_newton_step_in_se,
    halves_covariance,
    residual_correlation_factor,
)
from .result import result_message

CORRELATION_LIMIT = 0.95
C_REL_ERROR_LIMIT = LOG_STDERR_LIMIT  # (its former name) a larger standard error of log C: C not determined
# the convergence test with sigma estimated from the residuals uses standard errors at most this
# many times finer than those of the nominal sigma (a noise-free contour would otherwise ask for a
# minimum to round-off)
_GN_SCALE_FLOOR = 0.01


def _free_hint(free, extra) -> str:
    both = tuple(free) + tuple(k for k in extra if k not in free)
    return f"--free {','.join(both)}; free={both!r}"


def _score_warning(st: ScoreTest, free) -> str:
    fixed = ", ".join(f"{k} = {v:.4g}" for k, v in st.fixed.items())
    moved = ", ".join(f"{k} ~ {v:.3g}" for k, v in st.one_step.items())
    names = " and ".join(st.fixed)
    setters = "; ".join(f"--{k}, starts=[{{'{k}': ...}}]" for k in st.fixed)
    return (
        f"the data contradict the fixed {fixed} (score test p = {st.p_value:.2g} < {st.level:g}: freeing {names} "
        f"would lower chi2 by {st.chi2_drop:.3g} and the residual correlation factor from "
        f"{st.correlation_factor_fixed:.2f} to {st.correlation_factor_free:.2f}; one Gauss-Newton step moves it "
        f"to {moved}); fit {names} ({_free_hint(free, st.fixed)}) or give the right {names} ({setters})"
    )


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
    noise: dict = dataclasses.field(default_factory=dict)  # the edge noise used, estimated, and how the errors treat it
    identifiability: dict = dataclasses.field(default_factory=dict)  # `Identifiability.to_dict()`
    not_determined: dict = dataclasses.field(default_factory=dict)  # free parameter -> why the data do not determine it
    score_test: dict = dataclasses.field(default_factory=dict)  # `ScoreTest.to_dict()` of the fixed parameters
    notes: list = dataclasses.field(default_factory=list)  # what the fit did about the noise (not warnings)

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
        *,
        sigma_given: bool = True,
        fixed=None,
        normalisation=None,
        halves=None,
        radius_map=None,
    ) -> "Uncertainty":
        r"""Covariance, standard errors, correlation, convergence checks and warnings at the LM
        estimate `best` (a `driver.StartOutcome`: its residuals `rho`, Jacobian `jac`, `chi2`, `ok`
        the forward solve succeeded, `result` LM's result code; `what`: the name of the forward
        solve in the warnings).

        - `sigma_edge_um`: the edge noise the residuals are in units of (given, or the nominal one
          where `sigma_given` is False; then sigma is estimated from the residuals).
        - `scale_by_residuals`, `correlated_noise`: True, False or None (the defaults of
          `NoiseModel`: where needed).
        - `fixed`: `(values, jac)` of the parameters held fixed, `values` a dict name -> value
          and `jac` (M x q) the residuals' derivative in their logs at the estimate: they are
          score-tested (`ScoreTest`). None: no test.
        - `normalisation`: `(U, V)` of `noise.normalisation_map` (the observation's scaling and
          centring, taken from its own noisy points): the covariance is $GG^T$,
          $G=(J^TJ)^{-1}J^T(I-UV^T)$. None: $(J^TJ)^{-1}$.
        - `radius_map`: (M,) the change of the log of the observation's equivalent radius per unit of
          each residual's independent noise ($\sigma V_{:,0}$ of `noise.normalisation_map`): the radius
          that turns a capillary number into a modulus comes from the same noisy outline, so its variance
          and its covariance with the fitted parameters (`noise["log_radius"]`) enter the physical
          standard errors (`physical`). None: the radius counts as exact.
        - `halves`: (M,) the halves' noise sample in residual units (`Observation.halves`): the
          standard errors it implies are reported beside (`noise["rel_stderr_halves"]`)."""
        noise = NoiseModel(scale_by_residuals, correlated_noise)
        chi2, rho, jac, ok, result = best.chi2, best.rho, best.jac, best.ok, best.result
        m, k = int(rho.size), len(free)
        red = chi2 / max(m - k, 1)
        jac = np.asarray(jac)
        warn, notes = [], []
        cov = None
        fcorr = math.nan
        rel: dict[str, float] = {}
        corr = [[math.nan] * k for _ in range(k)]
        scale = noise.scales(sigma_given)
        sigma_hat = edge_noise_from_residuals(chi2, m, k, sigma_edge_um) if bool(ok) else math.nan
        info = {
            "sigma_edge_um": sigma_edge_um,
            "sigma_given": bool(sigma_given),
            "sigma_edge_from_residuals_um": sigma_hat,
            "scaled_by_residuals": bool(scale),
            "correlated_noise_applied": False,
        }
        ident, st, bad = None, None, {}
        # converged = at the minimum to a fraction of the standard error (the Gauss–Newton step there),
        # whatever LM's own stopping test said (it can run out of steps on round-off-sized steps); in
        # the standard errors of the sigma the errors are reported with
        gn = gauss_newton_step_in_se(jac, np.asarray(rho)) if bool(ok) else math.inf
        if bool(ok) and scale:
            gn = gn / math.sqrt(max(red, _GN_SCALE_FLOOR))
        if bool(ok):
            jtj = jac.T @ jac
            try:
                cov = np.linalg.inv(jtj)
            except np.linalg.LinAlgError:
                cov = np.linalg.pinv(jtj)
                warn.append("J^T J is singular: the parameters are not identifiable from this data")
            g = cov @ jac.T
            if normalisation is not None:
                u, v = normalisation
                g = g - (g @ u) @ v.T
                inflation = math.sqrt(float(np.max(np.diag(g @ g.T) / np.maximum(np.diag(cov), 1e-300))))
                cov = g @ g.T
                info.update(normalisation_factor=inflation)
                notes.append(
                    f"the observation's scaling and centring come from its own noisy outline: the standard errors "
                    f"include them (x {inflation:.4f} at most; `noise.normalisation_map`)"
                )
            if halves is not None:
                sd_h = np.sqrt(np.maximum(np.diag(halves_covariance(g, halves)), 0.0))
                info.update(rel_stderr_halves={name: float(sd_h[i]) for i, name in enumerate(free)})
            fcorr = residual_correlation_factor(np.asarray(rho))
            inflate = noise.inflates(fcorr)
            var_scale = (red if scale else 1.0) * (fcorr**2 if inflate else 1.0)
            cov = cov * var_scale
            if radius_map is not None:
                # noise e (independent, residual units) moves the residuals by (I - U V^T) e, so the
                # estimate by -G e, and log a by q.e
                q = np.asarray(radius_map, float)
                info.update(
                    log_radius={
                        "variance": float(q @ q) * var_scale,
                        "covariance": {name: -float(g[i] @ q) * var_scale for i, name in enumerate(free)},
                    }
                )
            info.update(correlated_noise_applied=inflate, covariance_scale=var_scale)
            if fixed is not None:
                values, jac_fixed = fixed
                st = ScoreTest.of(rho, jac, jac_fixed, values, noise)
            # only at the minimum: elsewhere the linearised test compares the wrong models
            misfit = st is not None and st.contradicted and gn < GN_STEP_LIMIT
            if inflate and noise.correlated_noise is None:
                notes.append(
                    f"the residuals are correlated along the contour (f = {fcorr:.2f} > {CORRELATION_FACTOR_LIMIT}): "
                    "the standard errors are multiplied by f (--no-correlated-noise, correlated_noise=False: not)"
                )
            elif not inflate and fcorr > CORRELATION_FACTOR_LIMIT:
                why = "a fixed parameter: see the score test" if misfit else "edge noise correlated over a few pixels?"
                warn.append(
                    f"the residuals are correlated along the contour (f = {fcorr:.2f}): the standard errors "
                    f"are too small by about f ({why}); try --correlated-noise (correlated_noise=True)"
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
            ident = Identifiability.of(jac, free, var_scale)
            bad = dict(ident.not_determined)
            for name, why in bad.items():
                warn.append(f"{name} is not determined by this data ({why}): not reported (kept as not determined)")
            ratio = math.sqrt(red)
            at_min = gn < GN_STEP_LIMIT  # short of the minimum the residuals say little about the noise
            if not sigma_given:
                notes.append(
                    f"edge noise estimated from the residuals: {sigma_hat:.3g} um (the fit started from "
                    f"{sigma_edge_um:.3g} um, from the asymmetry of the two halves)"
                )
                if at_min and ratio > SIGMA_MISMATCH_FACTOR:  # the nominal is model-free (rather too large: see noise)
                    warn.append(
                        f"the residuals ({sigma_hat:.3g} um) exceed the noise of the contour's two halves "
                        f"({sigma_edge_um:.3g} um) by a factor {ratio:.3g} > {SIGMA_MISMATCH_FACTOR:g}: the model "
                        "does not fit the shape within its noise"
                        + (" (see the score test below)" if misfit else " (a parameter held fixed, or the model)")
                    )
            elif at_min and not 1.0 / SIGMA_MISMATCH_FACTOR <= ratio <= SIGMA_MISMATCH_FACTOR:
                also = "; part of the misfit is a fixed parameter the data contradict (see below)" if misfit else ""
                done = "; the standard errors are scaled by the residuals" if scale else ""
                warn.append(
                    f"the given sigma_edge = {sigma_edge_um:.3g} um disagrees with the residuals' estimate "
                    f"{sigma_hat:.3g} um (factor {max(ratio, 1 / ratio):.3g} > {SIGMA_MISMATCH_FACTOR:g}{also}){done}: "
                    f"give --sigma-edge {sigma_hat:.2g} (sigma_edge={sigma_hat:.2g}), leave it out to estimate it "
                    "from the residuals, or scale the errors by them (--scale-by-residuals, scale_by_residuals=True)"
                )
            elif at_min and not scale and (red > 3.0 or red < 0.2):
                warn.append(
                    f"chi2/(M-k) = {red:.3g}: the noise model (sigma_edge = {sigma_edge_um:g} um) does not "
                    "match the residuals; standard errors are unreliable (try --scale-by-residuals, "
                    "scale_by_residuals=True, or leave sigma_edge out)"
                )
            if misfit and st is not None:
                warn.append(_score_warning(st, free))
        else:
            warn.append(f"the forward solve failed at the final parameters (no {what}); no estimate")
        success = bool(ok) and gn < GN_STEP_LIMIT
        if bool(ok) and gn >= GN_STEP_LIMIT:
            warn.append(
                f"not at the minimum: the Gauss–Newton step from the estimate is {gn:.2g} standard errors "
                f"(after {restarts} restarts; Levenberg–Marquardt: {result_message(result)}); try other "
                "starts (--start) or more steps (--max-steps, max_steps=)"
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
            noise=info,
            identifiability={} if ident is None else ident.to_dict(),
            not_determined=bad,
            # (its verdict is warned about at the minimum only: `at_minimum`)
            score_test={} if st is None else {**st.to_dict(), "at_minimum": bool(gn < GN_STEP_LIMIT)},
            notes=notes + ([] if ident is None else ident.lines()),
        )

    def physical(self, values, names, radius_um, viscosity, strain_rate) -> dict:
        r"""$E_s=\mu s a/Ca$ and $G$ with standard errors; $s$ is the strain rate $e$ (flow) or, for a
        field scene, $\varepsilon_e\varepsilon_0E_0^2/\mu$ (then $\mu s=\varepsilon_e\varepsilon_0E_0^2$).
        The radius $a$ is measured from the same outline: its variance and its covariance with the
        fitted parameters (`noise["log_radius"]`, where `at_estimate` had a radius_map) enter
        $\mathrm{Var}\ln E_s=\mathrm{Var}\ln Ca+\mathrm{Var}\ln a-2\,\mathrm{Cov}(\ln Ca,\ln a)$.
        (The view's radius ratio, which moves with the fitted shape, is taken as exact.)"""
        out = {}
        if viscosity is None or strain_rate is None:
            return out
        a = radius_um * 1e-6
        ca, c = values[names[0]], values["C"]
        es = viscosity * strain_rate * a / ca  # N/m
        # the joint covariance of the free log-parameters and log a (`at_estimate`'s radius_map)
        k = len(self.free)
        cov = np.zeros((k + 1, k + 1))
        if self.covariance is not None and self.covariance.size:
            cov[:k, :k] = self.covariance
        elif names[0] in self.free:
            cov[self.free.index(names[0]), self.free.index(names[0])] = self.rel_stderr.get(names[0], 0.0) ** 2
        log_a = self.noise.get("log_radius") or {}
        cov[k, k] = log_a.get("variance", 0.0)
        for i, name in enumerate(self.free):
            cov[i, k] = cov[k, i] = (log_a.get("covariance") or {}).get(name, 0.0)

        def rel_se(grad: dict) -> float:
            gv = np.array([grad.get(n, 0.0) for n in self.free] + [grad.get("a", 0.0)])
            return math.sqrt(max(float(gv @ cov @ gv), 0.0))

        out["E_s"] = {"value": es * 1e6, "units": "uN/m", "rel_stderr": rel_se({names[0]: -1.0, "a": 1.0})}
        g = es * (1.0 + c) / (2.0 * (1.0 + 2.0 * c))
        # log G = log E_s + log(1+C) - log(1+2C): gradient in (log Ca, log C, log a)
        dlc = c / (1.0 + c) - 2.0 * c / (1.0 + 2.0 * c)
        out["G"] = {"value": g * 1e6, "units": "uN/m", "rel_stderr": rel_se({names[0]: -1.0, "C": dlc, "a": 1.0})}
        out["a"] = {"value": radius_um, "units": "um", "rel_stderr": rel_se({"a": 1.0})}
        for key, deps in (("E_s", (names[0],)), ("G", (names[0], "C"))):
            nd = [d for d in deps if d in self.not_determined]
            if nd:  # kept, marked: the value rests on a parameter the data do not determine
                out[key]["not_determined"] = f"depends on {' and '.join(nd)}, which the data do not determine"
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
            "noise": self.noise,
            "identifiability": self.identifiability,
            "not_determined": self.not_determined,
            "score_test": self.score_test,
            "notes": self.notes,
        }


__all__ = ["CORRELATION_LIMIT", "C_REL_ERROR_LIMIT", "Uncertainty"]
