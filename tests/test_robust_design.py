"""inverse/robust_design.py: the robust stiffness design over a distribution of operating conditions.

Default tests are pure numpy or refusals before any compile (the quadrature rules against closed
forms, the interpolated exceedance, the bad-input messages of the API and of `capjax design`). The
designs themselves compile a vmapped steady solve and its L-BFGS step (about 2 minutes on two shared
cores at N = 12) and are `slow`: the degenerate distribution against the single-condition LM design,
the quadrature mean against forward simulations at the nodes, the gradient against central
differences, and the command line end to end."""

import json
import math
import warnings

import numpy as np
import pytest
from typer.testing import CliRunner

import inverse
from capjax import cli
from inverse import design as D
from inverse import design_check
from inverse import robust_design as R

runner = CliRunner()
# forward check accuracy (as tests/test_inverse_product.py): it stops at max |dx/dt| < 1e-5 a/t_H and
# the slowest relaxation time is below ~100 t_H, so its D is within ~1e-3 of the steady state and its
# tension within ~1 % of the deformation-induced part
FORWARD_D_TOL = 1e-3
FORWARD_T_REL_TOL = 1e-2


def _invoke(*args):
    return runner.invoke(cli.app, [str(a) for a in args])


@pytest.fixture(scope="module")
def scene():
    # what `capjax design --n 12` builds (and tests/test_inverse_product.py uses)
    return inverse.ExtensionalFlowScene.create("sphere", n=12, viscosity_ratio=1.0, bending=None)


# ---------------------------------------------------------------------------------------------
# quadrature and exceedance (numpy only)


def test_gauss_legendre_nodes_integrate_the_uniform_moments_exactly():
    lo, hi = 50.0, 150.0
    v, w = R.UniformRange(lo, hi, 3).nodes()
    assert np.all(np.diff(v) > 0) and lo < v[0] and v[-1] < hi
    for k in range(6):  # 3 nodes: exact to degree 2 * 3 - 1 = 5; round-off ~1e-15 relative
        exact = (hi ** (k + 1) - lo ** (k + 1)) / ((k + 1) * (hi - lo))
        assert math.isclose(float(np.sum(w * v**k)), exact, rel_tol=1e-13), k


def test_gauss_hermite_nodes_integrate_the_lognormal_moments():
    m, s = 100.0, 0.3
    v, w = R.LogNormalRange(m, s, 4).nodes()
    x = np.log(v / m)
    # central moments of log v: exact to degree 2 * 4 - 1 = 7 (sigma^k (k-1)!! for even k, 0 for odd)
    for k, exact in enumerate([1.0, 0.0, s**2, 0.0, 3 * s**4, 0.0, 15 * s**6, 0.0]):
        assert abs(float(np.sum(w * x**k)) - exact) < 1e-14, k
    # the mean of v = m exp(s^2/2) is not a polynomial in log v: Gauss-Hermite's remainder
    # n!/(2n)! s^{2n} E[e^{s x}] = 4!/8! 0.3^8 ~ 4e-8 relative bounds the error
    assert math.isclose(float(np.sum(w * v)), m * math.exp(s**2 / 2), rel_tol=1e-7)


def test_exceedance_is_the_probability_beyond_the_crossing():
    # log(T/T_lim) = 2 log(v / v*) is linear in log v: the interpolated crossing is v* exactly
    uni = R.UniformRange(50.0, 150.0, 4)
    v, _ = uni.nodes()
    assert math.isclose(uni.exceedance(v, 2.0 * np.log(v / 120.0)), 30.0 / 100.0, rel_tol=1e-12)
    assert uni.exceedance(v, 2.0 * np.log(v / 400.0)) == 0.0  # beyond the range: never exceeded
    ln = R.LogNormalRange(100.0, 0.3, 5)
    v, _ = ln.nodes()
    assert math.isclose(ln.exceedance(v, np.log(v / 100.0)), 0.5, rel_tol=1e-12)  # at the median
    # one sigma above the median: 1 - Phi(1)
    assert math.isclose(ln.exceedance(v, np.log(v / (100.0 * math.exp(0.3)))), 0.5 * math.erfc(1 / math.sqrt(2)))
    assert uni.exceedance(v[:4], np.asarray([0.1, -0.1, 0.2, 0.3])) is None  # not monotone: not told
    dis = R.ConditionValues((150.0, 50.0, 100.0), (1.0, 2.0, 1.0))  # sorted, normalised
    assert dis.values == (50.0, 100.0, 150.0) and dis.weights == (0.5, 0.25, 0.25)
    assert dis.exceedance(np.asarray(dis.values), np.asarray([-1.0, 0.5, 1.0])) == 0.5


# ---------------------------------------------------------------------------------------------
# bad input: refused before anything compiles


@pytest.fixture
def no_compile(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("compiled before the input was validated")

    monkeypatch.setattr(R, "_cold", refuse)
    monkeypatch.setattr(R, "evaluate", refuse)
    monkeypatch.setattr(design_check, "_forward", refuse)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: R.UniformRange(150.0, 50.0), r"lo, hi: the range needs lo < hi, got lo = 150.0, hi = 50.0"),
        (lambda: R.UniformRange(50.0, 50.0), r"lo, hi: the range needs lo < hi"),
        (lambda: R.UniformRange(-1.0, 50.0), r"lo: must be a positive finite number"),
        (
            lambda: R.UniformRange(50.0, 150.0, 1),
            r"count: the number of quadrature nodes must be an integer in \[2, 32\]",
        ),
        (lambda: R.UniformRange(50.0, 150.0, 40), r"count: .* integer in \[2, 32\], got 40"),
        (lambda: R.LogNormalRange(100.0, 0.0), r"sigma: must be a positive finite number"),
        (lambda: R.LogNormalRange(100.0, 5.0), r"sigma: the spread of log v must be in \(0, 3\]"),
        (lambda: R.ConditionValues(()), r"values: give at least one operating condition"),
        (lambda: R.ConditionValues((100.0, 200.0), (1.0,)), r"weights: 1 weights for 2 values"),
        (lambda: R.ConditionValues((100.0, 200.0), (1.0, -1.0)), r"weights\[1\]: must be a finite number >= 0"),
        (lambda: R.ConditionValues((100.0, 100.0)), r"values: repeated value"),
        (lambda: R.RobustObjective(0.1, 1e-2, 1.0), r"exceed_probability: must be in the open interval \(0, 1\)"),
        (lambda: R.RobustObjective(0.1, 1e-2, 0.0), r"exceed_probability: must be in the open interval"),
        (lambda: R.RobustObjective(0.1, -1e-2), r"lysis_tension: must be a positive finite number"),
        (lambda: R.RobustObjective(0.1, 1e-2, smoothing=0.0), r"smoothing: the width in log T must be in \(0, 0.5\]"),
        (lambda: R.RobustObjective(float("nan")), r"target_mean_deformation: must be finite"),
        (lambda: R.RobustOptions(xtol=0.0), r"xtol: must be a positive finite number"),
    ],
)
def test_bad_distribution_objective_and_options_name_the_field(make, match):
    with pytest.raises(ValueError, match=match):
        make()


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(objective=R.RobustObjective(0.6)), r"target_mean_deformation: 0.6 is out of the reachable range"),
        (dict(objective=R.RobustObjective(-0.05)), r"target_mean_deformation: -0.05 .*elongates"),
        (dict(free=("C",)), r"free: must include the capillary number 'Ca_f'"),
        (dict(distribution=(50.0, 150.0)), r"conditions_distribution: a ConditionValues, UniformRange or LogNormal"),
        (
            dict(conditions=D.FieldConditions(80.0, 1e5, 4.0)),
            r"conditions: FieldConditions gives Ca_e, but this scene's capillary number is Ca_f",
        ),
        # 5 mu e a at e >= 100/s (a = 4 um, 1 mPa s) is >= 2 uN/m: a 1.8 uN/m limit is exceeded by a
        # rigid sphere over the upper half of [50, 150]/s, far more often than 5 %
        (
            dict(objective=R.RobustObjective(0.1, 1.8e-6, 0.05), conditions=D.FlowConditions(1e-3, 100.0, 4.0)),
            r"lysis_tension: 1.8e-06 N/m is exceeded with probability 0.[5-7]\d* > exceed_probability = 0.05 even by "
            r"a rigid sphere",
        ),
    ],
)
def test_bad_robust_design_input_is_refused_before_any_compile(scene, no_compile, kw, match):
    args = dict(distribution=R.UniformRange(50.0, 150.0, 3), objective=R.RobustObjective(0.1))
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        R.design_robust(scene, args.pop("distribution"), args.pop("objective"), **args)


@pytest.mark.parametrize(
    "args, match",
    [
        (("--strain-rate-range", "150:50"), "needs 0 < LO < HI (finite, 1/s), got LO = 150, HI = 50"),
        (("--strain-rate-range", "50:150:1"), "COUNT is the number of quadrature nodes, an integer in [2, 32]"),
        (("--strain-rate-range", "50-150"), "--strain-rate-range: expected LO:HI or LO:HI:COUNT"),
        (("--strain-rate-range", "50:150"), "--strain-rate-range: needs --target-mean-deformation D"),
        (("--target-mean-deformation", 0.1), "give the operating range --strain-rate-range LO:HI[:COUNT]"),
        (
            ("--strain-rate-range", "50:150", "--target-mean-deformation", 0.1, "--target-deformation", 0.1),
            "--target-deformation and --max-tension-mN-per-m are the single-condition design",
        ),
        (
            ("--strain-rate-range", "50:150", "--target-mean-deformation", 0.1, "--strain-rate", 100),
            "--strain-rate: give one strain rate (single-condition design) or --strain-rate-range, not both",
        ),
        (
            ("--strain-rate-range", "50:150", "--target-mean-deformation", 0.1, "--lysis-tension", 10),
            "--lysis-tension: needs --viscosity (Pa s) and --radius-um (um)",
        ),
        (
            ("--strain-rate-range", "50:150", "--target-mean-deformation", 0.1, "--exceed-probability", 0.1),
            "--exceed-probability: needs --lysis-tension T",
        ),
        (
            (
                "--strain-rate-range", "50:150", "--target-mean-deformation", 0.1, "--lysis-tension", 10,
                "--exceed-probability", 1.5, "--viscosity", 1e-3, "--radius-um", 4,
            ),
            "--exceed-probability: must be in the open interval (0, 1), got 1.5",
        ),
        (
            ("--strain-rate-range", "50:150", "--target-mean-deformation", 0.9, "--n", 12),
            "--target-mean-deformation: 0.9 is out of the reachable range",
        ),
    ],
)  # fmt: skip
def test_cli_robust_design_bad_input_exits_2_with_the_problem_named(tmp_path, no_compile, args, match):
    res = _invoke("design", *args, "--out", tmp_path)
    assert res.exit_code == cli.EXIT_BAD_INPUT, res.output
    assert match in res.output
    assert not (tmp_path / "design.json").exists()


# ---------------------------------------------------------------------------------------------
# designs (slow: one compile of the vmapped steady solve and of the L-BFGS step per node count)

RANGE = (50.0, 150.0, 3)  # what `--strain-rate-range 50:150:3` gives


def _reference():
    v, w = R.UniformRange(*RANGE).nodes()
    return float(np.exp(np.sum(w * np.log(v))))  # the CLI's reference rate: the weighted geometric mean


@pytest.fixture(scope="module")
def robust(scene):
    # water, a = 4 um; lysis limit 10 uN/m = 26 mu e_ref a, far above the ~12 mu e_ref a at the top node:
    # the constraint does not bind, so the mean D reaches its target
    cond = D.FlowConditions(1e-3, _reference(), 4.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a converged design with its constraint met warns about nothing
        return R.design_robust(
            scene, R.UniformRange(*RANGE), R.RobustObjective(0.1, 1e-5, 0.05), conditions=cond, check_nodes=3
        )


@pytest.mark.slow
def test_degenerate_distribution_gives_the_single_condition_design(scene):
    # all weight on one strain rate: the robust objective is the LM design's squared residual, so its
    # minimiser is the LM root. LM stops at rtol = 1e-6 on log Ca_f and L-BFGS at a step below 1e-8,
    # both on the same Newton-polished steady state, so they agree to ~1e-6 (measured 3.3e-8)
    cond = D.FlowConditions(1e-3, 100.0, 4.0)
    lm = D.design_for_deformation(scene, 0.1, conditions=cond, check=False)
    rb = R.design_robust(scene, R.ConditionValues((100.0,)), R.RobustObjective(0.1), conditions=cond, check=False)
    assert lm.success and rb.success, (lm.message, rb.message)
    assert math.isclose(rb.values["Ca_f"], lm.values["Ca_f"], rel_tol=1e-6), (rb.values, lm.values)
    assert math.isclose(rb.physical["E_s"]["value"], lm.physical["E_s"]["value"], rel_tol=1e-6)
    assert abs(rb.mean_deformation - 0.1) < 1e-6 and rb.reference == 100.0


@pytest.mark.slow
def test_quadrature_mean_deformation_matches_forward_simulations_at_the_nodes(robust):
    r = robust
    assert r.success and r.condition == "strain_rate" and math.isclose(r.reference, _reference())
    assert abs(r.mean_deformation - 0.1) < 1e-6  # at the Newton-polished nodes (L-BFGS to a step < 1e-8)
    assert r.exceed_probability_smoothed < 1e-3 and r.exceed_probability == 0.0
    # the history: L-BFGS with a line search never increases the objective
    obj = [h["objective"] for h in r.history]
    assert all(b <= a * (1 + 1e-12) for a, b in zip(obj, obj[1:])), obj
    # forward simulations at every node (3 nodes: lowest, middle, highest), independent of the Newton polish
    assert [fc["value"] for fc in r.forward_checks] == [nd["value"] for nd in r.nodes]
    for fc, nd in zip(r.forward_checks, r.nodes):
        assert fc["status"] == "steady_state"
        assert abs(fc["deformation"] - nd["deformation"]) < FORWARD_D_TOL, fc
        assert abs(fc["max_tension"] / nd["max_tension"] - 1) < FORWARD_T_REL_TOL, fc
    mean_fc = sum(nd["weight"] * fc["deformation"] for fc, nd in zip(r.forward_checks, r.nodes))
    assert abs(mean_fc - 0.1) < FORWARD_D_TOL
    # the nodes' capillary numbers scale with the strain rate at one E_s = mu e a / Ca_f
    es = [1e-3 * nd["value"] * 4e-6 / nd["Ca_f"] for nd in r.nodes]
    assert max(es) / min(es) - 1 < 1e-12 and math.isclose(es[0] * 1e6, r.physical["E_s"]["value"], rel_tol=1e-12)
    d = json.loads(r.to_json())
    assert d["distribution"]["rule"] == "Gauss-Legendre in v" and len(d["history"]) == len(r.history)


@pytest.mark.slow
def test_averaged_objective_gradient_matches_central_differences(scene, robust):
    # a binding limit (7 mu e_ref a, nondimensional) so that the smoothed exceedance and the penalty
    # are in the gradient: at Ca_f = 9e-4 the smoothed exceedance is ~0.26 > p = 0.25 (the penalty is
    # active on both sides of the difference: a step of 1e-3 in log Ca moves it by ~5e-5)
    dist, obj = R.UniformRange(*RANGE), R.RobustObjective(0.1, 7.0, 0.25)
    theta = {"Ca_f": 9e-4, "C": 1.0}
    j, g, d, t = R.averaged_objective(scene, dist, obj, theta)
    h = 1e-3
    jp, jm = (R.averaged_objective(scene, dist, obj, {"Ca_f": 9e-4 * math.exp(s), "C": 1.0})[0] for s in (h, -h))
    fd = (jp - jm) / (2 * h)
    # central differences: the h^2 truncation (measured 4.7e-5 relative at h = 1e-2, 3.4e-6 at 3e-3) and,
    # at h = 1e-3, a floor from the Newton roots (updates < 1e-10, ~1e-9 in J, / h): measured 1.8e-6
    assert abs(g[0] - fd) < 1e-5 * abs(fd), (g, fd)
    assert j < R.FAILED_OBJECTIVE and np.all(np.diff(d) > 0) and np.all(np.diff(t) > 0)


@pytest.mark.slow
def test_averaged_objective_gradient_in_C_matches_central_differences(scene):
    # both free parameters (another compile: the tangent count is static); measured 3.5e-8 (Ca_f) and
    # 2.9e-7 (C) relative at h = 1e-3, the floor of the test above
    dist, obj, free = R.UniformRange(*RANGE), R.RobustObjective(0.1, 7.0, 0.25), ("Ca_f", "C")
    theta = {"Ca_f": 9e-4, "C": 2.0}
    _, g, _, _ = R.averaged_objective(scene, dist, obj, theta, free=free)
    h = 1e-3
    for k, name in enumerate(free):
        jp, jm = (
            R.averaged_objective(scene, dist, obj, {**theta, name: theta[name] * math.exp(s)}, free=free)[0]
            for s in (h, -h)
        )
        fd = (jp - jm) / (2 * h)
        assert abs(g[k] - fd) < 1e-5 * abs(fd), (name, g, fd)


@pytest.mark.slow
def test_cli_robust_design_writes_the_design_and_its_forward_checks(tmp_path, robust):
    res = _invoke(
        "design",
        "--strain-rate-range",
        "50:150:3",
        "--target-mean-deformation",
        0.1,
        "--lysis-tension",
        0.01,
        "--exceed-probability",
        0.05,
        "--viscosity",
        1e-3,
        "--radius-um",
        4,
        "--n",
        12,
        "--out",
        tmp_path,
    )
    assert res.exit_code == 0, res.output
    assert "robust design of Ca_f over 3 strain_rate nodes" in res.output and "forward check at" in res.output
    d = json.loads((tmp_path / "design.json").read_text())
    assert d["command"] == "design" and d["robust"] is True and d["options"]["strain_rate_range"] == [50, 150, 3]
    assert math.isclose(d["values"]["Ca_f"], robust.values["Ca_f"], rel_tol=1e-9)  # same design as the API
    assert len(d["forward_checks"]) == 3 and d["success"] is True
