r"""How a solve is carried out: the solver, its tolerances, the stopping events' limits.

One `SolveOptions` is accepted by `simulate`, by the segments of `capjax run`, and by the fits
and designs of `inverse`, instead of the same dozen keywords passed through every layer
(diffrax passes `PIDController(rtol=...)` and `SaveAt(...)` the same way). The solver is a
diffrax solver instance, or a `stiffness.StiffnessRule` that picks one per model from its stiffness
at the start (`SolveOptions.resolve`); the names of the TOML/CLI edge (`"auto"`, `"tsit5"`,
`"ros34pw2"`, `"ros34pw2_charge"`, `"kvaerno5"`, `"euler"`) become one through `solver_from_name`.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._checks import check_integer, check_range
from .events import VOLUME_LIMIT
from .rosenbrock import AbstractRosenbrockW, ChargeImplicitRos34PW2, Ros34PW2, membrane_charge
from .stiffness import StiffnessRule, spectral_radius

# the names the scene files and the command line accept, and the solver each stands for
SOLVERS = {
    "tsit5": diffrax.Tsit5,
    "ros34pw2": Ros34PW2,
    "ros34pw2_charge": ChargeImplicitRos34PW2,
    "kvaerno5": diffrax.Kvaerno5,
    "euler": diffrax.Euler,
}
# vector-field evaluations per step counted for each solver (its explicit stages; an implicit
# solver's Newton iterations come on top)
_STAGES = {diffrax.Tsit5: 6, Ros34PW2: 4, ChargeImplicitRos34PW2: 4, diffrax.Kvaerno5: 5, diffrax.Euler: 1}
# the largest step budget: beyond it a run is hours of steps of a collapsed step size
MAX_STEPS = 10**9


# the edge name of the choice by stiffness (`StiffnessRule`)
AUTO = "auto"


def solver_from_name(name: str) -> diffrax.AbstractSolver | StiffnessRule:
    """The diffrax solver a scene file or the command line names (`"auto"`: the choice by stiffness)."""
    if name == AUTO:
        return StiffnessRule()
    if name not in SOLVERS:
        raise ValueError(f"solver: must be one of {(AUTO, *SOLVERS)}, got {name!r}")
    return SOLVERS[name]()


def solver_name(solver: diffrax.AbstractSolver | StiffnessRule) -> str:
    """The edge name of `solver` (its class name in lower case for a solver without one)."""
    if isinstance(solver, StiffnessRule):
        return AUTO
    for name, cls in SOLVERS.items():
        if type(solver) is cls:
            return name
    return type(solver).__name__.lower()


def stages(solver: diffrax.AbstractSolver) -> int:
    """Nominal vector-field evaluations per step: the explicit stages (a Butcher tableau's
    stages less the first-same-as-last one for a solver not in the table)."""
    if type(solver) in _STAGES:
        return _STAGES[type(solver)]
    tableau = getattr(solver, "tableau", None)
    return 1 if tableau is None else len(tableau.c)


class FirstStepPID(diffrax.PIDController):
    """diffrax's PID controller that takes its first step from `first_step` (an array, traced
    like any other argument) instead of diffeqsolve's `dt0`. Passing `dt0=None` to
    diffeqsolve leaves no traced trace-time check in the program, hence no host callback,
    so the compiled solve can be kept in JAX's persistent compilation cache."""

    first_step: Float[Array, ""] = eqx.field(kw_only=True)

    def init(self, terms, t0, t1, y0, dt0, args, func, error_order):
        del dt0
        return super().init(terms, t0, t1, y0, self.first_step, args, func, error_order)


class SolveOptions(eqx.Module):
    r"""The solver and the limits of one solve.

    **Fields:**

    - `solver`: a diffrax solver (`diffrax.Tsit5()`, explicit adaptive, the default;
      `Ros34PW2()`, the Rosenbrock–W solver for stiff membranes, its Jacobian kept across steps;
      `ChargeImplicitRos34PW2()`, the same with the charging block of the Jacobian exact every step (a field
      scene whose charge relaxes much faster than the shape moves);
      `diffrax.Kvaerno5()`, implicit with Newton iterations; `diffrax.Euler()`, the paper's
      fixed-step scheme, kept as a baseline), or a `StiffnessRule` (`"auto"`), which `resolve` turns
      into one of the first three for a given model. A non-adaptive solver steps by `dt0`.
    - `rtol`, `atol`: the PID step-size controller's tolerances.
    - `dt0`: the first step (default $10^{-3}t_1$), or the fixed step of a non-adaptive solver.
    - `max_steps`: the step budget, in [1, `MAX_STEPS`].
    - `steady_tol`: the steady-state stop, $\max|\dot{\mathbf x}|<$ `steady_tol` (every rate, the
      membrane charge's included); None drops it (gradients at a fixed time).
    - `pole_gap`, `spacing_ratio`, `volume_limit`: the failure events' limits (`events`): the
      poles' distance in $a$ and the smallest over the mean node spacing, in [0, 1]; the relative
      volume drift, in (0, 1].
    """

    solver: diffrax.AbstractSolver | StiffnessRule = diffrax.Tsit5()
    rtol: float = 1e-6
    atol: float = 1e-8
    dt0: float | None = None
    max_steps: int = 20000
    steady_tol: float | None = 1e-6
    pole_gap: float = 0.05
    spacing_ratio: float = 0.05
    volume_limit: float = VOLUME_LIMIT

    def __check_init__(self):
        if not isinstance(self.solver, (diffrax.AbstractSolver, StiffnessRule)):
            raise TypeError(
                f"solver: must be a diffrax solver (e.g. diffrax.Tsit5()) or a StiffnessRule, got {self.solver!r}; "
                f"names {(AUTO, *SOLVERS)} go through solver_from_name"
            )
        check_range("rtol", self.rtol, 1e-14, 1.0)
        check_range("atol", self.atol, 0.0, 1.0, lo_open=True)
        check_integer("max_steps", self.max_steps, 1, MAX_STEPS)
        if self.dt0 is not None:
            check_range("dt0", self.dt0, 0.0, None, lo_open=True)
        if self.steady_tol is not None:
            check_range("steady_tol", self.steady_tol, 0.0, None, lo_open=True)
        check_range("pole_gap", self.pole_gap, 0.0, 1.0)
        check_range("spacing_ratio", self.spacing_ratio, 0.0, 1.0)
        check_range("volume_limit", self.volume_limit, 0.0, 1.0, lo_open=True)
        if not self.adaptive and self.dt0 is None:
            raise ValueError("dt0: the fixed-step Euler baseline needs an explicit time step")

    def resolve(self, model, state=None) -> tuple["SolveOptions", float | None]:
        """These options with the solver `StiffnessRule` chooses for `model` (from its Jacobian's spectral
        radius at `state`, the rest shape by default), and that estimate; unchanged (and None) for a given
        solver. Call it outside any trace: the estimate is a compiled program of its own."""
        if not isinstance(self.solver, StiffnessRule):
            return self, None
        rho = spectral_radius(model, state)
        state = model.initial_state() if state is None else state
        k_f = float(getattr(model, "kinematic_factor", 1.0))
        solver = self.solver.choose(rho, self.rtol, k_f, charging=membrane_charge(state) is not None)
        return eqx.tree_at(lambda o: o.solver, self, solver), rho

    def _concrete(self) -> diffrax.AbstractSolver:
        if isinstance(self.solver, StiffnessRule):
            raise ValueError("solver: 'auto' is chosen per model: call options.resolve(model) before solving")
        return self.solver

    @property
    def configured_solver(self) -> diffrax.AbstractSolver:
        """The solver as the solve uses it: a Rosenbrock–W solver's retry test takes the controller's tolerances."""
        solver = self._concrete()
        if isinstance(solver, AbstractRosenbrockW):
            return eqx.tree_at(lambda s: (s.rtol, s.atol), solver, (self.rtol, self.atol))
        return solver

    @property
    def adaptive(self) -> bool:
        # the solvers a StiffnessRule chooses from are adaptive
        return isinstance(self.solver, (diffrax.AbstractAdaptiveSolver, StiffnessRule))

    @property
    def stages(self) -> int:
        return stages(self._concrete())

    @property
    def solver_name(self) -> str:
        return solver_name(self.solver)

    def controller(self, first_step=None) -> diffrax.AbstractStepSizeController:
        """A PID controller for an adaptive solver (`FirstStepPID` when given the `first_step`),
        constant steps otherwise."""
        if not self.adaptive:
            return diffrax.ConstantStepSize()
        if first_step is None:
            return diffrax.PIDController(rtol=self.rtol, atol=self.atol)
        return FirstStepPID(rtol=self.rtol, atol=self.atol, first_step=jnp.asarray(first_step))


__all__ = ["AUTO", "MAX_STEPS", "SOLVERS", "FirstStepPID", "SolveOptions", "solver_from_name", "solver_name", "stages"]
