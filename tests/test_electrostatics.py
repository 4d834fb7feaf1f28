"""Electrostatics: Laplace layer operators, membrane fields, charging laws, phasors, Maxwell traction.

Closed forms: capjax.theory (Schwan 1957; Grosse & Schwan 1992; Kotnik et al. 1997).
Operators are built once per shape under jit with the quadrature plan as an argument."""

import functools

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import eval_legendre

from capjax import electrostatics as es
from capjax import theory as T
from capjax.geometry import meridian as M
from capjax.geometry import shapes, spectral
from capjax.kernels import quadrature

_build = jax.jit(lambda plan, r, y: es.laplace_operators(plan, M.geometry(r, y)))


@functools.lru_cache(maxsize=None)
def _ops(n, shape="sphere", a=1.0):
    r, y = shapes.sphere(n, a) if shape == "sphere" else shapes.evans_fung(n)
    return _build(quadrature.build_plan(n), jnp.asarray(r), jnp.asarray(y))


def _theta(n):
    return spectral.nodes(n)


# ---------------------------------------------------------------------------
# 1. Laplace layer operators
# ---------------------------------------------------------------------------


def test_sphere_operators_are_diagonal_in_legendre_modes():
    # radius a = 1.3: S P_l = a/(2l+1) P_l, K P_l = K' P_l = -P_l/(2(2l+1)), H P_l = -l(l+1)/((2l+1)a) P_l.
    # measured at N = 32: S, K, K' <= 1.2e-12; H grows with l (two spectral derivatives), 2.4e-11 at l = 4
    n, a = 32, 1.3
    ops = _ops(n, "sphere", a)
    th = _theta(n)
    for l in range(5):  # noqa: E741  (the Legendre degree l of the comment)
        p = eval_legendre(l, np.cos(th))
        k = -1.0 / (2 * (2 * l + 1))
        np.testing.assert_allclose(ops.single_layer @ p, a / (2 * l + 1) * p, atol=1e-11)
        np.testing.assert_allclose(ops.double_layer @ p, k * p, atol=1e-11)
        np.testing.assert_allclose(ops.adjoint_double_layer @ p, k * p, atol=1e-11)
        np.testing.assert_allclose(ops.hypersingular @ p, -l * (l + 1) / ((2 * l + 1) * a) * p, atol=1e-10)


def test_gauss_and_green_identities_on_discocyte():
    # Gauss: int dG/dn dS = -1/2 on the surface (K 1 = -1/2), measured 4e-13 at N = 48.
    # Green for the interior harmonics V = y and V = 1/|x - (0, 1.5)| (source outside):
    #   V/2 = S dV/dn - K V (measured 2e-11 and 1e-11), and its normal derivative
    #   (dV/dn)/2 = K' dV/dn - H V (measured 1.3e-7 and 9e-8: H differentiates the azimuthal single
    #   layer, whose spectrum on the discocyte decays like the rim curvature's; 8e-10 at N = 64).
    n = 48
    ops = _ops(n, "discocyte")
    g = ops.geo
    np.testing.assert_allclose(ops.double_layer @ jnp.ones(n + 1), -0.5, atol=1e-11)
    d2 = g.r**2 + (g.y - 1.5) ** 2
    point = (1.0 / jnp.sqrt(d2), -(g.r * g.n_r + (g.y - 1.5) * g.n_y) / d2**1.5)
    for v, dvdn in [(g.y, g.n_y), point]:
        np.testing.assert_allclose(ops.single_layer @ dvdn - ops.double_layer @ v, 0.5 * v, atol=1e-9)
        np.testing.assert_allclose(ops.adjoint_double_layer @ dvdn - ops.hypersingular @ v, 0.5 * dvdn, atol=1e-6)


def test_exterior_green_identity_on_sphere():
    # V = 1/|x - x_c| with x_c = (0, 0.4) inside a sphere of radius 1.2 is harmonic outside and
    # decays: V/2 = -S dV/dn + K V (exterior representation, V_inf = 0). Measured 3e-13 at N = 32.
    n = 32
    ops = _ops(n, "sphere", 1.2)
    g = ops.geo
    d2 = g.r**2 + (g.y - 0.4) ** 2
    v = 1.0 / jnp.sqrt(d2)
    dvdn = -(g.r * g.n_r + (g.y - 0.4) * g.n_y) / d2**1.5
    np.testing.assert_allclose(-ops.single_layer @ dvdn + ops.double_layer @ v, 0.5 * v, atol=1e-10)


# ---------------------------------------------------------------------------
# 2. membrane fields against Schwan's sphere
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("sigma_r", [0.1, 1.0, 10.0])
def test_sphere_fields_and_maxwell_stress_against_closed_form(sigma_r):
    # V_m = v cos(theta) with v = 0 (uncharged membrane: pure leaky-dielectric response) and
    # v = 3a/2 (fully charged, G_m = 0: no normal current, E_n = 0 on both sides); radius 1.3.
    # Measured worst over all seven fields and the traction: 1.9e-11 (sigma_r = 0.1), 8.7e-12 (1),
    # 8.5e-11 (10: the source term carries (sigma_r - 1) H V_m, and H two spectral derivatives).
    # Tolerance 3e-10.
    n, a, eps_r = 32, 1.3, 0.6
    r, y = shapes.sphere(n, a)
    th = _theta(n)
    for v in (0.0, 1.5 * a, -0.4):
        f = es.membrane_fields(r, y, v * np.cos(th), sigma_r)
        ref = T.sphere_membrane_fields(th, v, sigma_r, 1.0, 0.0, a)
        for name in ref._fields:
            np.testing.assert_allclose(getattr(f, name), getattr(ref, name), atol=3e-10, err_msg=name)
        tn, tt = es.maxwell_stress(f, eps_r)
        rn, rt = T.sphere_maxwell_stress(ref, eps_r)
        np.testing.assert_allclose(tn, rn, atol=3e-10)
        np.testing.assert_allclose(tt, rt, atol=3e-10)
        # (radial, axial) components of tau_n n + tau_t t
        geo = M.geometry(jnp.asarray(r), jnp.asarray(y))
        comp = es.maxwell_traction(geo, f, eps_r)
        np.testing.assert_allclose(comp[:, 0], rn * np.sin(th) + rt * np.cos(th), atol=3e-10)
        np.testing.assert_allclose(comp[:, 1], rn * np.cos(th) - rt * np.sin(th), atol=3e-10)


def test_sphere_fields_with_free_charge_gauss_law():
    # E_ne - eps_r E_ni = q with q = Q cos(theta), and the charge-state solve (V_m unknown) from the
    # face charges: against theory.sphere_field_coefficients / sphere_charge_readout; measured 1.4e-11.
    n, a, eps_r, cm = 32, 1.3, 0.6, 5.0
    ops = _ops(n, "sphere", a)
    th = _theta(n)
    f = es.fields_given_potential(ops, 0.7 * jnp.cos(th), eps_r, 1.0, source=0.4 * jnp.cos(th))
    ref = T.sphere_membrane_fields(th, 0.7, eps_r, 1.0, 0.4, a)
    for name in ref._fields:
        np.testing.assert_allclose(getattr(f, name), getattr(ref, name), atol=1e-10, err_msg=name)
    np.testing.assert_allclose(f.free_charge(eps_r), 0.4 * np.cos(th), atol=1e-10)
    params = es.MembraneElectrics(conductivity_ratio=3.0, capacitance=cm, permittivity_ratio=eps_r)
    state = es.ChargeState(outer_charge=-2.0 * jnp.cos(th), free_charge=0.3 * jnp.cos(th))
    g = es.fields_from_charge(ops, state, 1.0, params)
    v, eni, ene = T.sphere_charge_readout(-2.0, 0.3, 1.0, eps_r, cm, a)
    np.testing.assert_allclose(g.transmembrane_potential, v * np.cos(th), atol=1e-10)
    np.testing.assert_allclose(g.normal_field_in, eni * np.cos(th), atol=1e-10)
    np.testing.assert_allclose(g.normal_field_out, ene * np.cos(th), atol=1e-10)
    # round trip (V_m, q) -> (q_e, q)
    back = es.charge_state_from_potential(ops, g.transmembrane_potential, state.free_charge, 1.0, params)
    np.testing.assert_allclose(back.outer_charge, state.outer_charge, atol=1e-10)


def _interp(f, n_ref):
    """Spectral interpolant of an even nodal field onto the nodes of N = n_ref (same parametrisation)."""
    return np.asarray(spectral.evaluate(jnp.asarray(f), spectral.EVEN, jnp.asarray(_theta(n_ref))))


def _discocyte_convergence(ns, n_ref):
    """Max error over E_ne, V_e (given V_m), Re/Im V_m and <tau_n> (AC phasor, full form) of the
    discocyte at each N of `ns`, interpolated spectrally onto the nodes of the reference `n_ref`."""
    params = es.MembraneElectrics(conductivity_ratio=0.5, capacitance=5.0, permittivity_ratio=0.6, conductance=0.05)

    @jax.jit
    def solve(ops):
        th = jnp.pi * jnp.arange(ops.n + 1) / ops.n
        f = es.membrane_fields_from_operators(ops, 0.8 * jnp.cos(th) + 0.1 * jnp.cos(3 * th), 0.5)
        p = es.periodic_state(ops, 0.5, params)
        tn, _ = es.cycle_averaged_maxwell_stress(p, 0.6)
        vm = p.transmembrane_potential
        return jnp.stack([f.normal_field_out, f.potential_out, vm.real, vm.imag, tn])

    ref = np.asarray(solve(_ops(n_ref, "discocyte")))
    errs = []
    for n in ns:
        out = np.asarray(solve(_ops(n, "discocyte")))
        errs.append(max(np.abs(_interp(out[k], n_ref) - ref[k]).max() for k in range(ref.shape[0])))
    print(f"discocyte max errors vs N = {n_ref}:", dict(zip(ns, errs)))
    return errs


def test_discocyte_fields_converge_spectrally():
    # Evans-Fung discocyte (r = alpha sin(theta): one analytic parametrisation for all N), sigma_r = 0.5,
    # given V_m = 0.8 cos(theta) + 0.1 cos(3 theta), and the AC phasor state (omega = 0.5, full form),
    # compared between nodes too (spectral interpolation onto the reference's nodes, so the error is
    # the field's true resolution, not only its nodal accuracy). Measured vs N = 48:
    # N = 16: 3.1e-3, 24: 3.0e-4, 32: 2.1e-5: geometric, error ~ exp(-0.31 N) (10-15x per +8 nodes),
    # i.e. the apparent algebraic order of a doubling grows with N (7.2 for 16 -> 32, 11 for
    # 24 -> 48 in the slow test). Asserted: > 5x per +8 nodes and N = 32 below 1e-4.
    errs = _discocyte_convergence((16, 24, 32), 48)
    for e0, e1 in zip(errs, errs[1:]):
        assert e1 < e0 / 5, errs
    assert errs[-1] < 1e-4, errs


@pytest.mark.slow
def test_discocyte_fields_converge_spectrally_to_high_accuracy():
    # as above against N = 64: measured N = 32: 2.3e-5, 48: 1.1e-7 (220x for +16 nodes)
    errs = _discocyte_convergence((24, 32, 48), 64)
    assert errs[2] < errs[1] / 50 and errs[2] < 1e-6, errs


def _ac_objective(sigma_r, ops):
    """J = sum_j w_j |V_m_j|^2 + sum_j w_j <tau_n>_j of the AC periodic state (full form)."""
    params = es.MembraneElectrics(conductivity_ratio=sigma_r, capacitance=3.0, permittivity_ratio=0.6, conductance=0.1)
    p = es.periodic_state(ops, 0.7, params)
    tn, _ = es.cycle_averaged_maxwell_stress(p, 0.6)
    w = ops.area_weights
    return jnp.sum(w * jnp.abs(p.transmembrane_potential) ** 2) + jnp.sum(w * tn)


def _shape_objective(plan):
    return lambda sigma_r, r, y: _ac_objective(sigma_r, es.laplace_operators(plan, M.geometry(r, y)))


def test_no_nan_at_the_poles():
    # r = 0 at both poles: every division by r goes through the double-where. All fields finite,
    # tangential fields vanish there (odd fields); so does the forward derivative along a shape change
    # that moves the poles (dy = 1 at the poles).
    n = 16
    r, y = (jnp.asarray(a) for a in shapes.evans_fung(n))
    ops = _ops(n, "discocyte")
    params = es.MembraneElectrics(conductivity_ratio=2.0, capacitance=3.0, permittivity_ratio=0.6, conductance=0.1)
    p = jax.jit(es.periodic_state)(ops, 0.7, params)
    for leaf in jax.tree_util.tree_leaves(p):
        assert np.all(np.isfinite(np.asarray(leaf)))
    for e_t in (p.tangential_field_in, p.tangential_field_out):
        assert abs(complex(e_t[0])) < 1e-12 and abs(complex(e_t[-1])) < 1e-12


def test_gradients_match_central_differences():
    # dJ/d sigma_r by jax.grad, and the shape derivative along (dr, dy) = (0.5 sin 3 theta, 0.3 cos 3 theta)
    # (odd, even: poles stay on the axis; symmetric about the equator, so J changes at first order)
    # by forward-mode AD through the kernels, quadrature and solves (discocyte, N = 16), against
    # central differences with h = 1e-5 (truncation ~ h^2 ~ 1e-10 relative, round-off ~1e-11).
    # Measured 6e-11 (sigma_r) and 6e-12 (shape) relative. Tolerance 1e-7.
    # (Reverse mode through the shape: the slow test below.)
    n = 16
    r0, y0 = (jnp.asarray(a) for a in shapes.evans_fung(n))
    plan = quadrature.build_plan(n)
    ops = _ops(n, "discocyte")
    th = jnp.asarray(_theta(n))
    dr, dy = 0.5 * jnp.sin(3 * th), 0.3 * jnp.cos(3 * th)
    s0, h = 2.0, 1e-5
    js = jax.jit(_ac_objective)
    gs = jax.jit(jax.grad(_ac_objective))(s0, ops)
    fd_s = (js(s0 + h, ops) - js(s0 - h, ops)) / (2 * h)
    assert abs(float(gs - fd_s)) < 1e-7 * abs(float(fd_s)), (float(gs), float(fd_s))
    obj = _shape_objective(plan)
    jvp = jax.jit(lambda r, y: jax.jvp(lambda r, y: obj(s0, r, y), (r, y), (dr, dy)))
    _, ad_x = jvp(r0, y0)
    fd_x = (jvp(r0 + h * dr, y0 + h * dy)[0] - jvp(r0 - h * dr, y0 - h * dy)[0]) / (2 * h)
    assert abs(float(ad_x - fd_x)) < 1e-7 * abs(float(fd_x)), (float(ad_x), float(fd_x))


@pytest.mark.slow
def test_reverse_mode_shape_gradient_finite_at_poles_and_exact():
    # jax.grad w.r.t. every node of (r, y), poles included (r = 0 there: double-where), ~45 s of
    # compilation (the elliptic ring integrals under reverse mode). Finite everywhere, and its
    # contraction with (dr, dy) matches central differences to 1e-7 relative (measured ~1e-10).
    n = 16
    r0, y0 = (jnp.asarray(a) for a in shapes.evans_fung(n))
    plan = quadrature.build_plan(n)
    th = jnp.asarray(_theta(n))
    dr, dy = 0.5 * jnp.sin(3 * th), 0.3 * jnp.cos(3 * th)
    obj = _shape_objective(plan)
    gr, gy = jax.jit(jax.grad(lambda r, y: obj(2.0, r, y), argnums=(0, 1)))(r0, y0)
    assert np.all(np.isfinite(np.asarray(gr))) and np.all(np.isfinite(np.asarray(gy)))
    f = jax.jit(lambda r, y: obj(2.0, r, y))
    h = 1e-5
    fd_x = (f(r0 + h * dr, y0 + h * dy) - f(r0 - h * dr, y0 - h * dy)) / (2 * h)
    ad_x = jnp.sum(gr * dr) + jnp.sum(gy * dy)
    assert abs(float(ad_x - fd_x)) < 1e-7 * abs(float(fd_x)), (float(ad_x), float(fd_x))


# ---------------------------------------------------------------------------
# 3. charging: Schwan transients, phasors, periodic states
# ---------------------------------------------------------------------------


def _integrate(rhs, y0, t1, ts, args, rtol=1e-11, atol=1e-12):
    sol = dfx.diffeqsolve(
        dfx.ODETerm(rhs),
        dfx.Tsit5(),
        0.0,
        t1,
        0.01,
        y0,
        args=args,
        saveat=dfx.SaveAt(ts=ts),
        stepsize_controller=dfx.PIDController(rtol=rtol, atol=atol),
        max_steps=20000,
    )
    return sol.ys


def test_schwan_dc_transient_simplified_form():
    # Fixed sphere (N = 16), fluids quasi-steady: C_m dV_m/dt = E_ne - G_m V_m from V_m = 0, E0 = 1.
    # Closed form V_m = A_inf (1 - exp(-t/tau)) cos(theta) (theory.schwan_transient_amplitude).
    # sigma_r = 2, C_m = 2: tau = t_cap = 2; with G_m = 0.5: tau = 4/3, A_inf = 1. Tsit5 at
    # rtol 1e-11; measured error 1.7e-12 (the sphere's operator error, ~1e-12, dominates). Tol 1e-10.
    n = 16
    ops = _ops(n)
    th = _theta(n)
    ts = jnp.array([0.5, 1.0, 2.0, 4.0, 8.0])

    @jax.jit
    def run(params):
        rhs = lambda t, vm, args: es.dvm_dt(ops, vm, 1.0, params)
        return _integrate(rhs, jnp.zeros(n + 1), 8.0, ts, None)

    for gm in (0.0, 0.5):
        params = es.MembraneElectrics(conductivity_ratio=2.0, capacitance=2.0, conductance=gm)
        vm = np.asarray(run(params))
        amp = T.schwan_transient_amplitude(np.asarray(ts), 2.0, 2.0, gm)
        np.testing.assert_allclose(vm, amp[:, None] * np.cos(th)[None, :], atol=1e-10)
    assert float(es.charging_time(params)) == pytest.approx(2.0)


def test_full_form_sphere_transient_against_l1_solution():
    # Full current continuity with charge relaxation (state: outer-face charge q_e and free charge q),
    # sigma_r = 3, eps_r = 0.5, C_m = 5, G_m = 0.1, field switched on at t = 0 on an uncharged sphere.
    # Exact l = 1 solution: theory.sphere_full_transient (2x2 linear ODE, rates 0.22 and 2.17; V_m
    # jumps to the capacitive-divider value 1/9 at t = 0+). Measured error 1.2e-12 in V_m, 7e-12 in
    # q_e (which is ~ -C_m V_m, i.e. 7x larger). Tolerances 1e-10 and 1e-9.
    n = 16
    ops = _ops(n)
    th = _theta(n)
    params = es.MembraneElectrics(conductivity_ratio=3.0, capacitance=5.0, permittivity_ratio=0.5, conductance=0.1)
    ts = jnp.array([1e-3, 0.3, 1.0, 3.0, 10.0, 30.0])

    @jax.jit
    def run():
        rhs = lambda t, s, args: es.charge_rate(ops, s, 1.0, params)[0]
        return _integrate(rhs, es.ChargeState.uncharged(n), 30.0, ts, None)

    states = run()
    vm = jax.vmap(lambda s: es.fields_from_charge(ops, s, 1.0, params).transmembrane_potential)(states)
    v, qe, q = T.sphere_full_transient(np.asarray(ts), 3.0, 0.5, 5.0, 0.1)
    c = np.cos(th)[None, :]
    np.testing.assert_allclose(vm, v[:, None] * c, atol=1e-10)
    np.testing.assert_allclose(states.outer_charge, qe[:, None] * c, atol=1e-9)
    np.testing.assert_allclose(states.free_charge, q[:, None] * c, atol=1e-10)


def test_ac_amplitude_against_schwan():
    # |V_m(omega)| of the phasor solver (vmapped over omega) on a sphere of radius 1.3, both the
    # quasi-steady (paper's RBC model) and the full complex-conductivity form, against
    # theory.schwan_ac_amplitude (Kotnik et al. 1997). omega = 0 is the DC steady state.
    # Measured 4.7e-13 (and 5e-13 for the gauge-fixed G_m = 0 DC state). Tolerance 1e-10.
    n, a = 32, 1.3
    ops = _ops(n, "sphere", a)
    th = _theta(n)
    params = es.MembraneElectrics(conductivity_ratio=3.0, capacitance=5.0, permittivity_ratio=0.5, conductance=0.1)
    omegas = jnp.array([0.0, 0.01, 0.1, 0.3, 1.0, 3.0, 30.0])
    for relax, eps in ((False, None), (True, 0.5)):
        # the closure is traced and called within this iteration
        vm = jax.jit(
            jax.vmap(lambda w: es.periodic_state(ops, w, params, relaxation=relax).transmembrane_potential)  # noqa: B023
        )(omegas)
        ref = T.schwan_ac_amplitude(np.asarray(omegas), 5.0, 3.0, 0.1, eps_r=eps, a=a)
        np.testing.assert_allclose(vm, ref[:, None] * np.cos(th)[None, :], atol=1e-10)
    steady = es.steady_state(ops, params)
    np.testing.assert_allclose(
        steady.transmembrane_potential, T.schwan_steady_amplitude(3.0, 0.1, a) * np.cos(th), atol=1e-10
    )
    # a non-conducting membrane at DC: the free uniform mode is fixed at 0, V_m = 3a/2 cos
    p0 = es.MembraneElectrics(conductivity_ratio=3.0, capacitance=5.0)
    np.testing.assert_allclose(es.steady_state(ops, p0).transmembrane_potential, 1.5 * a * np.cos(th), atol=1e-10)


def _cycle_average_from_time_integration(relaxation):
    n, omega = 24, 1.5
    ops = _ops(n, "discocyte")
    params = es.MembraneElectrics(conductivity_ratio=3.0, capacitance=2.0, permittivity_ratio=0.6, conductance=0.1)
    period = 2 * np.pi / omega
    t1 = 16 * period
    m = 8  # periodic trapezoid: exact for the harmonics 0, +-2 omega of a quadratic
    ts = jnp.asarray(t1 - period + period * np.arange(m) / m)

    @jax.jit
    def run():
        if relaxation:
            rhs = lambda t, s, args: es.charge_rate(ops, s, jnp.cos(omega * t), params)[0]
            states = _integrate(rhs, es.ChargeState.uncharged(n), t1, ts, None)
            fields = jax.vmap(lambda s, t: es.fields_from_charge(ops, s, jnp.cos(omega * t), params))(states, ts)
        else:
            rhs = lambda t, vm, args: es.dvm_dt(ops, vm, jnp.cos(omega * t), params)
            vms = _integrate(rhs, jnp.zeros(n + 1), t1, ts, None)
            fields = jax.vmap(
                lambda vm, t: es.fields_given_potential(ops, vm, params.conductivity_ratio, jnp.cos(omega * t))
            )(vms, ts)
        tn, tt = jax.vmap(lambda f: es.maxwell_stress(f, 0.6))(fields)
        return fields.transmembrane_potential, tn.mean(0), tt.mean(0)

    vm_t, tn_avg, tt_avg = run()
    phasor = es.periodic_state(ops, omega, params, relaxation=relaxation)
    vm_p = jax.vmap(lambda t: es.evaluate_phasor(phasor, omega, t).transmembrane_potential)(ts)
    pn, pt = es.cycle_averaged_maxwell_stress(phasor, 0.6)
    return [float(np.abs(np.asarray(a) - np.asarray(b)).max()) for a, b in ((vm_t, vm_p), (tn_avg, pn), (tt_avg, pt))]


@pytest.mark.parametrize("relaxation", [False, True])
def test_phasor_state_matches_time_integration_on_discocyte(relaxation):
    # Fixed discocyte (N = 24), E0 cos(1.5 t), sigma_r = 3, eps_r = 0.6, C_m = 2, G_m = 0.1, integrated
    # from an uncharged membrane for 16 periods (slowest transient decays like exp(-0.4 t): 4e-8 left
    # after 10 periods, 3e-13 after 20); V_m over the last period and the cycle-averaged traction
    # (8-point periodic trapezoid, exact for a quadratic of a periodic state) against the phasor
    # solution. Measured 3e-12 (both forms; V_m and traction). Tolerance 1e-8 (allows the transient
    # and time-step error to be 1000x larger before failing).
    errs = _cycle_average_from_time_integration(relaxation)
    assert max(errs) < 1e-8, errs


# ---------------------------------------------------------------------------
# 4. closed forms: internal consistency
# ---------------------------------------------------------------------------


def test_sphere_closed_forms_are_consistent():
    # (a) the phasor of the l = 1 charging system equals the Kotnik complex-conductivity formula;
    # (b) the full transient tends to Schwan's steady state; (c) as C_m grows, charge relaxation is
    #     instantaneous on the t_cap scale and the full transient tends to the simplified one, O(1/C_m).
    J, b = T.sphere_charging_system(3.0, 0.5, 5.0, 0.1)
    for w in (0.1, 1.0, 3.0):
        x = np.linalg.solve(1j * w * np.eye(2) - J, b)
        v, _, _ = T.sphere_charge_readout(x[0], x[1], 1.0, 0.5, 5.0)
        assert abs(v - T.schwan_ac_amplitude(w, 5.0, 3.0, 0.1, eps_r=0.5)) < 1e-14
    v_end, _, _ = T.sphere_full_transient(1e4, 3.0, 0.5, 5.0, 0.1)
    assert abs(v_end - T.schwan_steady_amplitude(3.0, 0.1)) < 1e-12
    cm = 1e4
    tcap = T.schwan_charging_time(cm, 1.054)
    t = np.array([0.3, 1.0, 2.0]) * tcap
    v_full, _, _ = T.sphere_full_transient(t, 1.054, 0.6, cm)
    np.testing.assert_allclose(v_full, T.schwan_transient_amplitude(t, cm, 1.054), atol=5e-4)
    # the paper's RBC: t_cap = 282 (1/2 + 1/1.054) = 408.6 t_e
    assert T.schwan_charging_time(282.0, 1.054) == pytest.approx(408.55, rel=1e-4)
