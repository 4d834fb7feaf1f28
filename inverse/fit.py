r"""Fit membrane properties to an observed steady shape by differentiating through the simulation.

Parameters are fitted in logarithms, $p=(\log Ca_f,\log C)$ for a capsule in uniaxial
extensional flow (`ExtensionalFlowScene`) or $(\log Ca_e,\log C)$ in an electric field
(`FieldScene`, same interface). With the viscosity $\mu$ and strain rate $e$ of the
experiment and the equivalent radius $a$ measured from the observation,
$E_s=\mu e a/Ca_f$ (and $G=E_s(1+C)/(2(1+2C))$ for the Skalak law).

**Forward model.** `steady_state(scene, theta, method)` returns the steady meridian:

* `"implicit"` (default): `capjax.simulate` to the steady-state event (not differentiated),
  then Newton on the steady problem $\mathbf f(\mathbf x;\theta)=0$ and the implicit-function
  derivative $\tilde J\,d\mathbf c/d\theta=-\partial_\theta\mathbf f$ (a `jax.custom_jvp`: forward and
  reverse mode). The steady problem is singular (pole radii, axial translation, conserved
  volume, filter-damped modes); `_SpectralGauge` explains the coordinates and the volume
  border that make it regular. A Moore–Penrose pseudo-inverse of the raw Jacobian is *not*
  the answer (tried: dD/dCa_f off by a factor 3.6; the Jacobian is far from normal). Newton
  also converges the slow modes the event leaves behind (at N = 16, Ca_f = 0.02 the slowest
  relaxation time is about 85 t_H), so the result is a smooth function of theta that central
  differences can check (they agree to 1e-8). The Newton Jacobian in the shape is taken by
  central differences (`_central_jacobian`: same accuracy, a fraction of the compile time of
  `jax.jacfwd` through the kernels); the derivative in theta is exact (`jax.jvp`).
* continuation (`warm=WarmStart(...)`, what `fit` uses): Newton starts from a nearby steady
  state instead of after a trajectory (about 1/20 of the cost), the trajectory being the
  fallback; `steady_growth_rate` checks that the branch followed is stable (an under-resolved
  discretisation can have spurious growing modes: the paper's RBC at N = 24).
* `"forward"`: differentiate through the diffrax trajectory in forward mode
  (`diffrax.ForwardMode`, the natural choice for a Jacobian with two columns).
* `"reverse"`: through the trajectory in reverse mode (`RecursiveCheckpointAdjoint`).

A forward solve that does not reach a steady state (no steady event: the capsule keeps
stretching, the poles merge, the mesh tangles, Newton fails) is flagged `ok = False`;
`fit` then returns a large constant residual there, so Levenberg–Marquardt rejects the
step and shrinks its trust region instead of crashing.

**Fit.** `fit(obs, scene, ...)` runs `optimistix.LevenbergMarquardt` (its steps in one compiled
loop that also moves the warm state to each accepted iterate) on the residual vector
of `inverse.misfit` from one or several starts (`small_deformation_start` for a spherical
rest shape uses Barthès-Biesel's slope $D=\frac{15}{2}(2+\nu)Ca_f$, $\nu=C/(1+C)$), keeps the best,
and reports standard errors from $(J^TJ)^{-1}$ (residuals are already divided by $\sigma$),
their correlation, and warnings when the data cannot separate the parameters.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import time
import warnings

import diffrax
import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import optimistix as optx

import capjax
from capjax import theory
from capjax.capsule import CapsuleModel, State
from capjax.flow.farfield import Extensional, Quiescent
from capjax.geometry import shapes, spectral
from capjax.geometry.meridian import geometry, volume
from capjax.integrate.solve import simulate
from capjax.membrane.laws import Skalak

from . import misfit as _misfit
from .observe import Observation

METHODS = ("implicit", "forward", "reverse")
FAILED_RESIDUAL = 1.0e3  # residual (in noise units) returned where the forward solve failed
CORRELATION_LIMIT = 0.95
C_REL_ERROR_LIMIT = 0.5
GN_STEP_LIMIT = 0.1  # a converged fit's Gauss-Newton step, in standard errors of each parameter
CORRELATION_FACTOR_LIMIT = 1.3  # warn when correlated residuals make the standard errors this much too small
UNSTABLE_RATE = 1e-3  # 1/t_H: a fitted steady state whose perturbations grow faster than this is flagged


def residual_correlation_factor(rho: np.ndarray, max_lag: int = 25) -> float:
    r"""Variance inflation of a least-squares estimate by residuals correlated along the meridian,
    $f=\sqrt{1+2\sum_{k\ge1}\hat\rho_k}$: the integrated autocorrelation, as in an effective sample
    size, summed while positive (Geyer 1992's initial positive sequence), at most `max_lag`.
    About 1 for independent edge noise; 1.2-2.2 for edges extracted from images, whose noise is
    correlated over a few pixels (docs/inverse_recovery.md), where the nominal standard errors are
    too small by about f."""
    x = np.asarray(rho, float) - np.mean(rho)
    c0 = float(np.dot(x, x))
    if c0 == 0.0:
        return 1.0
    tot = 1.0
    for k in range(1, min(max_lag, x.size - 1) + 1):
        ck = float(np.dot(x[:-k], x[k:])) / c0
        if ck <= 0:
            break
        tot += 2.0 * ck
    return math.sqrt(tot)


def _gauss_newton_step_in_se(jac: np.ndarray, rho: np.ndarray) -> float:
    """max_i |dp_i| / se_i of the Gauss–Newton step dp = -(J^T J)^-1 J^T rho (0 at a minimum)."""
    jtj = jac.T @ jac
    try:
        cov = np.linalg.inv(jtj)
    except np.linalg.LinAlgError:
        return math.inf
    dp = -cov @ (jac.T @ rho)
    se = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    return float(np.max(np.abs(dp) / se))


# --------------------------------------------------------------------------------------------
# scenes


class _SceneBase(eqx.Module):
    """Shared solver controls of a steady scene (nondimensional: a, E_s, t_H = mu a / E_s).

    A scene is a pytree (an `equinox.Module`): its arrays, the rest shape and the capsule
    model, are traced inputs of a jitted fit, not constants folded into the program."""

    rest_r: jax.Array
    rest_y: jax.Array
    base_model: CapsuleModel
    t1: float = eqx.field(static=True, default=400.0)
    # the trajectory only has to reach the basin of the steady state: the implicit method
    # polishes it to a root, so these are loose (tighten them for methods "forward"/"reverse")
    steady_tol: float | None = eqx.field(static=True, default=1e-4)  # None: run to t1 (fixed horizon)
    rtol: float = eqx.field(static=True, default=1e-5)
    atol: float = eqx.field(static=True, default=1e-7)
    max_steps: int = eqx.field(static=True, default=4000)
    solver: str = eqx.field(static=True, default="tsit5")
    newton_steps: int = eqx.field(static=True, default=8)  # most Newton iterations polishing the steady state
    root_tol: float = eqx.field(static=True, default=1e-7)  # largest last Newton update of a converged polish (a)
    newton_tol: float = eqx.field(static=True, default=1e-10)  # Newton stops once its update is below this (a)
    freeze: float = eqx.field(static=True, default=1e-3)  # modes damped below this by the filter are frozen
    jacobian_step: float = eqx.field(static=True, default=1e-6)  # central-difference step of the steady Jacobian

    names: tuple[str, ...] = eqx.field(static=True, default=())
    units: tuple[str, ...] = eqx.field(static=True, default=())

    @property
    def n(self) -> int:
        return int(self.rest_r.shape[0] - 1)

    def model(self, theta) -> CapsuleModel:
        """The capsule model at the physical parameters `theta` (in the order of `names`)."""
        raise NotImplementedError

    def rest_deformation(self) -> float:
        return float(capjax.deformation(jnp.asarray(self.rest_r), jnp.asarray(self.rest_y)))


def _rest_shape(rest, n):
    if isinstance(rest, str):
        if rest == "sphere":
            return shapes.sphere(n)
        if rest in ("discocyte", "evans_fung"):
            return shapes.evans_fung(n)
        raise ValueError(f"rest: 'sphere', 'discocyte', ('p2', epsilon) or (r, y) arrays, got {rest!r}")
    if isinstance(rest, Observation):
        return rest.nodes(n)
    if isinstance(rest, tuple) and len(rest) == 2 and isinstance(rest[0], str):
        if rest[0] != "p2":
            raise ValueError(f"rest: unknown shape {rest[0]!r}")
        return shapes.legendre_p2(n, float(rest[1]))
    r, y = rest
    r, y, _ = shapes.from_contour(np.asarray(r), np.asarray(y), n, unit_volume=True)
    return r, y


class ExtensionalFlowScene(_SceneBase):
    r"""Skalak capsule in uniaxial extensional flow, parameters $\theta=(Ca_f, C)$ ($E_s$ = 1)."""

    names: tuple[str, ...] = eqx.field(static=True, default=("Ca_f", "C"))
    units: tuple[str, ...] = eqx.field(static=True, default=("mu e a / E_s", "1"))

    @classmethod
    def create(cls, rest="sphere", n: int = 16, viscosity_ratio: float = 1.0, bending=None,
               **controls) -> "ExtensionalFlowScene":
        """`rest`: 'sphere', 'discocyte', ('p2', epsilon), an `Observation` or (r, y) arrays;
        `controls`: the solver fields of the scene (t1, steady_tol, rtol, ...)."""
        r, y = _rest_shape(rest, n)
        model = CapsuleModel.create(r, y, Skalak.from_young(1.0, 1.0), Extensional(0.01), bending,
                                    viscosity_ratio=viscosity_ratio)
        return cls(rest_r=jnp.asarray(r), rest_y=jnp.asarray(y), base_model=model, **controls)

    def model(self, theta) -> CapsuleModel:
        ca, c = theta[0], theta[1]
        law = Skalak.from_young(1.0, c)
        return eqx.tree_at(lambda m: (m.law, m.farfield), self.base_model, (law, Extensional(ca)))


class FieldScene(_SceneBase):
    r"""Skalak capsule in a uniform electric field, parameters $\theta=(Ca_e, C)$: the same
    interface as `ExtensionalFlowScene`, a drop-in for `steady_state` and `fit`.

    `electric` is a `capjax.electrostatics.applied.ElectricField` whose capillary number is
    replaced by the fitted one. With `periodic=True` (the paper's RBC procedure: no charge
    state, cycle-averaged traction) the steady state is a root of the shape's vector field;
    with a charge state the charge is part of the root (and of the Newton unknowns)."""

    names: tuple[str, ...] = eqx.field(static=True, default=("Ca_e", "C"))
    units: tuple[str, ...] = eqx.field(static=True, default=("eps_e eps0 a E0^2 / E_s", "1"))

    @classmethod
    def create(cls, electric, rest="discocyte", n: int = 16, viscosity_ratio: float = 1.0, bending=None,
               kinematic_factor: float = 1.0, **controls) -> "FieldScene":
        r, y = _rest_shape(rest, n)
        model = CapsuleModel.create(r, y, Skalak.from_young(1.0, 1.0), Quiescent(), bending,
                                    viscosity_ratio=viscosity_ratio, kinematic_factor=kinematic_factor,
                                    electric=electric)
        return cls(rest_r=jnp.asarray(r), rest_y=jnp.asarray(y), base_model=model, **controls)

    def model(self, theta) -> CapsuleModel:
        ca, c = theta[0], theta[1]
        law = Skalak.from_young(1.0, c)
        return eqx.tree_at(lambda m: (m.law, m.electric.capillary), self.base_model, (law, ca))


# --------------------------------------------------------------------------------------------
# steady states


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


class _SpectralGauge(eqx.Module):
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
    def create(cls, n: int, filtered: bool, freeze: float) -> "_SpectralGauge":
        b = spectral.odd_coefficients_matrix(n)[:, 1:-1]
        a = spectral.even_coefficients_matrix(n)
        kr, ky = np.arange(1, n), np.arange(0, n + 1)
        # the exponential filter of `spectral.lowpass` (strength 36, order 16)
        damp = (lambda k: np.exp(-36.0 * (k / n) ** 16)) if filtered else (lambda k: np.ones_like(k, dtype=float))
        keep_r = tuple(int(i) for i in np.nonzero(damp(kr) >= freeze)[0])
        keep_y = tuple(int(i) for i in np.nonzero((damp(ky) >= freeze) & (ky > 0))[0])
        return cls(jnp.asarray(b), jnp.asarray(np.linalg.inv(b)), jnp.asarray(a), jnp.asarray(np.linalg.inv(a)),
                   keep_r, keep_y)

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
        return State(r=jnp.concatenate([z, self.b_inv @ cr, z]), y=self.a_inv @ cy,
                     charge=unravel(c[k2:]) if q_flat.size else reference.charge)

    def rates(self, rate: State):
        """The vector field in the same coordinates (the equations of the steady problem)."""
        return self.unknowns(rate)


def _reached(scene: _SceneBase, traj) -> jax.Array:
    """Did the trajectory end where it should: at the steady-state event, or, with
    `steady_tol=None` (a fixed horizon, e.g. for gradient checks), at t1 without a failure event?"""
    if scene.steady_tol is None:
        return (traj.result == diffrax.RESULTS.successful) & ~jnp.any(traj.event_mask)
    return traj.event_mask[0]


def _max_rate(model: CapsuleModel, state: State):
    v = model.vector_field(0.0, state)
    return jnp.max(jnp.stack([jnp.max(jnp.abs(a)) for a in jax.tree.leaves(v)]))


def _steady_problem(scene: _SceneBase, x0: State):
    gauge = _SpectralGauge.create(scene.n, scene.base_model.filter_velocity, scene.freeze)
    v0 = volume(geometry(scene.base_model.rest.r, scene.base_model.rest.y))

    def rate(c, th):
        return gauge.rates(scene.model(th).vector_field(0.0, gauge.state(c, x0)))

    def vol(c):
        x = gauge.state(c, x0)
        return volume(geometry(x.r, x.y)) - v0

    return gauge, rate, vol


def _central_jacobian(f, c, h):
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
    return ((fs[:m] - fs[m:2 * m]) / (2.0 * h)).T, fs[-1]


def _newton(theta, x0: State, scene: _SceneBase):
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
    rest = State(r=scene.base_model.rest.r, y=scene.base_model.rest.y, charge=x0.charge)
    w = jax.grad(lambda c: volume(geometry(*(lambda x: (x.r, x.y))(gauge.state(c, rest)))))(gauge.unknowns(rest))
    w = w / jnp.linalg.norm(w)
    s1 = 1.0

    def body(carry):
        i, c, _, _ = carry
        jr, f = _central_jacobian(lambda cc: rate(cc, theta), c, scene.jacobian_step)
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


def _polish(scene: _SceneBase, x0: State, theta):
    """Newton from the trajectory's steady state on the well-posed steady problem
    (`_SpectralGauge`), differentiable in theta by the implicit function theorem.

    Only the scene's arrays go through `custom_jvp`; its Python scalars stay static, since
    the model branches on some of them (omega == 0 selects the DC traction, lambda == 1 the
    single-layer formulation): traced, they would silently select the general branch."""
    gauge = _SpectralGauge.create(scene.n, scene.base_model.filter_velocity, scene.freeze)
    arrays, static = eqx.partition(scene, eqx.is_array)
    c, info = _steady_root(theta, x0, arrays, static)
    return gauge.state(c, x0), info


def _no_polish(x0: State, theta):
    return x0, jnp.full(2, jnp.inf)


def _trajectory_steady(scene: _SceneBase, theta):
    """`simulate` from the rest shape to the steady event, then the Newton polish."""
    model0 = scene.model(jax.lax.stop_gradient(theta))
    traj = simulate(model0, scene.t1, None, solver=scene.solver, rtol=scene.rtol, atol=scene.atol,
                    max_steps=scene.max_steps, steady_tol=scene.steady_tol)
    xt = jax.lax.stop_gradient(traj.state_final)
    reached = _reached(scene, traj) & _finite(xt)
    # a failed solve is not polished: the rest state stands in (finite), and ok is False
    x0 = jax.tree.map(lambda a, b: jnp.where(reached, a, b), xt, model0.initial_state())
    state, info = jax.lax.cond(reached, functools.partial(_polish, scene), _no_polish, x0, theta)
    return state, info, reached, jnp.asarray(traj.t_final, jnp.float64), jnp.asarray(traj.num_steps, jnp.int64)


def _finite(state: State) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(v)) for v in jax.tree.leaves(state)]))


def steady_state(scene: _SceneBase, theta, method: str = "implicit", warm: WarmStart | None = None) -> Steady:
    """The steady shape at physical parameters `theta`, differentiable in `theta` by `method`.

    `warm` (method "implicit" only): a steady state at nearby parameters. Newton starts from
    it (continuation: about 1/20 of a trajectory's cost) and the trajectory from the rest
    shape is run only where Newton does not converge. Continuation follows the branch of the
    warm state; `steady_growth_rate` tells whether that branch is stable."""
    if method not in METHODS:
        raise ValueError(f"method: must be one of {METHODS}, got {method!r}")
    if warm is not None and method != "implicit":
        raise ValueError(f"warm: only method 'implicit' uses a warm start, got method {method!r}")
    theta = jnp.asarray(theta, dtype=jnp.float64)
    if method == "implicit":
        if warm is None:
            state, info, reached, t_final, num_steps = _trajectory_steady(scene, theta)
        else:
            state_w, info_w = jax.lax.cond(warm.valid, functools.partial(_polish, scene), _no_polish, warm.state, theta)
            converged = warm.valid & (jax.lax.stop_gradient(info_w[0]) < scene.root_tol) & _finite(state_w)
            newton_only = (state_w, info_w, jnp.asarray(True), jnp.asarray(0.0, jnp.float64), jnp.asarray(0, jnp.int64))
            state, info, reached, t_final, num_steps = jax.lax.cond(
                converged, lambda: newton_only, lambda: _trajectory_steady(scene, theta))
        # the last Newton update and the residual of the steady problem before it
        newton_update, res = jax.lax.stop_gradient(info[0]), jax.lax.stop_gradient(info[1])
        ok = reached & (newton_update < scene.root_tol)
    else:
        adjoint = diffrax.ForwardMode() if method == "forward" else diffrax.RecursiveCheckpointAdjoint()
        traj = simulate(scene.model(theta), scene.t1, None, solver=scene.solver, rtol=scene.rtol, atol=scene.atol,
                        max_steps=scene.max_steps, steady_tol=scene.steady_tol, adjoint=adjoint)
        state, t_final, num_steps = traj.state_final, traj.t_final, traj.num_steps
        res = _max_rate(scene.model(jax.lax.stop_gradient(theta)), jax.lax.stop_gradient(state))
        ok = _reached(scene, traj)
        newton_update = jnp.asarray(jnp.inf)
    finite = jnp.all(jnp.isfinite(state.r)) & jnp.all(jnp.isfinite(state.y))
    return Steady(state=state, ok=ok & finite, t_final=t_final, num_steps=num_steps, residual=res,
                  newton_update=newton_update)


def shape_residuals(scene: _SceneBase, obs, theta, method: str = "implicit", warm: WarmStart | None = None):
    """(residual vector, Steady) of the steady shape at `theta` against `obs` (an `Observation`
    or `misfit.ObservedPoints`); a failed solve gives
    the constant `FAILED_RESIDUAL` (zero derivative), so an optimiser rejects the step."""
    st = steady_state(scene, theta, method, warm)
    r = jnp.where(st.ok, st.r, jnp.asarray(scene.rest_r))
    y = jnp.where(st.ok, st.y, jnp.asarray(scene.rest_y))
    rho = _misfit.observation_residuals(r, y, obs)
    rho = jnp.where(st.ok & jnp.all(jnp.isfinite(rho)), rho, FAILED_RESIDUAL)
    return rho, st


@eqx.filter_jit
def _steady_jit(scene: _SceneBase, theta, warm: WarmStart | None = None) -> Steady:
    return steady_state(scene, theta, "implicit", warm)


@eqx.filter_jit
def _steady_jacobian(scene: _SceneBase, theta, state: State):
    _, rate, _ = _steady_problem(scene, state)
    gauge = _SpectralGauge.create(scene.n, scene.base_model.filter_velocity, scene.freeze)
    return _central_jacobian(lambda c: rate(c, theta), gauge.unknowns(state), scene.jacobian_step)[0]


def steady_growth_rate(scene: _SceneBase, theta, state: State) -> float:
    r"""Largest growth rate (1/t_H) of a perturbation of the steady `state`: the largest real
    part of the eigenvalues of the steady problem's Jacobian in the coordinates of
    `_SpectralGauge`, less the volume mode (the eigenvalue nearest 0: volume is conserved, so
    the Jacobian is singular along it). Positive: the state is unstable and no trajectory
    reaches it. Measured for the paper's RBC (C = 10, Ca_e = 0.5, AC field): +0.010 at N = 24,
    -0.0023 at N = 32, i.e. N = 24 has a spurious unstable mode that N = 32 resolves."""
    ev = np.linalg.eigvals(np.asarray(_steady_jacobian(scene, jnp.asarray(theta, jnp.float64), state)))
    ev = np.delete(ev, np.argmin(np.abs(ev)))
    return float(np.max(ev.real)) if ev.size else -math.inf


# --------------------------------------------------------------------------------------------
# results


@dataclasses.dataclass
class FitResult:
    """Estimates with standard errors; nondimensional groups and, given mu and e, E_s and G."""

    names: tuple[str, ...]
    values: dict[str, float]
    rel_stderr: dict[str, float]  # standard error of log(value) = relative standard error
    correlation: list[list[float]]  # of the free log-parameters, in the order of `free`
    free: tuple[str, ...]
    chi2: float
    n_points: int
    reduced_chi2: float
    rms_distance_um: float
    success: bool
    message: str
    n_steps: int
    wall_s: float
    n_nodes: int
    method: str
    start: dict[str, float]
    physical: dict[str, dict[str, float | str]] = dataclasses.field(default_factory=dict)
    warnings: list[str] = dataclasses.field(default_factory=list)
    starts_tried: list[dict] = dataclasses.field(default_factory=list)
    gauss_newton_step_in_se: float = math.nan  # ~0 at a minimum (see GN_STEP_LIMIT)
    residual_correlation_factor: float = math.nan  # ~1 for independent noise (see residual_correlation_factor)
    growth_rate: float = math.nan  # 1/t_H, of the fitted steady state (< 0: stable; see steady_growth_rate)
    shape_r_um: list[float] | None = None  # the fitted steady meridian (nodes, north to south pole), in µm,
    shape_y_um: list[float] | None = None  # axial coordinate from its volume centroid (the observation's frame)

    def to_dict(self) -> dict:
        units = {"Ca_f": "1 (mu e a / E_s)", "Ca_e": "1 (eps_e eps0 a E0^2 / E_s)", "C": "1"}
        params = {k: {"value": v, "rel_stderr": self.rel_stderr.get(k), "units": units.get(k, "1"),
                      "fitted": k in self.free} for k, v in self.values.items()}
        d = dataclasses.asdict(self)
        d["parameters"] = params
        for k in ("values", "rel_stderr"):
            d.pop(k)
        d["units"] = {"rms_distance_um": "um", "wall_s": "s", "physical": "see each entry"}
        return d

    def to_json(self, **kw) -> str:
        def clean(o):
            if isinstance(o, float) and not math.isfinite(o):
                return None
            if isinstance(o, dict):
                return {k: clean(v) for k, v in o.items()}
            if isinstance(o, (list, tuple)):
                return [clean(v) for v in o]
            return o

        return json.dumps(clean(self.to_dict()), indent=kw.pop("indent", 2), **kw)

    def summary(self) -> str:
        lines = [f"fit of {', '.join(self.free)} ({'converged' if self.success else 'NOT converged'}: {self.message}); "
                 f"chi2/(M-k) = {self.reduced_chi2:.3g} with M = {self.n_points}, rms distance "
                 f"{self.rms_distance_um:.3g} um, {self.n_steps} LM steps, {self.wall_s:.1f} s"]
        for k, v in self.values.items():
            se = self.rel_stderr.get(k)
            lines.append(f"  {k} = {v:.5g}" + (f" +/- {100 * se:.2g} %" if se is not None else " (fixed)"))
        for k, q in self.physical.items():
            lines.append(f"  {k} = {q['value']:.4g} {q['units']} +/- {100 * q['rel_stderr']:.2g} %")
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# starts


def small_deformation_start(obs: Observation, scene: _SceneBase, C: float = 1.0) -> dict[str, float]:
    r"""Start from the first-order theory of a spherical capsule (Barthès-Biesel & Rallison 1981):
    $D=\frac{15}{2}(2+\nu)Ca_f$ with $\nu=C/(1+C)$, using the observed minus the rest deformation.
    For an electric scene, $D=\frac{9}{64}(5+\nu)Ca_e$ (`theory.capsule_dc_steady_deformation_slope`)."""
    nu = float(theory.skalak_poisson(C))
    dd = abs(obs.deformation() - scene.rest_deformation())
    slope = 7.5 * (2.0 + nu) if scene.names[0] == "Ca_f" else theory.capsule_dc_steady_deformation_slope(nu)
    sign = 1.0
    if scene.names[0] == "Ca_f" and obs.deformation() < scene.rest_deformation():
        sign = -1.0  # biaxial compression
    return {scene.names[0]: sign * max(dd, 1e-3) / slope, scene.names[1]: C}


# --------------------------------------------------------------------------------------------
# the fit


def _physical(values, rel, free, names, radius_um, viscosity, strain_rate, cov):
    r"""$E_s=\mu s a/Ca$ and $G$ with standard errors; $s$ is the strain rate $e$ (flow) or, for a
    field scene, $\varepsilon_e\varepsilon_0E_0^2/\mu$ (then $\mu s=\varepsilon_e\varepsilon_0E_0^2$)."""
    out = {}
    if viscosity is None or strain_rate is None:
        return out
    a = radius_um * 1e-6
    ca, c = values[names[0]], values["C"]
    es = viscosity * strain_rate * a / ca  # N/m
    se_ca = rel.get(names[0], 0.0) or 0.0
    out["E_s"] = {"value": es * 1e6, "units": "uN/m", "rel_stderr": se_ca}
    g = es * (1.0 + c) / (2.0 * (1.0 + 2.0 * c))
    # log G = log E_s + log(1+C) - log(1+2C): gradient in (log Ca, log C)
    dlc = c / (1.0 + c) - 2.0 * c / (1.0 + 2.0 * c)
    grad = {names[0]: -1.0, "C": dlc}
    gv = np.array([grad[k] for k in free])
    var = float(gv @ cov @ gv) if cov is not None and cov.size else 0.0
    out["G"] = {"value": g * 1e6, "units": "uN/m", "rel_stderr": math.sqrt(max(var, 0.0))}
    out["a"] = {"value": radius_um, "units": "um", "rel_stderr": 0.0}
    return out


def lm_runner(fn, rtol: float, atol: float, max_steps: int, jac: str = "fwd", follow=None):
    """A jitted `optimistix.LevenbergMarquardt` solve of `fn(p, args) -> (residuals, aux)`; `run(p0,
    args)` returns the estimate, the result code, the steps, and the residuals, aux and Jacobian at
    the accepted iterate (as the solver holds them). Shared by the steady, time-series and design fits.

    `follow(args, aux) -> args`: after every LM step the arguments are updated from the aux at the
    accepted iterate (continuation: the warm steady state follows the iterate), in the same
    compiled loop (the solver's own `init`/`step`, as `optimistix.least_squares` runs them)."""
    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)
    options = {"jac": jac}

    if follow is None:
        @eqx.filter_jit
        def run(p0, args):
            sol = optx.least_squares(fn, solver, p0, args, has_aux=True, max_steps=max_steps, throw=False,
                                     options=options)
            info = sol.state.f_info
            return sol.value, sol.result, sol.stats["num_steps"], info.residual, sol.state.aux, info.jac.as_matrix()

        return run

    @eqx.filter_jit
    def run_following(p0, args):
        tags = frozenset()
        # as `optimistix.least_squares` prepares its function (the Jacobian's jaxpr must be stable)
        f = eqx.filter_closure_convert(fn, p0, args)
        f_struct, aux_struct = f.out_struct
        state0 = solver.init(f, p0, args, options, f_struct, aux_struct, tags)
        dyn0, static = eqx.partition(state0, eqx.is_array)

        def cond(carry):
            _, dyn, _ = carry
            return ~dyn.terminate & (dyn.num_steps < max_steps)

        args_dyn, args_static = eqx.partition(args, eqx.is_array)  # the scene's Python floats stay static

        def body(carry):
            y, dyn, a_dyn = carry
            a = eqx.combine(a_dyn, args_static)
            y, state, _ = solver.step(f, y, a, options, eqx.combine(dyn, static), tags)
            return y, eqx.filter(state, eqx.is_array), eqx.filter(follow(a, state.aux), eqx.is_array)

        y, dyn, _ = jax.lax.while_loop(cond, body, (p0, dyn0, args_dyn))
        state = eqx.combine(dyn, static)
        result = optx.RESULTS.where(state.terminate, state.result, optx.RESULTS.nonlinear_max_steps_reached)
        info = state.f_info
        return y, result, state.num_steps, info.residual, state.aux, info.jac.as_matrix()

    return run_following


def _follow_steady(args, steady: "Steady"):
    """Continuation: the warm state of the LM arguments becomes the accepted iterate's steady state."""
    sc, fixed_theta, data, warm = args
    good = steady.ok
    state = jax.tree.map(lambda a, b: jnp.where(good, a, b), jax.lax.stop_gradient(steady.state), warm.state)
    return sc, fixed_theta, data, WarmStart(state=state, valid=warm.valid | good)


@functools.lru_cache(maxsize=None)
def _lm_runner(method: str, idx: tuple[int, ...], max_steps: int, rtol: float, atol: float, continuation: bool):
    """The compiled Levenberg–Marquardt solve (one per method and set of free parameters; jit
    then caches per scene structure and padded observation size, `misfit.padded_size`)."""

    def fn(p, args):
        sc, fixed_theta, data, warm = args
        rho, st = shape_residuals(sc, data, fixed_theta.at[jnp.asarray(idx)].set(jnp.exp(p)), method, warm)
        return rho, st

    return lm_runner(fn, rtol, atol, max_steps, "bwd" if method == "reverse" else "fwd",
                     _follow_steady if continuation else None)


def checked_starts(names, free, starts: list[dict] | None, base: dict) -> tuple[tuple[str, ...], list[dict]]:
    """The free names (default: all) and the starts completed by `base` (the small-deformation
    start), checked: known names, something to fit, and positive values for the fitted
    (log-parametrised) ones."""
    free = tuple(names) if free is None else tuple(free)
    for k in free:
        if k not in names:
            raise ValueError(f"free: unknown parameter {k!r}; this scene has {names}")
    if not free:
        raise ValueError("free: nothing to fit")
    starts = [{**base, **s} for s in (starts or [{}])]
    for s in starts:
        for k, v in s.items():
            if k not in names:
                raise ValueError(f"starts: unknown parameter {k!r}")
            if k in free and not (np.isfinite(v) and v > 0):
                raise ValueError(f"starts: {k} must be positive (fitted in logarithm), got {v!r}")
    return free, starts


def fit(obs: Observation, scene: _SceneBase, *, starts: list[dict] | None = None, free: tuple[str, ...] | None = None,
        method: str = "implicit", max_steps: int = 40, rtol: float = 1e-4, atol: float = 1e-4,
        viscosity: float | None = None, strain_rate: float | None = None,
        scale_by_residuals: bool = False, correlated_noise: bool = False, restarts: int = 3,
        continuation: bool = True) -> FitResult:
    """Levenberg–Marquardt fit of the steady shape of `scene` to `obs`.

    - `starts`: list of dicts {name: value} (physical values; missing names default to the
      small-deformation start); the fit with the smallest chi2 is kept. Default: one
      small-deformation start at C = 1.
    - `free`: names fitted (others fixed at their start value). Default: all.
    - `method`: derivative of the steady state, see `steady_state`.
    - `viscosity` (Pa s) and `strain_rate` (1/s): give E_s and G in physical units (field scene:
      `strain_rate` = eps_e eps0 E0^2 / viscosity, so that viscosity x rate is the Maxwell stress).
    - `scale_by_residuals`: multiply the covariance by chi2/(M-k), i.e. estimate sigma
      from the residuals instead of trusting sigma_edge.
    - `correlated_noise`: multiply the covariance by f^2, f = `residual_correlation_factor` of
      the residuals at the estimate (always reported; a warning above CORRELATION_FACTOR_LIMIT).
    - `restarts`: LM is restarted from where it stopped (fresh trust region) while the
      Gauss–Newton step there exceeds `GN_STEP_LIMIT` standard errors; the result is
      flagged not converged if it still does.
    - `continuation` (method "implicit"): each start's steady state is found once by a
      trajectory; every trial step of LM then starts Newton from the last accepted steady
      state (`steady_state(warm=...)`), falling back to the trajectory where Newton fails.
      The warm state follows LM's accepted iterate, step by step (`lm_runner(follow=...)`).
      The estimate's steady state is checked for stability (`steady_growth_rate`)."""
    names = scene.names
    free, starts = checked_starts(names, free, starts, small_deformation_start(obs, scene))
    idx = tuple(names.index(k) for k in free)
    data = _misfit.ObservedPoints.of(obs, pad=True)
    m_obs = int(np.asarray(obs.r).size)

    def theta_of(p, fixed_theta):
        return fixed_theta.at[jnp.asarray(idx)].set(jnp.exp(p))

    tried = []
    best = None
    t0 = time.perf_counter()
    warm_start = continuation and method == "implicit"
    run = _lm_runner(method, idx, int(max_steps), float(rtol), float(atol), warm_start)
    for s in starts:
        fixed_theta = jnp.asarray([float(s[k]) for k in names])
        p = jnp.log(jnp.asarray([float(s[k]) for k in free]))
        warm = WarmStart.of(_steady_jit(scene, fixed_theta)) if warm_start else None
        nsteps_total = 0
        for attempt in range(restarts + 1):
            p, result, nsteps, rho, st_fit, jac = jax.block_until_ready(run(p, (scene, fixed_theta, data, warm)))
            ok = st_fit.ok
            if warm_start and bool(ok):
                warm = WarmStart.of(st_fit)
            rho, jac = rho[:m_obs], jac[:m_obs]  # drop the padding (zero rows)
            nsteps_total += int(nsteps)
            gn = _gauss_newton_step_in_se(np.asarray(jac), np.asarray(rho)) if bool(ok) else math.inf
            # a trust region shrunk by rejected trial steps (failed solves, a curved valley) can
            # make LM stop on a small step short of the minimum: restart with a fresh region
            if gn < GN_STEP_LIMIT:
                break
        nsteps = nsteps_total
        chi2 = float(jnp.sum(rho**2)) if bool(ok) else math.inf
        rec = {"start": {k: float(v) for k, v in s.items()}, "chi2": chi2, "steps": int(nsteps),
               "message": _result_message(result), "ok": bool(ok), "restarts": attempt,
               "gauss_newton_step_in_se": gn}
        tried.append(rec)
        if best is None or chi2 < best[0]:
            best = (chi2, s, fixed_theta, p, result, nsteps, rho, ok, jac, st_fit)
    chi2, s, fixed_theta, p, result, nsteps, rho, ok, jac, st_fit = best
    theta = np.asarray(theta_of(p, fixed_theta))
    growth = steady_growth_rate(scene, theta, st_fit.state) if method == "implicit" and bool(ok) else math.nan
    wall = time.perf_counter() - t0
    values = {k: float(theta[i]) for i, k in enumerate(names)}
    red, cov, rel, corr, fcorr, warn, success, gn, msg = _uncertainty(
        chi2, rho, jac, ok, result, free, names, obs.sigma_edge_um, scale_by_residuals, correlated_noise, restarts)
    m = int(rho.size)
    if growth > UNSTABLE_RATE:
        warn.append(f"the fitted steady state is unstable (growth rate {growth:.3g}/t_H > {UNSTABLE_RATE:g}): no "
                    f"trajectory reaches it; at N = {scene.n} the shape is probably under-resolved (raise n)")
    for w in warn:
        warnings.warn(w, stacklevel=2)
    phys = _physical(values, rel, free, names, obs.radius_um, viscosity, strain_rate, cov) if bool(ok) else {}
    return FitResult(names=tuple(names), values=values, rel_stderr=rel, correlation=corr, free=free, chi2=chi2,
                     n_points=m, reduced_chi2=red, rms_distance_um=float(np.sqrt(chi2 / m) * obs.sigma * obs.radius_um)
                     if bool(ok) else math.nan, success=success, message=msg,
                     n_steps=int(nsteps), wall_s=wall, n_nodes=scene.n, method=method,
                     start={kk: float(v) for kk, v in s.items()}, physical=phys, warnings=warn, starts_tried=tried,
                     residual_correlation_factor=fcorr, growth_rate=growth,
                     gauss_newton_step_in_se=gn, **_fitted_shape(st_fit.r, st_fit.y, obs, bool(ok)))


def _uncertainty(chi2, rho, jac, ok, result, free, names, sigma_edge_um, scale_by_residuals, correlated_noise,
                 restarts, what="steady state"):
    """Covariance, standard errors, correlation, convergence checks and warnings at an LM estimate
    (shared by the steady and the time-series fit)."""
    m, k = int(rho.size), len(free)
    red = chi2 / max(m - k, 1)
    jac = np.asarray(jac)
    warn = []
    cov = None
    fcorr = math.nan
    rel: dict[str, float] = {}
    corr = [[math.nan] * k for _ in range(k)]
    if bool(ok):
        jtj = jac.T @ jac
        try:
            cov = np.linalg.inv(jtj)
        except np.linalg.LinAlgError:
            cov = np.linalg.pinv(jtj)
            warn.append("J^T J is singular: the parameters are not identifiable from this data")
        if scale_by_residuals:
            cov = cov * red
        fcorr = residual_correlation_factor(np.asarray(rho))
        if correlated_noise:
            cov = cov * fcorr**2
        elif fcorr > CORRELATION_FACTOR_LIMIT:
            warn.append(f"the residuals are correlated along the contour (f = {fcorr:.2f}): the standard errors "
                        "are too small by about f (image edge noise?); try correlated_noise=True")
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
        rel = {name: float(sd[i]) for i, name in enumerate(free)}
        cm = cov / np.outer(sd, sd)
        corr = cm.tolist()
        if k == 2 and abs(cm[0, 1]) > CORRELATION_LIMIT:
            warn.append(f"{free[0]} and {free[1]} are correlated (rho = {cm[0, 1]:+.3f} > {CORRELATION_LIMIT}): "
                        "the data cannot tell them apart; consider fixing one")
        cname = names[1]
        if cname in rel and rel[cname] > C_REL_ERROR_LIMIT:
            warn.append(f"{cname} is not identifiable from this data (relative standard error "
                        f"{100 * rel[cname]:.0f} % > {100 * C_REL_ERROR_LIMIT:.0f} %)")
        if not scale_by_residuals and (red > 3.0 or red < 0.2):
            warn.append(f"chi2/(M-k) = {red:.3g}: the noise model (sigma_edge = {sigma_edge_um:g} um) does not "
                        "match the residuals; standard errors are unreliable (try scale_by_residuals=True)")
    else:
        warn.append(f"the forward solve failed at the final parameters (no {what}); no estimate")
    # converged = at the minimum to a fraction of the standard error (the Gauss–Newton step there),
    # whatever LM's own stopping test said (it can run out of steps on round-off-sized steps)
    gn = _gauss_newton_step_in_se(jac, np.asarray(rho)) if bool(ok) else math.inf
    success = bool(ok) and gn < GN_STEP_LIMIT
    if bool(ok) and gn >= GN_STEP_LIMIT:
        warn.append(f"not at the minimum: the Gauss–Newton step from the estimate is {gn:.2g} standard errors "
                    f"(after {restarts} restarts; Levenberg–Marquardt: {_result_message(result)}); try other starts "
                    "or more max_steps")
    msg = _result_message(result)
    if success and msg != "converged":
        msg = f"at the minimum (Gauss–Newton step {gn:.1e} se; LM stopped on: {msg})"
    return red, cov, rel, corr, fcorr, warn, success, gn, msg


def _fitted_shape(r, y, obs, ok: bool) -> dict:
    """The steady meridian at the estimate in µm, centred on its volume centroid like the observation."""
    if not ok:
        return {}
    rc, yc = _misfit.centred(jnp.asarray(r), jnp.asarray(y))
    return {"shape_r_um": (np.asarray(rc) * obs.radius_um).tolist(), "shape_y_um": (np.asarray(yc) * obs.radius_um).tolist()}


def _result_message(result) -> str:
    if result == optx.RESULTS.successful:
        return "converged"
    for name in ("max_steps_reached", "nonlinear_max_steps_reached", "nonlinear_divergence"):
        if hasattr(optx.RESULTS, name) and result == getattr(optx.RESULTS, name):
            return name.replace("_", " ")
    return "failed"


# --------------------------------------------------------------------------------------------
# costs of the derivatives


def gradient_costs(n: int = 16, ca: float = 0.02, C: float = 1.0, repeats: int = 2,
                   reverse_jacobian: bool = False) -> dict[str, dict[str, float]]:
    """Wall time (compiled) of a forward steady solve, of the 2-column Jacobian of the misfit
    residuals by forward mode through the trajectory and by the implicit method, and of the
    gradient of the scalar misfit by reverse mode (one backward pass), plus the compile times.
    `reverse_jacobian=True` adds jacrev of the M residuals (M backward passes: measured 68 s
    at N = 16, M = 71). Run `python -m inverse.fit [N]`."""
    from .observe import meridian_from_contour, contour_from_arrays, synthetic_contour

    scene = ExtensionalFlowScene.create("sphere", n)
    th = jnp.asarray([ca, C])
    st = steady_state(scene, th * jnp.asarray([1.1, 1.0]))
    x, y = synthetic_contour(np.asarray(st.r), np.asarray(st.y), 120, noise_um=0.0)
    obs = meridian_from_contour(contour_from_arrays(x, y, "um"), 0.02)
    p = jnp.log(th)
    out = {}

    @eqx.filter_jit
    def forward_only(p, scene):
        model = scene.model(jnp.exp(p))
        tr = simulate(model, scene.t1, None, solver=scene.solver, rtol=scene.rtol, atol=scene.atol,
                      max_steps=scene.max_steps, steady_tol=scene.steady_tol)
        return _misfit.observation_residuals(tr.state_final.r, tr.state_final.y, obs), tr.num_steps

    cases = {"forward solve (no derivative)": forward_only}
    for m in METHODS:
        if m == "reverse" and not reverse_jacobian:
            continue

        def jac(p, scene, m=m):
            f = lambda q: shape_residuals(scene, obs, jnp.exp(q), m)[0]  # noqa: E731
            return (jax.jacrev if m == "reverse" else jax.jacfwd)(f)(p)
        cases[f"jacobian, {m}"] = eqx.filter_jit(jac)

    def grad_misfit(p, scene):
        return jax.grad(lambda q: jnp.mean(shape_residuals(scene, obs, jnp.exp(q), "reverse")[0] ** 2))(p)

    def grad_misfit_from_forward(p, scene):
        j = jax.jacfwd(lambda q: shape_residuals(scene, obs, jnp.exp(q), "forward")[0])(p)
        rho = shape_residuals(scene, obs, jnp.exp(p), "forward")[0]
        return 2.0 * j.T @ rho / rho.size

    cases["gradient of the misfit, reverse"] = eqx.filter_jit(grad_misfit)
    cases["gradient of the misfit, forward"] = eqx.filter_jit(grad_misfit_from_forward)
    for name, f in cases.items():
        t0 = time.perf_counter()
        val = jax.block_until_ready(f(p, scene))
        first = time.perf_counter() - t0
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            val = jax.block_until_ready(f(p, scene))
            ts.append(time.perf_counter() - t0)
        out[name] = {"compile_and_first_s": first, "run_s": min(ts),
                     "value": np.asarray(val[0] if isinstance(val, tuple) else val).tolist()}
    return out


if __name__ == "__main__":  # pragma: no cover
    import sys

    n = int(sys.argv[1]) if len(sys.argv) > 1 else 16
    res = gradient_costs(n)
    for k, v in res.items():
        print(f"{k:34s} compile+first {v['compile_and_first_s']:7.2f} s   run {v['run_s']:7.3f} s")
    jf = np.asarray(res["jacobian, forward"]["value"])
    for k in ("jacobian, reverse", "jacobian, implicit"):
        if k in res:
            j = np.asarray(res[k]["value"])
            print(f"{k}: max |J - J_forward| / max |J_forward| = {np.abs(j - jf).max() / np.abs(jf).max():.2e}")
    gr = np.asarray(res["gradient of the misfit, reverse"]["value"])
    gf = np.asarray(res["gradient of the misfit, forward"]["value"])
    print(f"misfit gradient, reverse vs forward: {np.abs(gr - gf).max() / np.abs(gf).max():.2e}")
