"""Velocity and pressure off the membrane (`capjax.flow.field`) against closed forms.

Distances are in units of the node spacing h = s_theta pi / N. Measured accuracy of the
8-points-per-interval smooth quadrature (sphere, N = 32): lambda = 1: 1e-8 (u) / 3e-7 (p) at
d = h/2, 3e-12 / 7e-11 at d = h, machine precision from d = 2h; lambda = 5 (the double
layer is 1/d^2-singular): 5e-6 / 2e-4 at h/2, 1e-9 / 2e-8 at h, 1e-13 at 2h. The tests
use d >= h with tolerances one decade above the measured errors.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from capjax import theory
from capjax.flow import boundary_integral
from capjax.flow.farfield import AbstractFarField, Extensional
from capjax.flow.field import MeridianSources, _point, flow_field, flow_field_from_densities
from capjax.flow.pressure import double_layer_pressure_kernel, membrane_pressure, single_layer_pressure_kernel
from capjax.geometry import meridian as M
from capjax.geometry import shapes
from capjax.kernels import stokes
from capjax.kernels.quadrature import build_plan

N = 32
_iv = eqx.filter_jit(boundary_integral.interface_velocity)


def interface_velocity(plan, g, jump, u_inf, lam):
    return _iv(plan, g, jump, u_inf, jnp.asarray(lam))


def _sphere(n=N, a=1.0):
    r, y = (jnp.asarray(v) for v in shapes.sphere(n, a))
    return r, y, M.geometry(r, y), build_plan(n)


def _vec(g, fn, ft):
    return jnp.stack([fn * g.n_r + ft * g.t_r, fn * g.n_y + ft * g.t_y], -1)


def _shell_points(a, dists, n_theta=13):
    """Points at distance d from the sphere r = a, both sides, polar angles avoiding the poles."""
    th = np.linspace(0.1, np.pi - 0.1, n_theta)
    pts = [np.stack([(a + s * d) * np.sin(th), (a + s * d) * np.cos(th)], -1) for d in dists for s in (1, -1)]
    return np.concatenate(pts)


def test_translating_sphere_lambda1():
    # uniform Delta f = -(3/2a) U on a sphere, lambda = 1: exterior = Stokeslet + potential dipole,
    # u = (3/4) a (I/r + xx/r^3).U + (1/4) a^3 (I/r^3 - 3xx/r^5).U, p = (3/2) a U.x / r^3; interior u = U, p = 0.
    # Includes axis points (r = 0, ring modulus m = 0) inside and outside, and a mirrored point (r < 0).
    # measured max error 2e-12 (u), 4e-11 (p) at d = h
    a, U = 1.3, 0.7
    r, y, g, plan = _sphere(a=a)
    h = a * np.pi / N
    jump = jnp.stack([0 * r, -1.5 * U / a + 0 * r], -1)
    u_s = jnp.stack([0 * r, U + 0 * r], -1)
    pts = np.concatenate(
        [_shell_points(a, [h, 2 * h, 0.5]), [[0.0, 2.0], [0.0, -1.7], [0.0, 0.4], [0.0, 0.0], [-0.6, 0.9]]]
    )
    F = flow_field_from_densities(g, jump, u_s, pts)
    X = pts
    R = np.linalg.norm(X, axis=1)
    out = R > a
    xu = X[:, 1] * U
    e_y = np.array([0.0, 1.0])
    with np.errstate(all="ignore"):  # the origin is inside: its exterior formula is computed but unused
        ext = 0.75 * a * (U * e_y / R[:, None] + X * (xu / R**3)[:, None]) + 0.25 * a**3 * (
            U * e_y / R[:, None] ** 3 - 3 * X * (xu / R**5)[:, None]
        )
        p_ext = 1.5 * a * xu / R**3
    u_ex = np.where(out[:, None], ext, U * e_y)
    p_ex = np.where(out, p_ext, 0.0)
    assert np.array_equal(np.asarray(F.inside), ~out)
    np.testing.assert_allclose(F.velocity, u_ex, atol=3e-11)
    np.testing.assert_allclose(F.pressure, p_ex, atol=5e-10)
    assert float(F.velocity[-5, 0]) == 0.0  # radial velocity exactly 0 on the axis


def test_rigid_sphere_in_strain_disturbance_field():
    # fixed sphere in u = E.x, Delta f = 5 E.n, lambda = 1: the classical field (theory.rigid_sphere_flow_extensional)
    # outside, rest inside. measured 2e-13 (u), 1e-12 (p)
    e = 0.8
    r, y, g, plan = _sphere()
    jump = 5.0 * e * jnp.stack([-g.n_r, 2 * g.n_y], -1)
    h = np.pi / N
    pts = _shell_points(1.0, [h, 3 * h, 0.4, 1.5])
    F = flow_field_from_densities(g, jump, 0 * jump, pts, 1.0, Extensional(e))
    ur, uy, p = theory.rigid_sphere_flow_extensional(pts[:, 0], pts[:, 1], e=e)
    out = np.hypot(pts[:, 0], pts[:, 1]) > 1.0
    np.testing.assert_allclose(F.velocity[:, 0], np.where(out, ur, 0.0), atol=1e-10)
    np.testing.assert_allclose(F.velocity[:, 1], np.where(out, uy, 0.0), atol=1e-10)
    np.testing.assert_allclose(F.pressure, np.where(out, p, 0.0), atol=1e-9)


def _drop_field(pts, lam, e, c0, c2, ct):
    """Exact fields of the spherical drop of `test_pressure._spherical_drop_pressure` (a = 1, axis = y)."""
    A = -(2 * c2 - ct + 10 * e * (lam - 1)) / (2 * (2 * lam + 3))
    B = -(18 * c2 * lam + 12 * c2 - 13 * ct * lam - 12 * ct + 114 * e * lam**2 - 18 * e * lam - 96 * e) / (
        3 * (2 * lam + 3) * (19 * lam + 16)
    )
    C = -(16 * c2 * lam + 19 * c2 - ct * lam + ct - 95 * e * lam - 80 * e) / ((2 * lam + 3) * (19 * lam + 16))
    D = (3 * c2 + ct) / (3 * (19 * lam + 16))
    R, Y = pts[:, 0], pts[:, 1]
    rr = np.hypot(R, Y)[:, None]
    q = (2 * Y**2 - R**2)[:, None]
    Ex = np.stack([-R, 2 * Y], -1)
    uo = e * Ex + A * pts * q / rr**5 + B * (Ex / rr**5 - 2.5 * pts * q / rr**7)
    ui = C * Ex + D * (5 * rr**2 * Ex - 2 * pts * q)
    out = rr[:, 0] > 1.0
    return np.where(out[:, None], uo, ui), np.where(out, 2 * A * q[:, 0] / rr[:, 0] ** 5, c0 + 21 * lam * D * q[:, 0])


@pytest.mark.parametrize("lam", [0.3, 4.0])
def test_spherical_drop_fields_any_lambda(lam):
    # spherical drop in extension carrying a P2 normal + tangential load (Taylor-type exact solution, derived
    # with sympy), lambda != 1: exercises the double layer and the interior 1/lambda weighting.
    # measured max error at d >= h: 1e-9 (u), 2e-8 (p)
    e, c0, c2, ct = 0.5, 0.7, 0.4, -0.9
    r, y, g, plan = _sphere()
    c, s = g.n_y, g.n_r
    jump = _vec(g, c0 + c2 * (3 * c**2 - 1), ct * s * c)
    ff = Extensional(e)
    u = interface_velocity(plan, g, jump, ff.velocity(r, y), lam)
    h = np.pi / N
    pts = _shell_points(1.0, [h, 2 * h, 0.3, 0.7])
    F = flow_field_from_densities(g, jump, u, pts, lam, ff)
    u_ex, p_ex = _drop_field(pts, lam, e, c0, c2, ct)
    np.testing.assert_allclose(F.velocity, u_ex, atol=1e-8)
    np.testing.assert_allclose(F.pressure, p_ex, atol=2e-7)


def test_hadamard_rybczynski_drop_fields():
    # translating drop, lambda = 2, Delta f = (c0 + c1 cos) n: U = -2(1+lam) c1/(3(3lam+2));
    # outside u = alpha (I/r + xx/r^3).U + beta (I/r^3 - 3xx/r^5).U, alpha = (2+3lam)/(4(1+lam)),
    # beta = lam/(4(1+lam)), p = 2 alpha U.x/r^3; inside u = a1 U + a2 (2 r^2 U - x (x.U)),
    # a2 = -1/(2(1+lam)), a1 = 1 - a2, p = c0 + 10 lam a2 U.x (Happel & Brenner 1965 §4.23). measured 1e-9 / 2e-8
    lam, c0, c1 = 2.0, 0.3, -1.2
    r, y, g, plan = _sphere()
    jump = _vec(g, c0 + c1 * g.n_y, 0 * r)
    u = interface_velocity(plan, g, jump, 0 * jump, lam)
    U = -2 * (1 + lam) * c1 / (3 * (3 * lam + 2))
    h = np.pi / N
    pts = _shell_points(1.0, [h, 3 * h, 0.5])
    F = flow_field_from_densities(g, jump, u, pts, lam)
    R = np.hypot(pts[:, 0], pts[:, 1])[:, None]
    xu = pts[:, 1:2] * U
    ey = np.array([0.0, 1.0]) * U
    al, be = (2 + 3 * lam) / (4 * (1 + lam)), lam / (4 * (1 + lam))
    a2 = -1 / (2 * (1 + lam))
    uo = al * (ey / R + pts * xu / R**3) + be * (ey / R**3 - 3 * pts * xu / R**5)
    ui = (1 - a2) * ey + a2 * (2 * R**2 * ey - pts * xu)
    out = R[:, 0] > 1
    np.testing.assert_allclose(F.velocity, np.where(out[:, None], uo, ui), atol=1e-8)
    p_ex = np.where(out, 2 * al * xu[:, 0] / R[:, 0] ** 3, c0 + 10 * lam * a2 * xu[:, 0])
    np.testing.assert_allclose(F.pressure, p_ex, atol=2e-7)


class _QuadraticFlow(AbstractFarField):
    r"""A Stokes flow regular in all space: $\mathbf u=k(5\rho^2\hat E\mathbf x-2\mathbf x\,q)$,
    $q=\mathbf x\cdot\hat E\cdot\mathbf x$,
    $\hat E=\mathrm{diag}(-1,2)$ in (r, y), pressure $21kq$ (viscosity 1)."""

    k: float

    def velocity(self, r, y):
        rho2, q = r**2 + y**2, 2 * y**2 - r**2
        return self.k * jnp.stack([-5 * rho2 * r - 2 * r * q, 10 * rho2 * y - 2 * y * q], -1)

    def pressure(self, r, y):
        return 21.0 * self.k * (2 * y**2 - r**2)

    def strain_dot(self, r, y, n_r, n_y):
        """$\\mathbf e\\cdot\\mathbf n$,
        $e_{ik}=k[3(x_k(\\hat E x)_i+x_i(\\hat E x)_k)+5\\rho^2\\hat E_{ik}-2\\delta_{ik}q]$."""
        rho2, q = r**2 + y**2, 2 * y**2 - r**2
        ex = jnp.stack([-r, 2 * y], -1)
        x = jnp.stack([r, y], -1)
        n = jnp.stack([n_r, n_y], -1)
        xn = jnp.sum(x * n, -1, keepdims=True)
        exn = jnp.sum(ex * n, -1, keepdims=True)
        return self.k * (
            3 * (ex * xn + x * exn) + 5 * rho2[:, None] * jnp.stack([-n_r, 2 * n_y], -1) - 2 * q[:, None] * n
        )


def test_capsule_invisible_in_quadratic_flow_discocyte():
    # manufactured exact solution on a NON-spherical shape, lambda = 3: if the imposed flow (u, p) is regular in all
    # space, the capsule with Delta f = (1 - lam)(-p n + 2 e.n) leaves it undisturbed: u = u_inf everywhere,
    # p_out = p_inf, p_in = lam p_inf. Checks the BIE, the membrane pressure (first-kind composite solve,
    # div_s u term, p_inf) and the off-surface field with its inside/outside test, on the discocyte (N = 48).
    # measured (|p| <= 12, |u| <= 2.4): u on membrane 2.6e-10; membrane pressure 4.1e-7 (out) / 4.8e-7 (in)
    # [N = 32: 1.4e-4, N = 64: 1e-9: the first-kind solve costs ~3 decades against the velocity];
    # field at d >= h: 4e-10 (u), 7e-9 (p)
    lam, n = 3.0, 48
    r, y = (jnp.asarray(v) for v in shapes.evans_fung(n))
    g = M.geometry(r, y)
    plan = build_plan(n)
    ff = _QuadraticFlow(0.3)
    p_inf = ff.pressure(r, y)
    en = ff.strain_dot(r, y, g.n_r, g.n_y)
    jump = (1 - lam) * (-p_inf[:, None] * jnp.stack([g.n_r, g.n_y], -1) + 2 * en)
    u = interface_velocity(plan, g, jump, ff.velocity(r, y), lam)
    np.testing.assert_allclose(u, ff.velocity(r, y), atol=3e-9)
    p = membrane_pressure(plan, g, jump, u, lam, p_inf)
    np.testing.assert_allclose(p.outside, p_inf, atol=4e-6)
    np.testing.assert_allclose(p.inside, lam * p_inf, atol=5e-6)
    h = float(jnp.max(g.s_t)) * np.pi / n
    idx = np.arange(2, n - 1, 3)
    pts = np.concatenate(
        [np.stack([r[idx] + s * d * g.n_r[idx], y[idx] + s * d * g.n_y[idx]], -1) for d in (h, 0.5) for s in (1, -1)]
        + [np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0], [2.0, 1.5]])]
    )
    F = flow_field_from_densities(g, jump, u, pts, lam, ff, min_distance=0.9 * h)
    ok = np.isfinite(np.asarray(F.pressure))
    assert ok.sum() >= len(pts) - 4  # inward offsets of 0.5 through the thin dimple come too close: masked
    P = jnp.asarray(pts[ok])
    inside = np.asarray(F.inside)[ok]
    np.testing.assert_allclose(np.asarray(F.velocity)[ok], ff.velocity(P[:, 0], P[:, 1]), atol=5e-9)
    scale = np.where(inside, lam, 1.0)
    np.testing.assert_allclose(np.asarray(F.pressure)[ok], scale * ff.pressure(P[:, 0], P[:, 1]), atol=1e-7)
    # the centre (inside the thin dimple), a point above the dimple (outside), the rim (inside), far (outside)
    np.testing.assert_array_equal(np.asarray(F.inside)[-4:], [True, False, True, False])


def test_continuity_across_the_membrane():
    # general load on the oblate P2 shape (eps = -0.3), lambda = 5, extension: cubic extrapolation to the membrane
    # of u and p sampled at d = (1, 2, 3, 4) f h on either side (16-point panels, so that the smooth quadrature is
    # not the limit at d = h/4) must give the boundary-integral velocity and the two membrane pressures
    # (double-layer pressure off the surface vs composite single layer on it). Measured max |error|
    # (u out, u in, p out, p in) with |u| <= 0.095, |p| <= 2.5:
    #   f = 1/2: 1.0e-3, 6.1e-5, 3.1e-3, 1.9e-3;  f = 1/4: 1.1e-4, 6.0e-6, 3.1e-4, 1.8e-4
    # i.e. a factor ~10 per halving (the O(d^4) extrapolation error, pre-asymptotic): continuity on both sides.
    lam, n = 5.0, N
    r, y = (jnp.asarray(v) for v in shapes.legendre_p2(n, -0.3))
    g = M.geometry(r, y)
    plan = build_plan(n)
    th = jnp.pi * jnp.arange(n + 1) / n
    jump = _vec(g, 1.0 + 0.5 * jnp.cos(2 * th), 0.3 * jnp.sin(2 * th))
    ff = Extensional(0.2)
    u = interface_velocity(plan, g, jump, ff.velocity(r, y), lam)
    p = membrane_pressure(plan, g, jump, u, lam)
    idx = np.arange(1, n, 2)
    hl = np.asarray(g.s_t[idx]) * np.pi / n

    def extrapolate(fac):
        pts = [
            np.stack([r[idx] + s * k * fac * hl * g.n_r[idx], y[idx] + s * k * fac * hl * g.n_y[idx]], -1)
            for k in (1, 2, 3, 4)
            for s in (1, -1)
        ]
        F = flow_field_from_densities(g, jump, u, np.concatenate(pts), lam, ff, order=16, min_distance=0.0)
        V = np.asarray(F.velocity).reshape(4, 2, len(idx), 2)
        P = np.asarray(F.pressure).reshape(4, 2, len(idx))
        w = (4, -6, 4, -1)
        ext = lambda A: sum(wk * A[k] for k, wk in enumerate(w))  # noqa: E731
        return (
            np.abs(ext(V[:, 0]) - u[idx]).max(),
            np.abs(ext(V[:, 1]) - u[idx]).max(),
            np.abs(ext(P[:, 0]) - p.outside[idx]).max(),
            np.abs(ext(P[:, 1]) - p.inside[idx]).max(),
        )

    e1 = extrapolate(0.5)
    e2 = extrapolate(0.25)
    umax, pmax = float(jnp.max(jnp.abs(u))), float(jnp.max(jnp.abs(p.inside)))
    assert max(e2[:2]) < 3e-3 * umax and max(e2[2:]) < 3e-4 * pmax, e2
    assert all(b < a / 6 for a, b in zip(e1, e2)), (e1, e2)


def test_fused_kernels_match_stokes_kernels():
    # the fused evaluation in field._point equals the kernels of kernels.stokes and flow.pressure (measured 1e-15 rel.)
    rng = np.random.default_rng(0)
    q = 40
    src = MeridianSources(
        sigma=jnp.asarray(rng.uniform(0.1, 1.0, q)),
        x=jnp.asarray(rng.uniform(-1, 1, q)),
        n_sigma=jnp.asarray(np.cos(t := rng.uniform(0, np.pi, q))),
        n_x=jnp.asarray(np.sin(t)),
        dl=jnp.asarray(rng.uniform(0.01, 0.1, q)),
        jump=jnp.asarray(rng.normal(size=(q, 2))),
        velocity=jnp.asarray(rng.normal(size=(q, 2))),
    )
    for s0, x0 in ((0.7, 0.3), (0.0, 0.5), (1.4, -2.0)):
        sl, dl, psl, pdl = _point(src, jnp.asarray(s0), jnp.asarray(x0), True)
        from capjax.flow.field import _ring

        g = _ring(src, jnp.asarray(s0), jnp.asarray(x0))
        ref_sl = jnp.einsum("q,qab,qb->a", g.dl, stokes.single_layer_kernel(g), src.jump)
        ref_dl = jnp.einsum("q,qab,qb->a", g.dl, stokes.double_layer_kernel(g), src.velocity)
        ref_psl = jnp.einsum("q,qa,qa->", g.dl, single_layer_pressure_kernel(g), src.jump)
        ref_pdl = jnp.einsum("q,qa,qa->", g.dl, double_layer_pressure_kernel(g), src.velocity)
        for a, b in ((sl, ref_sl), (dl, ref_dl), (psl, ref_psl), (pdl, ref_pdl)):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * float(jnp.max(jnp.abs(b))))


def test_model_api_gradients_finite_on_axis_and_masked():
    # flow_field(model, state, points) for a drop in extension (Taylor: u inside = 5/(2lam+3) E.x, lambda = 2),
    # points on the axis and on the membrane (masked -> NaN); gradients w.r.t. the flow rate stay finite.
    # measured 1e-13
    from capjax import CapsuleModel, ConstantTension

    lam, e = 2.0, 0.4
    r, y = shapes.sphere(16)
    pts = jnp.asarray([[0.0, 0.5], [0.0, 1.6], [0.3, 0.2], [0.0, 1.0], [float(r[3]), float(y[3])]])

    def field(rate):
        model = CapsuleModel.create(r, y, ConstantTension(0.5), Extensional(rate), viscosity_ratio=lam)
        return flow_field(model, model.initial_state(), pts)

    def loss(rate):
        f = field(rate)
        return jnp.sum(jnp.where(jnp.isnan(f.velocity), 0.0, f.velocity) ** 2) + jnp.nansum(f.pressure), f

    (_, F), gr = jax.value_and_grad(loss, has_aux=True)(jnp.asarray(e))
    assert np.isfinite(float(gr)) and float(gr) != 0.0
    k = 5 / (2 * lam + 3)
    np.testing.assert_allclose(F.velocity[0], [0.0, 2 * e * k * 0.5], atol=1e-10)
    np.testing.assert_allclose(F.velocity[2], [-e * k * 0.3, 2 * e * k * 0.2], atol=1e-10)
    assert np.all(np.isnan(np.asarray(F.velocity[3:]))) and np.all(np.isnan(np.asarray(F.pressure[3:])))


def test_plot_flow_field_returns_grid_arrays():
    # streamline figure helper: checks the arrays it plots (not pixels). Drop in extension, lambda = 2: the
    # interior is Taylor's pure strain 5/(2 lam + 3) E.x; mirror symmetry about the axis; points next to the
    # membrane masked.
    import matplotlib.pyplot as plt

    from capjax import CapsuleModel, ConstantTension
    from capjax.io.streamlines import plot_flow_field

    lam, e = 2.0, 0.4
    r, y = shapes.sphere(16)
    model = CapsuleModel.create(r, y, ConstantTension(0.5), Extensional(e), viscosity_ratio=lam)
    fig, ax = plt.subplots()
    g = plot_flow_field(ax, model, model.initial_state(), shape=(21, 11), extent=(-2.0, 2.0, 2.0))
    assert g.u_y.shape == g.u_r.shape == g.pressure.shape == g.mask.shape == (11, 21)
    assert g.r.shape == (11,) and g.y.shape == (21,) and g.r[5] == 0.0
    np.testing.assert_array_equal(g.mask, g.mask[::-1])
    np.testing.assert_allclose(np.nan_to_num(g.u_y), np.nan_to_num(g.u_y[::-1]), atol=1e-14)
    np.testing.assert_allclose(np.nan_to_num(g.u_r), -np.nan_to_num(g.u_r[::-1]), atol=1e-14)
    R, Y = np.meshgrid(g.r, g.y, indexing="ij")
    rho = np.hypot(R, Y)
    assert np.all(g.mask[np.abs(rho - 1.0) < 0.05]) and not np.any(g.mask[np.abs(rho - 1.0) > 0.2])
    k = 5 / (2 * lam + 3)
    ins = g.inside & ~g.mask
    assert ins.sum() >= 5 and np.array_equal(g.inside, rho < 1.0)
    # grid points down to the default min_distance h/2 (h = pi/16 here): measured 1.5e-7 (module doc: 5e-6 at h/2
    # for lambda = 5)
    np.testing.assert_allclose(g.u_y[ins], 2 * e * k * Y[ins], atol=1e-6)
    np.testing.assert_allclose(g.u_r[ins], -e * k * R[ins], atol=1e-6)
    assert len(ax.collections) >= 2  # the pcolormesh and the streamlines
    plt.close(fig)


def test_axis_gradients_match_the_off_axis_limit():
    # d/d(r, y) of (u_r, u_y, p) at a target ON the axis equals its value a hair off the axis (1e-7): u_r is odd
    # in r (du_r/dr != 0, kept although u_r = 0 exactly there), u_y and p are even (d/dr = 0). Guards the
    # one-sided clips of the ring modulus and the stop-gradient trick. measured agreement 1e-8 (the O(r) offset)
    r, y = (jnp.asarray(v) for v in shapes.sphere(16))
    g = M.geometry(r, y)
    th = jnp.pi * jnp.arange(17) / 16
    jump = jnp.stack([0.3 * jnp.sin(2 * th), 1 + 0.5 * jnp.cos(2 * th)], -1)

    def fields(pt):
        F = flow_field_from_densities(g, jump, 0.3 * jump, pt[None, :], 2.0, batch_size=8)
        return jnp.stack([F.velocity[0, 0], F.velocity[0, 1], F.pressure[0]])

    jac = jax.jit(jax.jacfwd(fields))
    for y0 in (0.5, 1.5):
        on = np.asarray(jac(jnp.asarray([0.0, y0])))
        off = np.asarray(jac(jnp.asarray([1e-7, y0])))
        np.testing.assert_allclose(on, off, atol=1e-6)
        assert abs(on[0, 0]) > 1e-3 and np.all(np.abs(on[1:, 0]) < 1e-12)


def test_matched_viscosities_are_a_structural_choice_and_a_traced_lambda_gives_the_same_velocity():
    # lambda = 1 (the single layer alone) is fixed where the model is built, from the number given
    # (stored as None), never from a value that may be traced; a JAX array lambda keeps the general
    # form (valid at lambda = 1 too, kappa = 0), so tracing it changes neither the velocity nor the variant
    from capjax import CapsuleModel, Skalak

    r, y = shapes.legendre_p2(12, -0.3)
    law, far = Skalak.from_young(1.0, 1.0), Extensional(0.1)
    for lam in (1.0, 5.0):
        concrete = CapsuleModel.create(r, y, law, far, viscosity_ratio=lam)
        assert (concrete.viscosity_ratio is None) == (lam == 1.0)
        traced = CapsuleModel.create(r, y, law, far, viscosity_ratio=jnp.asarray(lam))
        state = concrete.initial_state()
        u = concrete.velocity(state)
        np.testing.assert_allclose(eqx.filter_jit(type(concrete).velocity)(traced, state), u, rtol=0, atol=1e-14)
        np.testing.assert_allclose(jax.jit(type(concrete).velocity)(concrete, state), u, rtol=0, atol=1e-14)
        if lam == 1.0:  # the matched model compiles no double layer; the traced 1 does
            size = [len(str(jax.make_jaxpr(m.velocity)(state))) for m in (concrete, traced)]
            assert size[0] < 0.8 * size[1], size
