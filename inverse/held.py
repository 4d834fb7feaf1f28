r"""Fits that hold a physical constant fixed while the modulus is fitted: the bending modulus.

A red cell's bending modulus is known physically ($\kappa_b\approx2\times10^{-19}$ J, e.g. Evans &
Skalak 1980); holding $\hat\kappa_b=\kappa_b/(a^2E_s)$ fixed instead would change $\kappa_b$ with every
trial $E_s$, and the estimate would depend on the $E_s$ the user assumed to convert it. Here
$\hat\kappa_b=\beta\,Ca$ with $\beta=\kappa_b/(\tau a^3)$ (`AbstractFitProblem.with_physical_bending`),
$\tau$ the forcing's stress scale ($\mu e$; in a field, $\varepsilon_e\varepsilon_0E_0^2=\mu\times$ the
fit's `strain_rate`) and $a$ the cell's equivalent radius. For a silhouette $a$ is the observed
radius times the view's ratio at the *fitted* shape (`inverse.views`), which the fit does not know
beforehand: it starts from the ratio of the rest shape and refits, from the estimate, until the
ratio changes by less than `RADIUS_TOL` (each round starts from the last estimate, and a steady fit
from its steady state). A transient
(`inverse.series.fit_series`) is held the same way (`fit_series_holding_bending`: $a$ the frames' mean
observed radius times the ratio at the last frame's fitted shape).

**Fitted instead of held** (`with_free_bending`, `capjax fit --free ...,bending_modulus`): the same
parametrisation with $\beta$ a third fitted parameter, named `bending_modulus` in units of $\tau a^3$,
$\theta=(Ca, C, \beta)$ and $\hat\kappa_b=\beta\,Ca$. Its logarithm is that of $\kappa_b$ up to the
constant $\log(\tau a^3)$, so its relative standard error is that of $\kappa_b$, the identifiability
report (`inverse.noise.Identifiability`) names it as it names C, and a $\kappa_b$ the data do not
determine is marked so and not reported; `physical_bending` gives $\kappa_b=\beta\tau a^3$ in J.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import equinox as eqx
import numpy as np

from .problems import AbstractFitProblem
from .uncertainty import Uncertainty

# the fields of an `Uncertainty` that its `physical` reads (`free_bending_physical` replaces them)
_UNCERTAINTY_PROXY = Uncertainty(
    free=(),
    reduced_chi2=math.nan,
    covariance=None,
    rel_stderr={},
    correlation=[],
    correlation_factor=math.nan,
    warnings=[],
    success=False,
    gauss_newton_step_in_se=math.nan,
    message="",
)

BENDING_NAME = "bending_modulus"  # the fitted beta = kappa_b / (tau a^3)
RADIUS_TOL = 1e-4  # relative change of the cell's radius between rounds (kappa-hat moves 3x that)
MAX_ROUNDS = 4
# a round whose radius moved less than this since a round that checked the fit's resolution is not
# checked again: its kappa-hat differs by a few per cent, which does not change the mesh a shape needs
# (the AC example: 3 rounds, each check at N = 64 a steady state and a Jacobian there)
RECHECK_RADIUS = 0.05


def fit_holding_bending(fit, obs, scene, bending_modulus_J: float, viscosity, strain_rate, **fit_kw):
    """`fit(obs, scene_held, ...)` with the bending modulus (J) held physically (see the module doc);
    the result's `notes` say what was held and how many rounds the radius took."""
    if viscosity is None or strain_rate is None:
        raise ValueError(
            "bending_modulus: a physical bending modulus needs the viscosity and the strain rate "
            "(or, in a field, strain_rate = eps_e eps0 E0^2 / viscosity) to set its stress scale"
        )
    stress = float(viscosity) * float(strain_rate)
    ratio = obs.view.radius_ratio(scene.rest_r, scene.rest_y)
    return _rounds(
        lambda held, kw: fit(obs, held, viscosity=viscosity, strain_rate=strain_rate, **kw),
        scene,
        bending_modulus_J,
        stress,
        obs.radius_um,
        ratio,
        fit_kw,
    )


def fit_series_holding_bending(
    fit_series, observations, scene, bending_modulus_J: float, forcing_rate, viscosity, **fit_kw
):
    """`fit_series(observations, scene_held, forcing_rate, ...)` with the bending modulus (J) held
    physically: as `fit_holding_bending`, $a$ the frames' mean observed radius times the view's ratio
    (of the rest shape first, then of the last frame's fitted shape)."""
    if viscosity is None:
        raise ValueError(
            "bending_modulus: a physical bending modulus needs the viscosity (with the forcing rate, the "
            "stress scale tau = viscosity x forcing_rate)"
        )
    obs = list(observations)
    a_obs = float(np.mean([o.radius_um for o in obs]))
    ratio = obs[-1].view.radius_ratio(scene.rest_r, scene.rest_y)
    return _rounds(
        lambda held, kw: fit_series(obs, held, forcing_rate, viscosity=viscosity, **kw),
        scene,
        bending_modulus_J,
        float(viscosity) * float(forcing_rate),
        a_obs,
        ratio,
        fit_kw,
    )


def _rounds(run, scene, bending_modulus_J, stress, a_obs, ratio, fit_kw):
    """Fit with kappa_b held at the radius a_obs x ratio, refitting from the estimate until the fitted
    radius (`result.radius_um`) moves the ratio by less than `RADIUS_TOL` (at most `MAX_ROUNDS`)."""
    res, rounds, refined, checked = None, 0, [], None
    while rounds < MAX_ROUNDS:
        rounds += 1
        held = scene.with_physical_bending(bending_modulus_J, stress, a_obs * ratio)
        res = run(held, fit_kw)
        if not res.success:
            break
        note = next((n for n in res.notes if n.startswith("resolution checked at N")), None)
        if note is not None:  # this round's model was checked (the ratio it was built with)
            checked = (note, ratio)
        new = res.radius_um / a_obs
        if abs(new / ratio - 1.0) < RADIUS_TOL:
            break
        ratio = new
        fit_kw = {**fit_kw, "starts": [dict(res.values)]}
        if getattr(res, "n_nodes", scene.n) != scene.n:  # the fit refined N (`inverse.resolution`): stay there
            refined += [n for n in res.notes if n.startswith("refined from N")]
            scene = scene.at_resolution(res.n_nodes)
        fit_kw.pop("check_resolution", None)
        if checked is not None and abs(ratio / checked[1] - 1.0) < RECHECK_RADIUS:
            fit_kw["check_resolution"] = False
        if getattr(res, "steady", None) is not None:
            # Newton from the last estimate's steady state: no trajectory from rest (which can fail on a
            # refined mesh where the coarse one reached the state: the AC example at N = 48)
            fit_kw["warm"] = res.steady
    assert res is not None
    if checked is not None and checked[0] not in res.notes:
        refined.append(f"{checked[0]} (in an earlier round: this one's radius differs by < {RECHECK_RADIUS:.0%})")
    res.notes[:0] = [n for n in refined if n not in res.notes]
    ca = res.values[scene.names[0]]
    kappa_hat = float(held.bending_per_capillary) * ca
    res.notes.append(
        f"bending modulus held at {bending_modulus_J:.3g} J: kappa_b / (a^2 E_s) = {kappa_hat:.3g} at the "
        f"estimate (a = {a_obs * ratio:.4g} um, {rounds} round(s) for the radius)"
    )
    return res


class AbstractFreeBending(AbstractFitProblem):
    r"""A fit problem with the bending modulus fitted: $\theta=(Ca, C, \beta)$, $\beta=\kappa_b/(\tau a^3)$,
    the model that of `inner` at $(Ca, C)$ with $\hat\kappa_b=\beta\,Ca$ (module doc). Build it with
    `with_free_bending`."""

    inner: AbstractFitProblem = eqx.field(kw_only=True)

    def model(self, theta):
        ca = theta[0]
        m = self.inner.model(theta[:2])
        return eqx.tree_at(lambda m: m.bending.rigidity, m, theta[2] * ca)


class FlowFreeBending(AbstractFreeBending):
    r"""`ExtensionalFlowScene` with $\kappa_b$ fitted: $\theta=(Ca_f, C, \kappa_b/(\mu e a^3))$."""

    names: ClassVar[tuple[str, ...]] = ("Ca_f", "C", BENDING_NAME)
    units: ClassVar[tuple[str, ...]] = ("mu e a / E_s", "1", "mu e a^3")


class FieldFreeBending(AbstractFreeBending):
    r"""`FieldScene` with $\kappa_b$ fitted: $\theta=(Ca_e, C, \kappa_b/(\varepsilon_e\varepsilon_0E_0^2a^3))$."""

    names: ClassVar[tuple[str, ...]] = ("Ca_e", "C", BENDING_NAME)
    units: ClassVar[tuple[str, ...]] = ("eps_e eps0 a E0^2 / E_s", "1", "eps_e eps0 E0^2 a^3")


def with_free_bending(problem: AbstractFitProblem) -> AbstractFreeBending:
    """`problem` (an `ExtensionalFlowScene` or `FieldScene` created with bending, not held) with the
    bending modulus a third fitted parameter, `BENDING_NAME` (module doc); a ValueError naming what is
    missing otherwise."""
    if isinstance(problem, AbstractFreeBending):
        return problem
    if problem.base_model.bending is None:
        raise ValueError(
            f"{BENDING_NAME}: the scene has no bending to fit; give it one (membrane.kappa_b or "
            "physical.bending_modulus; Python: bending=capjax.Bending(...))"
        )
    if problem.bending_per_capillary is not None:
        raise ValueError(f"{BENDING_NAME}: the scene holds the bending modulus; fit it or hold it, not both")
    cls = {"Ca_f": FlowFreeBending, "Ca_e": FieldFreeBending}.get(problem.names[0])
    if cls is None or len(problem.names) != 2:
        raise ValueError(f"problem: an ExtensionalFlowScene or FieldScene, got {type(problem).__name__}")
    shared = {f.name: getattr(problem, f.name) for f in dataclasses.fields(problem)}
    return cls(inner=problem, **shared)


def physical_bending(result, stress_Pa: float | None) -> dict | None:
    r"""The fitted bending modulus in J of a fit of a `with_free_bending` problem, as an entry of
    `FitResult.physical`: $\kappa_b=\beta\,\tau a^3$ ($a$ the result's radius), its relative standard
    error that of $\ln\beta+3\ln a$ (`noise["log_radius"]`: $a$ is measured from the same outline,
    `Uncertainty.physical`), marked where the data do not determine it; None when $\beta$ was not
    fitted, without a stress scale or where the fit failed."""
    if BENDING_NAME not in result.free or stress_Pa is None or not math.isfinite(result.values[BENDING_NAME]):
        return None
    beta = result.values[BENDING_NAME]
    log_a = result.noise.get("log_radius") or {}
    var = result.rel_stderr.get(BENDING_NAME, math.nan) ** 2 + 9.0 * log_a.get("variance", 0.0)
    var += 6.0 * (log_a.get("covariance") or {}).get(BENDING_NAME, 0.0)
    out = {
        "value": float(beta * stress_Pa * (result.radius_um * 1e-6) ** 3),
        "units": "J",
        "rel_stderr": float(math.sqrt(max(var, 0.0))) if math.isfinite(var) else math.nan,
        "kappa_b_hat": float(beta * result.values[result.names[0]]),  # kappa_b / (a^2 E_s) at the estimate
    }
    if BENDING_NAME in result.not_determined:
        out["not_determined"] = f"the data do not determine it ({result.not_determined[BENDING_NAME]})"
    return out


def free_bending_physical(result, viscosity: float | None, strain_rate: float | None) -> dict:
    r"""`FitResult.physical` of a fit with the bending modulus free: $E_s$, $G$ and $a$ as
    `Uncertainty.physical` gives them (from the covariance of the other free log-parameters, its
    sub-block: $E_s$ and $G$ do not depend on $\beta$), and `physical_bending`. Empty without the
    viscosity and rate, or where the fit failed. (`inverse.fit.fit` cannot give them itself while
    `Uncertainty.physical` takes no parameter besides the capillary number and C.)"""
    if viscosity is None or strain_rate is None or not result.rel_stderr:
        return {}
    free = [k for k in result.free if k != BENDING_NAME]
    keep = [result.free.index(k) for k in free]
    se = np.array([result.rel_stderr[k] for k in result.free])
    cov = np.asarray(result.correlation, float) * np.outer(se, se)
    proxy = dataclasses.replace(
        _UNCERTAINTY_PROXY,
        free=tuple(free),
        covariance=cov[np.ix_(keep, keep)],
        rel_stderr={k: result.rel_stderr[k] for k in free},
        not_determined=dict(result.not_determined),
        noise=dict(result.noise),
    )
    out = Uncertainty.physical(proxy, result.values, result.names, result.radius_um, viscosity, strain_rate)
    q = physical_bending(result, float(viscosity) * float(strain_rate))
    if q is not None:
        out[BENDING_NAME] = q
    return out


def add_physical_bending(result, viscosity: float | None, strain_rate: float | None):
    """`result` with its `physical` entries (`free_bending_physical`) where its bending modulus was fitted."""
    if BENDING_NAME in result.free:
        result.physical.update(free_bending_physical(result, viscosity, strain_rate))
    return result


__all__ = [
    "AbstractFreeBending",
    "BENDING_NAME",
    "MAX_ROUNDS",
    "RADIUS_TOL",
    "FieldFreeBending",
    "FlowFreeBending",
    "add_physical_bending",
    "free_bending_physical",
    "fit_holding_bending",
    "fit_series_holding_bending",
    "physical_bending",
    "with_free_bending",
]
