"""Boundary-integral operators against closed-form Stokes solutions."""

import jax.numpy as jnp
import numpy as np
import pytest

from capjax.geometry import meridian as M
from capjax.geometry import shapes
from capjax.kernels import quadrature, stokes


@pytest.mark.parametrize("n", [16, 32])
def test_sphere_uniform_traction_translates(n):
    # a uniform Delta f on a sphere of radius a moves it rigidly with u = -(2a/3) Delta f / mu
    # (Stokes drag F = 6 pi mu a U with F = 4 pi a^2 |Delta f|); measured error ~4e-13
    r, y = shapes.sphere(n, radius=1.5)
    f = jnp.stack([0 * r, jnp.ones_like(r)], -1)
    u = stokes.single_layer_velocity(r, y, f, viscosity=2.0)
    np.testing.assert_allclose(u[:, 1], -(2 * 1.5 / 3) / 2.0, atol=1e-11)
    np.testing.assert_allclose(u[:, 0], 0.0, atol=1e-11)


def test_rigid_sphere_in_straining_flow_is_at_rest():
    # traction 5 mu E.n on a sphere held in u = E.x cancels the far field on its surface
    r, y = (jnp.asarray(a) for a in shapes.sphere(32))
    g = M.geometry(r, y)
    en = jnp.stack([-g.n_r, 2 * g.n_y], -1)
    u = stokes.single_layer_velocity(r, y, 5 * en) + jnp.stack([-r, 2 * y], -1)
    assert float(jnp.max(jnp.abs(u))) < 1e-10


def test_density_carried_with_the_ring_geometry_gives_the_same_single_layer():
    # one interpolation pass for geometry and traction (the vector field's path) against the
    # separate one: the same sums in another order, so equal to round-off
    r, y = (jnp.asarray(a) for a in shapes.evans_fung(24))
    g = M.geometry(r, y)
    plan = quadrature.build_plan(24)
    f = jnp.stack([jnp.sin(2 * r), jnp.cos(y)], -1)
    carried = stokes.single_layer(plan, stokes.ring_geometry(plan, g, density=f))
    separate = stokes.single_layer(plan, stokes.ring_geometry(plan, g), f)
    np.testing.assert_allclose(carried, separate, rtol=0, atol=1e-13)
    with pytest.raises(ValueError, match="no density"):
        stokes.single_layer(plan, stokes.ring_geometry(plan, g))


def test_double_layer_identity():
    # int T.n dS = -4 pi I for a target on a closed surface (outward n); discocyte, N = 48
    r, y = (jnp.asarray(a) for a in shapes.evans_fung(48))
    g = M.geometry(r, y)
    plan = quadrature.build_plan(48)
    D = stokes.double_layer_matrix(plan, stokes.ring_geometry(plan, g))
    ones_y = jnp.stack([0 * r, jnp.ones_like(r)], -1)
    du = jnp.einsum("iajb,jb->ia", D, ones_y)
    np.testing.assert_allclose(du[:, 1], -4 * np.pi, atol=1e-7)
    np.testing.assert_allclose(du[:, 0], 0.0, atol=1e-7)


def _discocyte_velocity(n):
    r, y = (jnp.asarray(a) for a in shapes.evans_fung(n))
    th = jnp.pi * jnp.arange(n + 1) / n
    g = M.geometry(r, y)
    fn = 1.0 + 0.5 * jnp.cos(2 * th)  # smooth, even, non-trivial normal load
    ft = 0.3 * jnp.sin(2 * th)
    f = jnp.stack([fn * g.n_r + ft * g.t_r, fn * g.n_y + ft * g.t_y], -1)
    u = stokes.single_layer_velocity(r, y, f)
    return u


def test_single_layer_converges_spectrally_on_discocyte():
    # nodes of N are a subset of those of 2N: compare at the shared nodes
    ref = _discocyte_velocity(96)
    errs = []
    for n in (12, 24, 48):
        u = _discocyte_velocity(n)
        errs.append(float(jnp.max(jnp.abs(u - ref[:: 96 // n]))))
    # spectral: each doubling gains far more than the 2^2 = 4 of a second-order method
    assert errs[1] < errs[0] / 20 and errs[2] < errs[1] / 20, errs
    assert errs[2] < 1e-7, errs


def test_single_layer_velocity_is_compiled_once_per_n_and_equals_the_eager_path():
    # issue 14: the public function compiled (one program per N) and its plan built once
    from capjax.run import CompileCounter

    r, y = shapes.evans_fung(12)
    f = jnp.stack([jnp.sin(jnp.pi * jnp.arange(13) / 12), jnp.cos(jnp.pi * jnp.arange(13) / 12)], -1)
    eager = stokes.single_layer_velocity_eager(r, y, f, viscosity=2.0)
    first = stokes.single_layer_velocity(r, y, f, viscosity=2.0)
    # XLA fuses the compiled form's products and sums differently: rounding only (measured 3e-17 and,
    # on a loaded box, 5.2e-17 against velocities of order 0.05, i.e. 0.7-1.2e-15 relative: a bound of
    # 1e-15 failed once; 1e-14 is some 50 ulp of the largest component, far below any quadrature error)
    np.testing.assert_allclose(first, eager, rtol=0, atol=1e-14 * float(jnp.abs(eager).max()))
    plan, f3 = quadrature.build_plan(12), 3.0 * f
    with CompileCounter() as cc:
        again = stokes.single_layer_velocity(r, y, f3, viscosity=1.5)  # other values, same N
    assert cc.count == 0  # neither a compile nor a new plan (a plan's numpy build compiles 3 ops)
    assert quadrature.build_plan(12) is plan  # kept, keyed by N and the rule
    assert quadrature.build_plan(12, quadrature.QuadratureRule(grading=4)) is not plan
    # linear in f / viscosity: (3 / 1.5) / (1 / 2) = 4 times the first, to rounding
    np.testing.assert_allclose(again, 4.0 * first, rtol=0, atol=1e-14 * float(jnp.abs(first).max()))
