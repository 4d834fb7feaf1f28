r"""Forward-mode derivatives of a trajectory with every parameter tangent taken in one pass.

Levenberg–Marquardt (optimistix, `jac="fwd"`) takes the Jacobian of the residuals by
`jax.linearize`. A diffrax solve is a `while_loop`, whose linearisation JAX cannot split
into a primal part and a linear part: the linear map it returns re-runs the whole solve
(primal and tangent) at each application, and LM applies it to materialise the Jacobian and
again for its predicted reduction. `jacobian_in_primal(fn)` gives `fn` a JVP rule that
computes the whole Jacobian $J=\partial f/\partial\theta$ from the primal, all $n_\theta$
tangents batched in one forward-mode pass (`jax.vmap` over `jax.jvp`, i.e. `jax.jacfwd`), and
returns $J\,\dot\theta$. `jax.linearize` then runs the solve once and keeps $J$; each
application of the linear map is a matrix product, and reverse mode (`jax.grad`) transposes
that product, so it costs the same one pass.

The derivative is the one of `jax.jvp(fn)` (same operations, batched), so it is the exact
derivative of the discrete solution, step-size controller included (Griewank & Walther 2008,
*Evaluating Derivatives*, §3 on the forward mode, §15 on derivatives of iterative processes).
Only the first argument is differentiated: the rule raises a `ValueError` at trace time if
any other argument carries a tangent, rather than dropping it.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero
from jaxtyping import Array, Float


def _zero_tangent(x):
    """The zero tangent of an output `x` (float0 for integer and boolean outputs)."""
    x = jnp.asarray(x)
    if jnp.issubdtype(x.dtype, jnp.inexact):
        return jnp.zeros_like(x)
    return np.zeros(x.shape, dtype=jax.dtypes.float0)


def _contract(dtheta: Float[Array, " p"], columns):
    r"""$\sum_i \dot\theta_i\,\partial f/\partial\theta_i$ for one output leaf (columns stacked on axis 0)."""
    if columns.dtype == jax.dtypes.float0:
        return np.zeros(columns.shape[1:], dtype=jax.dtypes.float0)
    return jnp.tensordot(dtheta.astype(columns.dtype), columns, axes=1)


def jacobian_in_primal(fn: Callable) -> Callable:
    r"""`fn(theta, *args)` with a JVP in `theta` that materialises the Jacobian in the primal pass.

    $$\dot f = J\,\dot\theta,\qquad J_{:,i}=\frac{\partial f}{\partial\theta_i}\ \text{(one batched
    forward pass, the primal included)}.$$

    **Arguments:** `fn`, a function of a 1-D array `theta` (the parameters) and further
    arguments (pytrees; their arrays must not be differentiated), returning a pytree.

    **Returns:** a function with the signature and values of `fn`; differentiating it in
    `theta` (jvp, linearize, jacfwd, grad) costs one forward pass with $n_\theta$ tangents.
    Reference: Griewank & Walther (2008), *Evaluating Derivatives*, 2nd ed., §3."""

    @functools.wraps(fn)
    def wrapped(theta, *args):
        theta = jnp.asarray(theta)
        if theta.ndim != 1:
            raise ValueError(f"theta: jacobian_in_primal differentiates a 1-D parameter array, got shape {theta.shape}")
        dynamic, static = eqx.partition(args, eqx.is_array)

        @jax.custom_jvp
        def f(q, dyn):
            return fn(q, *eqx.combine(dyn, static))

        def f_jvp(primals, tangents):
            q, dyn = primals
            dq, ddyn = tangents
            if not all(isinstance(t, SymbolicZero) for t in jax.tree.leaves(ddyn)):
                raise ValueError(
                    "args: jacobian_in_primal differentiates its first argument (theta) only; "
                    "another argument carries a tangent"
                )
            basis = jnp.eye(q.size, dtype=q.dtype)
            g = lambda z: fn(z, *eqx.combine(dyn, static))  # noqa: E731
            out, cols = jax.vmap(lambda e: jax.jvp(g, (q,), (e,)), out_axes=(None, 0))(basis)
            if isinstance(dq, SymbolicZero):
                return out, jax.tree.map(_zero_tangent, out)
            return out, jax.tree.map(functools.partial(_contract, dq), cols)

        f.defjvp(f_jvp, symbolic_zeros=True)
        return f(theta, dynamic)

    return wrapped


__all__ = ["jacobian_in_primal"]
