"""Membrane pressure (inside and outside) against closed-form Stokes solutions.

Errors quoted are measured (N = 32 unless stated). The default `QuadratureRule` has an
accuracy floor near 1e-10 for the 1/d pressure kernel at the node next to each pole
(the panel [0, theta_1] sees the mirror singularity at -theta_1; with near_points=30 it
drops to 1e-13), so sphere tolerances are 1e-9 on O(1) pressures.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from capjax import theory
from capjax.flow import boundary_integral
from capjax.flow.pressure import capsule_pressure, membrane_pressure, surface_divergence
from capjax.geometry import meridian as M
from capjax.geometry import shapes
from capjax.kernels.quadrature import build_plan

N = 32
_PLAN = {}
# compiled once per shape, lambda traced (eager dispatch of the ring integrals costs ~7 s per new N)
_iv = eqx.filter_jit(boundary_integral.interface_velocity)


def interface_velocity(plan, g, jump, u_inf, lam):
    return _iv(plan, g, jump, u_inf, jnp.asarray(lam))


def _plan(n):
    if n not in _PLAN:
        _PLAN[n] = build_plan(n)
    return _PLAN[n]


def _sphere(n=N, a=1.0):
    r, y = (jnp.asarray(v) for v in shapes.sphere(n, a))
    return r, y, M.geometry(r, y), _plan(n)


def _vec(g, fn, ft):
    return jnp.stack([fn * g.n_r + ft * g.t_r, fn * g.n_y + ft * g.t_y], -1)


def _strain(r, y, e):
    return jnp.stack([-e * r, 2.0 * e * y], -1)


@pytest.mark.parametrize("lam", [1.0, 4.0])
def test_static_drop_laplace(lam):
    # drop of radius a = 1.3 with tension gamma in fluid at rest: u = 0, p_in - p_out = 2 gamma / a, p_out = 0.
    # measured: |u| ~ 1e-13, pressure error ~ 1e-10 (pole-adjacent quadrature floor)
    a, gamma = 1.3, 0.45
    r, y, g, plan = _sphere(a=a)
    jump = _vec(g, 2 * gamma / a + 0 * r, 0 * r)
    u = interface_velocity(plan, g, jump, 0 * jump, lam)
    assert float(jnp.max(jnp.abs(u))) < 1e-10
    p = membrane_pressure(plan, g, jump, u, lam)
    np.testing.assert_allclose(p.inside - p.outside, 2 * gamma / a, atol=1e-9)
    np.testing.assert_allclose(p.outside, 0.0, atol=1e-9)


def test_translating_rigid_sphere():
    # rigid sphere translating with U along y (lambda = 1, interior in rigid motion, p_in = 0):
    # Delta f = -(3/2a) U uniform; Stokes: p = (3/2) mu a U.x / r^3 -> (3/2a) U n_y on r = a. Measured ~7e-12.
    a, U = 1.3, 0.7
    r, y, g, plan = _sphere(a=a)
    jump = jnp.stack([0 * r, -1.5 * U / a + 0 * r], -1)
    p = membrane_pressure(plan, g, jump)
    np.testing.assert_allclose(p.outside, 1.5 * U * g.n_y / a, atol=1e-10)
    np.testing.assert_allclose(p.inside, 0.0, atol=1e-10)


def test_rigid_sphere_in_straining_flow():
    # fixed sphere in u = E.x, traction 5 mu E.n, interior at rest (lambda = 1): p_out = -5 mu x.E.x / a^2,
    # p_in = 0 (theory.rigid_sphere_surface_pressure_extensional). Measured 1.4e-10 (pole-adjacent node).
    e = 0.8
    r, y, g, plan = _sphere()
    jump = 5.0 * e * jnp.stack([-g.n_r, 2 * g.n_y], -1)
    p = membrane_pressure(plan, g, jump)
    theta = np.pi * np.arange(N + 1) / N
    np.testing.assert_allclose(p.outside, theory.rigid_sphere_surface_pressure_extensional(theta, e=e), atol=1e-9)
    np.testing.assert_allclose(p.inside, 0.0, atol=1e-9)


def _spherical_drop_pressure(c, lam, e, c0, c2, ct):
    r"""Surface pressures of a spherical drop (radius 1, viscosity ratio lam) in u = e diag(-1,-1,2) x
    (axis last) carrying Delta f = [c0 + c2 (3c^2-1)] n + ct sin cos t, c = cos(theta).

    Exterior u = E.x + A x(x.E^.x)/r^5 + B (E^.x/r^5 - 5/2 x (x.E^.x)/r^7), p = 2A (x.E^.x)/r^5;
    interior u = C E^.x + D (5 r^2 E^.x - 2 x (x.E^.x)), p = c0 + 21 lam D (x.E^.x), E^ = diag(-1,-1,2);
    A, B, C, D from continuity of u, the tangential and normal stress jumps (derived with sympy;
    c2 = ct = 0 is Taylor's drop, Rallison 1984 eq. 2.6: u_s = 5/(2 lam + 3) E.x)."""
    A = -(2 * c2 - ct + 10 * e * (lam - 1)) / (2 * (2 * lam + 3))
    D = (3 * c2 + ct) / (3 * (19 * lam + 16))
    return c0 + 21 * lam * D * (3 * c**2 - 1), 2 * A * (3 * c**2 - 1)


@pytest.mark.parametrize("lam", [0.3, 4.0])
def test_taylor_spherical_drop_in_extension(lam):
    # uniform tension on a sphere in extension: p_in = 2 gamma / a (uniform), p_out = -10 (lam-1)/(2 lam+3) x.E.x
    # (zero for lam = 1: the drop is then invisible). Exercises the lambda != 1 composite-density path
    # (first-kind solve) and the 2(1 - lam) div_s u term (= -p_out here). Measured ~5e-11.
    e, gamma = 0.5, 0.35
    r, y, g, plan = _sphere()
    jump = _vec(g, 2 * gamma + 0 * r, 0 * r)
    u = interface_velocity(plan, g, jump, _strain(r, y, e), lam)
    th = np.pi * np.arange(N + 1) / N
    un, ut = theory.spherical_drop_velocity_extensional(th, lam, e=e)
    np.testing.assert_allclose(u[:, 0] * g.n_r + u[:, 1] * g.n_y, un, atol=1e-10)
    p = membrane_pressure(plan, g, jump, u, lam)
    p_in, p_out = _spherical_drop_pressure(g.n_y, lam, e, 2 * gamma, 0.0, 0.0)
    np.testing.assert_allclose(p.outside, p_out, atol=1e-9)
    np.testing.assert_allclose(p.inside, p_in, atol=1e-9)
    # the interior flow is the pure strain 5/(2 lam + 3) E.x, whose surface divergence is -p_out / (2 (1 - lam))
    np.testing.assert_allclose(2 * (1 - lam) * surface_divergence(g, u), -p_out, atol=1e-9)


@pytest.mark.parametrize("lam", [0.3, 1.0, 4.0])
def test_spherical_drop_with_p2_load(lam):
    # the same with a P2 normal load and a tangential load: non-trivial interior pressure
    # p_in = c0 + 7 lam (3 c2 + ct)(3 cos^2 - 1)/(19 lam + 16). Measured 8e-12 (lam = 1) .. 5e-11.
    e, c0, c2, ct = 0.5, 0.7, 0.4, -0.9
    r, y, g, plan = _sphere()
    c, s = g.n_y, g.n_r
    jump = _vec(g, c0 + c2 * (3 * c**2 - 1), ct * s * c)
    u = interface_velocity(plan, g, jump, _strain(r, y, e), lam)
    p = membrane_pressure(plan, g, jump, u, lam)
    p_in, p_out = _spherical_drop_pressure(c, lam, e, c0, c2, ct)
    np.testing.assert_allclose(p.outside, p_out, atol=1e-9)
    np.testing.assert_allclose(p.inside, p_in, atol=1e-9)


@pytest.mark.parametrize("lam", [0.5, 2.0])
def test_hadamard_rybczynski_drop(lam):
    # translating spherical drop (odd in y): Delta f = (c0 + c1 cos) n gives U = -2(1+lam) c1 / (3(3 lam+2)),
    # p_out = (2+3lam)/(2(1+lam)) U cos, p_in = c0 - 5 lam U cos/(1+lam) on r = 1 (derived with sympy from
    # the Hadamard-Rybczynski fields, Happel & Brenner 1965 §4.23). Measured ~4e-12.
    c0, c1 = 0.3, -1.2
    r, y, g, plan = _sphere()
    c = g.n_y
    jump = _vec(g, c0 + c1 * c, 0 * r)
    u = interface_velocity(plan, g, jump, 0 * jump, lam)
    U = -2 * (1 + lam) * c1 / (3 * (3 * lam + 2))
    np.testing.assert_allclose(u[:, 0] * g.n_r + u[:, 1] * g.n_y, U * c, atol=1e-10)
    p = membrane_pressure(plan, g, jump, u, lam)
    np.testing.assert_allclose(p.outside, (2 + 3 * lam) / (2 * (1 + lam)) * U * c, atol=1e-10)
    np.testing.assert_allclose(p.inside, c0 - 5 * lam * U * c / (1 + lam), atol=1e-10)


def _discocyte(n, lam):
    r, y = (jnp.asarray(v) for v in shapes.evans_fung(n))
    g = M.geometry(r, y)
    plan = _plan(n)
    th = jnp.pi * jnp.arange(n + 1) / n
    jump = _vec(g, 1.0 + 0.5 * jnp.cos(2 * th), 0.3 * jnp.sin(2 * th))
    u = None if lam == 1.0 else interface_velocity(plan, g, jump, _strain(r, y, 0.2), lam)
    p = membrane_pressure(plan, g, jump, u, lam)
    return np.asarray(p.inside), np.asarray(p.outside)


def _orders(ns, ref_n, lam):
    ref = _discocyte(ref_n, lam)
    errs = []
    for n in ns:
        p = _discocyte(n, lam)
        k = ref_n // n
        errs.append(max(np.abs(p[0] - ref[0][::k]).max(), np.abs(p[1] - ref[1][::k]).max()))
    return errs


def test_pressure_converges_on_discocyte():
    # Evans-Fung discocyte, smooth load, extensional far field, lambda = 1; nodes of N are a subset of 2N's.
    # measured max error vs N = 64: N = 16: 1.7e-3, N = 32: 6.6e-6 (a factor 260 per doubling: spectral,
    # a p-th order method would gain 2^p)
    errs = _orders([16, 32], 64, 1.0)
    assert errs[1] < errs[0] / 100 and errs[1] < 2e-5, errs


@pytest.mark.slow
def test_pressure_convergence_study_discocyte():
    # full study against N = 128, lambda = 1 and 5. Measured max |error| (inside / outside):
    #   lam = 1: N = 16: 1.7e-3, 32: 6.6e-6, 64: 9.7e-11
    #   lam = 5: N = 16: 1.8e-2 / 1.7e-3, 32: 8.5e-5 / 9.9e-6, 64: 3.1e-9 / 4.1e-10
    # error ratio per doubling grows (260 -> 7e4): exponential (spectral) convergence
    for lam, tol in ((1.0, 1e-9), (5.0, 1e-8)):
        errs = _orders([16, 32, 64], 128, lam)
        assert errs[1] < errs[0] / 100 and errs[2] < errs[1] / 1e3 and errs[2] < tol, (lam, errs)


def test_snapshot_carries_pressure():
    # a drop at rest through the whole model/Snapshot path: Laplace's law p_in - p_out = 2 gamma/a
    from capjax import CapsuleModel, ConstantTension, snapshot

    r, y = shapes.sphere(16)
    model = CapsuleModel.create(r, y, ConstantTension(0.6))
    snap = eqx.filter_jit(snapshot)(model, model.initial_state())
    assert snap.pressure_in.shape == (17,) and snap.pressure_out.shape == (17,)
    np.testing.assert_allclose(snap.pressure_in - snap.pressure_out, 1.2, atol=1e-9)
    np.testing.assert_allclose(snap.pressure_out, 0.0, atol=1e-9)


def test_capsule_pressure_taylor_drop_model():
    # capsule_pressure through a CapsuleModel with lambda = 4 in extension (the lambda != 1 route of the
    # snapshot): Taylor's spherical drop again, p_in = 2 gamma, p_out = -10 (lam-1)/(2 lam+3) x.E.x
    from capjax import CapsuleModel, ConstantTension, Extensional

    r, y = shapes.sphere(16)
    lam, e, gamma = 4.0, 0.5, 0.35
    model = CapsuleModel.create(r, y, ConstantTension(gamma), Extensional(e), viscosity_ratio=lam)
    p = eqx.filter_jit(capsule_pressure)(model, model.initial_state())
    c = jnp.asarray(y)
    p_in, p_out = _spherical_drop_pressure(c, lam, e, 2 * gamma, 0.0, 0.0)
    np.testing.assert_allclose(p.outside, p_out, atol=1e-9)
    np.testing.assert_allclose(p.inside, p_in, atol=1e-9)


@pytest.mark.slow
def test_pressure_gradients_finite():
    # d(pressure)/d(node positions) through capsule_pressure, lambda = 3, a deformed Skalak capsule in extension:
    # through the poles (the limits of u_r/r and k_phi use the double-where), checked against a central finite
    # difference along a smooth shape perturbation that moves every node (FD step 1e-5: truncation ~1e-10 rel.)
    from capjax import CapsuleModel, Extensional, Skalak, State

    n = 16
    r0, y0 = shapes.legendre_p2(n, -0.2)
    model = CapsuleModel.create(r0, y0, Skalak(1.0, 1.0), Extensional(0.1), viscosity_ratio=3.0)
    th = np.pi * np.arange(n + 1) / n
    dr, dy = 0.05 * np.sin(2 * th), 0.03 * np.cos(2 * th)

    def objective(t):
        st = State(r=jnp.asarray(r0) * (1 + 0.1 * t) + t * dr, y=jnp.asarray(y0) * (1 - 0.1 * t) + t * dy)
        p = capsule_pressure(model, st)
        return jnp.sum(p.inside**2) + p.outside[0] + p.outside[-1]

    vg = eqx.filter_jit(jax.value_and_grad(objective))  # one compilation serves the gradient and the FD
    t0, eps = 0.3, 1e-5
    _, g = vg(jnp.asarray(t0))
    fd = (vg(jnp.asarray(t0 + eps))[0] - vg(jnp.asarray(t0 - eps))[0]) / (2 * eps)
    assert np.isfinite(float(g))
    np.testing.assert_allclose(g, fd, rtol=1e-6)


def test_pressure_gradient_lambda1_shape():
    # cheaper companion of the slow test above: lambda = 1, a drop-like load Delta f = gamma (k_s + k_phi) n on a
    # perturbed P2 shape; d/dt of a pressure functional vs central FD (moves every node, poles included)
    n = 16
    r0, y0 = (jnp.asarray(v) for v in shapes.legendre_p2(n, -0.2))
    plan = _plan(n)
    th = np.pi * np.arange(n + 1) / n
    dr, dy = 0.05 * np.sin(2 * th), 0.03 * np.cos(2 * th)

    def objective(t):
        g = M.geometry(r0 + t * dr, y0 + t * dy)
        jump = _vec(g, 0.7 * (g.k_s + g.k_phi), 0.0 * g.r)
        p = membrane_pressure(plan, g, jump)
        return jnp.sum(p.inside * p.outside) + p.outside[0]

    vg = jax.jit(jax.value_and_grad(objective))
    t0, eps = 0.3, 1e-5
    _, gr = vg(jnp.asarray(t0))
    fd = (vg(jnp.asarray(t0 + eps))[0] - vg(jnp.asarray(t0 - eps))[0]) / (2 * eps)
    assert np.isfinite(float(gr))
    np.testing.assert_allclose(gr, fd, rtol=1e-6)


def test_reported_pressure_is_filtered_like_the_velocity():
    # capsule_pressure filters the traction jump with the velocity's spectral filter.
    # (a) On a deformed discocyte (Skalak, stretched by 5 %) the filter changes the pressure by
    #     the traction's own truncation error, which converges spectrally: measured 1.7e-2,
    #     2.6e-3, 6.6e-5, 1.7e-6 relative at N = 24, 32, 48, 64; asserted: below 1e-4 at
    #     N = 48 and falling by more than 10 from N = 32 to 48.
    # (b) A node-to-node sawtooth of 1e-5 in the positions (the top mode, as on marginally
    #     resolved shapes) reaches the traction amplified ~N^2 and moves the unfiltered pressure
    #     by 1.5e-2; filtered, by 4.7e-3 (asserted: less than half). What is left is the sawtooth's
    #     effect on the geometry itself (curvatures, normals), which the filter does not touch.
    from capjax import CapsuleModel, Skalak, State

    def pressures(r0, y0, r, y, filt):
        model = CapsuleModel.create(r0, y0, Skalak.from_young(1.0, 1.0), filter_velocity=filt)
        return eqx.filter_jit(capsule_pressure)(model, State(r=jnp.asarray(r), y=jnp.asarray(y)))

    change = {}
    for n in (32, 48):
        r0, y0 = shapes.evans_fung(n)
        r, y = 1.05 * r0, y0 / 1.05**2
        pf, pu = pressures(r0, y0, r, y, True), pressures(r0, y0, r, y, False)
        change[n] = float(jnp.max(jnp.abs(pf.outside - pu.outside)) / jnp.max(jnp.abs(pu.outside)))
    assert change[48] < 1e-4 and change[32] > 10 * change[48], change
    saw = 1e-5 * (-1.0) ** np.arange(49)
    qf = pressures(r0, y0, r + saw * np.sin(np.pi * np.arange(49) / 48), y, True)
    qu = pressures(r0, y0, r + saw * np.sin(np.pi * np.arange(49) / 48), y, False)
    dev_u = float(jnp.max(jnp.abs(qu.outside - pu.outside)))
    dev_f = float(jnp.max(jnp.abs(qf.outside - pf.outside)))
    assert dev_u > 1e-3 and dev_f < 0.5 * dev_u, (dev_u, dev_f)
