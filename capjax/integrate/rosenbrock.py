r"""A Rosenbrock–W solver that keeps its Jacobian across steps: stiff membranes at a few vector fields a step.

An implicit Runge–Kutta step (diffrax's `Kvaerno5`) solves a nonlinear system per stage by Newton's
method and forms and factorises the dense Jacobian of the whole state every step; for a capsule
the Jacobian is $n\approx 2N$ Jacobian-vector products of the boundary-integral vector field, which
is what made the stiff path 90 times dearer than Tsit5. A Rosenbrock–W method is linearly implicit:
each stage is one linear solve with $W=I-h\gamma A$,

$$(I-h\gamma A)\,k_i=h\,f\Big(t_0+\alpha_ih,\;y_0+\sum_{j<i}\alpha_{ij}k_j\Big)
+hA\sum_{j<i}\gamma_{ij}k_j+h^2\gamma_i\,b,\qquad y_1=y_0+\sum_ib_ik_i,$$

and a *W*-method keeps its order for **any** matrix $A$ (and any $b$ in place of $\partial f/\partial t$):
the exact Jacobian only buys stability. So the Jacobian $A=\partial f/\partial y$ (with $b=\partial f/\partial t$,
one column more) is formed by one-sided differences, $n+2$ vector fields in one batch (a Jacobian-vector
product of the boundary integrals costs ~7 vector fields, `jax.jacfwd` ~500 at N = 32), and only every
`refresh_every` accepted steps, or at once when a step taken with an older Jacobian fails the error test
by more than `retry_above` (it is then retried with the fresh one in the same call: a stale Jacobian's
instability shows as an error far above the tolerance; a step merely too long is left to the step-size
controller). A step then costs 4 vector fields, one $LU$ of an $n\times n$ matrix and a few products.

Scheme: ROS34PW2 of Rang & Angermann (2005), 4 stages, order 3 for any $A$, embedded order 2,
stiffly accurate and L-stable with the exact Jacobian, with its third-order dense output
(coefficients as published in PETSc's `TSROSWRA34PW2`).

Reference: J. Rang and L. Angermann, *New Rosenbrock W-methods of order 3 for partial differential
algebraic equations of index 1*, BIT Numer. Math. 45 (2005) 761–787; E. Hairer and G. Wanner,
*Solving Ordinary Differential Equations II*, §IV.7 (W-methods, eq. 7.4').
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, Bool, Float, Int, PyTree

from .._checks import check_integer, check_range

# ROS34PW2 (Rang & Angermann 2005, Table 4.2; PETSc TSROSWRA34PW2): alpha_ij, gamma_ij (gamma on the diagonal)
GAMMA = 4.3586652150845900e-01
ALPHA = np.array(
    [
        [0.0, 0.0, 0.0, 0.0],
        [8.7173304301691801e-01, 0.0, 0.0, 0.0],
        [8.4457060015369423e-01, -1.1299064236484185e-01, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ]
)
GAMMA_LOWER = np.array(  # strictly below the diagonal
    [
        [0.0, 0.0, 0.0, 0.0],
        [-8.7173304301691801e-01, 0.0, 0.0, 0.0],
        [-9.0338057013044082e-01, 5.4180672388095326e-02, 0.0, 0.0],
        [2.4212380706095346e-01, -1.2232505839045147e00, 5.4526025533510214e-01, 0.0],
    ]
)
B = np.array([2.4212380706095346e-01, -1.2232505839045147e00, 1.5452602553351020e00, 4.3586652150845900e-01])
B_EMBEDDED = np.array([3.7810903145819369e-01, -9.6042292212423178e-02, 5.0e-01, 2.1793326075422950e-01])
# dense output: y(t0 + theta h) = y0 + sum_i (sum_j DENSE[i, j] theta^(j+1)) k_i (equals B at theta = 1)
DENSE = np.array(
    [
        [1.0564298455794094, -1.3864882699759573, 0.5721822314575016],
        [2.296429974281067, -8.262611700275677, 4.742931142090097],
        [-1.307599564525376, 7.250979895056055, -4.398120075195578],
        [-1.045260255335102, 2.398120075195581, -0.9169932983520199],
    ]
)
STAGES = 4
# the finite-difference step of the Jacobian, relative to max(|z|, 1): ~sqrt of the float64 epsilon
FD_STEP = 1.5e-8
NODES = ALPHA.sum(axis=1)  # alpha_i: the stage times
GAMMA_SUMS = GAMMA_LOWER.sum(axis=1) + GAMMA  # gamma_i: the weights of df/dt


class RosenbrockInterpolation(diffrax.AbstractLocalInterpolation):
    """The scheme's third-order dense output over one step."""

    t0: Float[Array, ""]
    t1: Float[Array, ""]
    y0: PyTree[Array]
    k: PyTree[Array]  # the stages, each leaf with a leading axis of STAGES

    def evaluate(self, t0, t1=None, left: bool = True):
        del left
        if t1 is not None:
            return jax.tree.map(lambda a, b: a - b, self.evaluate(t1), self.evaluate(t0))
        theta = (t0 - self.t0) / (self.t1 - self.t0)
        weights = jnp.asarray(DENSE) @ jnp.stack([theta, theta**2, theta**3])
        return jax.tree.map(lambda y, k: y + jnp.tensordot(weights, k, axes=1), self.y0, self.k)


class JacobianState(eqx.Module):
    """What a step passes to the next: the Jacobian $A=\\partial f/\\partial y$ and $b=\\partial f/\\partial t$
    (on the flattened state), the accepted steps since they were formed, and how many were formed."""

    jac: Float[Array, "n n"]
    dfdt: Float[Array, " n"]
    age: Int[Array, ""]
    formed: Int[Array, ""]


def _rms(x):
    return jnp.sqrt(jnp.mean(x**2))


class AbstractRosenbrockW(diffrax.AbstractAdaptiveSolver):
    """The ROS34PW2 W-method with its Jacobian kept across steps (module docstring); the final classes say
    which block of the Jacobian, if any, is formed anew at every step."""

    refresh_every: eqx.AbstractVar[int]
    retry_above: eqx.AbstractVar[float]
    rtol: eqx.AbstractVar[float]
    atol: eqx.AbstractVar[float]

    term_structure: ClassVar = diffrax.ODETerm
    interpolation_cls: ClassVar = RosenbrockInterpolation

    def __check_init__(self):
        check_integer("refresh_every", self.refresh_every, 1, 10**6)
        check_range("retry_above", self.retry_above, 1.0, None)
        check_range("rtol", self.rtol, 1e-14, 1.0)
        check_range("atol", self.atol, 0.0, 1.0, lo_open=True)

    def order(self, terms) -> int:
        return 3

    def error_order(self, terms) -> float:
        return 3.0  # the embedded pair's orders 3 and 2: min + 1

    def init(self, terms, t0, t1, y0, args) -> JacobianState:
        v0 = ravel_pytree(y0)[0]
        # too old to use: the first step forms the Jacobian
        return JacobianState(
            jnp.zeros((v0.size, v0.size), v0.dtype), jnp.zeros_like(v0), jnp.asarray(self.refresh_every), jnp.asarray(0)
        )

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)


class Ros34PW2(AbstractRosenbrockW):
    r"""Rang & Angermann's ROS34PW2 Rosenbrock–W method, its Jacobian kept across steps (module docstring).

    **Fields:**

    - `refresh_every`: accepted steps between Jacobians, in [1, 10⁶]; it bounds how stale a Jacobian that
      keeps passing may get.
    - `retry_above`: a step taken with an older Jacobian whose scaled error (the controller's RMS norm) is
      above this, >= 1, is retried at once with a fresh one. The defaults (50, 4) cost the fewest vector
      fields on the measured matrix (`benchmarks/reports/stiff_solver.md`): 1 retried every borderline step
      (55 Jacobians in 248 steps on the main job against 8 in 402).
    - `rtol`, `atol`: the error test of that retry, the step-size controller's (`SolveOptions` sets them).

    For ODE terms (`diffrax.ODETerm`) of array-pytree states; the Jacobian is dense, for states of up to a few
    hundred unknowns (a capsule at N <= 128). Differentiable: the Jacobian is held constant under
    differentiation (a W-method's order does not depend on it)."""

    refresh_every: int = 50
    retry_above: float = 4.0
    rtol: float = 1e-6
    atol: float = 1e-8

    def step(self, terms, t0, t1, y0, args, solver_state: JacobianState, made_jump):
        return _w_step(self, terms, t0, t1, y0, args, solver_state, made_jump)


def membrane_charge(state):
    """The membrane charge of a capsule's state (`capsule.State.charge`; None without one)."""
    return state.charge


def block_index(y: PyTree[Array], select: Callable[[PyTree], PyTree]) -> Int[np.ndarray, " m"]:
    """The positions in `ravel_pytree(y)` of the leaves of `select(y)` (a sub-pytree of `y`'s own leaves)."""
    leaves = jax.tree.leaves(y)
    chosen = {id(x) for x in jax.tree.leaves(select(y))}
    ends = np.cumsum([0] + [int(np.size(x)) for x in leaves])
    parts = [np.arange(ends[i], ends[i + 1]) for i, x in enumerate(leaves) if id(x) in chosen]
    return np.concatenate(parts) if parts else np.zeros(0, dtype=int)


class ChargeImplicitRos34PW2(AbstractRosenbrockW):
    r"""ROS34PW2 with the charging rows of its Jacobian exact at every step, the shape's rows kept across steps.

    In a field scene the membrane charge $c$ relaxes on the Maxwell–Wagner time ($t_{MW}=0.25\,t_e$ at
    $\sigma_r=10$) while the shape moves on $t_H$: the charge is nearly slaved to the shape,
    $c\approx c^*(\mathbf x)$, a singularly perturbed system. At fixed shape the charging law is linear,
    $\dot c=M(\mathbf x)\,c+g(\mathbf x)E_0$ (`electrostatics.charging`). In a W-stage the fast rows
    $(I-h\gamma A_{c\cdot})k=\ldots$ with $h\|M\|\gg1$ act as the linearised constraint that puts $c$ on
    its slow manifold; with a stale $A_{c\cdot}$ taken at another shape the stage misses it by
    $\sim M^{-1}(A_{c\cdot}-\partial\dot c/\partial\mathbf y)k$, which the error estimate sees, and the
    step is cut to where that is within the tolerance. Here the rows
    $A_{c\cdot}=[\partial\dot c/\partial\mathbf x,\ \partial\dot c/\partial c]$ are formed exactly by
    forward mode at the start of every step (a Jacobian of the charging law alone: the boundary integrals
    of the flow are not in it), the shape's rows as in `Ros34PW2`. It stays a W-method of order 3 for any
    $A$; for the charge it is ROS34PW2 with its exact Jacobian (L-stable, stiffly accurate).

    **Fields:** as `Ros34PW2`, and

    - `fast`: the state's stiff sub-pytree whose rows are exact (the membrane charge by default,
      `membrane_charge`; a state whose `fast` part is None is stepped as by `Ros34PW2`);
    - `rows_every`: accepted steps between exact rows, in [1, 10⁶] (kept in between; formed anew on a retry and
      with every full Jacobian). The rows cost ~20 vector fields at N = 24 (forward mode through the
      Laplace operators), five times a step's 4: the default 10 is the cheapest measured on the DC scene
      (1, 5, 10 measured, `benchmarks/reports/stiff_solver.md`).

    A non-finite charging Jacobian at an accepted state (no step size can cure it) ends the solve with
    `diffrax.RESULTS.singular` (`Status.solver_failure`), the last state kept as the final one.

    Reference: Hairer & Wanner II §IV.7 (W-methods: order for any $A$, stability where $A$ is the Jacobian)
    and §VI.3 (Rosenbrock methods for singular perturbation problems); Rang & Angermann (2005)."""

    refresh_every: int = 50
    retry_above: float = 4.0
    rtol: float = 1e-6
    atol: float = 1e-8
    fast: Callable[[PyTree], PyTree] = eqx.field(static=True, default=membrane_charge)
    rows_every: int = 10

    def __check_init__(self):
        check_integer("rows_every", self.rows_every, 1, 10**6)

    def step(self, terms, t0, t1, y0, args, solver_state: JacobianState, made_jump):
        if self.fast(y0) is None:
            return _w_step(self, terms, t0, t1, y0, args, solver_state, made_jump)
        rows = block_index(y0, self.fast)
        columns = np.arange(ravel_pytree(y0)[0].size)
        return _w_step(self, terms, t0, t1, y0, args, solver_state, made_jump, rows, columns, self.rows_every)


def _contiguous(index) -> bool:
    return bool(index.size) and bool(np.all(np.diff(index) == 1))


def _take(v, index):
    # a slice where it can be one: the compiler drops what only the other components need (a gather keeps all)
    return v[int(index[0]) : int(index[-1]) + 1] if _contiguous(index) else v[index]


def _put(v, index, c):
    if _contiguous(index):
        return jnp.concatenate([v[: int(index[0])], c, v[int(index[-1]) + 1 :]])
    return v.at[index].set(c)


def _w_step(
    solver, terms, t0, t1, y0, args, solver_state: JacobianState, made_jump, rows=None, columns=None, block_every=1
):
    """One ROS34PW2 step with the kept Jacobian (module docstring); `rows`, `columns`: the flattened state's
    components whose block of the Jacobian is formed exactly by forward mode every `block_every` accepted steps
    (None: none; `columns` None: the same as `rows`)."""
    v0, unravel = ravel_pytree(y0)
    dtype = v0.dtype
    n = v0.size
    h = t1 - t0

    def f(t, v):
        return ravel_pytree(terms.vf(t, unravel(v), args))[0]

    def jacobian():
        # [df/dt, df/dy] at (t0, y0) by one-sided differences: f at z0 and at its n + 1 displacements in one
        # batch (a W-method needs no exact Jacobian; a Jacobian-vector product of the boundary integrals
        # costs ~7 vector fields)
        z0 = jnp.concatenate([jnp.reshape(t0, (1,)).astype(dtype), v0])
        steps = FD_STEP * jnp.maximum(jnp.abs(z0), 1.0)
        points = jnp.concatenate([z0[None], z0 + jnp.diag(steps)])
        fz = jax.vmap(lambda z: f(z[0], z[1:]))(points)
        full = jax.lax.stop_gradient((fz[1:] - fz[0]) / steps[:, None]).T
        return full[:, 1:], full[:, 0]

    def attempt(jac, dfdt):
        lu = jsl.lu_factor(jnp.eye(n, dtype=dtype) - (h * GAMMA) * jac)
        alpha, gamma = jnp.asarray(ALPHA, dtype), jnp.asarray(GAMMA_LOWER, dtype)
        nodes, gamma_sums = jnp.asarray(NODES, dtype), jnp.asarray(GAMMA_SUMS, dtype)

        def stage(i, k):
            rhs = (
                h * f(t0 + nodes[i] * h, v0 + alpha[i] @ k)
                + h * (jac @ (gamma[i] @ k))
                + (h * h * gamma_sums[i]) * dfdt
            )
            return k.at[i].set(jsl.lu_solve(lu, rhs))

        k = jax.lax.fori_loop(0, STAGES, stage, jnp.zeros((STAGES, n), dtype))
        v1 = v0 + jnp.asarray(B, dtype) @ k
        err = jnp.asarray(B - B_EMBEDDED, dtype) @ k
        return k, v1, err

    # the exact block at (t0, y0), every `block_every` accepted steps and on every retry: forward mode on its
    # columns (what the rest of the vector field computes from them only is dead code to the compiler)
    block = None
    cols = rows if columns is None else columns
    due = jnp.asarray(False)
    if rows is not None and cols is not None and rows.size:
        sub = lambda c: _take(f(t0, _put(v0, cols, c)), rows)  # noqa: E731

        def exact_block():
            return jax.lax.stop_gradient(jax.jacfwd(sub)(_take(v0, cols)))

        due = (solver_state.age % block_every == 0) | made_jump | (solver_state.age >= solver.refresh_every)
        block = jax.lax.cond(due, exact_block, lambda: solver_state.jac[np.ix_(rows, cols)])

    def passes(v1, err) -> Bool[Array, ""]:
        scale = solver.atol + solver.rtol * jnp.maximum(jnp.abs(v0), jnp.abs(v1))
        return _rms(err / scale) <= solver.retry_above  # the PID controller's norm (RMS)

    stale = (solver_state.age >= solver.refresh_every) | made_jump

    def tries(i, carry):
        jac, dfdt, fresh, formed, done, k, v1, err = carry

        def go():
            refresh = ~fresh & ((i > 0) | stale)
            j, b = jax.lax.cond(refresh, jacobian, lambda: (jac, dfdt))
            if block is not None and rows is not None and cols is not None:
                # a retry forms the block anew where it was kept from an earlier step
                now = jax.lax.cond((i > 0) & ~due, exact_block, lambda: block)
                j = j.at[np.ix_(rows, cols)].set(now)
            k_, v1_, err_ = attempt(j, b)
            now_fresh = fresh | refresh
            # done when it passes, or when it failed with a fresh Jacobian (a too long step: the controller's)
            return j, b, now_fresh, formed + refresh, passes(v1_, err_) | now_fresh, k_, v1_, err_

        return jax.lax.cond(done, lambda: carry, go)

    zeros = jnp.zeros(n, dtype)
    init = (
        solver_state.jac,
        solver_state.dfdt,
        jnp.asarray(False),
        solver_state.formed,
        jnp.asarray(False),
        jnp.zeros((STAGES, n), dtype),
        zeros,
        zeros,
    )
    jac, dfdt, fresh, formed, _, k, v1, err = jax.lax.fori_loop(0, 2, tries, init)
    age = jnp.where(fresh, 0, solver_state.age) + 1
    result = diffrax.RESULTS.successful
    if block is not None:
        # a non-finite exact block at an accepted state: no shorter step helps; the step is "accepted" (zero
        # error) on the state it started from, so the solve ends there with the named result
        broken = ~jnp.all(jnp.isfinite(block))
        v1 = jnp.where(broken, v0, v1)
        err = jnp.where(broken, 0.0, err)
        k = jnp.where(broken, 0.0, k)
        result = diffrax.RESULTS.where(broken, diffrax.RESULTS.singular, result)  # pyright: ignore[reportArgumentType]
    y1 = unravel(v1)
    dense_info = dict(y0=y0, k=jax.vmap(unravel)(k))
    return (
        y1,
        unravel(err),
        dense_info,
        JacobianState(jac, dfdt, age, formed),
        result,
    )


__all__ = [
    "AbstractRosenbrockW",
    "ChargeImplicitRos34PW2",
    "JacobianState",
    "Ros34PW2",
    "RosenbrockInterpolation",
    "block_index",
    "membrane_charge",
]
