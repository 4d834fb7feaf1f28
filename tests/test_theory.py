"""Consistency checks of the closed-form small-deformation oracle
(capjax/theory/).  Pure numpy; the package is loaded from its files so these
tests run even if the rest of capjax is mid-edit.  Coordinates (r, y), y the
symmetry axis, theta from +y."""

import ast
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

_DIR = Path(__file__).resolve().parents[1] / "capjax" / "theory"
_spec = importlib.util.spec_from_file_location(
    "capjax_theory_standalone", _DIR / "__init__.py", submodule_search_locations=[str(_DIR)]
)
th = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = th  # the submodules' relative imports resolve through it
_spec.loader.exec_module(th)

NUS = [-0.5, 0.0, 1.0 / 3.0, 0.5, 0.9, 1.0]


def test_module_imports_only_numpy_and_math():
    mods = set()
    for path in _DIR.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                mods |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:  # relative: within the package
                mods.add((node.module or "").split(".")[0])
    assert mods <= {"numpy", "math", "__future__", "typing"}, mods


def test_every_public_name_is_exported():
    # the package re-exports each submodule's public names (`from .x import Y as Y`)
    for sub in ("capsule", "drop", "electric", "membrane", "rigid_sphere", "shape"):
        for name in getattr(th, sub).__all__:
            assert getattr(th, name) is getattr(getattr(th, sub), name), (sub, name)


# --------------------------------------------------------------------------
# geometry
# --------------------------------------------------------------------------


def _taylor_D_numeric(r_of_theta, n=20001):
    t = np.linspace(0.0, math.pi, n)
    r = r_of_theta(t)
    L = np.max(r * np.cos(t)) - np.min(r * np.cos(t))  # along y
    B = 2.0 * np.max(r * np.sin(t))  # 2 max r
    return (L - B) / (L + B)


@pytest.mark.parametrize("f", [-0.24, -0.1, -0.01, 0.0, 0.02, 0.15, 0.28])
def test_taylor_deformation_of_p2_surface_is_exact(f):
    D_num = _taylor_D_numeric(lambda t: 1.0 + f * th.legendre_p2(np.cos(t)))
    assert th.taylor_deformation_from_p2(f) == pytest.approx(D_num, abs=1e-7)
    assert th.p2_from_taylor_deformation(th.taylor_deformation_from_p2(f)) == pytest.approx(f, abs=1e-14)
    if f != 0.0:  # first order: D = 3f/4
        assert th.taylor_deformation_from_p2(f) / f == pytest.approx(0.75, rel=0.5 * abs(f))


def test_taylor_relation_fails_outside_exact_range():
    f = 0.4  # > 2/7: the widest section is no longer the equator
    D_num = _taylor_D_numeric(lambda t: 1.0 + f * th.legendre_p2(np.cos(t)))
    assert abs(th.taylor_deformation_from_p2(f) - D_num) > 1e-4


# --------------------------------------------------------------------------
# capsule
# --------------------------------------------------------------------------


def test_capsule_extensional_formula_and_linearity():
    for nu in NUS:
        for Ca in (1e-4, 3e-3):
            assert th.capsule_deformation_extensional(Ca, nu) == pytest.approx(7.5 * (2 + nu) * Ca, rel=1e-14)
            assert th.capsule_p2_amplitude_extensional(Ca, nu) == pytest.approx(10 * (2 + nu) * Ca, rel=1e-14)
    Ca = np.array([1e-4, 2e-4, 4e-4])
    D = th.capsule_deformation_extensional(Ca, 0.5)
    np.testing.assert_allclose(D / Ca, D[0] / Ca[0], rtol=1e-14)
    assert th.capsule_deformation_extensional(0.0, 0.3) == 0.0


def test_neo_hookean_values():
    assert th.NEO_HOOKEAN_POISSON == 0.5
    assert th.young_over_shear(th.NEO_HOOKEAN_POISSON) == th.NEO_HOOKEAN_YOUNG_OVER_SHEAR == 3.0
    assert th.area_over_shear(0.5) == pytest.approx(3.0)
    Ca_f = 1e-3
    D = th.capsule_deformation_extensional(Ca_f, th.NEO_HOOKEAN_POISSON)
    assert D == pytest.approx(75.0 / 4.0 * Ca_f)
    # in terms of the shear modulus: mu e a / G_s = 3 Ca_f
    assert D / (3 * Ca_f) == pytest.approx(25.0 / 4.0)


def _linear_flow_D(E, coeff, plane):
    """D measured in the plane spanned by the two unit vectors in ``plane``,
    for the first-order shape r = 1 + coeff * n.E.n (linearised)."""
    u, v = plane
    phi = np.linspace(0, 2 * np.pi, 7201)
    n = np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v
    nen = np.einsum("ij,jk,ik->i", n, E, n)
    r = 1.0 + coeff * nen
    return (r.max() - r.min()) / 2.0  # first order: (rmax-rmin)/(rmax+rmin)


@pytest.mark.parametrize("nu", NUS)
def test_shear_reduction_reproduces_barthes_biesel_rallison(nu):
    # r = a[1 + 5(2+nu) (mu a/E_s) n.E.n]; simple shear u = gdot y e_x
    gdot, Es = 1.0, 1.0
    c = th.capsule_linear_flow_coefficient(nu)
    E_shear = 0.5 * gdot * np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, 0]])
    ex, ey, _ = np.eye(3)
    D_shear = _linear_flow_D(E_shear, c / Es, (ex, ey))
    G = Es / th.young_over_shear(nu)
    bbr = 1.25 * (2 + nu) / (1 + nu) * gdot / G  # Barthes-Biesel & Rallison 1981
    assert D_shear == pytest.approx(bbr, rel=1e-6)
    assert th.capsule_deformation_shear(gdot / Es, nu) == pytest.approx(bbr, rel=1e-12)
    # the same construction in uniaxial extension (along y) gives the extensional result
    e = 1.0
    E_ext = e * np.diag([-1.0, 2.0, -1.0])
    assert _linear_flow_D(E_ext, c / Es, (ex, ey)) == pytest.approx(
        th.capsule_deformation_extensional(e / Es, nu), rel=1e-6
    )


def test_neo_hookean_shear_25_over_4():
    # Barthes-Biesel (1980): D = 25/4 Ca with Ca = mu gdot a / E_s  (E_s = 3 G_s);
    # i.e. 25/12 in terms of the surface shear modulus G_s.
    assert th.capsule_deformation_shear(1.0, th.NEO_HOOKEAN_POISSON) == pytest.approx(25.0 / 4.0)
    assert th.capsule_deformation_shear(1.0 / 3.0, 0.5) == pytest.approx(25.0 / 12.0)


def test_skalak_limits():
    assert th.skalak_poisson(1.0) == pytest.approx(th.NEO_HOOKEAN_POISSON)
    assert th.skalak_young_over_shear(1.0) == pytest.approx(3.0)
    for C in (0.1, 1.0, 10.0):
        nu = th.skalak_poisson(C)
        assert th.skalak_young_over_shear(C) == pytest.approx(2 * (1 + 2 * C) / (1 + C))
        assert th.area_over_shear(nu) == pytest.approx(th.skalak_area_over_shear(C))
    assert th.skalak_poisson(math.inf) == 1.0
    # C -> inf: area-incompressible membrane.  In units of mu e a / G_s:
    for C in (1e6, 1e9, math.inf):
        nu = th.skalak_poisson(C)
        Es_over_G = th.skalak_young_over_shear(C)
        Ca_G = 1e-3
        D = th.capsule_deformation_extensional(Ca_G / Es_over_G, nu)
        assert D == pytest.approx(45.0 / 8.0 * Ca_G, rel=1e-5)
        sol = th.capsule_first_order_extensional(Ca_G / Es_over_G, nu)
        assert abs(sol.area_dilatation) <= 1e-5 * sol.f
    # direct K -> inf solution: tr(eps) = 2f - 6g = 0 and g = 5/2 mu e a/G
    sol = th.capsule_first_order_extensional(1.0 / 4.0, 1.0)
    assert sol.f == pytest.approx(3 * sol.g) and sol.g == pytest.approx(2.5)


def test_invalid_poisson_ratio():
    with pytest.raises(ValueError):
        th.capsule_deformation_extensional(1e-3, 1.5)
    with pytest.raises(ValueError):
        th.capsule_deformation_extensional(1e-3, -1.0)


@pytest.mark.parametrize("nu", [0.0, 0.5, 0.8])
def test_capsule_membrane_equilibrium_and_constitutive_consistency(nu):
    mu, e, a = 1.3, 0.7, 1.1
    Es = 2.0
    Ca_f = mu * e * a / Es
    t = np.linspace(0.05, math.pi - 0.05, 41)
    Ttt, Tpp = th.capsule_tensions_extensional(t, mu, e, a)
    # tensions from the displacement-derived strains through the linear law
    ett, epp = th.capsule_strains_extensional(t, Ca_f, nu)
    G = Es / th.young_over_shear(nu)
    K = G * th.area_over_shear(nu)
    np.testing.assert_allclose((K + G) * ett + (K - G) * epp, Ttt, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose((K + G) * epp + (K - G) * ett, Tpp, rtol=1e-12, atol=1e-12)
    # strains from displacements (finite differences of w)
    h = 1e-5
    wn, wt = th.capsule_displacement_extensional(t, Ca_f, nu, a)
    _, wtp = th.capsule_displacement_extensional(t + h, Ca_f, nu, a)
    _, wtm = th.capsule_displacement_extensional(t - h, Ca_f, nu, a)
    np.testing.assert_allclose(((wtp - wtm) / (2 * h) + wn) / a, ett, atol=1e-8)
    np.testing.assert_allclose((wt / np.tan(t) + wn) / a, epp, atol=1e-12)
    # equilibrium with the rigid-sphere load q = 5 mu E.n
    q = th.rigid_sphere_traction_extensional(t, mu, e)
    np.testing.assert_allclose((Ttt + Tpp) / a, q.f_n, rtol=1e-12, atol=1e-12)
    Tp, _ = th.capsule_tensions_extensional(t + h, mu, e, a)
    Tm, _ = th.capsule_tensions_extensional(t - h, mu, e, a)
    tang = (Tp - Tm) / (2 * h) + (Ttt - Tpp) / np.tan(t) + a * q.f_theta
    np.testing.assert_allclose(tang, 0.0, atol=1e-8)


def test_capsule_material_points_lie_on_first_order_shape():
    Ca_f, nu, a = 1e-4, 0.5, 1.0
    t0 = np.linspace(0, math.pi, 33)
    r, y = th.capsule_material_positions_extensional(t0, Ca_f, nu, a)
    R, tt = np.hypot(r, y), np.arctan2(r, y)  # theta from +y
    f = th.capsule_p2_amplitude_extensional(Ca_f, nu)
    np.testing.assert_allclose(R, a * (1 + f * th.legendre_p2(np.cos(tt))), atol=20 * f**2)
    rs, ys = th.capsule_shape_extensional(tt, Ca_f, nu, a)
    np.testing.assert_allclose(np.hypot(rs, ys), R, atol=20 * f**2)
    np.testing.assert_allclose(np.arctan2(rs, ys), tt, atol=1e-14)


# --------------------------------------------------------------------------
# drop
# --------------------------------------------------------------------------


def test_drop_limits_and_shear_reduction():
    Ca = 1e-3
    assert th.drop_deformation_extensional(Ca, 0.0) == pytest.approx(3.0 * Ca)
    assert th.drop_deformation_extensional(Ca, 1.0) == pytest.approx(105.0 / 32.0 * Ca)
    assert th.drop_deformation_extensional(Ca, math.inf) == pytest.approx(57.0 / 16.0 * Ca)
    assert th.drop_deformation_extensional(Ca, 1e12) == pytest.approx(57.0 / 16.0 * Ca, rel=1e-9)
    assert th.drop_deformation_shear(Ca, 0.0) == pytest.approx(Ca)
    assert th.drop_deformation_shear(Ca, math.inf) == pytest.approx(19.0 / 16.0 * Ca)
    for lam in (0.0, 0.2, 1.0, 5.0, 100.0):
        taylor = Ca * (19 * lam + 16) / (16 * lam + 16)
        assert th.drop_deformation_shear(Ca, lam) == pytest.approx(taylor, rel=1e-14)
        assert th.drop_deformation_extensional(Ca, lam) == pytest.approx(3 * taylor, rel=1e-14)
        # linear-flow construction r = 1 + c n.E.n
        c = th.drop_linear_flow_coefficient(lam) * Ca  # mu a/gamma = Ca/e with e = 1
        E_ext = np.diag([-1.0, 2.0, -1.0])  # extension along y
        ex, ey, _ = np.eye(3)
        assert _linear_flow_D(E_ext, c, (ex, ey)) == pytest.approx(th.drop_deformation_extensional(Ca, lam), rel=1e-6)
        E_sh = 0.5 * np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, 0]])
        assert _linear_flow_D(E_sh, c, (ex, ey)) == pytest.approx(taylor, rel=1e-6)
    D = th.drop_deformation_extensional(np.array([1e-3, 2e-3]), 2.0)
    assert D[1] == pytest.approx(2 * D[0], rel=1e-14)


def test_drop_steady_amplitude_is_forcing_over_relaxation():
    # df/dt = 10 e/(2 lam + 3) - s f  ->  f_steady = 10 e /((2 lam + 3) s)
    for lam in (0.0, 0.5, 1.0, 7.0):
        e, gamma, mu, a = 0.3, 2.0, 1.5, 0.8
        Ca = mu * e * a / gamma
        un, _ = th.spherical_drop_velocity_extensional(0.0, lam, e, a)  # = a df/dt at the pole
        s = th.drop_relaxation_rate(lam, gamma, mu, a)
        assert (un / a) / s == pytest.approx(th.drop_p2_amplitude_extensional(Ca, lam), rel=1e-13)


def test_spherical_drop_lambda_one_is_invisible():
    t = np.linspace(0, math.pi, 17)
    un, ut = th.spherical_drop_velocity_extensional(t, 1.0, e=0.5, a=2.0)
    c, s = np.cos(t), np.sin(t)
    ur, uy = -0.5 * (2.0 * s), 0.5 * 2 * (2.0 * c)  # u_inf = e (-r, 2y) on R = 2
    np.testing.assert_allclose(un, ur * s + uy * c, atol=1e-14)  # n = (sin, cos)
    np.testing.assert_allclose(ut, ur * c - uy * s, atol=1e-14)  # e_theta = (cos, -sin)
    np.testing.assert_allclose(th.drop_steady_interface_velocity_extensional(t, 1e15), 0.0, atol=1e-14)


# --------------------------------------------------------------------------
# rigid sphere in a straining flow
# --------------------------------------------------------------------------


def _fd_grad_u(fun, X, h=1e-4):
    J = np.zeros(X.shape[:-1] + (3, 3))
    for j in range(3):
        dX = np.zeros(3)
        dX[j] = h
        J[..., :, j] = (fun(X + dX)[0] - fun(X - dX)[0]) / (2 * h)
    return J


def _random_E(rng):
    A = rng.normal(size=(3, 3))
    E = 0.5 * (A + A.T)
    return E - np.trace(E) / 3 * np.eye(3)


def test_rigid_sphere_flow_solves_stokes_with_no_slip():
    rng = np.random.default_rng(0)
    E, mu, a = _random_E(rng), 1.7, 0.9
    fun = lambda X: th.rigid_sphere_flow(X, E, mu, a)
    d = rng.normal(size=(20, 3))
    X = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(1.2 * a, 3 * a, size=(20, 1))
    h = 1e-3
    lap = np.zeros((20, 3))
    gp = np.zeros((20, 3))
    for j in range(3):
        dX = np.zeros(3)
        dX[j] = h
        up, pp = fun(X + dX)
        um, pm = fun(X - dX)
        u0, _ = fun(X)
        lap += (up - 2 * u0 + um) / h**2
        gp[:, j] = (pp - pm) / (2 * h)
    np.testing.assert_allclose(mu * lap - gp, 0.0, atol=1e-4)
    div = np.trace(_fd_grad_u(fun, X), axis1=-2, axis2=-1)
    np.testing.assert_allclose(div, 0.0, atol=1e-7)
    n = d / np.linalg.norm(d, axis=1, keepdims=True)
    u_s, p_s = fun(a * n)
    np.testing.assert_allclose(u_s, 0.0, atol=1e-13)
    # far field tends to E.x
    Xf = 1e4 * n
    np.testing.assert_allclose(fun(Xf)[0], Xf @ E.T, rtol=0, atol=1e-4 * np.abs(Xf @ E.T).max())
    # surface traction (one-sided FD just outside would be biased: use centred
    # differences of the analytic field, which is smooth across r = a)
    J = _fd_grad_u(fun, a * n, h=1e-5)
    sig = -p_s[:, None, None] * np.eye(3) + mu * (J + np.swapaxes(J, -1, -2))
    f = np.einsum("nij,nj->ni", sig, n)
    np.testing.assert_allclose(f, 5 * mu * n @ E.T, atol=1e-7)
    np.testing.assert_allclose(p_s, -5 * mu * np.einsum("ni,ij,nj->n", n, E, n), atol=1e-12)


def test_axisymmetric_flow_and_traction_match_cartesian():
    mu, e, a = 0.8, 1.3, 1.2
    E = e * np.diag([-1.0, 2.0, -1.0])  # extension along y
    r = np.array([1.4, 0.2, 0.9, 2.5])
    y = np.array([0.3, 1.5, -2.0, 0.0])
    ur, uy, p = th.rigid_sphere_flow_extensional(r, y, mu, e, a)
    u3, p3 = th.rigid_sphere_flow(np.stack([r, y, 0 * r], -1), E, mu, a)
    np.testing.assert_allclose(ur, u3[:, 0], rtol=1e-13)
    np.testing.assert_allclose(uy, u3[:, 1], rtol=1e-13)
    np.testing.assert_allclose(p, p3, rtol=1e-13)
    t = np.linspace(0, math.pi, 13)
    tr = th.rigid_sphere_traction_extensional(t, mu, e)
    n = np.stack([np.sin(t), np.cos(t), 0 * t], -1)
    f = 5 * mu * n @ E.T
    np.testing.assert_allclose(tr.f_r, f[:, 0], atol=1e-13)
    np.testing.assert_allclose(tr.f_y, f[:, 1], atol=1e-13)
    np.testing.assert_allclose(tr.f_n, 10 * mu * e * th.legendre_p2(np.cos(t)), atol=1e-13)
    np.testing.assert_allclose(tr.f_theta, -15 * mu * e * np.sin(t) * np.cos(t), atol=1e-13)
    np.testing.assert_allclose(tr.p, th.rigid_sphere_surface_pressure_extensional(t, mu, e), atol=1e-13)
    _, _, p_surf = th.rigid_sphere_flow_extensional(a * np.sin(t), a * np.cos(t), mu, e, a)
    np.testing.assert_allclose(tr.p, p_surf, atol=1e-12)
    dist = th.rigid_sphere_traction_extensional(t, mu, e, part="disturbance")
    np.testing.assert_allclose(dist.f_y, 0.6 * tr.f_y, atol=1e-13)
    with pytest.raises(ValueError):
        th.rigid_sphere_traction_extensional(t, part="bogus")


def test_rigid_sphere_force_and_stresslet():
    mu, e, a = 1.0, 1.0, 1.0
    c, w = np.polynomial.legendre.leggauss(16)  # c = cos(theta)
    t = np.arccos(c)
    tr = th.rigid_sphere_traction_extensional(t, mu, e)
    dS = 2 * math.pi * a**2 * w
    assert np.sum(tr.f_y * dS) == pytest.approx(0.0, abs=1e-13)
    # S_yy = int y f_y dS = (20/3) pi mu a^3 E_yy, E_yy = 2e
    Syy = np.sum(a * c * tr.f_y * dS)
    assert Syy == pytest.approx(th.rigid_sphere_stresslet_coefficient() * mu * a**3 * 2 * e, rel=1e-13)
