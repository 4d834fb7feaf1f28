r"""Robust stiffness design: choose $E_s$ (and $C$) for an objective averaged over a distribution of
operating conditions (a microfluidic device's range of strain rates, a range of field strengths).

**Conditions.** At a fixed membrane the capillary number of condition $v$ (strain rate $e$, or field
strength $E_0$) is $Ca(v)=Ca_{ref}\,(v/v_{ref})^k$, $k=1$ in flow ($Ca_f=\mu e a/E_s$) and $k=2$ in a
field ($Ca_e=\varepsilon_e\varepsilon_0aE_0^2/E_s$), so one design variable $Ca_{ref}=S_{ref}/E_s$ at a
reference condition $v_{ref}$ (that of the `conditions`, else the weighted geometric mean of the nodes)
serves every condition. A distribution of $v$ is an object (`ConditionValues`, `UniformRange`,
`LogNormalRange`) that gives quadrature nodes $v_j$ and weights $w_j$ ($\sum_j w_j=1$):

* `ConditionValues(values, weights)`: a device's list of operating points, as given;
* `UniformRange(lo, hi, count)`: $v$ uniform on $[lo, hi]$, **Gauss–Legendre** nodes in $v$;
* `LogNormalRange(median, sigma, count)`: $\log v\sim\mathcal N(\log v_{med},\sigma^2)$,
  **Gauss–Hermite** nodes (probabilists') in $\log v$.

A Gauss rule is used, not sampling, so that the averaged objective is a deterministic, smooth function
of the design (exact gradients; L-BFGS needs one): the steady $D$ and $\hat T_{max}$ are analytic along
the steady branch, so an $n$-node rule integrates them with an error that falls like that of a degree
$2n-1$ polynomial fit, where Monte Carlo would leave noise $\propto M^{-1/2}$ in the objective.

**Objective** (`RobustObjective`). A target mean deformation $D^*$ and a lysis limit $T_{lim}$ to be
exceeded with probability at most $p$:
$$J(\mathbf p)=\Big(\frac{\bar D-D^*}{|D^*-D_0|}\Big)^2+\lambda\,\max\big(0,\tilde P-p\big)^2,\quad
\bar D=\sum_j w_jD_j,\quad \tilde P=\sum_j w_j\,\sigma\!\Big(\frac{\log(T_j/T_{lim})}{\delta}\Big),$$
$\mathbf p=\log\theta_{free}$, $D_j$ and $T_j=E_s\hat T_{max,j}$ the steady deformation and largest
tension at node $j$ (`inverse.design_check.design_metrics`), $\sigma$ the logistic function and $\delta$
the smoothing width in $\log T$ (default 0.05: a node within ~5 % of the limit counts partly; $\tilde P$
tends to the node-weighted exceedance as $\delta\to0$). The exterior penalty ($\lambda=10^3$) leaves a
violation of order $|\partial_p\bar D\text{-term}|/(\lambda\,\partial_p\tilde P)$ where the constraint
binds. The result also reports the exceedance without smoothing: the tension grows with the forcing at a
fixed membrane, so $P(T>T_{lim})=P(v>v^*)$ with $T(v^*)=T_{lim}$, $v^*$ interpolated in $\log T$ against
$\log v$ between the nodes (`exceedance` of the distribution).

**Gradients.** Every node's steady state is the Newton-polished root of `inverse.steady`
(`steady_state(..., ImplicitSteady())` cold, then Newton warm-started from the last iterate's states,
`implicit_steady(..., fallback=False)`), differentiated by the implicit function theorem; the nodes are
one `jax.vmap`, so one compile serves all of them. $dJ/d\mathbf p$ is taken in forward mode (one tangent
per free parameter, `jax.jacfwd`) and handed to optax's reverse-mode line search through an
`equinox.filter_custom_vjp`.

**Optimiser.** `optax.lbfgs` (zoom line search) on $\mathbf p$; the box `RobustOptions.bounds` by
projection (clipping) after each step. A trial point at which a node's warm Newton does not converge
returns the constant `FAILED_OBJECTIVE`, which the line search rejects. Stops when the step or the
gradient is below its tolerance.

**Check.** `forward_check` (plain simulations, no Newton polish) at a few nodes: their $D$ and
$T_{max}$ against the quadrature's values.

Reference: Nocedal & Wright, *Numerical Optimization* (2006), ch. 7 (L-BFGS) and 17 (penalty methods);
Golub & Welsch, *Math. Comp.* 23 (1969) (Gauss quadrature nodes).
"""

from __future__ import annotations

import abc
import dataclasses
import functools
import json
import math
import time
import typing
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float

from capjax.integrate import Status

from .conditions import FieldConditions, FlowConditions, check_positive
from .derivative import ImplicitSteady, steady_state
from .design import (
    RIGID_SPHERE_TENSION,
    check_conditions,
    check_free,
    check_start,
    check_target_deformation,
    default_capillary,
    is_sphere,
)
from .design_check import ForwardCheck, design_metrics, forward_check
from .problems import AbstractFitProblem
from .result import clean_json
from .steady import WarmStart, implicit_steady

FAILED_OBJECTIVE = 1.0e6  # J where a node's steady state failed: far above any reachable J, so rejected
# the exponent k of Ca ∝ v^k: strain rate in flow, field strength (Maxwell stress ∝ E0^2) in a field
CONDITION_EXPONENT = {"Ca_f": 1.0, "Ca_e": 2.0}
CONDITION_NAME = {"Ca_f": ("strain_rate", "1/s"), "Ca_e": ("field_strength", "V/m")}


# --------------------------------------------------------------------------------------------
# distributions of the operating condition


def _check_count(name: str, count, least: int) -> int:
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or not least <= int(count) <= 32:
        raise ValueError(f"{name}: the number of quadrature nodes must be an integer in [{least}, 32], got {count!r}")
    return int(count)


def _crossing(values: np.ndarray, log_excess: np.ndarray) -> float | None:
    r"""$v^*$ with $\log(T/T_{lim})=0$, linear in $\log v$ between (and beyond) the nodes; None unless
    the excess increases with $v$ (then the exceedance is not $P(v>v^*)$)."""
    lv, z = np.log(values), np.asarray(log_excess)
    if lv.size < 2 or np.any(np.diff(z) <= 0):
        return None
    j = int(np.clip(np.searchsorted(z, 0.0), 1, lv.size - 1))
    return float(np.exp(lv[j - 1] + (0.0 - z[j - 1]) * (lv[j] - lv[j - 1]) / (z[j] - z[j - 1])))


@dataclasses.dataclass(frozen=True)
class AbstractConditionDistribution(abc.ABC):
    """A distribution of the operating condition $v$ (a strain rate in 1/s, or a field strength in V/m)
    and its quadrature: `nodes()` gives sorted values and weights summing to 1."""

    @abc.abstractmethod
    def nodes(self) -> tuple[np.ndarray, np.ndarray]:
        """(values, weights) of the quadrature, values increasing."""

    @abc.abstractmethod
    def exceedance(self, values: np.ndarray, log_excess: np.ndarray) -> float | None:
        r"""$P(T>T_{lim})$ from the nodes' $\log(T_j/T_{lim})$ (None where it cannot be told)."""

    @abc.abstractmethod
    def describe(self) -> dict:
        """The distribution and its quadrature rule, for a results file."""


@dataclasses.dataclass(frozen=True)
class ConditionValues(AbstractConditionDistribution):
    """A list of operating points `values` with `weights` (default equal; normalised to sum 1). One
    value is allowed: the single-condition design (`inverse.design`) as a distribution."""

    values: tuple[float, ...]
    weights: tuple[float, ...] | None = None

    def __post_init__(self):
        vals = tuple(self.values) if np.ndim(self.values) else (self.values,)
        if not vals:
            raise ValueError("values: give at least one operating condition")
        for i, v in enumerate(vals):
            check_positive(f"values[{i}]", v)
        w = (1.0,) * len(vals) if self.weights is None else tuple(self.weights)
        if len(w) != len(vals):
            raise ValueError(f"weights: {len(w)} weights for {len(vals)} values; give one weight per value")
        for i, x in enumerate(w):
            if not (isinstance(x, (int, float, np.floating)) and math.isfinite(x) and x >= 0):
                raise ValueError(f"weights[{i}]: must be a finite number >= 0, got {x!r}")
        if sum(w) <= 0:
            raise ValueError("weights: at least one weight must be positive")
        if len(set(vals)) != len(vals):
            raise ValueError(f"values: repeated value in {vals}; give each operating point once")
        order = np.argsort(vals)
        object.__setattr__(self, "values", tuple(float(vals[i]) for i in order))
        object.__setattr__(self, "weights", tuple(float(w[i]) / sum(w) for i in order))

    def nodes(self):
        return np.asarray(self.values), np.asarray(self.weights)

    def exceedance(self, values, log_excess):
        # a discrete distribution: the exceeding points' weights, exactly
        return float(np.sum(np.asarray(self.weights)[np.asarray(log_excess) > 0]))

    def describe(self):
        return {"kind": "values", "values": list(self.values), "weights": list(self.weights or ()), "rule": "as given"}


@dataclasses.dataclass(frozen=True)
class UniformRange(AbstractConditionDistribution):
    r"""$v$ uniform on $[lo, hi]$; `count` Gauss–Legendre nodes in $v$ (exact for polynomials of degree
    $2\,$count$-1$ in $v$)."""

    lo: float
    hi: float
    count: int = 4

    def __post_init__(self):
        check_positive("lo", self.lo)
        check_positive("hi", self.hi)
        if not float(self.lo) < float(self.hi):
            raise ValueError(f"lo, hi: the range needs lo < hi, got lo = {self.lo!r}, hi = {self.hi!r}")
        _check_count("count", self.count, 2)

    def nodes(self):
        x, w = np.polynomial.legendre.leggauss(int(self.count))
        mid, half = 0.5 * (self.hi + self.lo), 0.5 * (self.hi - self.lo)
        return mid + half * x, 0.5 * w

    def exceedance(self, values, log_excess):
        v = _crossing(values, log_excess)
        return None if v is None else float(np.clip((self.hi - v) / (self.hi - self.lo), 0.0, 1.0))

    def describe(self):
        return {"kind": "uniform", "lo": self.lo, "hi": self.hi, "count": self.count, "rule": "Gauss-Legendre in v"}


@dataclasses.dataclass(frozen=True)
class LogNormalRange(AbstractConditionDistribution):
    r"""$\log v\sim\mathcal N(\log v_{med},\sigma^2)$; `count` Gauss–Hermite nodes in $\log v$ (exact for
    polynomials of degree $2\,$count$-1$ in $\log v$)."""

    median: float
    sigma: float
    count: int = 5

    def __post_init__(self):
        check_positive("median", self.median)
        check_positive("sigma", self.sigma)
        if self.sigma > 3.0:
            raise ValueError(f"sigma: the spread of log v must be in (0, 3] (a factor e^3 = 20), got {self.sigma!r}")
        _check_count("count", self.count, 2)

    def nodes(self):
        x, w = np.polynomial.hermite_e.hermegauss(int(self.count))
        return self.median * np.exp(self.sigma * x), w / math.sqrt(2.0 * math.pi)

    def exceedance(self, values, log_excess):
        v = _crossing(values, log_excess)
        if v is None:
            return None
        return float(0.5 * math.erfc(math.log(v / self.median) / (self.sigma * math.sqrt(2.0))))

    def describe(self):
        return {
            "kind": "lognormal",
            "median": self.median,
            "sigma": self.sigma,
            "count": self.count,
            "rule": "Gauss-Hermite in log v",
        }


# --------------------------------------------------------------------------------------------
# objective and options


@dataclasses.dataclass(frozen=True)
class RobustObjective:
    r"""Target mean deformation $D^*$; optionally a lysis limit $T_{lim}$ (N/m with `conditions`, else
    in units of the reference tension scale $S_{ref}$) exceeded with probability at most `exceed_probability`;
    `smoothing` $\delta$ (in $\log T$) and `penalty` $\lambda$ of $J$ (module doc)."""

    target_mean_deformation: float
    lysis_tension: float | None = None
    exceed_probability: float = 0.05
    smoothing: float = 0.05
    penalty: float = 1.0e3

    def __post_init__(self):
        try:
            d = float(self.target_mean_deformation)
        except (TypeError, ValueError):
            raise ValueError(
                f"target_mean_deformation: must be a number, got {self.target_mean_deformation!r}"
            ) from None
        if not math.isfinite(d):
            raise ValueError(f"target_mean_deformation: must be finite, got {d!r}")
        if self.lysis_tension is not None:
            check_positive("lysis_tension", self.lysis_tension)
        p = self.exceed_probability
        if not (isinstance(p, (int, float)) and 0.0 < float(p) < 1.0):
            raise ValueError(f"exceed_probability: must be in the open interval (0, 1), got {p!r}")
        if not (isinstance(self.smoothing, (int, float)) and 0.0 < self.smoothing <= 0.5):
            raise ValueError(f"smoothing: the width in log T must be in (0, 0.5], got {self.smoothing!r}")
        check_positive("penalty", self.penalty)


@dataclasses.dataclass(frozen=True)
class RobustOptions:
    """The optimiser: `optax.lbfgs` with `memory_size`, at most `max_steps` iterations, stopping when the
    largest step in log parameters is below `xtol` or the gradient below `gtol`; `bounds` on the
    free parameters (at the reference condition), kept by projection: the capillary number where the
    package's steady solves are used (a too-soft membrane has no steady state), C of the Skalak law."""

    max_steps: int = 40
    memory_size: int = 5
    xtol: float = 1e-8
    gtol: float = 1e-10
    bounds: tuple[tuple[str, float, float], ...] = (("Ca", 1e-4, 1.0), ("C", 0.05, 100.0))

    def __post_init__(self):
        if not (isinstance(self.max_steps, int) and self.max_steps >= 1):
            raise ValueError(f"max_steps: must be an integer >= 1, got {self.max_steps!r}")
        for name in ("xtol", "gtol"):
            check_positive(name, getattr(self, name))
        for k, lo, hi in self.bounds:
            if not (0 < lo < hi < math.inf):
                raise ValueError(f"bounds[{k!r}]: need 0 < lo < hi, got ({lo!r}, {hi!r})")

    def box(self, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of log theta for the free `names` (capillary number first)."""
        b = {("Ca" if k.startswith("Ca") else k): (lo, hi) for k, lo, hi in self.bounds}
        lo = [math.log(b["Ca" if n.startswith("Ca") else n][0]) for n in names]
        hi = [math.log(b["Ca" if n.startswith("Ca") else n][1]) for n in names]
        return np.asarray(lo), np.asarray(hi)


# --------------------------------------------------------------------------------------------
# the compiled pieces


class _Data(eqx.Module):
    """What the objective needs besides the design: the scene, the fixed parameters, the nodes'
    capillary factors and weights, and the objective's constants."""

    scene: AbstractFitProblem
    fixed_theta: Float[Array, " 2"]
    scales: Float[Array, " m"]
    weights: Float[Array, " m"]
    target: Float[Array, ""]
    d_scale: Float[Array, ""]
    log_limit: Float[Array, ""]  # log(T_lim / S_ref)
    p_max: Float[Array, ""]
    smoothing: Float[Array, ""]
    penalty: Float[Array, ""]  # 0 without a lysis limit
    idx: tuple[int, ...] = eqx.field(static=True)

    def thetas(self, p):
        theta = self.fixed_theta.at[jnp.asarray(self.idx)].set(jnp.exp(p))
        return theta, theta[None, :] * jnp.stack([self.scales, jnp.ones_like(self.scales)], axis=1)


def _objective_parts(p, warm: WarmStart, data: _Data):
    theta, thetas = data.thetas(p)
    scene = data.scene
    st = jax.vmap(lambda th, w: implicit_steady(scene, th, w, fallback=False))(thetas, warm)
    return _combine(theta, thetas, st, data)


def _combine(theta, thetas, st, data: _Data):
    scene = data.scene
    ok = st.ok
    r = jnp.where(ok[:, None], st.r, scene.rest_r[None, :])
    y = jnp.where(ok[:, None], st.y, scene.rest_y[None, :])
    d, t, _ = jax.vmap(lambda th, rr, yy: design_metrics(scene, th, rr, yy))(thetas, r, y)
    z = jnp.log(t) - jnp.log(theta[0]) - data.log_limit  # log(T_j / T_lim): T_j = E_s t_j, E_s = S_ref / Ca_ref
    dbar = jnp.sum(data.weights * d)
    pexc = jnp.sum(data.weights * jax.nn.sigmoid(z / data.smoothing))
    rd = (dbar - data.target) / data.d_scale
    j = rd**2 + data.penalty * jnp.maximum(pexc - data.p_max, 0.0) ** 2
    good = jnp.all(ok) & jnp.isfinite(j)
    j = jnp.where(good, j, FAILED_OBJECTIVE)
    return j, (d, t, z, dbar, pexc, good, ok, st.state)


def _value_and_gradient(p, warm, data):
    """J, dJ/dp (forward mode: one tangent per free parameter) and the nodes' metrics and states."""

    def f(q):
        j, aux = _objective_parts(q, warm, data)
        return j, (j, aux)

    jac, (j, aux) = jax.jacfwd(f, has_aux=True)(p)
    return j, jac, aux


@eqx.filter_custom_vjp
def _objective(p, warm, data):
    return _objective_parts(p, warm, data)[0]


@_objective.def_fwd
def _objective_fwd(perturbed, p, warm, data):
    j, g, _ = _value_and_gradient(p, warm, data)
    return j, g


@_objective.def_bwd
def _objective_bwd(g, ct, perturbed, p, warm, data):
    return ct * g


def value_fn(p, warm, data):
    """The objective J(p) as optax's line search calls it (keywords `warm`, `data`)."""
    return _objective(p, warm, data)


evaluate = eqx.filter_jit(_value_and_gradient)


@eqx.filter_jit
def _cold(p, data: _Data):
    """Every node from the rest shape: trajectory to the steady event, then the Newton polish."""
    theta, thetas = data.thetas(p)
    return jax.vmap(lambda th: steady_state(data.scene, th, ImplicitSteady()))(thetas)


@functools.lru_cache(maxsize=None)
def _optimizer(memory_size: int) -> optax.GradientTransformationExtraArgs:
    return optax.lbfgs(memory_size=memory_size)


@eqx.filter_jit
def _step(p, state, value, grad, warm, data, lo, hi, memory_size: int):
    opt = _optimizer(memory_size)
    updates, state = opt.update(grad, state, p, value=value, grad=grad, value_fn=value_fn, warm=warm, data=data)
    return jnp.clip(p + typing.cast(jax.Array, updates), lo, hi), state


# --------------------------------------------------------------------------------------------
# result


@dataclasses.dataclass
class RobustDesignResult:
    """A robust design: the optimum (nondimensional at the reference condition, and physical), what it
    achieves at each node and on average, the optimiser's record and the forward checks."""

    names: tuple[str, ...]
    values: dict[str, float]  # theta at the reference condition
    free: tuple[str, ...]
    condition: str  # strain_rate | field_strength
    condition_units: str
    reference: float  # v_ref
    distribution: dict
    objective: dict
    nodes: list[dict]  # per node: value, weight, capillary, D, max tension
    mean_deformation: float
    exceed_probability_smoothed: float | None  # the objective's P~ (None without a limit)
    exceed_probability: float | None  # by interpolation of the crossing (module doc)
    objective_value: float
    success: bool
    message: str
    n_steps: int
    wall_s: float
    n_nodes: int
    start: dict[str, float]
    history: list[dict]
    physical: dict = dataclasses.field(default_factory=dict)
    forward_checks: list[dict] = dataclasses.field(default_factory=list)
    warnings: list[str] = dataclasses.field(default_factory=list)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["units"] = {
            "values": f"nondimensional at the reference {self.condition} ({self.condition_units})",
            "nodes": {"value": self.condition_units, "max_tension": "E_s", "max_tension_scaled": "S_ref"},
            "wall_s": "s",
        }
        return d

    def to_json(self, **kw) -> str:
        return json.dumps(clean_json(self.to_dict()), indent=kw.pop("indent", 2), **kw)

    def summary(self) -> str:
        o = self.objective
        what = f"mean D = {o['target_mean_deformation']:.4g}"
        if o.get("lysis_tension") is not None:
            what += f", P(T > {o['lysis_tension']:.4g} {o['lysis_units']}) <= {o['exceed_probability']:.3g}"
        lines = [
            f"robust design of {', '.join(self.free)} over {len(self.nodes)} {self.condition} nodes "
            f"({self.distribution['rule']}) for {what} ({'converged' if self.success else 'NOT converged'}: "
            f"{self.message}); {self.n_steps} L-BFGS steps, {self.wall_s:.1f} s",
            f"  at the reference {self.condition} {self.reference:.5g} {self.condition_units}:",
        ]
        lines += [f"  {k} = {v:.6g}" + ("" if k in self.free else " (fixed)") for k, v in self.values.items()]
        for k, q in self.physical.items():
            if isinstance(q, dict) and "value" in q and k in ("E_s", "G"):
                lines.append(f"  {k} = {q['value']:.5g} {q['units']}")
        lines.append(f"  mean D = {self.mean_deformation:.6g}")
        if self.exceed_probability_smoothed is not None:
            ex = "n/a" if self.exceed_probability is None else f"{self.exceed_probability:.4g}"
            lines.append(f"  exceedance: smoothed {self.exceed_probability_smoothed:.4g}, interpolated {ex}")
        for nd in self.nodes:
            lines.append(
                f"    {self.condition} = {nd['value']:.5g} (w = {nd['weight']:.3g}): D = {nd['deformation']:.5g}, "
                f"T_max = {nd['max_tension']:.4g} E_s"
                + (f" = {nd['max_tension_mN_per_m']:.4g} mN/m" if nd.get("max_tension_mN_per_m") is not None else "")
            )
        for fc in self.forward_checks:
            lines.append(
                f"  forward check at {self.condition} = {fc['value']:.5g} ({fc['status']}): "
                f"D = {fc['deformation']:.6g} "
                f"(quadrature {fc['quadrature_deformation']:.6g}), T_max = {fc['max_tension']:.5g} E_s "
                f"(quadrature {fc['quadrature_max_tension']:.5g})"
            )
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# the design


def _prepare(scene, distribution, objective, free, target, start, conditions):
    """The nodes (values, weights, capillary factors), the reference condition, the start and the
    objective's `_Data` (inputs already checked)."""
    cap = scene.names[0]
    cname = CONDITION_NAME[cap][0]
    values, weights = distribution.nodes()
    reference = (
        float(getattr(conditions, cname)) if conditions is not None else float(np.exp(np.sum(weights * np.log(values))))
    )
    scales = (values / reference) ** CONDITION_EXPONENT[cap]
    if objective.lysis_tension is not None:
        s_ref = conditions.tension_scale if conditions is not None else 1.0
        log_limit = math.log(objective.lysis_tension / s_ref)
    else:
        log_limit = 0.0
    c0 = float((start or {}).get("C", 1.0))
    check_positive("start['C']", c0)
    # small-deformation start: mean D - D_0 = slope * Ca_ref * sum_j w_j s_j
    ca0 = default_capillary(scene, target, c0) / float(np.sum(weights * scales))
    s = check_start(scene, start, {cap: ca0, "C": c0})
    names = scene.names
    data = _Data(
        scene=scene,
        fixed_theta=jnp.asarray([float(s[k]) for k in names]),
        scales=jnp.asarray(scales),
        weights=jnp.asarray(weights),
        target=jnp.asarray(target),
        d_scale=jnp.asarray(abs(target - scene.rest_deformation())),
        log_limit=jnp.asarray(log_limit),
        p_max=jnp.asarray(float(objective.exceed_probability)),
        smoothing=jnp.asarray(float(objective.smoothing)),
        penalty=jnp.asarray(float(objective.penalty) if objective.lysis_tension is not None else 0.0),
        idx=tuple(names.index(k) for k in free),
    )
    return values, weights, scales, reference, s, data


@typing.no_type_check  # it checks its own inputs, wrong types included, naming the field
def averaged_objective(
    scene: AbstractFitProblem,
    conditions_distribution: AbstractConditionDistribution,
    objective: RobustObjective,
    theta: dict[str, float],
    *,
    free=("Ca_f",),
    conditions: FlowConditions | FieldConditions | None = None,
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    r"""$J$ and $dJ/d\log\theta_{free}$ at `theta` (at the reference condition; every node from the rest
    shape, then Newton), with the nodes' $D_j$ and $\hat T_{max,j}$: what `design_robust` minimises.
    `FAILED_OBJECTIVE` (zero gradient) where a node has no steady state."""
    free, target = check_robust_input(
        scene, conditions_distribution, objective, free=free, conditions=conditions, options=RobustOptions()
    )
    *_, data = _prepare(scene, conditions_distribution, objective, free, target, theta, conditions)
    p = jnp.log(jnp.asarray([float(theta[k]) for k in free]))
    cold = _cold(p, data)
    j, g, aux = evaluate(p, WarmStart(state=cold.state, valid=cold.ok), data)
    return float(j), np.asarray(g), np.asarray(aux[0]), np.asarray(aux[1])


def check_robust_input(scene, distribution, objective, *, free, conditions, options):
    """Validate everything `design_robust` takes (ValueError naming the field and valid range)."""
    if not isinstance(distribution, AbstractConditionDistribution):
        raise ValueError(
            "conditions_distribution: a ConditionValues, UniformRange or LogNormalRange, got "
            f"{type(distribution).__name__}"
        )
    if not isinstance(objective, RobustObjective):
        raise ValueError(f"objective: a RobustObjective, got {type(objective).__name__}")
    if not isinstance(options, RobustOptions):
        raise ValueError(f"options: a RobustOptions, got {type(options).__name__}")
    free = check_free(scene, free)
    check_conditions(scene, conditions)
    try:
        target = check_target_deformation(scene, objective.target_mean_deformation)
    except ValueError as e:
        raise ValueError(str(e).replace("target_D: ", "target_mean_deformation: ")) from None
    if objective.lysis_tension is not None and scene.names[0] == "Ca_f" and is_sphere(scene):
        # even a rigid sphere carries 5 mu e a (`design.RIGID_SPHERE_TENSION`): at the nodes where that
        # exceeds the limit no stiffness helps, so the exceedance is at least their probability
        values, weights = distribution.nodes()
        if isinstance(conditions, FlowConditions):  # S(v) = mu v a in N/m
            scale = conditions.tension_scale * values / conditions.strain_rate
        else:  # the limit is in units of S_ref at the reference (geometric-mean) rate
            scale = values / float(np.exp(np.sum(weights * np.log(values))))
        floor = distribution.exceedance(values, np.log(RIGID_SPHERE_TENSION * scale / objective.lysis_tension))
        if floor is not None and floor > objective.exceed_probability:
            unit = "N/m" if conditions is not None else "S_ref"
            raise ValueError(
                f"lysis_tension: {objective.lysis_tension!r} {unit} is exceeded with probability {floor:.3g} > "
                f"exceed_probability = {objective.exceed_probability:g} even by a rigid sphere (5 mu e a at each "
                "strain rate): raise the limit or the probability, or narrow the range"
            )
    return free, target


@typing.no_type_check  # it checks its own inputs, wrong types included, naming the field
def design_robust(
    scene: AbstractFitProblem,
    conditions_distribution: AbstractConditionDistribution,
    objective: RobustObjective,
    *,
    free=("Ca_f",),
    start: dict | None = None,
    conditions: FlowConditions | FieldConditions | None = None,
    options: RobustOptions = RobustOptions(),
    check: bool = True,
    check_nodes: int = 3,
    check_kw: dict | None = None,
) -> RobustDesignResult:
    r"""The $E_s$ (as $Ca_{ref}$; optionally $C$) minimising the condition-averaged objective (module doc).

    $$\min_{\mathbf p}\ \Big(\frac{\sum_jw_jD_j-D^*}{|D^*-D_0|}\Big)^2
    +\lambda\max\Big(0,\sum_jw_j\sigma\big(\log(T_j/T_{lim})/\delta\big)-p\Big)^2$$

    **Arguments:**
    - `scene`: an `ExtensionalFlowScene` (conditions are strain rates, 1/s) or `FieldScene` (field
      strengths, V/m).
    - `conditions_distribution`: `ConditionValues`, `UniformRange` or `LogNormalRange`.
    - `objective`: `RobustObjective`.
    - `free`: as `design_for_deformation` (the capillary number, optionally C).
    - `start`: {name: value} at the reference condition; default the small-deformation estimate
      $Ca_{ref}=|D^*-D_0|/(\text{slope}\sum_jw_js_j)$ at C = 1 (`design.default_capillary`).
    - `conditions`: `FlowConditions`/`FieldConditions`, the physical constants; its strain rate (field
      strength) is the reference condition. Needed for a lysis limit in N/m.
    - `options`: `RobustOptions`; `check`: forward checks at `check_nodes` nodes (lowest, highest, middle).

    **Returns:** a `RobustDesignResult`."""
    free, target = check_robust_input(
        scene, conditions_distribution, objective, free=free, conditions=conditions, options=options
    )
    cap, names = scene.names[0], scene.names
    cname, cunits = CONDITION_NAME[cap]
    values, weights, scales, reference, s, data = _prepare(
        scene, conditions_distribution, objective, free, target, start, conditions
    )
    lo, hi = options.box(free)
    p = jnp.clip(jnp.log(jnp.asarray([s[k] for k in free])), lo, hi)
    t0 = time.perf_counter()
    cold = _cold(p, data)
    warn: list[str] = []
    history: list[dict] = []
    message, success, steps = "", False, 0
    if not bool(np.all(np.asarray(cold.ok))):
        bad = [float(v) for v, k in zip(values, np.asarray(cold.ok)) if not k]
        message = f"no steady state at the start for {cname} = {bad}"
        j, g, aux = None, None, None
    else:
        warm = WarmStart(state=cold.state, valid=cold.ok)
        opt_state = _optimizer(options.memory_size).init(p)
        while True:
            j, g, aux = evaluate(p, warm, data)
            good = bool(aux[5])
            if not good:  # Newton from the last iterate failed at an accepted point: restart from rest
                cold = _cold(p, data)
                warm = WarmStart(state=cold.state, valid=cold.ok)
                j, g, aux = evaluate(p, warm, data)
                good = bool(aux[5])
                if not good:
                    message = "no steady state at an iterate"
                    break
            warm = WarmStart(state=aux[7], valid=aux[6])
            gn = float(jnp.max(jnp.abs(g)))
            history.append(
                {
                    "step": steps,
                    "objective": float(j),
                    "mean_deformation": float(aux[3]),
                    "exceed_probability_smoothed": float(aux[4]),
                    "gradient_max": gn,
                    **{k: float(np.exp(v)) for k, v in zip(free, np.asarray(p))},
                }
            )
            if gn < options.gtol:
                message, success = "converged (gradient)", True
                break
            if steps >= options.max_steps:
                message = f"not converged in {options.max_steps} steps"
                break
            p_new, opt_state = _step(
                p, opt_state, j, g, warm, data, jnp.asarray(lo), jnp.asarray(hi), options.memory_size
            )
            steps += 1
            dp = float(jnp.max(jnp.abs(p_new - p)))
            p = p_new
            if dp < options.xtol:
                j, g, aux = evaluate(p, warm, data)
                message, success = "converged (step)", bool(aux[5])
                break
    wall = time.perf_counter() - t0
    theta = np.asarray(data.thetas(p)[0])
    vals = {k: float(theta[i]) for i, k in enumerate(names)}
    at_bound = [k for k, v, a, b in zip(free, np.asarray(p), lo, hi) if v <= a + 1e-12 or v >= b - 1e-12]
    if at_bound:
        warn.append(f"the optimum is on the bound of {at_bound} (RobustOptions.bounds): the objective wants beyond it")
    if len(free) > 1:
        warn.append(
            f"{len(free)} free parameters for one target mean D: where the limit does not bind the designs form "
            "a family; this is the one reached from the start"
        )
    nodes_out: list[dict] = []
    mean_d = math.nan
    pexc_s = pexc = None
    if aux is not None and bool(aux[5]):
        d, t, z = (np.asarray(a) for a in aux[:3])
        mean_d = float(aux[3])
        for k in range(values.size):
            nd = {
                "value": float(values[k]),
                "weight": float(weights[k]),
                cap: float(theta[0] * scales[k]),
                "deformation": float(d[k]),
                "max_tension": float(t[k]),
                "log_tension_over_limit": float(z[k]) if objective.lysis_tension is not None else None,
                "max_tension_mN_per_m": None,
            }
            if conditions is not None:
                nd["max_tension_mN_per_m"] = float(t[k] * conditions.tension_scale / theta[0] * 1e3)
            nodes_out.append(nd)
        if objective.lysis_tension is not None:
            pexc_s = float(aux[4])
            pexc = conditions_distribution.exceedance(values, z)
            if pexc is None:
                warn.append(
                    "the maximum tension does not grow with the forcing over the nodes: no interpolated exceedance"
                )
            if pexc_s > objective.exceed_probability + 1e-3:
                warn.append(
                    f"the tension constraint is violated: smoothed exceedance {pexc_s:.3g} > "
                    f"{objective.exceed_probability:.3g} (the target mean D competes with it)"
                )
        if abs(mean_d - target) > 1e-4 * max(abs(target), 1.0) and objective.lysis_tension is None:
            warn.append(f"the mean deformation {mean_d:.5g} misses the target {target:.5g}")
    phys: dict = {}
    if conditions is not None:
        es = conditions.tension_scale / vals[cap]
        c = vals["C"]
        phys = {
            **conditions.describe(),
            "E_s": {"value": es * 1e6, "units": "uN/m", "formula": f"S_ref / {cap}"},
            "G": {
                "value": es * (1 + c) / (2 * (1 + 2 * c)) * 1e6,
                "units": "uN/m",
                "formula": "E_s (1 + C) / (2 (1 + 2 C))",
            },
        }
    obj = dataclasses.asdict(objective)
    obj["lysis_units"] = "N/m" if conditions is not None else "S_ref"
    res = RobustDesignResult(
        names=tuple(names),
        values=vals,
        free=free,
        condition=cname,
        condition_units=cunits,
        reference=reference,
        distribution=conditions_distribution.describe(),
        objective=obj,
        nodes=nodes_out,
        mean_deformation=mean_d,
        exceed_probability_smoothed=pexc_s,
        exceed_probability=pexc,
        objective_value=float(j) if j is not None else math.nan,
        success=success,
        message=message,
        n_steps=steps,
        wall_s=wall,
        n_nodes=scene.n,
        start={k: float(v) for k, v in s.items()},
        history=history,
        physical=phys,
        warnings=warn,
    )
    if check and nodes_out:
        for k in sorted({0, values.size - 1, values.size // 2})[: max(int(check_nodes), 0)]:
            th = np.asarray(theta).copy()
            th[0] = theta[0] * scales[k]
            cond_k = None if conditions is None else dataclasses.replace(conditions, **{cname: float(values[k])})
            fc: ForwardCheck = forward_check(
                scene,
                th,
                conditions=cond_k,
                objective="deformation",
                target=nodes_out[k]["deformation"],
                **(check_kw or {}),
            )
            res.forward_checks.append(
                {
                    "value": float(values[k]),
                    "status": fc.status,
                    "deformation": fc.deformation,
                    "quadrature_deformation": nodes_out[k]["deformation"],
                    "max_tension": fc.max_tension,
                    "quadrature_max_tension": nodes_out[k]["max_tension"],
                    "max_tension_mN_per_m": fc.max_tension_mN_per_m,
                    "t_final": fc.t_final,
                    "max_rate": fc.max_rate,
                }
            )
            if fc.status != Status.steady_state:
                res.warnings.append(f"the forward check at {cname} = {values[k]:.5g} ended without a steady state")
    for m in res.warnings:
        warnings.warn(m, stacklevel=2)
    return res


__all__ = [
    "AbstractConditionDistribution",
    "ConditionValues",
    "FAILED_OBJECTIVE",
    "LogNormalRange",
    "RobustDesignResult",
    "RobustObjective",
    "RobustOptions",
    "UniformRange",
    "averaged_objective",
    "check_robust_input",
    "design_robust",
    "evaluate",
    "value_fn",
]
