r"""The steady state of a fit problem and its derivative in the parameters.

`implicit_steady(scene, theta, warm)` returns the steady meridian, differentiable in theta:
`capjax.simulate` to the steady-state event (not differentiated), then Newton on the steady
problem $\mathbf f(\mathbf x;\theta)=0$ and the implicit-function derivative
$\tilde J\,d\mathbf c/d\theta=-\partial_\theta\mathbf f$ (a `jax.custom_jvp`: forward and reverse
mode). The steady problem is singular (pole radii, axial translation, conserved volume,
filter-damped modes); `SpectralGauge` explains the coordinates and the volume border that
make it regular. A Moore–Penrose pseudo-inverse of the raw Jacobian is *not* the answer
(tried: dD/dCa_f off by a factor 3.6; the Jacobian is far from normal). Newton also converges
the slow modes the event leaves behind (at N = 16, Ca_f = 0.02 the slowest relaxation time is
about 85 t_H), so the result is a smooth function of theta that central differences can check
(they agree to 1e-8). The Newton Jacobian in the shape is taken by central differences
(`central_jacobian`: same accuracy, a fraction of the compile time of `jax.jacfwd` through the
kernels); the derivative in theta is exact (`jax.jvp`).

Continuation (`warm=WarmStart(...)`, what `fit` uses): Newton starts from a nearby steady
state instead of after a trajectory (about 1/20 of the cost), the trajectory being the
fallback; `steady_growth_rate` checks that the branch followed is stable (an under-resolved
discretisation can have spurious growing modes: the paper's RBC at N = 24). With
`fallback=False` the trajectory is neither run nor compiled (Newton from the warm state only).
This Newton is undamped (what the fit's derivative is built on); `inverse.continuation` has the
damped Newton (`damped_newton`, `steady_newton`) and continuation along a parameter with the
stability by symmetry class, built on `SpectralGauge`, `volume_border` and `central_jacobian`.

`trajectory_steady(scene, theta, adjoint)` is the alternative: differentiate through the diffrax
trajectory itself (`inverse.derivative` chooses between them).

A forward solve that does not reach a steady state (no steady event: the capsule keeps
stretching, the poles merge, the mesh tangles, Newton fails) is flagged `ok = False`.
"""

from __future__ import annotations

import functools
import math

import diffrax
import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np

from capjax.capsule import CapsuleModel, State
from capjax.geometry import spectral
from capjax.geometry.meridian import geometry, volume
from capjax.integrate.solve import simulate

from .problems import AbstractFitProblem

UNSTABLE_RATE = 1e-3  # 1/t_H: a fitted steady state whose perturbations grow faster than this is flagged


class Steady(eqx.Module):
    """A steady state, whether it is trustworthy, and what it cost (`num_steps` = 0: found by
    Newton from a warm start, no trajectory)."""

    state: State
    ok: jax.Array
    t_final: jax.Array
    num_steps: jax.Array
    residual: jax.Array  # max |dx/dt|: at the returned state (trajectory methods), before the last Newton update
    newton_update: jax.Array  # size of the last Newton update (inf: not polished)

    @property
    def r(self) -> jax.Array:
        return self.state.r

    @property
    def y(self) -> jax.Array:
        return self.state.y


class WarmStart(eqx.Module):
    """A steady state near the one sought (`valid` False: none; the trajectory is run)."""

    state: State
    valid: jax.Array

    @classmethod
    def of(cls, steady: Steady) -> "WarmStart":
        return cls(state=jax.lax.stop_gradient(steady.state), valid=jnp.asarray(steady.ok))


class SpectralGauge(eqx.Module):
    r"""Coordinates of the steady problem in which it is well posed.

    The steady problem $\mathbf f(\mathbf x)=0$ of a capsule is singular in three ways:
    (i) the pole radii have identically zero rates; (ii) an axial translation is an exact
    null direction (the vector field removes the centroid velocity); (iii) the volume is
    conserved by the flow, so $\nabla V\cdot\mathbf f\equiv0$: a left null vector, with a
    family of steady states parametrised by the volume; and (iv) the velocity filter damps
    the top modes to round-off, which makes them near-null (eigenvalues ~1e-7 of both signs).
    A Moore–Penrose pseudo-inverse does not give the trajectory's limit here (the Jacobian is
    far from normal: it was off by a factor 3.6 in dD/dCa_f), so instead the unknowns are the
    sine (r) and cosine (y) coefficients of the meridian without the pole values, without
    the uniform axial shift (cosine mode 0) and without the modes the filter damps below
    `freeze` (left where the time integration left them: it never moves them either), and
    the volume is pinned by a bordering term: with $\hat{\mathbf w}$ the normalised volume gradient
    (in the unknowns, at the rest shape: by volume conservation the left null vector),
    $\tilde{\mathbf f}=\mathbf f+(V-V_0)\hat{\mathbf w}$, whose root is the steady state of volume
    $V_0$ and whose Jacobian is regular. (Where the discretisation leaks volume, at ~1e-6/t_H
    at N = 12, the root carries a residual of that size along $\hat{\mathbf w}$; a border taken
    from an SVD at each theta made the root depend on theta through the border, 1e-5
    relative in the derivative.) The charge state of an electric scene, if any, is
    appended as nodal unknowns."""

    b: jax.Array  # interior r nodes -> sine coefficients k = 1..n-1
    b_inv: jax.Array
    a: jax.Array  # y nodes -> cosine coefficients k = 0..n
    a_inv: jax.Array
    keep_r: tuple[int, ...] = eqx.field(static=True)
    keep_y: tuple[int, ...] = eqx.field(static=True)

    @classmethod
    def create(cls, n: int, filtered: bool, freeze: float) -> "SpectralGauge":
        b = spectral.odd_coefficients_matrix(n)[:, 1:-1]
        a = spectral.even_coefficients_matrix(n)
        kr, ky = np.arange(1, n), np.arange(0, n + 1)
        # the exponential filter of `spectral.lowpass` (strength 36, order 16)
        damp = (lambda k: np.exp(-36.0 * (k / n) ** 16)) if filtered else (lambda k: np.ones_like(k, dtype=float))
        keep_r = tuple(int(i) for i in np.nonzero(damp(kr) >= freeze)[0])
        keep_y = tuple(int(i) for i in np.nonzero((damp(ky) >= freeze) & (ky > 0))[0])
        return cls(
            jnp.asarray(b), jnp.asarray(np.linalg.inv(b)), jnp.asarray(a), jnp.asarray(np.linalg.inv(a)), keep_r, keep_y
        )

    def coefficients(self, state: State):
        return self.b @ state.r[1:-1], self.a @ state.y

    def unknowns(self, state: State):
        cr, cy = self.coefficients(state)
        q = jax.flatten_util.ravel_pytree(state.charge)[0]
        return jnp.concatenate([cr[np.asarray(self.keep_r)], cy[np.asarray(self.keep_y)], q])

    def state(self, c, reference: State) -> State:
        cr, cy = self.coefficients(reference)
        k1, k2 = len(self.keep_r), len(self.keep_r) + len(self.keep_y)
        cr = cr.at[np.asarray(self.keep_r)].set(c[:k1])
        cy = cy.at[np.asarray(self.keep_y)].set(c[k1:k2])
        q_flat, unravel = jax.flatten_util.ravel_pytree(reference.charge)
        z = jnp.zeros(1, dtype=c.dtype)
        return State(
            r=jnp.concatenate([z, self.b_inv @ cr, z]),
            y=self.a_inv @ cy,
            charge=unravel(c[k2:]) if q_flat.size else reference.charge,
        )

    def rates(self, rate: State):
        """The vector field in the same coordinates (the equations of the steady problem)."""
        return self.unknowns(rate)


def _reached(scene: AbstractFitProblem, traj) -> jax.Array:
    """Did the trajectory end where it should: at the steady-state event, or, with
    `steady_tol=None` (a fixed horizon, e.g. for gradient checks), at t1 without a failure event?"""
    if scene.options.steady_tol is None:
        return (traj.result == diffrax.RESULTS.successful) & ~jnp.any(traj.event_mask)
    return traj.event_mask[0]


def max_rate(model: CapsuleModel, state: State):
    """max |dx/dt| over every rate of `model` at `state` (a / t_H; the membrane charge's included)."""
    v = model.vector_field(0.0, state)
    return jnp.max(jnp.stack([jnp.max(jnp.abs(a)) for a in jax.tree.leaves(v)]))


def _steady_problem(scene: AbstractFitProblem, x0: State):
    gauge = SpectralGauge.create(scene.n, scene.base_model.filter_velocity, scene.freeze)
    v0 = volume(geometry(scene.base_model.rest.r, scene.base_model.rest.y))

    def rate(c, th):
        return gauge.rates(scene.model(th).vector_field(0.0, gauge.state(c, x0)))

    def vol(c):
        x = gauge.state(c, x0)
        return volume(geometry(x.r, x.y)) - v0

    return gauge, rate, vol


def central_jacobian(f, c, h):
    r"""$\partial f/\partial c$ by central differences, all $2m$ evaluations in one `vmap`.

    Exact-derivative Jacobians (`jax.jacfwd`) of the boundary-integral vector field cost
    15-20 s of compilation each (the kernels' derivatives in the geometry); with unknowns
    of size O(1) (a) and h = 1e-6 the truncation error is O(h^2) ~ 1e-12 and the round-off
    O(eps/h) ~ 1e-10, far below what the Newton step or the implicit derivative needs
    (tests/test_inverse.py checks the derivative against central differences of the whole
    steady solve). The derivative in theta stays exact (`jax.jvp`)."""
    m = c.size
    e = h * jnp.eye(m, dtype=c.dtype)
    fs = jax.vmap(f)(jnp.concatenate([c[None, :] + e, c[None, :] - e, c[None, :]]))
    return ((fs[:m] - fs[m : 2 * m]) / (2.0 * h)).T, fs[-1]


_central_jacobian = central_jacobian  # the name this module used before it was public


def volume_border(scene: AbstractFitProblem, gauge: SpectralGauge, charge=None) -> jax.Array:
    r"""The border $\hat{\mathbf w}$ of the steady problem: the volume gradient in the unknowns of
    `gauge` at the scene's *rest* shape, normalised. Theta-independent, so the bordered root is a
    smooth function of theta; by volume conservation it is the left null vector of the steady
    Jacobian up to the filtered modes (`SpectralGauge`). `charge`: the charge state appended to
    the unknowns (None without one)."""
    rest = State(r=scene.base_model.rest.r, y=scene.base_model.rest.y, charge=charge)
    w = jax.grad(lambda c: volume(geometry(*(lambda x: (x.r, x.y))(gauge.state(c, rest)))))(gauge.unknowns(rest))
    return w / jnp.linalg.norm(w)


def _newton(theta, x0: State, scene: AbstractFitProblem):
    """Newton on the bordered steady problem from the trajectory's state `x0`.

    One traced Jacobian (inside the loop) serves every iteration. The border vector is the
    volume gradient in the unknowns at the *rest* shape (normalised; theta-independent, so the
    bordered root is a smooth function of theta whose implicit derivative is exact): by
    volume conservation it is the left null vector of the Jacobian up to the filtered modes.
    Iterates until the update is below `scene.newton_tol` or `scene.newton_steps` times.
    Returns the root, the bordered Jacobian at the last iterate, the border and
    (last update, residual before it)."""
    gauge, rate, vol = _steady_problem(scene, x0)
    c0 = gauge.unknowns(x0)
    m = c0.size
    w = volume_border(scene, gauge, x0.charge)
    s1 = 1.0

    def body(carry):
        i, c, _, _ = carry
        jr, f = central_jacobian(lambda cc: rate(cc, theta), c, scene.jacobian_step)
        v, dv = jax.value_and_grad(vol)(c)
        jb = jr + s1 * jnp.outer(w, dv)
        dc = jnp.linalg.solve(jb, -(f + s1 * v * w))
        # a NaN update (a singular Jacobian, a tangled trial shape) ends the loop as not converged
        upd = jnp.where(jnp.all(jnp.isfinite(dc)), jnp.max(jnp.abs(dc)), jnp.inf)
        return i + 1, c + dc, jb, jnp.stack([upd, jnp.max(jnp.abs(f))])

    def more(carry):
        i, _, _, info = carry
        return (i < scene.newton_steps) & (info[0] > scene.newton_tol) & jnp.isfinite(info[0])

    init = (0, c0, jnp.eye(m), jnp.asarray([1.0, jnp.inf]))
    _, c, jb, info = jax.lax.while_loop(more, body, init)
    return c, jb, w, s1, info


@functools.partial(jax.custom_jvp, nondiff_argnums=(3,))
def _steady_root(theta, x0, scene_arrays, scene_static):
    c, _, _, _, info = _newton(theta, x0, eqx.combine(scene_arrays, scene_static))
    return c, info


@_steady_root.defjvp
def _steady_root_jvp(scene_static, primals, tangents):
    r"""Implicit function theorem on the bordered problem: $\tilde J\,\dot c=-\partial_\theta f\,\dot\theta$.
    (x0 and the scene are constants: the trajectory is not differentiated.)"""
    theta, x0, scene_arrays = primals
    dtheta = tangents[0]
    scene = eqx.combine(scene_arrays, scene_static)
    c, jb, w, s1, info = _newton(theta, x0, scene)
    _, rate, vol = _steady_problem(scene, x0)
    _, f_dot = jax.jvp(lambda th: rate(c, th), (theta,), (dtheta,))
    dc = jnp.linalg.solve(jb, -f_dot)
    return (c, info), (dc, jnp.zeros_like(info))


def _polish(scene: AbstractFitProblem, x0: State, theta):
    """Newton from the trajectory's steady state on the well-posed steady problem
    (`SpectralGauge`), differentiable in theta by the implicit function theorem.

    Only the scene's arrays go through `custom_jvp`; its Python scalars stay static, since
    the model branches on some of them (omega == 0 selects the DC traction, lambda == 1 the
    single-layer formulation): traced, they would silently select the general branch."""
    gauge = SpectralGauge.create(scene.n, scene.base_model.filter_velocity, scene.freeze)
    arrays, static = eqx.partition(scene, eqx.is_array)
    c, info = _steady_root(theta, x0, arrays, static)
    return gauge.state(c, x0), info


def _no_polish(x0: State, theta):
    return x0, jnp.full(2, jnp.inf)


def _polished_trajectory(scene: AbstractFitProblem, theta):
    """`simulate` from the rest shape to the steady event, then the Newton polish."""
    model0 = scene.model(jax.lax.stop_gradient(theta))
    traj = simulate(model0, scene.t1, None, options=scene.options)
    xt = jax.lax.stop_gradient(traj.state_final)
    reached = _reached(scene, traj) & _finite(xt)
    # a failed solve is not polished: the rest state stands in (finite), and ok is False
    x0 = jax.tree.map(lambda a, b: jnp.where(reached, a, b), xt, model0.initial_state())
    state, info = jax.lax.cond(reached, functools.partial(_polish, scene), _no_polish, x0, theta)
    return state, info, reached, jnp.asarray(traj.t_final, jnp.float64), jnp.asarray(traj.num_steps, jnp.int64)


def _finite(state: State) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(v)) for v in jax.tree.leaves(state)]))


def implicit_steady(
    scene: AbstractFitProblem, theta, warm: WarmStart | None = None, *, fallback: bool = True
) -> Steady:
    """The Newton-polished steady state, differentiable in `theta` by the implicit function theorem.

    `warm`: a steady state at nearby parameters. Newton starts from it (continuation: about
    1/20 of a trajectory's cost) and the trajectory from the rest shape is run only where
    Newton does not converge. Continuation follows the branch of the warm state;
    `steady_growth_rate` tells whether that branch is stable.

    `fallback=False` (with `warm`): Newton from the warm state only; the trajectory is neither
    run nor compiled (a fraction of the compile time), and a Newton that does not converge, or
    an invalid warm state, gives `ok = False` (`num_steps` = 0). A damped Newton for warm
    starts far from the root is `inverse.continuation.steady_newton`."""
    theta = jnp.asarray(theta, dtype=jnp.float64)
    if warm is not None and not fallback:
        state, info = jax.lax.cond(warm.valid, functools.partial(_polish, scene), _no_polish, warm.state, theta)
        newton_update, res = jax.lax.stop_gradient(info[0]), jax.lax.stop_gradient(info[1])
        ok = warm.valid & (newton_update < scene.root_tol) & _finite(state)
        zero_t, zero_n = jnp.asarray(0.0, jnp.float64), jnp.asarray(0, jnp.int64)
        return _checked(state, ok, zero_t, zero_n, res, newton_update)
    if warm is None:
        state, info, reached, t_final, num_steps = _polished_trajectory(scene, theta)
    else:
        state_w, info_w = jax.lax.cond(warm.valid, functools.partial(_polish, scene), _no_polish, warm.state, theta)
        converged = warm.valid & (jax.lax.stop_gradient(info_w[0]) < scene.root_tol) & _finite(state_w)
        newton_only = (state_w, info_w, jnp.asarray(True), jnp.asarray(0.0, jnp.float64), jnp.asarray(0, jnp.int64))
        state, info, reached, t_final, num_steps = jax.lax.cond(
            converged, lambda: newton_only, lambda: _polished_trajectory(scene, theta)
        )
    # the last Newton update and the residual of the steady problem before it
    newton_update, res = jax.lax.stop_gradient(info[0]), jax.lax.stop_gradient(info[1])
    ok = reached & (newton_update < scene.root_tol)
    return _checked(state, ok, t_final, num_steps, res, newton_update)


def trajectory_steady(scene: AbstractFitProblem, theta, adjoint: diffrax.AbstractAdjoint) -> Steady:
    """The state at the steady-state event (or at t1 with `steady_tol=None`), differentiated
    through the diffrax trajectory by `adjoint` (no Newton polish)."""
    theta = jnp.asarray(theta, dtype=jnp.float64)
    traj = simulate(scene.model(theta), scene.t1, None, options=scene.options, adjoint=adjoint)
    state, t_final, num_steps = traj.state_final, traj.t_final, traj.num_steps
    res = max_rate(scene.model(jax.lax.stop_gradient(theta)), jax.lax.stop_gradient(state))
    ok = _reached(scene, traj)
    return _checked(state, ok, t_final, num_steps, res, jnp.asarray(jnp.inf))


def _checked(state: State, ok, t_final, num_steps, residual, newton_update) -> Steady:
    finite = jnp.all(jnp.isfinite(state.r)) & jnp.all(jnp.isfinite(state.y))
    return Steady(
        state=state,
        ok=ok & finite,
        t_final=t_final,
        num_steps=num_steps,
        residual=residual,
        newton_update=newton_update,
    )


@eqx.filter_jit
def steady_jacobian(scene: AbstractFitProblem, theta, state: State):
    """The Jacobian of the steady problem at `state` in the unknowns of `SpectralGauge`."""
    _, rate, _ = _steady_problem(scene, state)
    gauge = SpectralGauge.create(scene.n, scene.base_model.filter_velocity, scene.freeze)
    return central_jacobian(lambda c: rate(c, theta), gauge.unknowns(state), scene.jacobian_step)[0]


def steady_growth_rate(scene: AbstractFitProblem, theta, state: State) -> float:
    r"""Largest growth rate (1/t_H) of a perturbation of the steady `state`: the largest real
    part of the eigenvalues of the steady problem's Jacobian in the coordinates of
    `SpectralGauge`, less the volume mode (the eigenvalue nearest 0: volume is conserved, so
    the Jacobian is singular along it). Positive: the state is unstable and no trajectory
    reaches it. Measured for the paper's RBC (C = 10, Ca_e = 0.5, AC field): +0.010 at N = 24,
    -0.0023 at N = 32, i.e. N = 24 has a spurious unstable mode that N = 32 resolves."""
    ev = np.linalg.eigvals(np.asarray(steady_jacobian(scene, jnp.asarray(theta, jnp.float64), state)))
    ev = np.delete(ev, np.argmin(np.abs(ev)))
    return float(np.max(ev.real)) if ev.size else -math.inf


__all__ = [
    "SpectralGauge",
    "central_jacobian",
    "volume_border",
    "Steady",
    "UNSTABLE_RATE",
    "WarmStart",
    "implicit_steady",
    "max_rate",
    "steady_growth_rate",
    "steady_jacobian",
    "trajectory_steady",
]
