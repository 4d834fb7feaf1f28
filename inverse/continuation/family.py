r"""The one-parameter steady problem: what the continuation needs of a problem (`AbstractFamily`)
and the capsule's bordered steady problem in one of its parameters (`SteadyFamily`).

**The steady problem.** In the unknowns $\mathbf c$ of `inverse.steady.SpectralGauge` (the
meridian's spectral coefficients without the pole values, the axial shift and the frozen
filter modes) the steady states at the parameter $p$ (one of the problem's `names`: Ca_f,
Ca_e, C) are the roots of the bordered vector field
$$\mathbf F(\mathbf c,p)=\mathbf f(\mathbf c;\theta(p))+\big(V(\mathbf c)-V_0\big)\,\hat{\mathbf w},$$
$\hat{\mathbf w}$ the volume border (`inverse.steady.volume_border`). Every Jacobian is taken by
central differences in $(\mathbf c,\hat p)$ (`inverse.steady.central_jacobian`), with the
parameter scaled, $\hat p=p/s$ ($s$ = the range continued over), so that an arclength mixes
shape and parameter in comparable units.
"""

from __future__ import annotations

import abc
import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp

import capjax
from capjax.capsule import State
from capjax.geometry.meridian import geometry, volume

from ..problems import AbstractFitProblem
from ..steady import SpectralGauge, Steady, WarmStart, central_jacobian, max_rate, volume_border

_DEFAULT_T1 = AbstractFitProblem.__dataclass_fields__["t1"].default
_DEFAULT_OPTIONS = AbstractFitProblem.__dataclass_fields__["options"].default


class Observed(eqx.Module):
    """What is recorded of a branch point: the meridian, grad V in the unknowns, D, max |dx/dt|
    (the unbordered rate) and the polar dimple max(y) - y(pole) (> 0: biconcave)."""

    r: jax.Array
    y: jax.Array
    grad_volume: jax.Array
    deformation: jax.Array
    rate: jax.Array
    dimple: jax.Array


class AbstractFamily(eqx.Module):
    r"""A one-parameter family of equations $\mathbf F(\mathbf u)=0$, $\mathbf u=(\mathbf c,\hat p)$
    ($m$ equations, $m+1$ unknowns, the parameter $p=s\hat p$ last, `scale` $=s$), what the
    continuation needs of a problem. `SteadyFamily` is the capsule's; a test gives an analytic one."""

    scale: eqx.AbstractVar[jax.Array]

    @abc.abstractmethod
    def residual(self, u) -> jax.Array:
        r"""$\mathbf F(\mathbf u)$ (m)."""

    @abc.abstractmethod
    def jacobian(self, u) -> tuple[jax.Array, jax.Array]:
        r"""$(\partial\mathbf F/\partial\mathbf u$ (m x m+1), $\mathbf F)$."""

    @abc.abstractmethod
    def observe(self, u) -> Observed:
        """What is recorded at the point `u`."""


class SteadyFamily(AbstractFamily):
    r"""The bordered steady problem of `problem` as a function of its parameter `name` (the
    others fixed at `theta`), in the unknowns $\mathbf u=(\mathbf c,\hat p)$, $p=s\hat p$.
    The problem's trajectory controls (`t1`, `options`) play no part here and are set to the
    defaults, so that one compiled step serves problems that differ only in them."""

    problem: AbstractFitProblem
    theta: jax.Array
    reference: State  # supplies the frozen modes and the charge layout
    gauge: SpectralGauge
    border: jax.Array
    v0: jax.Array
    scale: jax.Array  # traced: families that differ only in their range share one compiled step
    index: int = eqx.field(static=True)

    @classmethod
    def create(cls, problem: AbstractFitProblem, name: str, theta, reference: State, scale: float) -> SteadyFamily:
        index = parameter_index(problem, name)
        gauge = SpectralGauge.create(problem.n, problem.base_model.filter_velocity, problem.freeze)
        problem = dataclasses.replace(problem, t1=_DEFAULT_T1, options=_DEFAULT_OPTIONS)
        border = volume_border(problem, gauge, reference.charge)
        v0 = volume(geometry(problem.base_model.rest.r, problem.base_model.rest.y))
        return cls(
            problem=problem,
            theta=jnp.asarray(theta, jnp.float64),
            reference=reference,
            gauge=gauge,
            border=border,
            v0=v0,
            scale=jnp.asarray(scale, jnp.float64),
            index=index,
        )

    @property
    def name(self) -> str:
        return self.problem.names[self.index]

    def theta_at(self, p) -> jax.Array:
        return self.theta.at[self.index].set(p)

    def state(self, c) -> State:
        return self.gauge.state(c, self.reference)

    def volume_error(self, c) -> jax.Array:
        x = self.state(c)
        return volume(geometry(x.r, x.y)) - self.v0

    def residual(self, u) -> jax.Array:
        """$\\mathbf F(\\mathbf c, s\\hat p)$ at $\\mathbf u=(\\mathbf c,\\hat p)$."""
        c, p = u[:-1], self.scale * u[-1]
        rate = self.gauge.rates(self.problem.model(self.theta_at(p)).vector_field(0.0, self.state(c)))
        return rate + self.volume_error(c) * self.border

    def jacobian(self, u):
        """$(\\partial\\mathbf F/\\partial\\mathbf u$ (m x m+1), $\\mathbf F)$ by central differences."""
        return central_jacobian(self.residual, u, self.problem.jacobian_step)

    def observe(self, u) -> Observed:
        c, p = u[:-1], self.scale * u[-1]
        x = self.state(c)
        return Observed(
            r=x.r,
            y=x.y,
            grad_volume=jax.grad(self.volume_error)(c),
            deformation=capjax.deformation(x.r, x.y),
            rate=max_rate(self.problem.model(self.theta_at(p)), x),
            dimple=jnp.max(x.y) - x.y[0],
        )

    def point(self, state: State, p) -> jax.Array:
        return jnp.concatenate([self.gauge.unknowns(state), jnp.asarray([p / self.scale], jnp.float64)])


def parameter_index(problem: AbstractFitProblem, name: str) -> int:
    if name not in problem.names:
        raise ValueError(f"name: one of the problem's parameters {problem.names}, got {name!r}")
    return problem.names.index(name)


def as_state(problem: AbstractFitProblem, warm) -> State:
    if warm is None:
        return problem.base_model.initial_state()
    if isinstance(warm, (Steady, WarmStart)):
        return warm.state
    if isinstance(warm, State):
        return warm
    raise TypeError(f"warm: a State, Steady, WarmStart or None (the rest shape), got {type(warm).__name__}")


__all__ = ["AbstractFamily", "Observed", "SteadyFamily", "as_state", "parameter_index"]
