r"""Damped Newton for $\mathbf F(\mathbf x)=0$, traceable (one `lax.while_loop`).

**Damped Newton** (`damped_newton`): the update $\delta=-J^{-1}\mathbf F$ is cut to the trust
bound $\|\delta\|_\infty\le\Delta$, then halved until the residual norm decreases
(Armijo: $\|\mathbf F(\mathbf x+\alpha\delta)\|_2\le(1-10^{-4}\alpha)\|\mathbf F(\mathbf x)\|_2$);
the Jacobian is kept while the residual falls fast (a chord step) and refreshed otherwise. A
solve that finds no descent is reported (`converged` False), never diverged.

Reference: J. E. Dennis and R. B. Schnabel, Numerical Methods for Unconstrained Optimization
and Nonlinear Equations (SIAM, 1996), section 6.3.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp


class NewtonOptions(eqx.Module):
    """Controls of `damped_newton` (lengths in the unknowns' units, a).

    `max_steps` iterations at most; stop once an accepted update is below `step_tol`; a
    solve is converged where its last update is below `converged_tol`; `trust` bounds
    $\\|\\delta\\|_\\infty$; at most `max_halvings` halvings of a step; the Jacobian is refreshed
    after a step that cut the residual norm by less than the factor `refresh`."""

    max_steps: int = eqx.field(static=True, default=20)
    step_tol: float = eqx.field(static=True, default=1e-10)
    converged_tol: float = eqx.field(static=True, default=1e-7)
    trust: float = eqx.field(static=True, default=0.1)
    max_halvings: int = eqx.field(static=True, default=12)
    refresh: float = eqx.field(static=True, default=0.2)

    def __check_init__(self):
        if not (self.max_steps >= 1 and self.max_halvings >= 0 and self.trust > 0 and 0 < self.refresh <= 1):
            raise ValueError(f"NewtonOptions: max_steps >= 1, max_halvings >= 0, trust > 0, 0 < refresh <= 1: {self}")


class NewtonResult(eqx.Module):
    """What `damped_newton` found: the iterate `x`, its residual `F` (and max |F|), the last
    accepted update (max norm), the iterations, the Jacobians taken, and `converged`."""

    x: jax.Array
    F: jax.Array
    residual: jax.Array
    update: jax.Array
    iterations: jax.Array
    jacobians: jax.Array
    converged: jax.Array


def damped_newton(fun, jac, x0, options: NewtonOptions = NewtonOptions(), jacobian0=None) -> NewtonResult:
    r"""Damped Newton for $\mathbf F(\mathbf x)=0$ (traceable: one `lax.while_loop`).

    $\delta=-J^{-1}\mathbf F$, cut to $\|\delta\|_\infty\le$ `options.trust`, then halved until
    $\|\mathbf F(\mathbf x+\alpha\delta)\|_2\le(1-10^{-4}\alpha)\|\mathbf F(\mathbf x)\|_2$
    (Armijo backtracking; Dennis & Schnabel 1996, section 6.3). $J$ is reused while the residual
    norm falls by at least the factor `options.refresh` per step (a chord step) and taken afresh
    otherwise, and after a failed line search with a stale $J$. A line search that fails with a
    fresh $J$ ends the solve: converged if the update was already below `converged_tol` (the
    round-off floor), else not.

    **Arguments:** `fun(x) -> F`; `jac(x) -> (J, F)`; `x0`; `options`; `jacobian0`: a Jacobian
    to start with (e.g. at a nearby root), else `jac(x0)`.

    **Returns:** a `NewtonResult`."""
    o = options
    if jacobian0 is None:
        j0, f0 = jac(x0)
        n_jac0 = 1
    else:
        j0, f0 = jacobian0, fun(x0)
        n_jac0 = 0
    norm = jnp.linalg.norm

    def line_search(x, f, dx):
        fn = norm(f)

        def more(c):
            k, _, _, ok = c
            return ~ok & (k <= o.max_halvings)

        def body(c):
            k, alpha, _, _ = c
            ft = fun(x + alpha * dx)
            ok = jnp.all(jnp.isfinite(ft)) & (norm(ft) <= (1.0 - 1e-4 * alpha) * fn)
            return k + 1, jnp.where(ok, alpha, 0.5 * alpha), ft, ok

        _, alpha, ft, ok = jax.lax.while_loop(more, body, (0, jnp.asarray(1.0, x.dtype), f, jnp.asarray(False)))
        return alpha, ft, ok

    # carry: iteration, x, F, J, J fresh?, last update, jacobians taken, done, converged
    def body(c):
        i, x, f, j, fresh, _, nj, _, _ = c
        dx = jnp.linalg.solve(j, -f)
        size = jnp.max(jnp.abs(dx))
        good = jnp.all(jnp.isfinite(dx))
        dx = jnp.where(good, dx * jnp.minimum(1.0, o.trust / jnp.where(size > 0, size, 1.0)), 0.0)
        alpha, ft, ok = line_search(x, f, dx)
        ok = ok & good
        upd = jnp.where(ok, alpha * jnp.max(jnp.abs(dx)), jnp.where(good, size, jnp.inf))
        x_new = jnp.where(ok, x + alpha * dx, x)
        f_new = jnp.where(ok, ft, f)
        # refresh the Jacobian after a slow or damped step, or a failure with a stale one
        slow = norm(ft) > o.refresh * norm(f)
        need = ~ok | slow | (alpha < 1.0)
        j_new, f_new, nj = jax.lax.cond(
            need & (i + 1 < o.max_steps) & ~(~ok & fresh),
            lambda: (*jac(x_new), nj + 1),
            lambda: (j, f_new, nj),
        )
        fresh_new = need
        stop_fail = ~ok & fresh  # no descent along a fresh Newton direction
        done = (ok & (upd < o.step_tol)) | stop_fail
        converged = jnp.where(ok, upd < o.converged_tol, size < o.converged_tol)
        return i + 1, x_new, f_new, j_new, fresh_new, upd, nj, done, converged

    def more(c):
        i, *_, done, _ = c
        return (i < o.max_steps) & ~done

    init = (0, x0, f0, j0, jnp.asarray(jacobian0 is None), jnp.asarray(jnp.inf, x0.dtype), n_jac0, False, False)
    i, x, f, _, _, upd, nj, _, converged = jax.lax.while_loop(more, body, init)
    converged = converged & jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(f))
    return NewtonResult(
        x=x,
        F=f,
        residual=jnp.max(jnp.abs(f)),
        update=upd,
        iterations=jnp.asarray(i),
        jacobians=jnp.asarray(nj),
        converged=converged,
    )


__all__ = ["NewtonOptions", "NewtonResult", "damped_newton"]
