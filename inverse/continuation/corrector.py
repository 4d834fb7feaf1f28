r"""One predictor-corrector step on a family (`correct`: a corrected point, its Jacobian and unit
tangent, as a `Linearization`), and the steady state at a fixed parameter by the same damped
Newton (`steady_newton`: the step of length 0 with the parameter fixed).

The step from $\mathbf u_k$ along `direction` by $\Delta s$ solves
$$\mathbf F(\mathbf u)=0,\qquad \mathbf c\cdot(\mathbf u-\mathbf u_k)=\Delta s$$
for the constraint row $\mathbf c$ of the continuation method (`inverse.continuation.methods`);
the unit tangent at the corrected point is the null vector of $F_{\mathbf u}$, oriented by the
one before.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ..problems import AbstractFitProblem
from ..steady import Steady
from .family import AbstractFamily, Observed, SteadyFamily, as_state
from .newton import NewtonOptions, NewtonResult, damped_newton


def _extended(jf, constraint):
    """The bordered Jacobian [[F_u], [constraint]] of the arclength system."""
    return jnp.concatenate([jf, constraint[None, :]], axis=0)


def _tangent(jf, orient):
    """The unit null vector of F_u (m x m+1), oriented so that orient . tau > 0."""
    rhs = jnp.zeros(jf.shape[1], jf.dtype).at[-1].set(1.0)
    t = jnp.linalg.solve(_extended(jf, orient), rhs)
    t = t / jnp.linalg.norm(t)
    return jnp.where(jnp.dot(t, orient) < 0, -t, t)


class Linearization(eqx.Module):
    """A corrected point `u`, its Newton record, F_u at it, the unit tangent and what is observed."""

    u: jax.Array
    newton: NewtonResult
    jf: jax.Array
    tangent: jax.Array
    observed: Observed


@eqx.filter_jit
def correct(family: AbstractFamily, u_prev, direction, constraint, ds, jf_prev, orient, options: NewtonOptions):
    """One predictor-corrector step: predictor u_prev + ds * direction, corrector damped Newton on
    [F(u); constraint . (u - u_prev) - ds] = 0 (chord Jacobian from jf_prev), then the Jacobian, the
    tangent (oriented by `orient`) and grad V at the corrected point."""

    def fun(u):
        return jnp.concatenate([family.residual(u), jnp.atleast_1d(jnp.dot(constraint, u - u_prev) - ds)])

    def jac(u):
        jf, f = family.jacobian(u)
        return _extended(jf, constraint), jnp.concatenate([f, jnp.atleast_1d(jnp.dot(constraint, u - u_prev) - ds)])

    res = damped_newton(fun, jac, u_prev + ds * direction, options, jacobian0=_extended(jf_prev, constraint))
    jf, _ = family.jacobian(res.x)
    t = _tangent(jf, orient)
    return Linearization(u=res.x, newton=res, jf=jf, tangent=t, observed=family.observe(res.x))


@eqx.filter_jit
def linearize(family: AbstractFamily, u):
    jf, f = family.jacobian(u)
    return jf, f


def steady_newton(
    problem: AbstractFitProblem, theta, warm, newton: NewtonOptions = NewtonOptions()
) -> tuple[Steady, NewtonResult]:
    """The steady state at `theta` by damped Newton (`damped_newton`) on the bordered steady
    problem from `warm` (a `State`, `Steady` or `WarmStart`; None: the rest shape). No trajectory
    is run or compiled: a Newton that does not converge gives `ok = False` (and the iterate).
    Not differentiable in theta (`inverse.steady.implicit_steady` is)."""
    theta = jnp.asarray(theta, jnp.float64)
    x0 = as_state(problem, warm)
    name = problem.names[0]
    family = SteadyFamily.create(problem, name, theta, x0, 1.0)
    u0 = family.point(x0, theta[0])
    e_p = jnp.zeros(u0.size).at[-1].set(1.0)
    jf0, _ = linearize(family, u0)
    lin = correct(family, u0, e_p, e_p, jnp.asarray(0.0), jf0, e_p, newton)
    state = family.state(lin.u[:-1])
    ok = lin.newton.converged & jnp.all(jnp.isfinite(state.r)) & jnp.all(jnp.isfinite(state.y))
    st = Steady(
        state=state,
        ok=ok,
        t_final=jnp.asarray(0.0),
        num_steps=jnp.asarray(0),
        residual=lin.observed.rate,
        newton_update=lin.newton.update,
    )
    return st, lin.newton


__all__ = ["Linearization", "correct", "linearize", "steady_newton"]
