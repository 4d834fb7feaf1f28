r"""How the steady shape is differentiated in the parameters: the derivative method as an object.

* `ImplicitSteady()` (the default): `capjax.simulate` to the steady-state event (not
  differentiated), then Newton on the steady problem and the implicit-function derivative
  (`inverse.steady.implicit_steady`); the only method with continuation (`warm=WarmStart(...)`).
* `ForwardTrajectory()`: differentiate through the diffrax trajectory in forward mode
  (`diffrax.ForwardMode`, the natural choice for a Jacobian with two columns), both tangents
  in one pass whose Jacobian `jax.linearize` keeps (`inverse.tangents.jacobian_in_primal`).
* `ReverseTrajectory()`: through the trajectory in reverse mode (`RecursiveCheckpointAdjoint`).

`steady_state(scene, theta, method)` returns the steady meridian by the chosen method,
`shape_residuals` its misfit against an observation. A forward solve that does not reach a
steady state gives the constant residual `FAILED_RESIDUAL`, so that Levenberg–Marquardt
rejects the step and shrinks its trust region instead of crashing.

The names `"implicit"`, `"forward"`, `"reverse"` belong to the edge (a command line, the
`method` of a results file): `derivative_from_name` turns one into its object, once.
"""

import abc
from collections.abc import Callable
from typing import ClassVar

import diffrax
import equinox as eqx
import jax.numpy as jnp
from equinox import AbstractClassVar

from capjax.cache import SOURCES, StoredFunction

from . import misfit as _misfit
from .problems import AbstractFitProblem
from .steady import Steady, WarmStart, implicit_steady, trajectory_steady
from .tangents import jacobian_in_primal

FAILED_RESIDUAL = 1.0e3  # residual (in noise units) returned where the forward solve failed


class AbstractDerivative(eqx.Module):
    """A way to differentiate the steady state in theta. Final subclasses set `name` (the edge
    name, written as a result's `method`) and `lm_jacobian` (how Levenberg–Marquardt takes the
    Jacobian of the residuals: "fwd" or "bwd"), and define `steady`."""

    name: AbstractClassVar[str]
    lm_jacobian: AbstractClassVar[str]

    @abc.abstractmethod
    def steady(self, scene: AbstractFitProblem, theta, warm: WarmStart | None = None) -> Steady:
        """The steady state at `theta`, differentiable in `theta` by this method."""


class ImplicitSteady(AbstractDerivative):
    """Newton-polished steady state, differentiated by the implicit function theorem."""

    name: ClassVar[str] = "implicit"
    lm_jacobian: ClassVar[str] = "fwd"

    def steady(self, scene: AbstractFitProblem, theta, warm: WarmStart | None = None) -> Steady:
        return implicit_steady(scene, theta, warm)


class AbstractTrajectoryDerivative(AbstractDerivative):
    """Differentiate through the diffrax trajectory with the adjoint of `adjoint()`."""

    @abc.abstractmethod
    def adjoint(self) -> diffrax.AbstractAdjoint:
        """The diffrax adjoint of the trajectory."""

    @abc.abstractmethod
    def tangents(self, solve: Callable) -> Callable:
        """`solve(theta, scene)` as `steady` differentiates it (`inverse.tangents.jacobian_in_primal`
        for forward mode, unchanged for reverse mode)."""

    def steady(self, scene: AbstractFitProblem, theta, warm: WarmStart | None = None) -> Steady:
        if warm is not None:
            raise ValueError(f"warm: only method 'implicit' uses a warm start, got method {self.name!r}")
        adjoint = self.adjoint()
        return self.tangents(lambda th, sc: trajectory_steady(sc, th, adjoint))(theta, scene)


class ForwardTrajectory(AbstractTrajectoryDerivative):
    """Forward mode through the trajectory (`diffrax.ForwardMode`)."""

    name: ClassVar[str] = "forward"
    lm_jacobian: ClassVar[str] = "fwd"

    def adjoint(self) -> diffrax.AbstractAdjoint:
        return diffrax.ForwardMode()

    def tangents(self, solve: Callable) -> Callable:
        # all parameter tangents in one pass, the Jacobian kept by jax.linearize (LM applies it twice
        # a step; a solve's linearisation would re-run the trajectory each time)
        return jacobian_in_primal(solve)


class ReverseTrajectory(AbstractTrajectoryDerivative):
    """Reverse mode through the trajectory (`diffrax.RecursiveCheckpointAdjoint`)."""

    name: ClassVar[str] = "reverse"
    lm_jacobian: ClassVar[str] = "bwd"

    def adjoint(self) -> diffrax.AbstractAdjoint:
        return diffrax.RecursiveCheckpointAdjoint()

    def tangents(self, solve: Callable) -> Callable:
        return solve


DERIVATIVES = {c.name: c for c in (ImplicitSteady, ForwardTrajectory, ReverseTrajectory)}


def derivative_from_name(name: str) -> AbstractDerivative:
    """The derivative method a command line or a results file names ("implicit", "forward", "reverse")."""
    if name not in DERIVATIVES:
        raise ValueError(f"method: must be one of {tuple(DERIVATIVES)}, got {name!r}")
    return DERIVATIVES[name]()


def checked_derivative(method) -> AbstractDerivative:
    """`method` if it is a derivative method object, else a TypeError that names them."""
    if not isinstance(method, AbstractDerivative):
        raise TypeError(
            f"method: a derivative method ({', '.join(f'{c.__name__}()' for c in DERIVATIVES.values())}), "
            f"got {method!r}; a name goes through derivative_from_name"
        )
    return method


def steady_state(
    scene: AbstractFitProblem, theta, method: AbstractDerivative = ImplicitSteady(), warm: WarmStart | None = None
) -> Steady:
    """The steady shape at physical parameters `theta`, differentiable in `theta` by `method`.

    `warm` (`ImplicitSteady` only): a steady state at nearby parameters. Newton starts from
    it (continuation: about 1/20 of a trajectory's cost) and the trajectory from the rest
    shape is run only where Newton does not converge. Continuation follows the branch of the
    warm state; `steady_growth_rate` tells whether that branch is stable."""
    return checked_derivative(method).steady(scene, jnp.asarray(theta, dtype=jnp.float64), warm)


def shape_residuals(
    scene: AbstractFitProblem, obs, theta, method: AbstractDerivative = ImplicitSteady(), warm: WarmStart | None = None
):
    """(residual vector, Steady) of the steady shape at `theta` against `obs` (an `Observation`
    or `misfit.ObservedPoints`); a failed solve gives
    the constant `FAILED_RESIDUAL` (zero derivative), so an optimiser rejects the step."""
    st = steady_state(scene, theta, method, warm)
    r = jnp.where(st.ok, st.r, jnp.asarray(scene.rest_r))
    y = jnp.where(st.ok, st.y, jnp.asarray(scene.rest_y))
    rho = _misfit.observation_residuals(r, y, obs)
    rho = jnp.where(st.ok & jnp.all(jnp.isfinite(rho)), rho, FAILED_RESIDUAL)
    return rho, st


# inverse's programs are kept across processes (`capjax.cache.StoredFunction`) with inverse's
# source in their key, as capjax's are with capjax's
STORED_SOURCES = (*SOURCES, "inverse")


def _steady_implicit(scene: AbstractFitProblem, theta, warm: WarmStart | None = None) -> Steady:
    return steady_state(scene, theta, ImplicitSteady(), warm)


steady_jit = StoredFunction(_steady_implicit, "inverse.derivative.steady_jit", sources=STORED_SOURCES)
steady_jit.__doc__ = """`steady_state` by `ImplicitSteady`, compiled once per scene structure and kept across
processes (`capjax.cache.StoredFunction`): `steady_jit(scene, theta, warm=None) -> Steady`."""


__all__ = [
    "AbstractDerivative",
    "AbstractTrajectoryDerivative",
    "DERIVATIVES",
    "STORED_SOURCES",
    "FAILED_RESIDUAL",
    "ForwardTrajectory",
    "ImplicitSteady",
    "ReverseTrajectory",
    "checked_derivative",
    "derivative_from_name",
    "shape_residuals",
    "steady_jit",
    "steady_state",
]
