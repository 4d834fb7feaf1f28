"""inverse/noise.py and its use by inverse/uncertainty.py: the edge noise from the residuals, the
nominal noise of a contour, the Fisher information's identifiability, and the score test of a
fixed parameter (issue 15, item 3).

The statistics are checked on synthetic residual vectors and Jacobians in numpy, against their
sampling distributions (no simulation, well under a second each); one slow test runs the fit
itself (a C = 4 capsule fitted with C held at 1 must fail the score test, a C = 1 one must not)."""

import inspect
import math
import re
import types
import warnings
from pathlib import Path

import numpy as np
import optimistix as optx
import pytest
from scipy.signal import lfilter

import inverse
from inverse import noise
from inverse import observe as O
from inverse.uncertainty import Uncertainty

ROOT = Path(__file__).resolve().parents[1]


def _ar1(rng, shape, phi):
    """Unit-variance AR(1) noise along the last axis (stationary start)."""
    e = rng.standard_normal(shape)
    e[..., 0] /= math.sqrt(1 - phi**2)
    return lfilter([1.0], [1.0, -phi], e, axis=-1) * math.sqrt(1 - phi**2)


# ---------------------------------------------------------------------------------------------
# the edge noise


def test_noise_model_defaults_are_where_needed_and_bad_choices_are_refused():
    d = noise.DEFAULT_NOISE
    assert d.scales(sigma_given=False) and not d.scales(sigma_given=True)
    assert d.inflates(noise.CORRELATION_FACTOR_LIMIT + 0.01) and not d.inflates(noise.CORRELATION_FACTOR_LIMIT - 0.01)
    assert noise.NoiseModel(scale_by_residuals=True).scales(True)
    assert not noise.NoiseModel(correlated_noise=False).inflates(5.0)
    with pytest.raises(TypeError, match="correlated_noise"):  # (beartype checks it first under the tests)
        noise.NoiseModel(correlated_noise="yes")
    # one set of defaults: fit, fit_many and the command line take theirs from DEFAULT_NOISE
    for fn in (inverse.fit.fit, inverse.fit_many):
        sig = inspect.signature(fn).parameters
        assert sig["scale_by_residuals"].default is d.scale_by_residuals
        assert sig["correlated_noise"].default is d.correlated_noise
    from inverse import cli

    opts = inspect.signature(cli.fit).parameters
    assert opts["scale_by_residuals"].default.default is d.scale_by_residuals
    assert opts["correlated_noise"].default.default is d.correlated_noise
    assert opts["sigma_edge"].default.default is None  # optional


def test_edge_noise_from_gaussian_residuals_is_within_its_sampling_error():
    # residuals in units of a nominal sigma 0.05 of noise of true sigma 0.02: sigma_hat^2 is
    # sigma^2 chi2(M-k)/(M-k), so sigma_hat has relative standard deviation 1/sqrt(2(M-k)) = 0.036
    # (M = 400, k = 2). Over 500 draws its mean is within 3 x 0.036/sqrt(500) = 0.5 % of the truth
    # (plus the O(1/M) bias of a square root, 0.03 %) and its spread within 10 % of 0.036.
    rng = np.random.default_rng(7)
    m, k, nominal, truth = 400, 2, 0.05, 0.02
    rho = rng.normal(scale=truth, size=(500, m)) / nominal
    est = np.array([noise.edge_noise_from_residuals(float(r @ r), m, k, nominal) for r in rho])
    assert abs(est.mean() / truth - 1) < 3 * 0.036 / math.sqrt(500) + 3e-4
    assert abs(est.std() / truth / (1 / math.sqrt(2 * (m - k))) - 1) < 0.1


def _side_view(n, noise_um, rng, radius_um=4.0, eps=0.15):
    """A closed side view (µm) of the body of revolution rho(psi) = a exp(eps P2(cos psi)) (psi from
    its axis, along x), `n` points evenly spaced in psi, with Gaussian noise `noise_um` normal to it."""
    psi = 2 * np.pi * np.arange(n) / n
    rad = radius_um * np.exp(eps * 0.5 * (3 * np.cos(psi) ** 2 - 1))
    drad = radius_um * eps * (-3 * np.cos(psi) * np.sin(psi)) * rad / radius_um
    x, y = rad * np.cos(psi), rad * np.sin(psi)
    tx, ty = drad * np.cos(psi) - rad * np.sin(psi), drad * np.sin(psi) + rad * np.cos(psi)
    d = rng.standard_normal(n) * noise_um / np.hypot(tx, ty)
    return x + ty * d, y - tx * d


def test_nominal_edge_noise_is_the_asymmetry_of_the_two_halves_with_a_floor():
    # A = rms difference of the two halves / 2 is sigma_edge / sqrt 2 for independent edge noise
    # when the noise is small against the point spacing (here 0.005 um against 0.18 um: measured
    # sqrt(2) A / sigma = 0.92 +/- 0.08 per draw, see nominal_edge_noise_um); 10 draws: their mean
    # within the documented 0.89-1.15 widened by 3 sampling errors (0.08)
    rng = np.random.default_rng(4)
    ratios = []
    for _ in range(10):
        obs = O.meridian_from_contour(O.contour_from_arrays(*_side_view(140, 0.005, rng), "um"))
        assert not obs.sigma_given
        assert obs.sigma_edge_um == pytest.approx(noise.nominal_edge_noise_um(obs.asymmetry_um, obs.radius_um))
        assert obs.sigma * obs.radius_um == pytest.approx(obs.sigma_edge_um / math.sqrt(2), rel=1e-12)
        ratios.append(obs.sigma_edge_um / 0.005)
    assert 0.89 - 0.08 < np.mean(ratios) < 1.15 + 0.08, ratios
    # a noise-free contour (asymmetry ~1e-7 um): the floor, 1e-3 of the radius
    clean = O.contour_from_arrays(*_side_view(140, 0.0, rng), "um")
    obs = O.meridian_from_contour(clean)
    assert obs.sigma_edge_um == pytest.approx(noise.EDGE_NOISE_FLOOR * obs.radius_um)
    # a given sigma is kept as given
    given = O.meridian_from_contour(clean, "20 nm")
    assert given.sigma_given and given.sigma_edge_um == pytest.approx(0.02)


# ---------------------------------------------------------------------------------------------
# identifiability


def test_fisher_condition_number_and_directions_of_a_known_jacobian():
    # J = Q diag(s) V^T: J^T J has eigenvalues s^2 along the columns of V, so kappa = (s1/s2)^2
    # and the standard error along v_i is 1/s_i (scaled by the covariance factor, here 4)
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(50, 2)))
    th = 0.3
    v = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    s = np.array([200.0, 2.0])
    jac = q @ np.diag(s) @ v.T
    ident = noise.Identifiability.of(jac, ("Ca_f", "C"), variance_scale=4.0)
    assert ident.condition_number == pytest.approx((s[0] / s[1]) ** 2, rel=1e-10)
    best, worst = ident.directions
    # the best-determined direction is v1 = (cos, sin), normalised to its largest component
    assert best["coefficients"]["C"] == pytest.approx(math.tan(th), rel=1e-10)
    assert best["rel_stderr"] == pytest.approx(2.0 / s[0] / math.cos(th), rel=1e-10)
    assert worst["combination"] == f"log C - {math.tan(th):.2g} log Ca_f"
    # marginal se of log C: sqrt(4 (sin^2/s1^2 + cos^2/s2^2)) = 0.96 > LOG_STDERR_LIMIT; of log Ca_f 0.30 < it
    assert set(ident.not_determined) == {"C"} and "standard error of log C is 0.96" in ident.not_determined["C"]
    assert any("the data determine log Ca_f + 0.31 log C to" in line for line in ident.lines())
    # numerically singular: kappa = 1e12 > FISHER_CONDITION_LIMIT names the weak direction's parameter
    sing = noise.Identifiability.of(q @ np.diag([1e3, 1e-3]) @ v.T, ("Ca_f", "C"), variance_scale=1e-8)
    assert sing.condition_number > noise.FISHER_CONDITION_LIMIT
    assert "numerically singular" in sing.not_determined["C"] and "Ca_f" not in sing.not_determined


# ---------------------------------------------------------------------------------------------
# the score test of a fixed parameter


def _linear_score_rejections(rng, draws, m, beta_fixed=0.0, phi=0.0, model=noise.DEFAULT_NOISE):
    """Fraction of `draws` in which the score test rejects the fixed coefficient (truth `beta_fixed`)
    of the linear model y = 2 sin t + beta cos 2t + noise, fitted with the cos 2t column fixed at 0."""
    t = np.linspace(0, np.pi, m)
    x = np.stack([np.sin(t), np.cos(2 * t)], 1)
    e = _ar1(rng, (draws, m), phi) if phi else rng.standard_normal((draws, m))
    rejected = 0
    for k in range(draws):
        y = 2.0 * x[:, 0] + beta_fixed * x[:, 1] + e[k]
        b = np.linalg.lstsq(x[:, :1], y, rcond=None)[0]
        rho = x[:, :1] @ b - y  # residuals of the restricted fit (its minimum: J_free^T rho = 0)
        rejected += noise.ScoreTest.of(rho, x[:, :1], x[:, 1:], {"C": 1.0}, model).contradicted
    return rejected / draws


def test_score_test_false_alarm_rate_is_its_level_and_it_detects_a_wrong_fixed_value():
    # For a linear model with Gaussian noise the statistic is exactly F(1, M-2) under the null, so
    # the false-alarm rate is the level, 1 %: 2000 draws, binomial standard error 0.22 %, asserted
    # within 3 of them
    rng = np.random.default_rng(11)
    level = noise.SCORE_TEST_LEVEL
    rate = _linear_score_rejections(rng, 2000, 80)
    assert abs(rate - level) < 3 * math.sqrt(level * (1 - level) / 2000), rate
    # power: a fixed coefficient off by 0.5 noise units (x ~ 6 standard errors of it at M = 300)
    assert _linear_score_rejections(rng, 200, 300, beta_fixed=0.5) > 0.95
    # correlated noise (AR(1), phi = 0.5, f = sqrt 3): the correction by f' of the alternative's residuals
    # keeps the false alarms near the level (measured 1.4 % at M = 300, 2000 draws; asserted < 3 % with
    # 1000 draws: the binomial 3-sigma bound 1.1 % above 1.4 %), against 13 % without it
    rate_c = _linear_score_rejections(rng, 1000, 300, phi=0.5)
    rate_n = _linear_score_rejections(rng, 1000, 300, phi=0.5, model=noise.NoiseModel(correlated_noise=False))
    assert rate_c < 0.03 and rate_n > 0.08, (rate_c, rate_n)


def st_noise():
    """The noise model without the correlation correction (the linear-algebra identities are exact then)."""
    return noise.NoiseModel(correlated_noise=False)


def test_score_test_statistic_is_the_chi2_drop_of_one_gauss_newton_step():
    # S = U^T (X^T X)^-1 U with U = X^T rho equals |rho|^2 - |rho + X delta|^2 (the module doc)
    rng = np.random.default_rng(5)
    x = rng.normal(size=(60, 3))
    rho = rng.normal(size=60)
    rho -= x[:, :2] @ np.linalg.lstsq(x[:, :2], rho, rcond=None)[0]  # at the restricted minimum
    st = noise.ScoreTest.of(rho, x[:, :2], x[:, 2:], {"C": 2.0}, st_noise())
    u = x.T @ rho
    assert st.chi2_drop == pytest.approx(float(u @ np.linalg.solve(x.T @ x, u)), rel=1e-10)
    delta = np.linalg.lstsq(x, -rho, rcond=None)[0]
    assert st.one_step["C"] == pytest.approx(2.0 * math.exp(delta[2]), rel=1e-10)
    # away from the restricted minimum (the free parameters off by a step): for a linear model the
    # same statistic, as the free parameters' own gain is taken off
    off = noise.ScoreTest.of(rho + x[:, :2] @ [0.3, -0.2], x[:, :2], x[:, 2:], {"C": 2.0}, st_noise())
    assert off.chi2_drop == pytest.approx(st.chi2_drop, rel=1e-10) and off.statistic == pytest.approx(st.statistic)


# ---------------------------------------------------------------------------------------------
# the warnings of a fit (on a hand-made estimate: no simulation)


def _best(rho, jac):
    return types.SimpleNamespace(
        chi2=float(rho @ rho), rho=rho, jac=jac, ok=True, result=optx.RESULTS.successful, aux=None
    )


def _unc(rho, jac, sigma_um=0.02, given=True, fixed=None, **kw):
    args = (_best(rho, jac), ("Ca_f",), ("Ca_f", "C"), sigma_um, kw.get("scale"), kw.get("corr"), 3)
    return Uncertainty.at_estimate(*args, sigma_given=given, fixed=fixed)


def test_warnings_name_the_noise_mismatch_the_estimate_and_a_contradicted_fixed_value():
    rng = np.random.default_rng(2)
    m = 200
    t = np.linspace(0, np.pi, m)
    jac = 30 * np.sin(t)[:, None]
    white = rng.standard_normal(m)
    white -= jac[:, 0] * (jac[:, 0] @ white) / (jac[:, 0] @ jac[:, 0])  # at the minimum
    # sigma right: no warning about the noise
    u = _unc(white, jac)
    assert not [w for w in u.warnings if "sigma_edge" in w] and not u.noise["scaled_by_residuals"]
    # residuals 4x the given sigma: factor 4 > 3 is warned about, naming both numbers and the options
    u = _unc(4 * white, jac)
    (w,) = [w for w in u.warnings if "disagrees" in w]
    assert "given sigma_edge = 0.02 um" in w and f"estimate {u.noise['sigma_edge_from_residuals_um']:.3g} um" in w
    assert "--sigma-edge" in w and "--scale-by-residuals" in w
    # factor 2: within the factor 3 (the chi2 check still says the errors are unreliable)
    assert not [w for w in _unc(2 * white, jac).warnings if "disagrees" in w]
    # not given: the estimate is reported, the errors scaled by it (0.25 x the nominal's)
    u = _unc(0.25 * white, jac, given=False)
    est = u.noise["sigma_edge_from_residuals_um"]
    assert est == pytest.approx(0.005, rel=0.15)  # 0.25 x 0.02 um; M = 200: sampling error 5 %
    assert u.noise["scaled_by_residuals"] and f"edge noise estimated from the residuals: {est:.3g} um" in u.notes[0]
    assert u.rel_stderr["Ca_f"] == pytest.approx(_unc(white, jac).rel_stderr["Ca_f"] * est / 0.02, rel=1e-10)
    # a fixed C the residuals contradict: they carry its column (0.3 x it, ~40 noise units of chi2)
    col = 5 * np.cos(2 * t)[:, None]
    bad = white + 0.3 * col[:, 0]
    bad -= jac[:, 0] * (jac[:, 0] @ bad) / (jac[:, 0] @ jac[:, 0])
    u = _unc(bad, jac, fixed=({"C": 1.0}, col))
    (w,) = [w for w in u.warnings if "contradict" in w]
    assert w.startswith("the data contradict the fixed C = 1 (score test p = ")
    assert "--free Ca_f,C" in w and "--C" in w and u.score_test["contradicted"]
    assert not _unc(white, jac, fixed=({"C": 1.0}, col)).score_test["contradicted"]


def test_every_option_a_warning_recommends_exists_in_the_cli():
    # the options named in the messages of the fit's modules against the options of `capjax fit`
    import typer

    from inverse import cli

    app = typer.Typer()
    cli.register(app)
    command = typer.main.get_command(app)
    fit = command.commands["fit"]  # pyright: ignore[reportAttributeAccessIssue]  (a group of commands)
    names = {o for p in fit.params for o in (*p.opts, *p.secondary_opts)}
    named = set()
    for f in ("uncertainty.py", "fit.py", "report.py", "batch.py", "noise.py"):
        named |= set(re.findall(r"(--[a-z][a-z-]*[a-z])", (ROOT / "inverse" / f).read_text()))
    missing = named - names
    assert not missing, missing
    # and the Python names they recommend are arguments of `inverse.fit.fit`
    params = inspect.signature(inverse.fit.fit).parameters
    for f in ("uncertainty.py",):
        for name in set(re.findall(r"\b([a-z_]+)=(?:True|False|\.\.\.|\(|\[|\{)", (ROOT / "inverse" / f).read_text())):
            if name in ("free", "starts", "max_steps", "scale_by_residuals", "correlated_noise"):
                assert name in params, name


# ---------------------------------------------------------------------------------------------
# the fit (slow: compiles the fit and the score test's Jacobian)


@pytest.mark.slow
def test_a_wrong_fixed_C_fails_the_score_test_and_the_right_one_passes():
    # truth at N = 16: Ca_f = 0.02 with C = 4 or C = 1, 300 contour points, edge noise 5 nm on a
    # 4 um cell (image edges at 0.1 um/px with 0.05 px noise); fitted at N = 12 with C fixed at 1
    # and sigma_edge not given (estimated from the residuals). C = 4: the score test must reject
    # (measured p = 6e-40, f = 3.84 falling to 1.18 with C free; seeds 1-5: p < 1e-38); C = 1: it
    # must not (measured p = 0.53; seeds 1-5: 0.05-0.84; by construction 1 % of such draws fail)
    import equinox as eqx
    import jax.numpy as jnp

    scene16 = inverse.ExtensionalFlowScene.create("sphere", 16)
    scene12 = inverse.ExtensionalFlowScene.create("sphere", 12)
    for c, contradicted in ((4.0, True), (1.0, False)):
        st = eqx.filter_jit(lambda th, sc: inverse.steady_state(sc, th))(jnp.asarray([0.02, c]), scene16)
        x, y = O.synthetic_contour(np.asarray(st.r), np.asarray(st.y), 300, radius_um=4.0, noise_um=0.005, seed=0)
        obs = O.meridian_from_contour(O.contour_from_arrays(x, y, "um"))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            res = inverse.fit.fit(obs, scene12, free=("Ca_f",), starts=[{"C": 1.0}])
        assert res.success, res.summary()
        said = [str(w.message) for w in caught if "the data contradict the fixed C = 1" in str(w.message)]
        # C = 1: the residuals are independent (f ~ 1), so the score test is not even run (a note says so)
        assert res.score_test.get("contradicted", False) is contradicted and bool(said) is contradicted, res.summary()
        assert not res.noise["sigma_given"] and res.noise["scaled_by_residuals"]
        assert "edge noise estimated from the residuals" in res.summary()


def test_a_C_the_data_do_not_determine_is_kept_but_not_reported():
    # C's column is small (0.1 cos 2t, plus a little of Ca_f's): the standard error of log C, about
    # 1/|0.1 cos 2t| = 1.3, is far above LOG_STDERR_LIMIT, so C is kept in the result as not determined,
    # with the reason, and left out of the summary's values and the table; G, which depends on C,
    # is marked; E_s (from Ca_f alone) is not
    from inverse import report
    from inverse.result import FitResult

    rng = np.random.default_rng(8)
    m = 120
    t = np.linspace(0, np.pi, m)
    a = 40 * np.sin(t)
    jac = np.stack([a, 0.1 * np.cos(2 * t) + 0.002 * a], 1)
    rho = rng.standard_normal(m)
    rho -= jac @ np.linalg.lstsq(jac, rho, rcond=None)[0]
    best = _best(rho, jac)
    u = Uncertainty.at_estimate(best, ("Ca_f", "C"), ("Ca_f", "C"), 0.02, None, None, 3)
    assert set(u.not_determined) == {"C"} and u.rel_stderr["C"] > noise.LOG_STDERR_LIMIT
    assert any(w.startswith("C is not determined by this data (the standard error of log C is") for w in u.warnings)
    assert u.rel_stderr["Ca_f"] < 0.1 and u.identifiability["fisher_condition_number"] > 1e3
    phys = u.physical({"Ca_f": 0.02, "C": 3.0}, ("Ca_f", "C"), 4.0, 1e-3, 100.0)
    assert "not_determined" in phys["G"] and "not_determined" not in phys["E_s"]
    res = FitResult(
        names=("Ca_f", "C"),
        values={"Ca_f": 0.02, "C": 3.0},
        free=("Ca_f", "C"),
        chi2=best.chi2,
        n_points=m,
        n_steps=3,
        wall_s=1.0,
        n_nodes=12,
        method="implicit",
        start={"Ca_f": 0.02, "C": 1.0},
        rms_distance_um=0.01,
        physical=phys,
        **u.result_fields(),
    )
    assert "C: not determined by the data (3 kept, not reported)" in res.summary()
    assert res.to_dict()["parameters"]["C"]["determined"] is False
    obs = types.SimpleNamespace(source="x", time_s=None, radius_um=4.0, deformation=lambda: 0.1)
    row = report.csv_row(obs, res)
    assert row["C"] == "" and row["C_rel_stderr"] == "" and row["Ca_f"] == 0.02
    assert row["not_determined"].startswith("C: the standard error of log C")


def test_normalisation_map_against_rescaling_noisy_meridians():
    """`noise.normalisation_map` against Monte Carlo: white normal noise on a prolate meridian (unit
    volume, 65 points), each draw re-scaled to its own unit volume and re-centred on its own volume
    centroid (trapezoid rule, as `meridian_from_contour` does): the covariance of the points' normal
    deviations is sigma^2 W^-1/2 (I - U V^T)(I - U V^T)^T W^-1/2 along the scaling's own pattern, a
    pole-to-pole gradient and a smooth mode, within 3 sampling errors (4000 draws: 2.2 % each).
    Measured: 0.50, 0.42 and 1.00 of the independent noise's variance, where the plain (J^T J)^-1
    assumes 1; the map itself must matter (more than 3 sampling errors from 1) along the scaling's
    pattern."""
    from inverse.noise import normalisation_map

    t = np.linspace(0.0, np.pi, 65)
    r, y = 0.8 * np.sin(t), 1.5625 * np.cos(t)  # 0.8^2 x 1.5625 = 1: unit volume
    seg = np.hypot(np.diff(r), np.diff(y))
    w = np.zeros(r.size)
    w[:-1] += 0.5 * seg
    w[1:] += 0.5 * seg
    w *= r.size / w.sum()
    u, v = normalisation_map(r, y, w)
    tr, ty = np.gradient(r), np.gradient(y)
    nn = np.hypot(tr, ty)
    nr, ny = -ty / nn, tr / nn
    rng = np.random.default_rng(0)
    sigma, draws = 1e-3, 4000
    dev = np.empty((draws, r.size))
    log_a = np.empty(draws)
    for k in range(draws):
        eps = sigma * rng.standard_normal(r.size) / np.sqrt(w)
        rr, yy = r + eps * nr, y + eps * ny
        vol = -np.pi * np.trapezoid(rr**2, yy)
        yc = -np.pi * np.trapezoid(rr**2 * yy, yy) / vol
        a = (3.0 * vol / (4.0 * np.pi)) ** (1.0 / 3.0)
        log_a[k] = math.log(a)
        rr, yy = rr / a, (yy - yc) / a
        dev[k] = np.sqrt(w) * ((rr - r) * nr + (yy - y) * ny) / sigma  # residual units: white would be I
    b = np.eye(r.size) - u @ v.T
    q = sigma * v[:, 0]  # the radius map of `Uncertainty.at_estimate`: d log a per unit of independent noise
    assert float(np.var(log_a)) == pytest.approx(float(q @ q), rel=3 * np.sqrt(2 / draws))
    for m in (u[:, 0], np.sqrt(w) * np.cos(t), np.sqrt(w) * np.cos(2 * t)):
        m = m / np.linalg.norm(m)
        predicted = float(m @ b @ b.T @ m)
        observed = float(np.var(dev @ m))
        assert observed == pytest.approx(predicted, rel=3 * np.sqrt(2 / draws)), (observed, predicted)
        # log a's covariance with the mode (sampling error of a covariance: sqrt((s_a^2 s_m^2 + c^2) / n))
        cov = float(np.cov(log_a, dev @ m)[0, 1])
        tol = 3 * math.sqrt((float(q @ q) * predicted + cov**2) / draws)
        assert cov == pytest.approx(float(q @ b.T @ m), abs=tol), (cov, float(q @ b.T @ m))
    m = u[:, 0] / np.linalg.norm(u[:, 0])
    assert abs(float(np.var(dev @ m)) - 1.0) > 3 * np.sqrt(2 / draws)


def test_physical_standard_errors_include_the_measured_radius():
    """E_s = mu e a / Ca with a measured from the same outline as the shape: the reported standard error
    of log E_s is that of log a - log Ca under the linearised fit, checked by Monte Carlo over independent
    noise e (unit variance, residual units): the residuals move by (I - U V^T) e, so the estimate by -G e,
    G = (J^T J)^-1 J^T (I - U V^T), and log a by q.e (4000 draws: the variance within 3 sampling errors,
    2.2 % each). Leaving a out, as before, understates the error here by more than 3 sampling errors.
    (On the extensional RBC log a and log Ca_f are anti-correlated, -0.64: an outline moved outward both
    enlarges the cell and lowers its deformation; rbc_fit_study.)"""
    rng = np.random.default_rng(5)
    m = 80
    t = np.linspace(0, np.pi, m)
    jac = np.stack([30 * np.cos(2 * t) + 5, 3 * np.cos(4 * t)], 1)
    u = np.stack([np.cos(2 * t) + 0.5, np.cos(t)], 1) / np.sqrt(m)
    v = np.stack([np.sin(t), np.sin(t) * np.cos(t)], 1) / np.sqrt(m)
    q = -0.02 * np.sin(t) / np.sqrt(m)
    rho = rng.standard_normal(m)
    rho -= jac @ np.linalg.lstsq(jac, rho, rcond=None)[0]
    best = _best(rho, jac)
    free = ("Ca_f", "C")
    unc = Uncertainty.at_estimate(best, free, free, 0.02, False, False, 3, normalisation=(u, v), radius_map=q)
    phys = unc.physical({"Ca_f": 0.05, "C": 2.0}, free, 4.0, 1e-3, 100.0)
    g = np.linalg.inv(jac.T @ jac) @ jac.T @ (np.eye(m) - u @ v.T)
    draws = 4000
    e = rng.standard_normal((draws, m))
    log_e = e @ q + e @ g[0]  # log a - log Ca: the residuals move by (I - U V^T) e, the estimate by -G e
    assert phys["E_s"]["rel_stderr"] ** 2 == pytest.approx(float(np.var(log_e)), rel=3 * np.sqrt(2 / draws))
    assert phys["a"]["rel_stderr"] ** 2 == pytest.approx(float(np.var(e @ q)), rel=3 * np.sqrt(2 / draws))
    dlc = 2.0 / 3.0 - 4.0 / 5.0  # d log G / d log C at C = 2
    log_g = log_e - dlc * (e @ g[1])
    assert phys["G"]["rel_stderr"] ** 2 == pytest.approx(float(np.var(log_g)), rel=3 * np.sqrt(2 / draws))
    assert unc.rel_stderr["Ca_f"] ** 2 < float(np.var(log_e)) * (1 - 3 * np.sqrt(2 / draws))


def test_halves_covariance_against_monte_carlo():
    """`noise.halves_covariance`: the variance of a smooth linear functional g.x of stationary AR(1)
    noise x (phi = 0.5, 60 points), estimated from another draw of the same noise (the halves'
    difference), against its exact variance g Sigma g^T: the estimates' mean within 15 % (2000 draws;
    measured 3 % low to 15 % high for 40-80 points, 7-10 % high here: the first non-positive lag ends the sum, so noisy
    positive lags are kept), and the points nearest the poles left out of the autocovariance (the
    halves meet there: a sample that vanishes at its ends must not lower the estimate)."""
    rng = np.random.default_rng(3)
    m, phi, draws = 60, 0.5, 2000
    g = np.cos(2 * np.linspace(0, np.pi, m))[None, :]

    def ar1():
        x = np.empty(m)
        x[0] = rng.standard_normal()
        for i in range(1, m):
            x[i] = phi * x[i - 1] + math.sqrt(1 - phi**2) * rng.standard_normal()
        return x

    lag = np.abs(np.subtract.outer(np.arange(m), np.arange(m)))
    true = float((g @ phi**lag @ g.T)[0, 0])  # the AR(1) covariance phi^|i-j|
    est, est_pinched = [], []
    for _ in range(draws):
        y = ar1()
        est.append(noise.halves_covariance(g, y)[0, 0])
        y[:3] *= np.array([0.0, 0.3, 0.7])  # halves meeting at the poles: their difference vanishes there
        y[-3:] *= np.array([0.7, 0.3, 0.0])
        est_pinched.append(noise.halves_covariance(g, y)[0, 0])
    sample = [float((g @ ar1())[0]) ** 2 for _ in range(draws)]
    assert float(np.mean(sample)) == pytest.approx(true, rel=3 * np.sqrt(2 / draws))  # the draws themselves
    assert float(np.mean(est)) == pytest.approx(true, rel=0.15)
    assert float(np.mean(est_pinched)) == pytest.approx(float(np.mean(est)), rel=0.05)
