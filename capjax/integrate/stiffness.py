r"""How stiff a scene is at its start, and the solver that follows from it.

The explicit Tsit5 is stable for steps $h\lesssim 3.3/\rho$, $\rho$ the spectral radius of the
Jacobian $\partial f/\partial y$; its accuracy alone would let it step by $h_{acc}$. Where
$3.3/\rho \ll h_{acc}$ (an area-incompressible membrane, $C\gtrsim 50$, or a stiff bending mode at
large N) every explicit step is held to the stability limit, and the Rosenbrock–W solver
(`rosenbrock.Ros34PW2`: 4 vector fields a step and a Jacobian every few steps, unconditionally stable)
is the cheaper one.

`spectral_radius` estimates $\rho$ at the rest shape by the power iteration on finite-difference
products $Jv\approx(f(y+\epsilon v)-f(y))/\epsilon$ (`ITERATIONS` vector fields, one compiled program of
the vector field alone). `StiffnessRule` picks Ros34PW2 when $\rho\,h_{acc}>$ `threshold`, with
$h_{acc}=$ `accuracy_step` $\cdot(\mathrm{rtol}/10^{-6})^{1/5}$ the step the explicit solver's accuracy
asks for (its order 5), in the scene's time unit, over the kinematic factor $k_f$ (the shape moves with
$k_f\mathbf u$: in a field scene timed in $t_e$ with $t_H=100\,t_e$ its accuracy step is 100 times longer,
while the charge relaxation keeps $\rho$); the threshold is where the two solvers' costs cross on the
measured matrix (`benchmarks/stiff_solver.py`). A stiff state that carries a membrane charge gets
`rosenbrock.ChargeImplicitRos34PW2` (the charging rows of the Jacobian exact every step).
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from .._checks import check_integer, check_range
from .rosenbrock import ChargeImplicitRos34PW2, Ros34PW2

ITERATIONS = 16


@eqx.filter_jit
def _power_iteration(model, state, iterations: int):
    v0, unravel = ravel_pytree(state)
    f = lambda v: ravel_pytree(model.vector_field(0.0, unravel(v)))[0]  # noqa: E731
    eps = 1e-7 * jnp.maximum(jnp.max(jnp.abs(v0)), 1.0)

    def body(i, carry):
        # one vector field per iteration, f(y) itself at i = 0 (one copy of the vector field in the program)
        v, f0, rho = carry
        first = i == 0
        fz = f(jnp.where(first, v0, v0 + eps * v / jnp.linalg.norm(v)))
        f0 = jnp.where(first, fz, f0)
        jv = (fz - f0) / eps
        return jnp.where(first, v, jv), f0, jnp.where(first, rho, jnp.linalg.norm(jv))

    # a fixed start with every component (the ramp is in no invariant subspace of a capsule's Jacobian)
    start = jnp.linspace(1.0, 2.0, v0.size)
    _, _, rho = jax.lax.fori_loop(0, iterations + 1, body, (start, jnp.zeros_like(v0), jnp.asarray(0.0, v0.dtype)))
    return rho


def spectral_radius(model, state=None, iterations: int = ITERATIONS) -> float:
    r"""An estimate of the spectral radius $\rho$ of $\partial f/\partial y$ at `state` (the rest shape by
    default): the norm growth of the power iteration (a lower bound that converges to $\rho$ from below,
    to ~10 % in 16 iterations on the capsules measured)."""
    check_integer("iterations", iterations, 1, 1000)
    state = model.initial_state() if state is None else state
    # Python floats as arrays: models that differ in parameter values share one compiled program
    model = jax.tree.map(lambda x: jnp.asarray(x) if type(x) is float else x, model)
    return float(_power_iteration(model, state, iterations))


class StiffnessRule(eqx.Module):
    r"""Choose the solver from the stiffness at the start (module docstring): Ros34PW2 where
    $\rho\,h_{acc}>$ `threshold`, Tsit5 otherwise.

    **Fields:** `threshold` (> 0), `accuracy_step` (> 0, in the scene's time unit at rtol = 1e-6)."""

    threshold: float = 3.0
    accuracy_step: float = 0.1

    def __check_init__(self):
        check_range("threshold", self.threshold, 0.0, None, lo_open=True)
        check_range("accuracy_step", self.accuracy_step, 0.0, None, lo_open=True)

    def stiffness(self, rho: float, rtol: float, kinematic_factor: float = 1.0) -> float:
        """$\\rho\\,h_{acc}$: how many explicit stability limits fit in an accuracy-limited step
        ($h_{acc}$ over the kinematic factor $k_f$)."""
        return rho * self.accuracy_step / kinematic_factor * (rtol / 1e-6) ** 0.2

    def choose(
        self, rho: float, rtol: float, kinematic_factor: float = 1.0, charging: bool = False
    ) -> diffrax.AbstractSolver:
        """Tsit5 below the threshold; above it `Ros34PW2`, or `ChargeImplicitRos34PW2` for a state with a
        membrane charge (`charging`)."""
        if self.stiffness(rho, rtol, kinematic_factor) <= self.threshold:
            return diffrax.Tsit5()
        return ChargeImplicitRos34PW2() if charging else Ros34PW2()


__all__ = ["ITERATIONS", "StiffnessRule", "spectral_radius"]
