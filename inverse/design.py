r"""Gradient-based stiffness design: choose $E_s$ (and $C$) for a target steady deformation
or a membrane-tension limit.

A fit problem of `inverse.problems` (`ExtensionalFlowScene`, parameters $\theta=(Ca_f, C)$, or
`FieldScene`, $\theta=(Ca_e, C)$) maps the capillary number and the Skalak dilatation
modulus to a steady shape. The capillary number *is* the stiffness in a given forcing:

$$Ca_f=\frac{\mu e a}{E_s}\quad(\text{flow}),\qquad
Ca_e=\frac{\varepsilon_e\varepsilon_0 a E_0^2}{E_s}\quad(\text{field}),
\qquad\text{so}\quad E_s=\frac{S}{Ca},\quad S=\mu e a\ \text{or}\ \varepsilon_e\varepsilon_0 a E_0^2,$$

$S$ being the tension scale of the forcing (`inverse.conditions`: `FlowConditions`, `FieldConditions`). Tensions
of capjax are in units of $E_s$, so a physical tension is $E_s\,\hat T=S\,\hat T/Ca$.

**Target deformation** (`design_for_deformation`). Solve
$$\rho(p)=\frac{D(\theta)-D^*}{|D^*-D_0|}=0,\qquad p=\log\theta_{free},$$
with $D=(L-B)/(L+B)$ of the steady shape (Newton-polished, `inverse.steady_state`
with `ImplicitSteady()`: $dD/dp$ exact by the implicit function theorem) and $D_0$ the
rest deformation, by `optimistix.LevenbergMarquardt` on the log parameters. With one free
parameter ($Ca$) this is a root find (LM converges quadratically at a zero residual). With
two ($Ca$, $C$) and one target the designs form a curve; LM returns the point on it reached
from the start (Levenberg steps tend to the minimum-norm Gauss–Newton step, so to first
order the design closest to the start in $\log\theta$), and `sensitivity` gives the local
trade-off $\partial D/\partial\log\theta_i$.

**Tension limit** (`design_for_max_tension`). The largest membrane tension of the steady
shape, $\hat T_{max}=\max_j\max(\hat T_s,\hat T_\phi)$ over the nodes (an even $N$ has nodes
at both poles and at the equator, where the extrema of a symmetric steady shape sit), in
units of the forcing scale is $g(\theta)=\hat T_{max}/Ca$, so the physical maximum is
$S\,g$. A softer membrane deforms more and carries more tension at the same forcing
($g$ increases with $Ca$, from the rigid-sphere value $g\to5$ of a spherical capsule in
extensional flow, `capjax.theory.capsule_tensions_extensional`: $T_{\theta\theta}=5\mu e a$).
The smallest stiffness whose maximum tension stays below the limit $T_{lim}$ is therefore
the root of
$$\rho(p)=\log g(\theta)-\log\frac{T_{lim}}{S}=0 ,$$
i.e. the $E_s$ at which the maximum tension equals the limit; any stiffer membrane is
below it. `sensitivity` reports $d\log g/d\log\theta$ (positive where this holds).

**Forward check.** Every design is checked by an independent plain forward simulation at
the optimum (`capjax.integrate.solve.simulate` to its steady-state event, tighter
tolerances, no Newton polish): its $D$ and $\hat T_{max}$ against the target. Stopping at
$\max|\dot{\mathbf x}|<$ `steady_tol`, its state is within about `steady_tol` $\times\,\tau$
of the steady state, $\tau$ the slowest relaxation time (~85 $t_H$ at $Ca_f=0.02$,
docs/method/inverse.md), which bounds its own accuracy.

Bad input (unknown parameter names, a target outside the reachable range, a
non-positive limit, conditions that do not match the scene) raises `ValueError` naming
the field and the valid range before anything is compiled.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import time
import typing
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from capjax import theory
from capjax.integrate import Status

from .conditions import FieldConditions, FlowConditions, check_positive
from .derivative import FAILED_RESIDUAL, ImplicitSteady, steady_state
from .design_check import ForwardCheck, design_metrics, forward_check
from .driver import lm_runner
from .problems import AbstractFitProblem
from .result import clean_json, result_message

MAX_DEFORMATION = 0.4  # |D| beyond which steady solves at N ~ 12-16 are not trusted (target range)
MIN_DEFORMATION_CHANGE = 1e-4  # |D* - D_rest| below which the design is the rest shape (nothing to design)
RIGID_SPHERE_TENSION = 5.0  # max tension of a rigid sphere in uniaxial extension, units of mu e a
OBJECTIVES = ("deformation", "max_tension")


# --------------------------------------------------------------------------------------------
# results


@dataclasses.dataclass
class DesignResult:
    """A stiffness design: parameters (nondimensional and physical), what they achieve, the
    optimiser's record and the forward check."""

    objective: str  # "deformation" | "max_tension"
    target: float  # D*, or the tension limit in units of the forcing's tension scale S
    names: tuple[str, ...]
    values: dict[str, float]
    free: tuple[str, ...]
    achieved: dict[str, float]  # deformation, max_tension (E_s), max_tension_scaled (S), at the Newton root
    sensitivity: dict[str, float]  # d(objective metric)/d log(theta_i) for the free parameters
    success: bool
    message: str
    n_steps: int
    wall_s: float  # the optimisation (includes compilation on a first call)
    n_nodes: int
    start: dict[str, float]
    physical: dict = dataclasses.field(default_factory=dict)
    forward_check: ForwardCheck | None = None
    warnings: list[str] = dataclasses.field(default_factory=list)

    def to_dict(self) -> dict:
        units = {"Ca_f": "1 (mu e a / E_s)", "Ca_e": "1 (eps_e eps0 a E0^2 / E_s)", "C": "1"}
        d = dataclasses.asdict(self)
        d["parameters"] = {
            k: {"value": v, "units": units.get(k, "1"), "designed": k in self.free} for k, v in self.values.items()
        }
        d.pop("values")
        d["forward_check"] = None if self.forward_check is None else self.forward_check.to_dict()
        d["units"] = {
            "target": "1 (D)" if self.objective == "deformation" else "S (tension scale of the forcing)",
            "achieved": {"deformation": "1", "max_tension": "E_s", "max_tension_scaled": "S"},
            "sensitivity": "d metric / d log(parameter); metric D, or log(max_tension_scaled)",
            "wall_s": "s",
            "physical": "see each entry",
        }
        return d

    def to_json(self, **kw) -> str:
        return json.dumps(clean_json(self.to_dict()), indent=kw.pop("indent", 2), **kw)

    def summary(self) -> str:
        what = (
            f"target D = {self.target:.4g}"
            if self.objective == "deformation"
            else f"max tension <= {self.target:.4g} S"
        )
        lines = [
            f"design of {', '.join(self.free)} for {what} "
            f"({'converged' if self.success else 'NOT converged'}: {self.message}); "
            f"{self.n_steps} LM steps, {self.wall_s:.1f} s"
        ]
        lines += [f"  {k} = {v:.6g}" + ("" if k in self.free else " (fixed)") for k, v in self.values.items()]
        lines.append("  achieved (Newton root): " + ", ".join(f"{k} = {v:.6g}" for k, v in self.achieved.items()))
        for k, q in self.physical.items():
            if isinstance(q, dict) and "value" in q:
                lines.append(f"  {k} = {q['value']:.5g} {q['units']}")
        fc = self.forward_check
        if fc is not None:
            lines.append(
                f"  forward check ({fc.status}, t = {fc.t_final:.4g} t_H, {fc.num_steps} steps): "
                f"D = {fc.deformation:.6g}, max tension = {fc.max_tension:.5g} E_s"
                + (f" = {fc.max_tension_mN_per_m:.4g} mN/m" if fc.max_tension_mN_per_m is not None else "")
                + (
                    f"; relative error against the target {fc.relative_error:+.2e}"
                    if fc.relative_error is not None
                    else ""
                )
            )
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)


@functools.lru_cache(maxsize=None)
def _design_runner(idx: tuple[int, ...], max_steps: int, rtol: float, atol: float):
    r"""The compiled LM design solve, one per set of free parameters (jit then caches per scene
    structure). Both objectives share it: the residual is
    $(w_D (D-D^*),\ w_T(\log g-\log g^*))$ with one weight zero, the weights and targets traced."""

    def fn(p, args):
        scene, fixed_theta, weights, targets = args
        theta = fixed_theta.at[jnp.asarray(idx)].set(jnp.exp(p))
        st = steady_state(scene, theta, ImplicitSteady())
        r = jnp.where(st.ok, st.r, scene.rest_r)
        y = jnp.where(st.ok, st.y, scene.rest_y)
        d, t, g = design_metrics(scene, theta, r, y)
        rho = weights * (jnp.stack([d, jnp.log(g)]) - targets)
        good = st.ok & jnp.all(jnp.isfinite(rho))
        rho = jnp.where(good, rho, FAILED_RESIDUAL)
        return rho, (good, jnp.stack([d, t, g]))

    return lm_runner(fn, rtol, atol, max_steps)


# --------------------------------------------------------------------------------------------
# validation (before anything compiles)


def check_free(scene: AbstractFitProblem, free) -> tuple[str, ...]:
    if isinstance(free, str):
        free = (free,)
    free = tuple(free)
    if not free:
        raise ValueError(f"free: nothing to design; choose from {scene.names}")
    for k in free:
        if k not in scene.names:
            raise ValueError(f"free: unknown parameter {k!r}; this scene has {scene.names}")
    if len(set(free)) != len(free):
        raise ValueError(f"free: repeated parameter in {free}")
    if scene.names[0] not in free:
        raise ValueError(f"free: must include the capillary number {scene.names[0]!r} (the stiffness); got {free}")
    return free


def check_start(scene: AbstractFitProblem, start: dict | None, default: dict) -> dict[str, float]:
    s = dict(default)
    for k, v in (start or {}).items():
        if k not in scene.names:
            raise ValueError(f"start: unknown parameter {k!r}; this scene has {scene.names}")
        check_positive(f"start[{k!r}]", v)
        s[k] = float(v)
    return s


def check_conditions(scene: AbstractFitProblem, conditions):
    if conditions is None:
        return
    if not isinstance(conditions, (FlowConditions, FieldConditions)):
        raise ValueError(f"conditions: a FlowConditions or FieldConditions, got {type(conditions).__name__}")
    if conditions.capillary_name != scene.names[0]:
        raise ValueError(
            f"conditions: {type(conditions).__name__} gives {conditions.capillary_name}, but this scene's "
            f"capillary number is {scene.names[0]} (use "
            f"{'FlowConditions' if scene.names[0] == 'Ca_f' else 'FieldConditions'})"
        )


def is_sphere(scene: AbstractFitProblem) -> bool:
    rad = np.hypot(np.asarray(scene.rest_r), np.asarray(scene.rest_y))
    return bool(np.max(np.abs(rad - rad.mean())) < 1e-8)


def deformation_range(scene: AbstractFitProblem) -> tuple[float, float]:
    """Targets accepted by `design_for_deformation`: in extensional flow (Ca_f > 0, fitted in
    log) the capsule elongates, so D_rest < D* <= MAX_DEFORMATION; in a field the sign depends on
    the electric parameters: |D*| <= MAX_DEFORMATION, D* != D_rest."""
    d0 = scene.rest_deformation()
    if scene.names[0] == "Ca_f":
        return d0, MAX_DEFORMATION
    return -MAX_DEFORMATION, MAX_DEFORMATION


def check_target_deformation(scene: AbstractFitProblem, target) -> float:
    try:
        target = float(target)
    except (TypeError, ValueError):
        raise ValueError(f"target_D: must be a number, got {target!r}") from None
    lo, hi = deformation_range(scene)
    d0 = scene.rest_deformation()
    if not math.isfinite(target) or not (lo < target <= hi) or abs(target - d0) < MIN_DEFORMATION_CHANGE:
        what = (
            "the capsule elongates in extensional flow (Ca_f > 0)"
            if scene.names[0] == "Ca_f"
            else "steady shapes are trusted up to this size"
        )
        raise ValueError(
            f"target_D: {target!r} is out of the reachable range {lo:.4g} < D <= {hi:.4g} "
            f"(rest deformation D_rest = {d0:.4g}; {what}; |D - D_rest| >= {MIN_DEFORMATION_CHANGE:g})"
        )
    return target


# --------------------------------------------------------------------------------------------
# the designs


def default_capillary(scene: AbstractFitProblem, target_d: float, c: float) -> float:
    r"""Small-deformation start: $D-D_0=\frac{15}{2}(2+\nu)Ca_f$ (sphere in extension, Barthès-Biesel &
    Rallison), or $\frac{9}{64}(5+\nu)Ca_e$ in a DC field; it underestimates Ca by up to 2x at D ~ 0.2."""
    nu = float(theory.skalak_poisson(c))
    slope = 7.5 * (2.0 + nu) if scene.names[0] == "Ca_f" else theory.capsule_dc_steady_deformation_slope(nu)
    return max(abs(target_d - scene.rest_deformation()) / slope, 1e-4)


def _solve(
    scene, objective, target_metric, weights, report_target, free, s, conditions, max_steps, rtol, atol, check, check_kw
):
    names = scene.names
    idx = tuple(names.index(k) for k in free)
    fixed_theta = jnp.asarray([float(s[k]) for k in names])
    p0 = jnp.log(jnp.asarray([float(s[k]) for k in free]))
    targets = jnp.asarray(target_metric)
    run = _design_runner(idx, int(max_steps), float(rtol), float(atol))
    t0 = time.perf_counter()
    p, result, nsteps, rho, (ok, metrics), jac = jax.block_until_ready(
        run(p0, (scene, fixed_theta, jnp.asarray(weights), targets))
    )
    wall = time.perf_counter() - t0
    theta = np.asarray(fixed_theta.at[jnp.asarray(idx)].set(jnp.exp(p)))
    values = {k: float(theta[i]) for i, k in enumerate(names)}
    d, t, g = (float(v) for v in np.asarray(metrics))
    row = 0 if objective == "deformation" else 1
    w = float(weights[row])
    jac = np.asarray(jac)
    sens = {k: float(jac[row, i] / w) for i, k in enumerate(free)} if bool(ok) else {}
    msg = result_message(result)
    success = bool(ok) and result == optx.RESULTS.successful and abs(float(np.asarray(rho)[row])) < 1e-4
    warn = []
    if not bool(ok):
        warn.append("no steady state at the final parameters (the forward solve failed): no design")
    elif not success:
        warn.append(f"the design did not reach its target ({msg}; residual {float(np.asarray(rho)[row]):.2e})")
    if objective == "max_tension" and bool(ok) and sens.get(names[0], 1.0) <= 0:
        warn.append(
            "the maximum tension decreases with Ca here: softer membranes are below the limit too, "
            "so this is not the smallest admissible E_s"
        )
    if len(free) > 1:
        warn.append(
            f"{len(free)} free parameters for one target: the designs form a family; this is the one "
            "reached from the start (see sensitivity for the trade-off)"
        )
    phys = {}
    if conditions is not None:
        es = conditions.tension_scale / values[names[0]]
        c = values["C"]
        phys = {
            **conditions.describe(),
            "E_s": {"value": es * 1e6, "units": "uN/m", "formula": "S / " + names[0]},
            "G": {
                "value": es * (1.0 + c) / (2.0 * (1.0 + 2.0 * c)) * 1e6,
                "units": "uN/m",
                "formula": "E_s (1 + C) / (2 (1 + 2 C))",
            },
            "max_tension": {"value": g * conditions.tension_scale * 1e3, "units": "mN/m"},
        }
        if objective == "max_tension":
            phys["limit"] = {"value": report_target * conditions.tension_scale * 1e3, "units": "mN/m"}
    res = DesignResult(
        objective=objective,
        target=float(report_target),
        names=tuple(names),
        values=values,
        free=free,
        achieved={"deformation": d, "max_tension": t, "max_tension_scaled": g},
        sensitivity=sens,
        success=success,
        message=msg,
        n_steps=int(nsteps),
        wall_s=wall,
        n_nodes=scene.n,
        start={k: float(v) for k, v in s.items()},
        physical=phys,
        warnings=warn,
    )
    if check and bool(ok):
        res.forward_check = forward_check(
            scene, theta, conditions=conditions, objective=objective, target=report_target, **(check_kw or {})
        )
        if res.forward_check.status != Status.steady_state:
            res.warnings.append(f"the forward check ended without a steady state ({res.forward_check.status})")
    for m in res.warnings:
        warnings.warn(m, stacklevel=3)
    return res


@typing.no_type_check  # it checks its own inputs, wrong types included, naming the field and the valid range
def design_for_deformation(
    scene: AbstractFitProblem,
    target_D: float,
    *,
    free=("Ca_f",),
    start: dict | None = None,
    conditions: FlowConditions | FieldConditions | None = None,
    max_steps: int = 30,
    rtol: float = 1e-6,
    atol: float = 1e-6,
    check: bool = True,
    check_kw: dict | None = None,
) -> DesignResult:
    r"""The capillary number (and optionally C) at which the steady deformation of `scene` is `target_D`.

    $$\text{solve}\quad \frac{D(\theta)-D^*}{|D^*-D_0|}=0\quad\text{in}\quad p=\log\theta_{free}$$

    - `free`: `("Ca_f",)` (C fixed at its start value) or `("Ca_f", "C")`; for a `FieldScene`
      `("Ca_e",)`, `("Ca_e", "C")`. The capillary number must be free (it is the stiffness).
    - `start`: {name: value}; default the small-deformation estimate of Ca at C = 1.
    - `conditions`: `FlowConditions(viscosity, strain_rate, radius_um)` (or `FieldConditions`)
      to report $E_s=S/Ca$, G and the maximum tension in physical units.
    - `rtol`, `atol`: LM's tolerances on the log parameters; `max_steps`: LM steps.
    - `check`: run the forward check (`forward_check`, options `check_kw`).

    Reachable targets: `deformation_range(scene)`; outside it a `ValueError` names the range."""
    free = check_free(scene, free)
    target = check_target_deformation(scene, target_D)
    check_conditions(scene, conditions)
    c0 = float((start or {}).get("C", 1.0))
    check_positive("start['C']", c0)
    s = check_start(scene, start, {scene.names[0]: default_capillary(scene, target, c0), "C": c0})
    scale = abs(target - scene.rest_deformation())
    controls = (free, s, conditions, max_steps, rtol, atol, check, check_kw)
    return _solve(scene, "deformation", [target, 0.0], [1.0 / scale, 0.0], target, *controls)


def design_for_max_tension(
    scene: AbstractFitProblem,
    limit: float,
    *,
    conditions=None,
    free=("Ca_f",),
    start: dict | None = None,
    max_steps: int = 30,
    rtol: float = 1e-6,
    atol: float = 1e-6,
    check: bool = True,
    check_kw: dict | None = None,
) -> DesignResult:
    r"""The smallest stiffness $E_s$ (largest Ca) whose steady maximum membrane tension stays within `limit`.

    $$\text{solve}\quad \log\frac{\hat T_{max}(\theta)}{Ca}-\log\frac{T_{lim}}{S}=0,\qquad E_s=\frac{S}{Ca}$$

    - `limit`: in N/m when `conditions` (`FlowConditions`/`FieldConditions`, giving the tension
      scale S) are given, e.g. 10e-3 for RBC lysis (~10 mN/m); otherwise in units of S
      (mu e a in flow). Must be positive; for a spherical capsule in extensional flow above the
      rigid-sphere value 5 S (no stiffness brings the tension below it).
    - `start`: {name: value}, default Ca = 0.01, C = 1; other options as `design_for_deformation`.

    Returns the E_s at which the maximum tension equals the limit: every stiffer membrane
    stays below it (where the tension grows with Ca, reported by `sensitivity`). If the limit
    is above the tension of every steady state (a limit that never binds), LM drives Ca to
    where steady states end and the result is flagged not converged."""
    free = check_free(scene, free)
    check_conditions(scene, conditions)
    try:
        lim = float(limit)
    except (TypeError, ValueError):
        raise ValueError(f"limit: must be a number, got {limit!r}") from None
    unit = "N/m" if conditions is not None else "units of the forcing's tension scale S"
    if not (math.isfinite(lim) and lim > 0):
        raise ValueError(f"limit: the tension limit must be positive and finite ({unit}), got {limit!r}")
    scaled = lim / conditions.tension_scale if conditions is not None else lim
    if scene.names[0] == "Ca_f" and is_sphere(scene) and scaled <= RIGID_SPHERE_TENSION:
        lo = (
            f"{RIGID_SPHERE_TENSION * conditions.tension_scale * 1e3:.4g} mN/m (5 mu e a)"
            if conditions is not None
            else f"{RIGID_SPHERE_TENSION:g} (5 mu e a)"
        )
        raise ValueError(
            f"limit: {limit!r} {unit} is out of the reachable range: even a rigid sphere carries a "
            f"maximum tension of {lo} in this flow; the limit must exceed it (or weaken the flow)"
        )
    c0 = float((start or {}).get("C", 1.0))
    s = check_start(scene, start, {scene.names[0]: 0.01, "C": c0})
    controls = (free, s, conditions, max_steps, rtol, atol, check, check_kw)
    return _solve(scene, "max_tension", [0.0, math.log(scaled)], [0.0, 1.0], scaled, *controls)
