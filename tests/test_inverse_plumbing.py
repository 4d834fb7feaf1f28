"""Plumbing of `capjax fit` and `capjax design` (issue 15): a fitted bending modulus, transient fits with a
held bending modulus and without a given edge noise, a field-strength range for the robust design, and
the touching-cells test on contour files.

The default tests compile nothing (pure numpy, equinox pytrees, and the command line refused before
any compile: the `no_fit_compile` fixture); the fits themselves are `slow`."""

from __future__ import annotations

import json
import math
import re

import jax.numpy as jnp
import numpy as np
import pytest
from typer.testing import CliRunner

import capjax
import inverse
from capjax.cli import app
from capjax.geometry import shapes
from inverse import held, noise, scenes, series, views
from inverse import observe as O
from inverse.observe import files

EXAMPLES = inverse.__path__[0].rsplit("/", 1)[0] + "/examples"
CONTOUR = f"{EXAMPLES}/observed_contour_sphere_Ca0.02_C1.csv"
TRANSIENT = f"{EXAMPLES}/observed_transient_sphere_Ca0.02_C1.csv"
RBC_FLOW = f"{EXAMPLES}/rbc_extensional_physical.toml"
RBC_FIELD = f"{EXAMPLES}/images/rbc_ac_C10_physical.toml"
FIELD_NONDIM = f"{EXAMPLES}/rbc_ac_C10_Ca0.5.toml"
runner = CliRunner()


def _out(res) -> str:
    return " ".join(res.output.split())


# ---------------------------------------------------------------------------------------------
# 1. the bending modulus fitted


def test_free_bending_is_a_third_parameter_with_kappa_hat_beta_ca():
    scene = inverse.ExtensionalFlowScene.create("sphere", 12, bending=capjax.Bending(1.0))
    fb = held.with_free_bending(scene)
    assert fb.names == ("Ca_f", "C", "bending_modulus") and fb.n == 12
    for ca, beta in ((0.01, 0.03), (0.04, 0.5)):
        m = fb.model(jnp.asarray([ca, 2.0, beta]))
        # kappa-hat = kappa_b / (a^2 E_s) with E_s = tau a / Ca and kappa_b = beta tau a^3: beta Ca exactly
        assert float(m.bending.rigidity) == pytest.approx(beta * ca, rel=1e-15)
        ref = scene.model(jnp.asarray([ca, 2.0]))  # all else is the inner problem's model
        assert float(m.farfield.rate) == float(ref.farfield.rate) == ca
        assert float(m.law.dilatation) == float(ref.law.dilatation)


def test_free_bending_needs_bending_and_is_not_also_held():
    with pytest.raises(ValueError, match="bending_modulus: the scene has no bending"):
        held.with_free_bending(inverse.ExtensionalFlowScene.create("sphere", 12))
    scene = inverse.ExtensionalFlowScene.create("sphere", 12, bending=capjax.Bending(1.0))
    with pytest.raises(ValueError, match="fit it or hold it, not both"):
        held.with_free_bending(scene.with_physical_bending(2e-19, 0.1, 4.0))


def test_scene_start_of_the_fitted_bending_is_the_scene_s_physical_kappa():
    """The start beta = kappa-hat / Ca of the scene gives back its physical.bending_modulus (2e-19 J) as
    beta tau a^3 at the scene's own radius: the conversion through E_s cancels."""
    sc = capjax.Scene.from_toml(RBC_FLOW)
    fit = scenes.scene_fit(sc, 8, free_bending=True)
    assert fit.problem.names == ("Ca_f", "C", "bending_modulus") and fit.bending_modulus is None
    phys = dict(sc.physical.si)
    tau = phys["viscosity_out"] * phys["strain_rate"]
    kappa = fit.start["bending_modulus"] * tau * phys["radius"] ** 3
    assert kappa == pytest.approx(phys["bending_modulus"], rel=1e-12)
    assert scenes.free_names("shear_modulus,bending_modulus", "Ca_f") == ("Ca_f", "bending_modulus")


class _Result:
    """The fields of a `FitResult` that `held.free_bending_physical` reads."""

    def __init__(self, not_determined, rho=0.5, noise=None):
        self.noise = noise or {}
        self.free = ("Ca_f", "C", "bending_modulus")
        self.names = ("Ca_f", "C", "bending_modulus")
        self.values = {"Ca_f": 0.02, "C": 1.0, "bending_modulus": 0.03125}
        self.rel_stderr = {"Ca_f": 0.01, "C": 0.2, "bending_modulus": 0.4}
        self.correlation = [[1.0, rho, 0.9], [rho, 1.0, -0.3], [0.9, -0.3, 1.0]]
        self.radius_um = 4.0
        self.physical = {}
        self.not_determined = not_determined


def test_fitted_bending_in_joules_and_marked_when_not_determined():
    # beta = 0.03125 at tau = mu e = 0.1 Pa and a = 4 um is kappa_b = 2e-19 J (0.03125 x 0.1 x 64e-18)
    r = held.add_physical_bending(_Result({}), 1e-3, 100.0)
    q = r.physical["bending_modulus"]
    assert q["value"] == pytest.approx(2e-19, rel=1e-12) and q["units"] == "J" and q["rel_stderr"] == 0.4
    assert q["kappa_b_hat"] == pytest.approx(0.03125 * 0.02) and "not_determined" not in q
    # E_s = mu e a / Ca_f = 20 uN/m with Ca_f's error; G = E_s (1 + C) / (2 (1 + 2C)) with the error of
    # log G = -log Ca_f + dlc log C from the (Ca_f, C) block only: dlc = C/(1+C) - 2C/(1+2C) = -1/6 at C = 1
    es, g = r.physical["E_s"], r.physical["G"]
    assert es["value"] == pytest.approx(20.0, rel=1e-12) and es["rel_stderr"] == 0.01
    assert g["value"] == pytest.approx(20.0 / 3.0, rel=1e-12)
    dlc = -1.0 / 6.0
    var = 0.01**2 + dlc**2 * 0.2**2 + 2 * (-1.0) * dlc * 0.5 * 0.01 * 0.2
    assert g["rel_stderr"] == pytest.approx(math.sqrt(var), rel=1e-12)
    why = "the standard error of log bending_modulus is 3 > 1"
    r = held.add_physical_bending(_Result({"bending_modulus": why}), 1e-3, 100.0)
    assert why in r.physical["bending_modulus"]["not_determined"]
    assert held.add_physical_bending(_Result({}), None, None).physical == {}  # no units: nothing physical
    # the radius measured from the same outline: E_s = mu e a / Ca_f has the error of log a - log Ca_f,
    # kappa_b = beta tau a^3 that of log beta + 3 log a (`noise["log_radius"]`, `Uncertainty.at_estimate`)
    var_a, cov = 1e-6, {"Ca_f": -2e-6, "C": 1e-5, "bending_modulus": -3e-5}
    r = held.add_physical_bending(
        _Result({}, noise={"log_radius": {"variance": var_a, "covariance": cov}}), 1e-3, 100.0
    )
    assert r.physical["E_s"]["rel_stderr"] == pytest.approx(math.sqrt(0.01**2 + var_a - 2 * cov["Ca_f"]), rel=1e-12)
    kappa_var = 0.4**2 + 9 * var_a + 6 * cov["bending_modulus"]
    assert r.physical["bending_modulus"]["rel_stderr"] == pytest.approx(math.sqrt(kappa_var), rel=1e-12)
    assert r.physical["a"]["rel_stderr"] == pytest.approx(math.sqrt(var_a), rel=1e-12)


def test_a_bending_modulus_the_data_do_not_determine_is_named():
    """The Fisher report of a fit with (Ca_f, bending_modulus) free when the residuals hardly depend on
    beta (its column 1e-4 of Ca_f's): the identifiability names bending_modulus, as it names C."""
    rng = np.random.default_rng(0)
    ca_col = rng.standard_normal(200)
    jac = np.stack([ca_col, 1e-4 * rng.standard_normal(200)], axis=1)
    ident = noise.Identifiability.of(jac, ("Ca_f", "bending_modulus"))
    assert set(ident.not_determined) == {"bending_modulus"}
    assert "log bending_modulus" in ident.not_determined["bending_modulus"]


@pytest.mark.parametrize(
    "scene, extra, match",
    [
        (f"{EXAMPLES}/capsule_extensional_physical.toml", (), "--free bending_modulus: the scene has no bending"),
        (f"{EXAMPLES}/discocyte_extensional.toml", (), "--free bending_modulus: needs the stress scale"),
    ],
)
def test_bad_free_bending_is_refused_before_any_compile(tmp_path, no_fit_compile, scene, extra, match):
    args = ["fit", scene, CONTOUR, "--free", "young_modulus,bending_modulus", *extra, "--out", str(tmp_path)]
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    assert match in _out(res), res.output


# ---------------------------------------------------------------------------------------------
# 2. transient fits: held bending, noise from the residuals, field scenes


def _frames(sigma_edge, n=3):
    out = []
    for k in range(n):
        r, y = shapes.legendre_p2(16, 0.05 * (k + 1))
        x, yy = O.synthetic_contour(r, y, 120, radius_um=4.0, noise_um=0.02, seed=k)
        c = O.contour_from_arrays(x, yy, "um", time_s=1e-3 * (k + 1))
        out.append(O.meridian_from_contour(c, sigma_edge))
    return out


def test_frames_without_a_given_noise_share_one_nominal_noise():
    obs = _frames(None)
    same, given = series.common_nominal_noise(obs)
    assert not given
    common = float(np.median([o.sigma_edge_um for o in obs]))
    for o, s in zip(obs, same):
        assert s.sigma_edge_um == common and not s.sigma_given
        # sigma (units of a, reduced by averaging) scales with sigma_edge: the ratio is kept
        assert s.sigma / s.sigma_edge_um == pytest.approx(o.sigma / o.sigma_edge_um, rel=1e-14)
    given_obs = _frames(0.02)
    assert series.common_nominal_noise(given_obs) == (given_obs, True)
    with pytest.raises(ValueError, match="give sigma_edge for every frame or for none"):
        series.common_nominal_noise([given_obs[0], obs[1]])


class _FakeSeriesResult:
    def __init__(self, values, radius_um):
        self.values, self.radius_um, self.success, self.notes = values, radius_um, True, []


def test_held_bending_of_a_series_refits_until_the_radius_settles():
    """`fit_series_holding_bending` with a stand-in for `fit_series` whose fitted radius is 1.1 times the
    frames' mean (a view's ratio): the first round holds kappa_b at the rest shape's radius, the second
    at 1.1 a, then it stops; beta = kappa_b / (tau a^3) each time."""
    scene = inverse.ExtensionalFlowScene.create("sphere", 12, bending=capjax.Bending(1.0))
    obs = _frames(0.02)
    a = float(np.mean([o.radius_um for o in obs]))
    seen = []

    def fake(observations, sc, rate, viscosity=None, **kw):
        seen.append((float(sc.bending_per_capillary), kw.get("starts")))
        return _FakeSeriesResult({"Ca_f": 0.02, "C": 1.0}, 1.1 * a)

    res = held.fit_series_holding_bending(fake, obs, scene, 2e-19, 100.0, 1e-3, starts=None)
    tau = 1e-3 * 100.0
    assert [b for b, _ in seen] == pytest.approx([2e-19 / (tau * (r * 1e-6) ** 3) for r in (a, 1.1 * a)], rel=1e-12)
    assert seen[1][1] == [{"Ca_f": 0.02, "C": 1.0}]  # the second round starts from the estimate
    assert "bending modulus held at 2e-19 J" in res.notes[0] and "2 round(s)" in res.notes[0]
    with pytest.raises(ValueError, match="needs the viscosity"):
        held.fit_series_holding_bending(fake, obs, scene, 2e-19, 100.0, None)


def test_transient_field_scene_with_another_kinematic_factor_is_refused(tmp_path, monkeypatch):
    """A field scene's transient runs in t_H (`inverse.series`): a scene with flow.kinematic_factor != 1
    is refused; `scene_fit` is the last step before the compile and is stubbed to stop there."""
    text = open(RBC_FIELD).read().replace('kind = "quiescent"', 'kind = "quiescent"\nkinematic_factor = 0.5')
    toml = tmp_path / "kf.toml"
    toml.write_text(text)
    monkeypatch.setattr(scenes, "scene_fit", lambda *a, **k: type("F", (), {"problem": None, "start": {}})())
    res = runner.invoke(app, ["fit", str(toml), TRANSIENT, "--transient", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2, res.output
    assert "kinematic_factor = 0.5; a transient fit runs in t_H" in _out(res)


def test_transient_in_a_field_scene_reaches_the_series_fit_with_its_rate_and_held_bending(tmp_path, monkeypatch):
    """`capjax fit RBC_FIELD.toml FRAMES --transient`: the joint fit gets the field's rate
    eps_e eps0 E0^2 / mu_e (from the scene's [physical] table), its viscosity, the bending modulus held
    at the scene's 1.5e-19 J and no given noise (estimated). `fit_series` is stubbed, and `scene_fit`
    (building the field problem costs seconds) returns a small flow problem: nothing compiles."""
    seen = {}

    def stub(observations, scene, rate, **kw):
        seen.update(kw, rate=rate, sigma_given=[o.sigma_given for o in observations])
        raise ValueError("stub: stopped before the compile")

    small = inverse.ExtensionalFlowScene.create("sphere", 8, bending=capjax.Bending(1.0))
    sc = capjax.Scene.from_toml(RBC_FIELD)
    monkeypatch.setattr(scenes, "scene_fit", lambda *a, **k: scenes.SceneFit(small, None, None, None, {}, sc))
    monkeypatch.setattr(series, "fit_series", stub)
    res = runner.invoke(app, ["fit", RBC_FIELD, TRANSIENT, "--transient", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "stub: stopped before the compile" in res.output, res.output
    phys = dict(sc.physical.si)
    from capjax.units import EPS0

    rate = phys["permittivity_out"] * EPS0 * phys["field_strength"] ** 2 / phys["viscosity_out"]
    assert seen["rate"] == pytest.approx(rate, rel=1e-12) and seen["viscosity"] == phys["viscosity_out"]
    assert seen["bending_modulus"] == phys["bending_modulus"]
    assert not any(seen["sigma_given"]) and seen["scale_by_residuals"] is None


@pytest.mark.slow
def test_a_periodic_field_problem_is_accepted_by_the_series_fit():
    """The charge-state check of `fit_series` passes a periodic field problem (the paper's RBC
    procedure, no charge state): the refusal that follows is about the times, checked before any
    compile. (Slow only because building the field problem takes 2-5 s.)"""
    sc = capjax.Scene.from_toml(FIELD_NONDIM)
    problem = scenes.scene_fit(sc, 8).problem
    obs = _frames(0.02, 2)
    with pytest.raises(ValueError, match="times_s: must be finite, > 0 s"):
        series.fit_series(obs, problem, 1.0, times_s=[-1.0, 1.0])


def test_transient_of_a_scene_without_time_scale_is_refused(tmp_path, no_fit_compile):
    res = runner.invoke(app, ["fit", FIELD_NONDIM, TRANSIENT, "--transient", "--out", str(tmp_path)])
    assert res.exit_code == 2, res.output
    assert "has no time scale t_H = mu a / E_s" in _out(res)


# ---------------------------------------------------------------------------------------------
# 3. the robust design over field strengths


@pytest.mark.parametrize(
    "args, match",
    [
        (("--field-strength-range", "1e4:4e4"), "--field-strength-range: needs --scene FIELD.toml"),
        (
            ("--field-strength-range", "1e4:4e4", "--strain-rate-range", "1:2"),
            "--strain-rate-range, --field-strength-range: the operating conditions are",
        ),
        (("--scene", FIELD_NONDIM, "--field-strength-range", "4e4:1e4"), "needs 0 < LO < HI (finite, V/m)"),
        (("--scene", FIELD_NONDIM, "--field-strength-range", "1e4:4e4:1"), "COUNT is the number of quadrature"),
        (("--scene", FIELD_NONDIM, "--field-strength-range", "strong"), "expected LO:HI or LO:HI:COUNT (V/m"),
        (("--scene", FIELD_NONDIM, "--strain-rate-range", "1:2"), "is a field scene; give --field-strength-range"),
        (("--scene", RBC_FLOW, "--field-strength-range", "1e4:2e4"), "is a flow scene; give --strain-rate-range"),
        (
            ("--scene", FIELD_NONDIM, "--field-strength-range", "1e4:4e4", "--viscosity", "1e-3"),
            "--viscosity: the scene",
        ),
        (
            ("--scene", FIELD_NONDIM, "--field-strength-range", "1e4:4e4", "--lysis-tension", "10"),
            "--lysis-tension: " + FIELD_NONDIM + " needs [physical] radius and permittivity_out",
        ),
        (("--scene", RBC_FIELD, "--field-strength-range", "1e4:4e4"), "physical.bending_modulus: the robust design"),
        (("--scene", FIELD_NONDIM), "--scene: the scene form of the robust design"),
    ],
)
def test_bad_field_strength_designs_are_refused_before_any_compile(tmp_path, monkeypatch, args, match):
    from inverse import robust_design

    monkeypatch.setattr(robust_design, "design_robust", lambda *a, **k: pytest.fail("compiled"))
    extra = () if "--target-mean-deformation" in args else ("--target-mean-deformation", "0.05")
    res = runner.invoke(app, ["design", *args, *extra, "--out", str(tmp_path / "d")])
    assert res.exit_code == 2, res.output
    assert match in _out(res), res.output
    assert not (tmp_path / "d" / "design.json").exists()


# ---------------------------------------------------------------------------------------------
# 4. touching cells in contour files


def _two_discs(s=1.4, r2=0.7, m=300):
    """The outline of the union of discs of radii 1 and r2, centres (-s/2, 0) and (s/2, 0): each disc's
    arc outside the other, counter-clockwise, from the upper crossing point. (Unequal discs: two equal
    ones side by side are, as an outline, a deep biconcave cell's section, which the section test
    passes: `contour.touching_cells`.)"""
    xc = (s**2 + 1 - r2**2) / (2 * s)  # the crossing points from the left centre: (xc, +-h)
    h = math.sqrt(1 - xc**2)
    a = math.atan2(h, xc)  # the upper crossing seen from the left centre
    b = math.atan2(h, xc - s)  # ... and from the right one
    t1 = np.linspace(a, 2 * math.pi - a, m, endpoint=False)  # over the left pole to the lower crossing
    t2 = np.linspace(-b, b, m, endpoint=False)  # over the right pole back to the upper one
    x = np.concatenate([-s / 2 + np.cos(t1), s / 2 + r2 * np.cos(t2)])
    y = np.concatenate([np.sin(t1), r2 * np.sin(t2)])
    return x, y


def _csv(path, x, y, unit="um"):
    path.write_text(f"x_{unit},y_{unit}\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(x, y)))
    return path


@pytest.mark.parametrize("unit, scale", [("um", 4.0), ("px", 40.0)])
def test_touching_cells_in_a_contour_file_are_refused(tmp_path, unit, scale):
    x, y = _two_discs()
    p = _csv(tmp_path / "two.csv", scale * x, scale * y, unit)
    for view in (None, views.Silhouette(), views.Section()):
        with pytest.raises(ValueError, match=r"two\.csv: one closed outline, but the outline has .* pocket"):
            O.read_contours(p, pixel_size="0.1 um" if unit == "px" else None, view=view)


def test_touching_cells_in_a_contour_file_are_refused_by_fit_before_any_compile(tmp_path, no_fit_compile):
    x, y = _two_discs()
    p = _csv(tmp_path / "two.csv", 4.0 * x, 4.0 * y)
    res = runner.invoke(app, ["fit", str(p), "--sigma-edge", "0.02", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2, res.output
    assert re.search(
        r"two\.csv: one closed outline, but .* two or more cells touching\? \(seen as a silhouette\)", _out(res)
    )


def _evans_fung_outline(silhouette: bool, m=300, radius_um=4.0, noise_um=0.02, seed=0):
    """The closed-form Evans-Fung side view (numpy, not the code's spectral shape): half-thickness
    h(rho) = sqrt(1 - rho^2)(0.207161 + 2.002558 rho^2 - 1.122762 rho^4) / 2 at rho = cos t, the section
    itself or, as a silhouette, flat at max h inside the rim; white noise normal to the curve."""
    t = np.linspace(0.0, 2 * np.pi, m, endpoint=False) + 0.37
    rho = np.cos(t)
    h = 0.5 * np.abs(np.sin(t)) * (0.207161 + 2.002558 * rho**2 - 1.122762 * rho**4)
    if silhouette:
        fine = np.linspace(0.0, 1.0, 4001)
        hf = 0.5 * np.sqrt(1 - fine**2) * (0.207161 + 2.002558 * fine**2 - 1.122762 * fine**4)
        rim = fine[np.argmax(hf)]
        h = np.where(np.abs(rho) < rim, hf.max(), h)
    x, y = radius_um * rho, radius_um * np.sign(np.sin(t)) * h
    tx, ty = np.roll(x, -1) - np.roll(x, 1), np.roll(y, -1) - np.roll(y, 1)
    dn = noise_um * np.random.default_rng(seed).standard_normal(m) / np.hypot(tx, ty)
    return x + dn * ty, y - dn * tx  # displaced along the normal, as an edge detector errs


def test_a_discocyte_section_passes_as_a_section_not_as_a_silhouette(tmp_path):
    """The mid-plane section of the Evans-Fung cell has its dimples (pockets at the poles): a section
    passes, a silhouette (which hides them) does not; its silhouette passes both."""
    p = _csv(tmp_path / "section.csv", *_evans_fung_outline(False))
    for view in (None, views.Section()):
        assert len(O.read_contours(p, view=view)) == 1
    with pytest.raises(ValueError, match="seen as a silhouette"):
        O.read_contours(p, view=views.Silhouette())
    p = _csv(tmp_path / "silhouette.csv", *_evans_fung_outline(True))
    for view in (None, views.Silhouette(), views.Section()):
        assert len(O.read_contours(p, view=view)) == 1


@pytest.mark.parametrize(
    "name",
    [
        "observed_contour_sphere_Ca0.02_C1.csv",
        "observed_contour_sphere_pixels.csv",
        "observed_transient_sphere_Ca0.02_C1.csv",
    ],
)
def test_the_shipped_contours_pass(name):
    for view in (None, views.Silhouette(), views.Section()):
        assert O.read_contours(f"{EXAMPLES}/{name}", view=view)


def test_outline_noise_estimates_white_edge_noise():
    """A circle of radius 4 with normal white noise sigma at 400 points: the MAD estimate within 25 %
    (the MAD's efficiency for a normal law is 37 %, so its relative standard error at M = 400 is about
    1/sqrt(0.37 x 400) = 8 %; 25 % is 3 of them)."""
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    for sigma, seed in ((0.01, 0), (0.05, 1), (0.1, 2)):
        rad = 4.0 + sigma * np.random.default_rng(seed).standard_normal(t.size)
        est = files.outline_noise(rad * np.cos(t), rad * np.sin(t))
        assert abs(est / sigma - 1) < 0.25, (sigma, est)
    # noise-free: only the curve's own h^2 kappa / 2 spread, far below the pocket limits
    assert files.outline_noise(4 * np.cos(t), 4 * np.sin(t)) < 1e-6


# ---------------------------------------------------------------------------------------------
# the fits (slow: they compile)


@pytest.mark.slow
def test_transient_without_sigma_edge_estimates_the_noise(tmp_path):
    """The shipped transient (edge noise 0.02 um, truth Ca_f = 0.02) without --sigma-edge: the output says
    the noise is estimated; the estimate is within 25 % of 0.02 (measured 0.0176 at N = 12: the chi2 of
    M = 244 residuals alone allows ~5 %, the nominal asymmetry start and N = 12 vs the truth's 16 the
    rest), and Ca_f within 3 se + 1 % of the truth (measured 0.019805 +/- 0.7 %)."""
    args = ["fit", TRANSIENT, "--transient", "--free", "Ca_f,C", "--viscosity", "1e-3", "--strain-rate", "100"]
    res = runner.invoke(app, [*args, "--n", "12", "--no-figure", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert "edge noise estimated from the residuals" in _out(res)
    d = json.loads((tmp_path / "observed_transient_sphere_Ca0.02_C1_fit.json").read_text())
    noise_info = d["transient"]["noise"]
    assert not noise_info["sigma_given"] and abs(noise_info["sigma_edge_from_residuals_um"] / 0.02 - 1) < 0.25
    ca = d["transient"]["parameters"]["Ca_f"]
    assert abs(math.log(ca["value"] / 0.02)) < 3 * ca["rel_stderr"] + 0.01


@pytest.mark.slow
def test_transient_with_held_bending_does_not_depend_on_the_start(tmp_path):
    """The shipped transient with kappa_b held at 2e-19 J, from Ca_f = 0.01 and 0.04 (E_s assumed 40 and
    10 uN/m): the same E_s within 3 LM tolerances (rtol 1e-4 on log Ca_f), and the note says what was held."""
    obs = [O.meridian_from_contour(c, 0.02) for c in O.read_contours(TRANSIENT)]
    scene = inverse.ExtensionalFlowScene.create("sphere", 12, bending=capjax.Bending(1.0))
    got = []
    for ca0 in (0.01, 0.04):
        res = series.fit_series(
            obs, scene, 100.0, starts=[{"Ca_f": ca0}], free=("Ca_f",), viscosity=1e-3, bending_modulus=2e-19
        )
        assert res.success, res.summary()
        assert any("bending modulus held at 2e-19 J" in n for n in res.notes)
        got.append(res.physical["E_s"]["value"])
    assert abs(math.log(got[0] / got[1])) < 3e-4


@pytest.mark.slow
def test_free_bending_fit_reports_what_the_data_determine(tmp_path):
    """The shipped steady contour (no bending in the truth) fitted with young_modulus and bending_modulus
    free from a scene holding 2e-19 J: kappa_b has next to no effect on a sphere at Ca_f = 0.02, so the
    result names it not determined (and keeps its value unreported), while E_s stays within 3 se + 1 %
    of the truth 20 uN/m."""
    text = open(f"{EXAMPLES}/capsule_extensional_physical.toml").read()
    toml = tmp_path / "bend.toml"
    toml.write_text(text.replace('strain_rate = "100 1/s"', 'strain_rate = "100 1/s"\nbending_modulus = "2e-19 J"'))
    args = ["fit", str(toml), CONTOUR, "--free", "young_modulus,bending_modulus", "--sigma-edge", "0.02"]
    res = runner.invoke(app, [*args, "--no-figure", "--no-check", "--out", str(tmp_path / "o")])
    d = json.loads((tmp_path / "o" / "observed_contour_sphere_Ca0.02_C1_fit.json").read_text())
    cell = d["cells"][0]
    assert "bending_modulus" in cell["not_determined"], res.output
    assert "not_determined" in cell["physical"]["bending_modulus"]
    es = cell["physical"]["E_s"]
    assert abs(math.log(es["value"] / 20.0)) < 3 * es["rel_stderr"] + 0.01, res.output


def _sphere_in_ac_field(tmp_path):
    """The paper's AC-field scene at sigma_r = 10 (prolate: it stretches along the field) on a spherical
    capsule without bending, N = 12."""
    text = open(f"{EXAMPLES}/rbc_ac_sigma10_Ca0.5.toml").read()
    for old, new in (('kind = "evans_fung"', 'kind = "sphere"'), ("n = 32", "n = 12"), ("kappa_b = 1e-3", "")):
        text = text.replace(old, new)
    toml = tmp_path / "sphere_ac.toml"
    toml.write_text(text.replace("Ca_e = 0.5", "Ca_e = 0.2"))
    return toml


@pytest.mark.slow
def test_field_strength_range_design_reaches_the_mean_deformation(tmp_path):
    """`capjax design --scene FIELD.toml --field-strength-range 0.8:1.2:2 --target-mean-deformation 0.05`:
    converged with the quadrature mean D at the target to 1e-3 (2 % of it: L-BFGS's tolerance on the
    objective), and the forward checks (plain simulations at the nodes, no Newton polish) agree with the
    quadrature's D at their nodes within 2e-3 (they stop at a steady_tol whose D error is ~1e-3:
    tests/test_robust_design.py); Ca_e grows as E0^2, so the outer node deforms more."""
    toml = _sphere_in_ac_field(tmp_path)
    args = ["design", "--scene", str(toml), "--field-strength-range", "0.8:1.2:2", "--target-mean-deformation", "0.05"]
    res = runner.invoke(app, [*args, "--out", str(tmp_path / "d")])
    assert res.exit_code == 0, res.output
    d = json.loads((tmp_path / "d" / "design.json").read_text())
    assert d["robust"] and d["options"]["field_strength_range"] == [0.8, 1.2, 2]
    assert abs(d["mean_deformation"] - 0.05) < 1e-3, res.output
    checks = d["forward_checks"]
    assert checks and all(fc["status"] == "steady_state" for fc in checks)
    assert all(abs(fc["deformation"] - fc["quadrature_deformation"]) < 2e-3 for fc in checks), res.output
    lo, hi = d["nodes"]  # Ca_e = eps_e eps0 a E0^2 / E_s at one membrane: its ratio is that of E0^2
    assert hi["Ca_e"] / lo["Ca_e"] == pytest.approx((hi["value"] / lo["value"]) ** 2, rel=1e-12)
    assert lo["deformation"] < hi["deformation"]
