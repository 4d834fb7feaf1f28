"""inverse/: observed contours, the misfit, gradients of the steady shape, and the fit.

Fast tests need no simulation (contour input, validation messages, the misfit's independence
of sampling, its gradient). Tests that compile the forward solve and its derivatives take
30-90 s on two shared cores (compilation dominates) and are marked slow."""

import io
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import central_gradient

import capjax
import inverse
from inverse import derivative, noise, steady
from inverse import fit as F
from inverse import misfit as M
from inverse import observe as O

FORWARD, REVERSE, IMPLICIT = inverse.ForwardTrajectory(), inverse.ReverseTrajectory(), inverse.ImplicitSteady()

# ---------------------------------------------------------------------------------------------
# helpers


def _p2_meridian(n, eps=-0.3):
    return capjax.legendre_p2(n, eps)


def _exp_meridian(n, eps):
    """r = R sin, y = R cos with R = exp(eps P2(cos theta)): an infinite (geometrically decaying)
    spectrum, unlike P2 or Evans-Fung, which the nodes represent exactly."""
    th = np.pi * np.arange(n + 1) / n
    rad = np.exp(eps * 0.5 * (3 * np.cos(th) ** 2 - 1))
    return rad * np.sin(th), rad * np.cos(th)


def _ellipse(n=64, a=5.0, b=3.0, angle=0.0, centre=(1.0, 2.0)):
    t = 2 * np.pi * np.arange(n) / n
    x, y = a * np.cos(t), b * np.sin(t)
    c, s = np.cos(angle), np.sin(angle)
    return centre[0] + c * x - s * y, centre[1] + s * x + c * y


def _c_shape(n_arc=60):
    """A thick C (outer radius 2.5, inner 1.5, opening to the right): not star-shaped."""
    t = np.linspace(np.pi / 4, 7 * np.pi / 4, n_arc)
    cap = np.linspace(0, np.pi, 8)[1:-1]
    outer = np.stack([2.5 * np.cos(t), 2.5 * np.sin(t)], 1)
    inner = np.stack([1.5 * np.cos(t[::-1]), 1.5 * np.sin(t[::-1])], 1)
    e1 = 2.0 * np.array([np.cos(t[-1]), np.sin(t[-1])])
    cap1 = e1 + 0.5 * np.stack([np.cos(t[-1] + cap), np.sin(t[-1] + cap)], 1)
    e0 = 2.0 * np.array([np.cos(t[0]), np.sin(t[0])])
    cap0 = e0 + 0.5 * np.stack([np.cos(t[0] + np.pi + cap), np.sin(t[0] + np.pi + cap)], 1)
    p = np.concatenate([outer, cap1, inner, cap0])
    return p[:, 0], p[:, 1]


# ---------------------------------------------------------------------------------------------
# observations


def test_contour_to_meridian_recovers_shape_axis_centre_and_radius():
    # the P2 (eps = -0.3, oblate, slightly dimpled) meridian traced as a section with its axis at 35
    # degrees, in µm (its silhouette: tests/test_silhouette.py)
    r, y = _p2_meridian(32)
    x, yy = O.synthetic_contour(r, y, 200, radius_um=4.0, angle_deg=35.0, centre_um=(10.0, -3.0), view="section")
    obs = O.meridian_from_contour(O.contour_from_arrays(x, yy, "um"), sigma_edge=0.02, axis="minor", view="section")
    assert abs(obs.radius_um - 4.0) < 1e-4 * 4.0  # unit volume shape scaled by 4 µm
    assert abs(((obs.axis_angle_deg - 35.0 + 90.0) % 180.0) - 90.0) < 1e-6
    np.testing.assert_allclose(obs.centre_um, (10.0, -3.0), atol=1e-6)
    assert obs.r[0] == 0.0 and obs.r[-1] == 0.0 and obs.y[0] > obs.y[-1]
    assert obs.asymmetry_um < 1e-4
    assert abs(obs.sigma - 0.02 / np.sqrt(2) / obs.radius_um) < 1e-15
    # the observed points lie on the true meridian: misfit against the (N = 32) truth ~ 0
    assert float(M.rms_distance(jnp.asarray(r), jnp.asarray(y), obs)) < 2e-5
    rn, yn = obs.nodes(16)  # right parity, unit volume
    geo = capjax.geometry(jnp.asarray(rn), jnp.asarray(yn))
    assert abs(float(capjax.volume(geo)) - 4 * np.pi / 3) < 1e-3


def test_pixels_frames_and_units_from_the_file():
    x, y = _ellipse(40)
    rows = [f"{f},{0.25 * f},{a / 0.1:.6f},{b / 0.1:.6f}" for f in (3, 7) for a, b in zip(x, y)]
    text = "# pixel_size: 100 nm\n# time_unit: ms\nframe,time,x_px,y_px\n" + "\n".join(rows)
    cs = O.read_contours(io.StringIO(text))
    assert [c.frame for c in cs] == [3, 7]
    assert cs[1].time_s == pytest.approx(0.25 * 7 * 1e-3)
    np.testing.assert_allclose(cs[0].x_um, x, atol=1e-5)
    # whitespace, two unnamed columns, unit by argument
    cs = O.read_contours(io.StringIO("\n".join(f"{a} {b}" for a, b in zip(x, y))), units="um")
    assert len(cs) == 1 and cs[0].n_points == 40
    obs = O.read_observation(cs[0], sigma_edge="20 nm", axis="major")
    assert obs.sigma_edge_um == pytest.approx(0.02)
    assert obs.radius_um == pytest.approx((5.0 * 3.0 * 3.0) ** (1 / 3), rel=2e-3)  # prolate spheroid 5, 3, 3


@pytest.mark.parametrize(
    "kind, match",
    [
        ("open", "open curve"),
        ("self_intersecting", "intersects itself"),
        ("short", "too short"),
        ("nan", "NaN or infinite"),
        ("duplicate", "duplicate point"),
        ("zero_pixel", "pixel_size: must be a positive"),
        ("no_units", "units: the contour's unit is not stated"),
        ("no_pixel_size", "no pixel size was given"),
        ("bad_unit", "not a length unit"),
        ("axis_crossings", "crosses the contour"),
    ],
)
def test_bad_contours_are_refused_with_the_problem_named(kind, match):
    x, y = _ellipse(64)
    units, pix = "um", None
    if kind == "open":
        x, y = x[:48], y[:48]
    elif kind == "self_intersecting":
        x, y = x.copy(), y.copy()
        x[10], x[30], y[10], y[30] = x[30], x[10], y[30], y[10]
    elif kind == "short":
        x, y = _ellipse(12)
    elif kind == "nan":
        x = x.copy()
        x[5] = np.nan
    elif kind == "duplicate":
        x, y = np.insert(x, 7, x[7]), np.insert(y, 7, y[7])
    elif kind == "zero_pixel":
        units, pix = "px", 0.0
    elif kind == "no_units":
        units = None
    elif kind == "no_pixel_size":
        units = "px"
    elif kind == "bad_unit":
        units = "seconds"
    elif kind == "axis_crossings":
        x, y = _c_shape()  # its vertical line through the centroid cuts both arms of the C
    with pytest.raises(ValueError, match=match):
        c = O.contour_from_arrays(x, y, units, pix)
        O.meridian_from_contour(c, 0.02, axis=90.0 if kind == "axis_crossings" else "minor")


def test_file_without_units_is_refused():
    with pytest.raises(ValueError, match="unit is not stated"):
        O.read_contours(io.StringIO("x,y\n" + "\n".join(f"{a},{b}" for a, b in zip(*_ellipse(30)))))
    with pytest.raises(ValueError, match="name them in a header"):
        O.read_contours(io.StringIO("\n".join(f"1 {a} {b}" for a, b in zip(*_ellipse(30)))), units="um")


def test_nearly_round_contour_warns_that_the_axis_is_undefined():
    x, y = _ellipse(64, 3.0, 2.999)
    with pytest.warns(UserWarning, match="poorly defined"):
        O.meridian_from_contour(O.contour_from_arrays(x, y, "um"), 0.02)


# ---------------------------------------------------------------------------------------------
# misfit


def test_misfit_is_independent_of_node_count_and_of_observation_sampling():
    # truth R = exp(-0.3 P2) sampled at N = 64; observed at two contour samplings (80, 300 points)
    rt, yt = _exp_meridian(64, -0.3)
    obs = []
    for npts in (80, 300):
        x, y = O.synthetic_contour(rt, yt, npts, radius_um=4.0, noise_um=0.0)
        obs.append(O.meridian_from_contour(O.contour_from_arrays(x, y, "um"), 0.02, axis="minor"))
    # the model shape, eps = -0.28, at N = 12, 16, 24, 48
    ns = (12, 16, 24, 48)
    vals = np.array([[float(M.misfit(*map(jnp.asarray, _exp_meridian(n, -0.28)), o)) for n in ns] for o in obs])
    # node count: the interpolant converges spectrally (N = 12 vs 48 to 1e-3, 16 vs 48 to 1e-4)
    np.testing.assert_allclose(vals[:, 0], vals[:, -1], rtol=1e-3)
    np.testing.assert_allclose(vals[:, 1], vals[:, -1], rtol=1e-4)
    # observation sampling (arc-length weighted): 80 vs 300 contour points agree to 0.1 %
    np.testing.assert_allclose(vals[0], vals[1], rtol=1e-3)
    assert vals.min() > 5.0  # while the 0.02 difference in eps is seen (misfit >> 1)


def test_misfit_gradient_in_the_nodes_matches_central_differences():
    # envelope theorem: theta* under stop_gradient gives the exact derivative of the distance
    rt, yt = _p2_meridian(32)
    x, y = O.synthetic_contour(rt, yt, 90, radius_um=4.0, noise_um=0.05, seed=7)
    obs = O.meridian_from_contour(O.contour_from_arrays(x, y, "um"), 0.05, axis="minor")
    r, y0 = map(jnp.asarray, _p2_meridian(16, -0.25))
    f = jax.jit(lambda r, y: M.misfit(r, y, obs))
    g_r, g_y = jax.grad(f, argnums=(0, 1))(r, y0)
    h = 1e-6
    for j in (3, 8, 12):
        fd_r = (f(r.at[j].add(h), y0) - f(r.at[j].add(-h), y0)) / (2 * h)
        fd_y = (f(r, y0.at[j].add(h)) - f(r, y0.at[j].add(-h))) / (2 * h)
        assert abs(float(g_r[j] - fd_r)) < 1e-6 * max(1.0, abs(float(fd_r)))
        assert abs(float(g_y[j] - fd_y)) < 1e-6 * max(1.0, abs(float(fd_y)))


def test_padded_observation_gives_the_same_residuals_misfit_and_gradient():
    # padding (so that cells of different point counts share one compiled fit) adds zero-weight
    # points: residuals and their node derivatives are those of the real points, exactly, plus zeros
    rt, yt = _p2_meridian(32)
    x, y = O.synthetic_contour(rt, yt, 90, radius_um=4.0, noise_um=0.05, seed=7)
    obs = O.meridian_from_contour(O.contour_from_arrays(x, y, "um"), 0.05, axis="minor")
    plain, padded = M.ObservedPoints.of(obs), M.ObservedPoints.of(obs, pad=True)
    m = plain.r.size
    assert padded.r.size == M.padded_size(m) > m and int(padded.count) == m
    assert M.padded_size(64) == 64 and M.padded_size(65) == 128 and M.padded_size(3) == 64
    r, y0 = map(jnp.asarray, _p2_meridian(16, -0.25))
    rho_p, rho = M.observation_residuals(r, y0, padded), M.observation_residuals(r, y0, plain)
    np.testing.assert_array_equal(rho_p[m:], 0.0)
    np.testing.assert_allclose(rho_p[:m], rho, rtol=0, atol=1e-15)
    assert float(M.misfit(r, y0, padded)) == pytest.approx(float(M.misfit(r, y0, plain)), rel=1e-14)
    j_p = jax.jacfwd(M.observation_residuals, argnums=0)(r, y0, padded)
    j = jax.jacfwd(M.observation_residuals, argnums=0)(r, y0, plain)
    assert bool(jnp.all(jnp.isfinite(j_p)))
    np.testing.assert_array_equal(j_p[m:], 0.0)
    np.testing.assert_allclose(j_p[:m], j, rtol=0, atol=1e-13)


def test_failed_forward_solve_gives_a_large_constant_residual_not_a_crash():
    # t1 far too short for a steady state: ok is False, residuals are the constant, finite,
    # with zero derivative (Levenberg–Marquardt then rejects the step)
    scene = inverse.ExtensionalFlowScene.create("sphere", 12, t1=0.5)
    x, y = O.synthetic_contour(*capjax.sphere(12), 60)
    obs = M.ObservedPoints.of(O.meridian_from_contour(O.contour_from_arrays(x, y, "um"), 0.02, axis=0.0))

    @eqx.filter_jit
    def res(th, sc, d):
        return inverse.shape_residuals(sc, d, th, FORWARD)

    rho, st = res(jnp.asarray([0.02, 1.0]), scene, obs)
    assert not bool(st.ok)
    assert np.all(np.asarray(rho) == derivative.FAILED_RESIDUAL)


def test_residual_correlation_factor_is_one_for_white_noise_and_the_ar1_value_for_correlated_noise():
    # f^2 = 1 + 2 sum_k rho_k: 1 for independent residuals; (1 + phi)/(1 - phi) for AR(1) noise
    # (phi = 0.6: f = 2). M = 4000: sampling error of the lag correlations ~1/sqrt(M) = 0.016 each,
    # summed over the ~10 lags that stay positive: 5 % on f, asserted 10 %.
    rng = np.random.default_rng(1)
    white = rng.normal(size=4000)
    assert abs(inverse.residual_correlation_factor(white) - 1.0) < 0.05
    ar = np.zeros(4000)
    for i in range(1, ar.size):
        ar[i] = 0.6 * ar[i - 1] + white[i]
    assert abs(inverse.residual_correlation_factor(ar) / 2.0 - 1.0) < 0.1


# ---------------------------------------------------------------------------------------------
# gradients of the steady shape (slow: compile the solve and its derivatives)


@pytest.mark.slow
def test_implicit_derivative_of_the_steady_shape_matches_central_differences():
    # Newton-polished steady state at N = 16, Ca_f = 0.02, C = 1: the implicit-function
    # derivative of the misfit residuals against central differences of the whole solve
    # (h = 1e-4 in log-parameters: truncation ~1e-8, Newton converged to 1e-13). Measured
    # 1e-8 relative; assert 1e-6. (At N = 12 the agreement is 1.1e-5: the filter-frozen top
    # modes, which the implicit derivative holds fixed, still creep during the trajectory.)
    scene = inverse.ExtensionalFlowScene.create("sphere", 16)
    rt, yt = _p2_meridian(32, 0.25)
    x, y = O.synthetic_contour(rt, yt, 80, radius_um=4.0)
    obs = M.ObservedPoints.of(O.meridian_from_contour(O.contour_from_arrays(x, y, "um"), 0.02))
    p = jnp.log(jnp.asarray([0.02, 1.0]))
    f = eqx.filter_jit(lambda p, sc, d: inverse.shape_residuals(sc, d, jnp.exp(p))[0])
    jac = eqx.filter_jit(lambda p, sc, d: jax.jacfwd(lambda q: inverse.shape_residuals(sc, d, jnp.exp(q))[0])(p))
    j = np.asarray(jac(p, scene, obs))
    h = 1e-4
    for k in range(2):
        e = jnp.zeros(2).at[k].set(h)
        fd = (np.asarray(f(p + e, scene, obs)) - np.asarray(f(p - e, scene, obs))) / (2 * h)
        assert np.abs(j[:, k] - fd).max() < 1e-6 * np.abs(fd).max(), (k, np.abs(j[:, k] - fd).max())


@pytest.mark.slow
def test_forward_and_reverse_mode_through_the_trajectory_match_central_differences():
    # fixed horizon t1 = 40 (steady_tol=None: smooth in theta), rtol 1e-10: jacfwd with
    # diffrax.ForwardMode and jacrev with RecursiveCheckpointAdjoint of the residuals against
    # central differences (h = 1e-4: truncation 1e-8, solver noise 1e-10/h = 1e-6): 1e-4 relative.
    scene = inverse.ExtensionalFlowScene.create(
        "sphere", 12, t1=40.0, options=capjax.SolveOptions(steady_tol=None, rtol=1e-10, atol=1e-12, max_steps=4000)
    )
    rt, yt = _p2_meridian(32, 0.25)
    x, y = O.synthetic_contour(rt, yt, 80, radius_um=4.0)
    obs = M.ObservedPoints.of(O.meridian_from_contour(O.contour_from_arrays(x, y, "um"), 0.02))
    p = jnp.log(jnp.asarray([0.02, 1.0]))

    def res(q, sc, d, m):
        return inverse.shape_residuals(sc, d, jnp.exp(q), m)[0]

    jf = np.asarray(eqx.filter_jit(lambda p, sc, d: jax.jacfwd(res)(p, sc, d, FORWARD))(p, scene, obs))
    jr = np.asarray(eqx.filter_jit(lambda p, sc, d: jax.jacrev(res)(p, sc, d, REVERSE))(p, scene, obs))
    f = eqx.filter_jit(lambda p, sc, d: res(p, sc, d, FORWARD))
    h = 1e-4
    for k in range(2):
        e = jnp.zeros(2).at[k].set(h)
        fd = (np.asarray(f(p + e, scene, obs)) - np.asarray(f(p - e, scene, obs))) / (2 * h)
        scale = np.abs(fd).max()
        assert np.abs(jf[:, k] - fd).max() < 1e-4 * scale
        assert np.abs(jr[:, k] - fd).max() < 1e-4 * scale
    np.testing.assert_allclose(jf, jr, atol=1e-7 * np.abs(jf).max())


# ---------------------------------------------------------------------------------------------
# recovery


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(free=("E_s",)), r"free: unknown parameter 'E_s'; this scene has \('Ca_f', 'C'\)"),
        (dict(free=()), "free: nothing to fit"),
        (dict(starts=[{"Ca_f": -0.01}]), "starts: Ca_f must be positive"),
        (dict(starts=[{"E_s": 1.0}]), "starts: unknown parameter 'E_s'"),
    ],
)
def test_bad_fit_parameters_are_refused_before_any_compile(kw, match):
    x, y = O.synthetic_contour(*_p2_meridian(16, 0.1), 80)
    obs = O.meridian_from_contour(O.contour_from_arrays(x, y, "um"), 0.02, axis=0.0)
    scene = inverse.ExtensionalFlowScene.create("sphere", 12)
    with pytest.raises(ValueError, match=match):
        F.fit(obs, scene, **kw)


def test_warm_start_is_refused_for_the_trajectory_methods_before_any_compile():
    scene = inverse.ExtensionalFlowScene.create("sphere", 12)
    warm = inverse.WarmStart(state=scene.base_model.initial_state(), valid=jnp.asarray(True))
    with pytest.raises(ValueError, match="warm: only method 'implicit'"):
        inverse.steady_state(scene, jnp.asarray([0.02, 1.0]), FORWARD, warm)


@pytest.mark.slow
def test_warm_started_steady_state_is_the_trajectory_one_and_its_derivative_matches_central_differences():
    # Continuation: Newton from the steady state at Ca_f = 0.02 finds the one at 0.023 with no
    # trajectory (num_steps = 0), and it is the root that trajectory + polish reach from the rest
    # shape (measured 2e-9 a apart: the filter-frozen top modes differ; assert 1e-7). Its implicit
    # derivative matches central differences of warm-started solves (h = 1e-4, as in the test of
    # the cold path above: assert 1e-6 relative). An invalid warm start falls back on the trajectory.
    scene = inverse.ExtensionalFlowScene.create("sphere", 16)
    solve = eqx.filter_jit(lambda th, sc, w: inverse.steady_state(sc, th, IMPLICIT, w))
    warm = inverse.WarmStart.of(solve(jnp.asarray([0.02, 1.0]), scene, None))
    th = jnp.asarray([0.023, 1.0])
    cold, hot = solve(th, scene, None), solve(th, scene, warm)
    assert bool(cold.ok) and bool(hot.ok)
    assert int(hot.num_steps) == 0 < int(cold.num_steps)
    assert max(float(jnp.max(jnp.abs(hot.r - cold.r))), float(jnp.max(jnp.abs(hot.y - cold.y)))) < 1e-7
    invalid = inverse.WarmStart(state=warm.state, valid=jnp.asarray(False))
    assert int(solve(th, scene, invalid).num_steps) > 0

    rt, yt = _p2_meridian(32, 0.25)
    x, y = O.synthetic_contour(rt, yt, 80, radius_um=4.0)
    obs = M.ObservedPoints.of(O.meridian_from_contour(O.contour_from_arrays(x, y, "um"), 0.02))
    p = jnp.log(th)
    f = eqx.filter_jit(lambda p, sc, d, w: inverse.shape_residuals(sc, d, jnp.exp(p), IMPLICIT, w)[0])
    jac = eqx.filter_jit(
        lambda p, sc, d, w: jax.jacfwd(lambda q: inverse.shape_residuals(sc, d, jnp.exp(q), IMPLICIT, w)[0])(p)
    )
    j = np.asarray(jac(p, scene, obs, warm))
    h = 1e-4
    for k in range(2):
        e = jnp.zeros(2).at[k].set(h)
        fd = (np.asarray(f(p + e, scene, obs, warm)) - np.asarray(f(p - e, scene, obs, warm))) / (2 * h)
        assert np.abs(j[:, k] - fd).max() < 1e-6 * np.abs(fd).max(), (k, np.abs(j[:, k] - fd).max())


@pytest.mark.slow
def test_steady_growth_rate_is_the_decay_rate_of_a_perturbation_along_the_slowest_mode():
    # Independent of the eigen-analysis: perturb the steady capsule (N = 12, Ca_f = 0.02) along the
    # slowest eigenvector by 3e-3 and integrate; max |dr/dt| then decays at that eigenvalue.
    # Measured -0.0823 against the eigenvalue -0.0829 (at amplitude 1e-2 the nonlinear terms give
    # -0.089); assert 3 %. The volume mode (eigenvalue ~1e-5) is the one left out.
    from capjax.capsule import State

    n = 12
    scene = inverse.ExtensionalFlowScene.create("sphere", n)
    th = jnp.asarray([0.02, 1.0])
    st = eqx.filter_jit(lambda th, sc: inverse.steady_state(sc, th))(th, scene)
    growth = inverse.steady_growth_rate(scene, th, st.state)
    ev, vec = np.linalg.eig(np.asarray(steady.steady_jacobian(scene, th, st.state)))
    slow = [i for i in np.argsort(-ev.real) if abs(ev[i]) > 1e-4][0]
    assert growth == pytest.approx(ev[slow].real, rel=1e-12) and growth < 0
    gauge = steady.SpectralGauge.create(n, scene.base_model.filter_velocity, scene.freeze)
    v = np.real(vec[:, slow])
    x0 = gauge.state(gauge.unknowns(st.state) + 3e-3 * jnp.asarray(v / np.abs(v).max()), st.state)
    model = scene.model(th)
    ts = np.linspace(0.0, 25.0, 26)
    traj = capjax.simulate(
        model, 25.0, ts, state0=x0, options=capjax.SolveOptions(rtol=1e-10, atol=1e-12, steady_tol=None)
    )
    rate = jax.vmap(lambda r, y: jnp.max(jnp.abs(model.vector_field(0.0, State(r=r, y=y)).r)))(
        traj.states.r[: ts.size], traj.states.y[: ts.size]
    )
    sel = ts > 3
    slope = np.polyfit(ts[sel], np.log(np.asarray(rate)[sel]), 1)[0]
    assert slope == pytest.approx(growth, rel=0.03)


@pytest.mark.slow
def test_an_under_resolved_rbc_steady_state_is_flagged_unstable():
    # The paper's RBC in the AC field (C = 10, Ca_e = 0.5): at N = 24 the steady state that the
    # trajectory reaches carries a spurious growing mode (measured +0.0103/t_H), at N = 32 it is
    # stable (-0.0023/t_H; the next resolution N = 48 gives -0.0023). Sign is what matters.
    from pathlib import Path

    sc = capjax.Scene.from_toml(Path(__file__).resolve().parents[1] / "examples" / "rbc_ac_C10_Ca0.5.toml")
    rates = {}
    for n in (24, 32):
        scene = inverse.FieldScene.create(
            sc.electric.field(),
            rest="discocyte",
            n=n,
            bending=sc.membrane.bending(),
            kinematic_factor=sc.kinematic_factor_used(),
        )
        th = jnp.asarray([0.5, 10.0])
        st = eqx.filter_jit(lambda th, sc: inverse.steady_state(sc, th))(th, scene)
        assert bool(st.ok)
        rates[n] = inverse.steady_growth_rate(scene, th, st.state)
    assert rates[24] > steady.UNSTABLE_RATE and rates[32] < 0, rates


@pytest.fixture(scope="module")
def synthetic_observation():
    # truth at N = 16 (Ca_f = 0.02, C = 1), traced at 140 contour points (not the node count),
    # axis at 20 degrees, noise 0.02 µm on a 4 µm cell (sigma / a = 0.005)
    scene16 = inverse.ExtensionalFlowScene.create("sphere", 16)
    st = eqx.filter_jit(lambda th, sc: inverse.steady_state(sc, th))(jnp.asarray([0.02, 1.0]), scene16)
    assert bool(st.ok)
    x, y = O.synthetic_contour(
        np.asarray(st.r),
        np.asarray(st.y),
        140,
        radius_um=4.0,
        angle_deg=20.0,
        centre_um=(30.0, 40.0),
        noise_um=0.02,
        seed=3,
    )
    return O.meridian_from_contour(O.contour_from_arrays(x, y, "um"), 0.02)


@pytest.mark.slow
def test_recovers_capillary_number_from_a_noisy_synthetic_shape(synthetic_observation):
    # fit at N = 12 (the data came from N = 16). With C fixed at its true value Ca_f is well
    # determined: measured 0.01995 +/- 0.35 % (0.7 standard errors low); the fit of the same
    # data without noise gives 0.0200002 (N = 12 vs 16 discretisation bias 1e-5).
    # Tolerance: 3 standard errors + 0.1 % (the bias and the LM tolerance 1e-4, with margin).
    obs = synthetic_observation
    scene = inverse.ExtensionalFlowScene.create("sphere", 12)
    res = F.fit(obs, scene, free=("Ca_f",), starts=[{"C": 1.0}], viscosity=1e-3, strain_rate=100.0)
    assert res.success, res.summary()
    se = res.rel_stderr["Ca_f"]
    assert 1e-4 < se < 0.01
    assert abs(res.values["Ca_f"] / 0.02 - 1.0) < 3 * se + 1e-3, res.summary()
    assert 0.5 < res.reduced_chi2 < 1.5  # the noise model is right (sigma = sigma_edge / sqrt 2)
    assert res.gauss_newton_step_in_se < noise.GN_STEP_LIMIT
    assert res.residual_correlation_factor < noise.CORRELATION_FACTOR_LIMIT  # independent synthetic edge noise
    # E_s = mu e a / Ca_f = 1e-3 * 100 * 4e-6 / 0.02 = 20 uN/m (a measured from the contour)
    assert res.physical["E_s"]["value"] == pytest.approx(20.0, rel=3 * se + 1e-3)
    assert res.physical["E_s"]["units"] == "uN/m"
    js = res.to_json()
    assert '"Ca_f"' in js and '"uN/m"' in js
    # the fitted steady meridian comes with the result, in µm and centred like the observation:
    # it lies on the observed points to within the edge noise (rms distance 0.02 µm / sqrt 2)
    r_fit, y_fit = (jnp.asarray(v) / obs.radius_um for v in (res.shape_r_um, res.shape_y_um))
    assert len(res.shape_r_um) == 13
    assert float(M.rms_distance(r_fit, y_fit, obs)) * obs.radius_um < 0.03


@pytest.mark.slow
def test_continuation_fit_gives_the_estimate_of_the_trajectory_fit(synthetic_observation):
    # The same LM fit with each trial solved by Newton from the last steady state (default) and
    # by a trajectory from the rest shape: the estimates agree far inside the standard error
    # (both roots are Newton-converged to 1e-10; the LM tolerance is 1e-4: assert 1e-3 of se).
    scene = inverse.ExtensionalFlowScene.create("sphere", 12)
    kw = dict(free=("Ca_f",), starts=[{"C": 1.0}])
    hot = F.fit(synthetic_observation, scene, **kw)
    cold = F.fit(synthetic_observation, scene, continuation=False, **kw)
    assert hot.success and cold.success
    se = hot.rel_stderr["Ca_f"]
    assert abs(hot.values["Ca_f"] / cold.values["Ca_f"] - 1.0) < 1e-3 * se
    assert hot.growth_rate < 0 and np.isfinite(hot.growth_rate)
    assert '"growth_rate"' in hot.to_json()


@pytest.mark.slow
def test_a_fit_that_does_not_reach_the_minimum_says_so(synthetic_observation):
    # two LM steps from Ca_f = 0.005 (truth 0.02) cannot reach the minimum: not converged, with the
    # Gauss–Newton step from the estimate (in standard errors) in the warning
    scene = inverse.ExtensionalFlowScene.create("sphere", 12)
    with pytest.warns(UserWarning, match="not at the minimum: the Gauss–Newton step from the estimate is"):
        res = F.fit(
            synthetic_observation, scene, free=("Ca_f",), starts=[{"Ca_f": 0.005, "C": 1.0}], max_steps=2, restarts=0
        )
    assert not res.success and "NOT converged" in res.summary()
    assert res.gauss_newton_step_in_se > noise.GN_STEP_LIMIT


@pytest.mark.slow
def test_two_parameter_fit_warns_that_C_and_Ca_are_confounded(synthetic_observation):
    # D = 0.21: Ca_f and C are nearly confounded (small-deformation D depends on Ca_f (2 + nu)):
    # the fit must say so. From C = 1 (measured: Ca_f = 0.01987 +/- 1.5 %, C = 1.08 +/- 32 %,
    # correlation -0.974) Ca_f is recovered within 3 standard errors. (From C = 3 the same data
    # lead to a second, equally good minimum at C = 61: the valley runs to the
    # area-incompressible limit; both fits carry the warnings.)
    scene = inverse.ExtensionalFlowScene.create("sphere", 12)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = F.fit(synthetic_observation, scene)
    assert res.success
    assert any("correlated" in str(w.message) for w in caught)
    assert abs(res.correlation[0][1]) > 0.95
    se = res.rel_stderr["Ca_f"]
    assert abs(res.values["Ca_f"] / 0.02 - 1.0) < 3 * se + 1e-3, res.summary()


@pytest.mark.slow
def test_field_scene_is_a_drop_in_and_its_gradient_matches_small_deformation_theory():
    # DC field (periodic=True at omega = 0: no charge state), sphere, C = 1, Ca_e = 0.02:
    # D = s Ca_e + b Ca_e^2 + O(Ca_e^3) with s = (9/64)(5 + nu) = 0.773 (nu = 1/2), so
    # D / Ca_e = s + O(Ca_e) (10 %) and dD/dCa_e = 2 D / Ca_e - s + O(Ca_e^2): the implicit
    # derivative must match the latter to 2 % of s (measured 0.676 vs 0.673); dD/dC is small.
    from capjax import theory
    from capjax.electrostatics.applied import ElectricField
    from capjax.electrostatics.charging import MembraneElectrics

    ef = ElectricField(0.02, MembraneElectrics(0.1, 50.0, 1.0, 0.0), periodic=True)
    scene = inverse.FieldScene.create(ef, rest="sphere", n=12)

    def d_of(th, sc):
        st = inverse.steady_state(sc, th)
        return capjax.deformation(st.r, st.y), st.ok

    th = jnp.asarray([0.02, 1.0])
    d, ok = eqx.filter_jit(d_of)(th, scene)
    g = eqx.filter_jit(lambda th, sc: jax.jacfwd(lambda t: d_of(t, sc)[0])(th))(th, scene)
    slope = theory.capsule_dc_steady_deformation_slope(0.5)
    assert bool(ok)
    assert abs(float(d) / 0.02 - slope) < 0.1 * slope
    assert abs(float(g[0]) - (2 * float(d) / 0.02 - slope)) < 0.02 * slope
    assert abs(float(g[1])) < 0.1 * slope


@pytest.mark.slow
@pytest.mark.parametrize("field", ["dc", "ac"])
def test_gradient_of_a_shape_loss_in_a_field_matches_central_differences(field):
    # Issue 3: the misfit of the steady shape in a DC field (sigma_r = 10, full traction at
    # omega = 0) and in the paper's AC field (RBC groups, omega Cm = 2.5, cycle-averaged
    # traction), with respect to log Ca_e (i.e. E_s) and log C, by the implicit derivative,
    # against central differences of the whole solve (trajectory + Newton polish). Sphere at
    # N = 12, Ca_e = 0.2 (DC: D ~ 0.15), observation = the steady shape at 1.1 Ca_e, C = 2.
    # h = 1e-4: truncation ~1e-8 relative; Newton converged to ~1e-13 so its noise/h ~1e-9.
    # The tolerance 1e-4 relative leaves room for the filter-frozen top modes (1e-5 at N = 12
    # in the flow test above).
    from capjax.electrostatics.applied import ElectricField
    from capjax.electrostatics.charging import MembraneElectrics

    if field == "dc":
        ef = ElectricField(0.2, MembraneElectrics(10.0, 50.0, 1.0, 0.0), periodic=True)
        ca = 0.2
    else:
        ef = ElectricField(1.0, MembraneElectrics(1.054, 282.0, 0.6, 6.75e-7), omega=2.5 / 282.0, periodic=True)
        ca = 1.0
    scene = inverse.FieldScene.create(ef, rest="sphere", n=12)
    st = eqx.filter_jit(lambda th, sc: inverse.steady_state(sc, th))(jnp.asarray([1.1 * ca, 2.0]), scene)
    assert bool(st.ok)
    assert abs(float(capjax.deformation(st.r, st.y))) > 0.02  # the loss sees a real deformation
    x, y = O.synthetic_contour(np.asarray(st.r), np.asarray(st.y), 80, radius_um=4.0)
    obs = M.ObservedPoints.of(O.meridian_from_contour(O.contour_from_arrays(x, y, "um"), 0.02))
    p = jnp.log(jnp.asarray([ca, 1.0]))

    def loss(q, sc, d):
        return jnp.sum(inverse.shape_residuals(sc, d, jnp.exp(q))[0] ** 2)

    g = np.asarray(eqx.filter_jit(lambda p, sc, d: jax.jacfwd(loss)(p, sc, d))(p, scene, obs))
    fd = central_gradient(eqx.filter_jit(loss), p, scene, obs, h=1e-4)
    assert np.abs(g - fd).max() < 1e-4 * np.abs(g).max(), (field, g, fd)
