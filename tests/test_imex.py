"""The charge-implicit W-solver (`capjax.integrate.rosenbrock.ChargeImplicitRos34PW2`) against independent references.

The model problem is a singularly perturbed pair with a closed-form solution, the structure of a
charging membrane (a fast component slaved to a slow one through a large coupling):

$$\\dot x=-x^2,\\qquad \\dot q=\\lambda\\,(q-x^2)-2x^3+p,\\qquad x=\\frac1{1+t},\\quad q=x^2\\ (p=0),$$

with $\\lambda=-10^4$ (steps of $h|\\lambda|=125$-$1000$) and $\\partial\\dot q/\\partial x=-2\\lambda x-6x^2$,
as large as the charging law's dependence on the shape.

- Order: with fixed steps the error at $t=1$ falls by $2^3$ per halving (a W-method of order 3), while
  `Ros34PW2` with the same stale Jacobian (formed once at $t=0$) loses an order in the fast component.
- Derivative through one step: `jax.jacfwd` through a step at $h|\\lambda|=1000$ against central
  differences of the same step, with respect to $p$ (the Jacobian does not depend on $p$, so the two
  differentiate the same map).
- Failure: a charging law whose Jacobian turns non-finite at an accepted state ends the solve with a named
  status (`diffrax.RESULTS.singular`, `Status.solver_failure`) and keeps the states before it.
- The field scene: the same steady shape as Tsit5 (slow).
"""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from capjax.integrate import Ros34PW2
from capjax.integrate.rosenbrock import ChargeImplicitRos34PW2
from capjax.integrate.status import EVENTS, Status

jax.config.update("jax_enable_x64", True)

LAMBDA = -1e4
T = 1.0
EXACT = (1.0 / (1.0 + T), 1.0 / (1.0 + T) ** 2)


def slaved(t, y, p):
    x, q = y
    return (-(x**2), LAMBDA * (q - x**2) - 2.0 * x**3 + p)


def fast(y):
    return y[1]


Y0 = (jnp.asarray(1.0), jnp.asarray(1.0))


@jax.jit
def _fixed_steps(solver, dt):
    sol = diffrax.diffeqsolve(diffrax.ODETerm(slaved), solver, 0.0, T, dt, Y0, args=0.0, max_steps=1000)
    return jax.tree.map(lambda a: a[-1], sol.ys)


def test_order_three_on_a_stiff_slaved_pair():
    # rtol = atol = 1: the retry test always passes, so the stale Jacobian is the one formed at t = 0
    new = ChargeImplicitRos34PW2(fast=fast, refresh_every=10**6, rows_every=1, rtol=1.0, atol=1.0)
    old = Ros34PW2(refresh_every=10**6, rtol=1.0, atol=1.0)
    steps = (10, 20, 40, 80)
    errs = {}
    for name, solver in (("new", new), ("old", old)):
        ys = [_fixed_steps(solver, jnp.asarray(T / s)) for s in steps]
        errs[name] = np.array([[abs(float(y[i]) - EXACT[i]) for i in (0, 1)] for y in ys])
    total = errs["new"].max(axis=1)
    rates = np.log2(total[:-1] / total[1:])
    # measured 2.93-2.98 (the slow component's error dominates): order 3
    assert np.all(rates > 2.7) and np.all(rates < 3.3), rates
    # the fast component: measured 1.3e-3 ... 2.1e-5 (order 2.0) with the stale rows, 2.8e-6 ... 1.0e-8 with
    # the exact ones (460-3700 times smaller): asserted 100 times
    assert np.all(errs["new"][:, 1] * 100 < errs["old"][:, 1]), errs
    old_rate = np.log2(errs["old"][0, 1] / errs["old"][-1, 1]) / 3
    assert 1.8 < old_rate < 2.3, old_rate  # the order reduction the exact rows remove (measured 1.97)


def test_derivative_through_one_step_against_central_differences():
    solver = ChargeImplicitRos34PW2(fast=fast)
    term = diffrax.ODETerm(slaved)
    h = 0.1  # h |lambda| = 1000: a stiff step

    def one_step(p):
        state = solver.init(term, 0.0, h, Y0, p)
        y1, err, _, _, result = solver.step(term, 0.0, h, Y0, p, state, False)
        return jnp.stack([y1[0], y1[1], err[1]])

    p0 = 0.3
    ad = jax.jit(jax.jacfwd(one_step))(p0)
    d = 1e-4  # the step is affine in p (the Jacobian does not depend on it): central differences are exact
    step = jax.jit(one_step)
    cd = (step(p0 + d) - step(p0 - d)) / (2 * d)
    assert float(jnp.abs(ad[1])) > 1e-5  # a derivative worth comparing (q responds to p by ~1/|lambda|)
    # rounding of the differences: ~1e-16 |y| / d = 1e-12
    np.testing.assert_allclose(np.asarray(ad), np.asarray(cd), rtol=1e-7, atol=1e-11)


def test_a_singular_charging_jacobian_ends_with_a_named_status():
    def breaking(t, y, args):
        x, q = y
        # the value is unchanged, its derivative in q is 0/0 once x < 1/2 (t > 1 on x = 1/(1+t))
        broken = jnp.where(x < 0.5, jnp.sqrt(jnp.abs(q - q)), 0.0)
        return (-(x**2), LAMBDA * (q - x**2) - 2.0 * x**3 + broken)

    ts = jnp.array([0.25, 0.5, 0.75, 3.0])
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(breaking),
        ChargeImplicitRos34PW2(fast=fast, rtol=1e-6, atol=1e-8),
        0.0,
        3.0,
        1e-3,
        Y0,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(rtol=1e-6, atol=1e-8),
        max_steps=500,
        throw=False,
    )
    assert sol.result == diffrax.RESULTS.singular
    assert Status.decode(np.zeros(len(EVENTS), bool), sol.result) is Status.solver_failure
    assert sol.ys is not None
    # the states before the failure, to the tolerance (rtol 1e-6 over ~50 steps)
    np.testing.assert_allclose(np.asarray(sol.ys[0][:3]), 1.0 / (1.0 + np.asarray(ts[:3])), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(sol.ys[1][:3]), 1.0 / (1.0 + np.asarray(ts[:3])) ** 2, rtol=1e-5)


def test_the_rule_picks_the_charge_implicit_solver_for_slow_shapes_in_a_field():
    """`StiffnessRule`: the accuracy step scales with 1/k_f (the shape moves with k_f u); the DC scene's
    charge relaxation (rho ~ 8 per t_e at N = 12-24, benchmarks/reports/stiff_solver.md) is not stiff at
    k_f = 1 and is at k_f = 0.01, where a state with a charge gets the charge-implicit solver."""
    from capjax.integrate import StiffnessRule
    from capjax.integrate.options import SolveOptions, solver_from_name, solver_name

    rule = StiffnessRule()
    assert isinstance(rule.choose(8.0, 1e-6, 1.0, charging=True), diffrax.Tsit5)
    assert isinstance(rule.choose(8.0, 1e-6, 0.01, charging=True), ChargeImplicitRos34PW2)
    assert type(rule.choose(8.0, 1e-6, 0.01, charging=False)) is Ros34PW2
    assert solver_name(solver_from_name("ros34pw2_charge")) == "ros34pw2_charge"
    # the controller's tolerances reach the retry test, as for Ros34PW2
    opts = SolveOptions(solver=ChargeImplicitRos34PW2(), rtol=1e-5, atol=1e-7)
    assert (opts.configured_solver.rtol, opts.configured_solver.atol) == (1e-5, 1e-7)
    with pytest.raises(ValueError, match="rows_every"):
        ChargeImplicitRos34PW2(rows_every=0)


@pytest.mark.slow
def test_same_steady_shape_as_tsit5_in_a_dc_field():
    """The paper's DC scene sigma_r = 10, Ca_e = 0.4 (k_f = 1) at N = 24: Tsit5 and the charge-implicit W-solver
    to the scene's steady tolerance reach the same prolate shape. Two states with |dx/dt| < tol differ by at most
    ~tol / (the slowest relaxation rate, ~0.02 per t_e: the membrane charging, `charging_time` = 30 t_e): asserted
    100 tol. (At N = 12 this discocyte is under-resolved in the field: Tsit5 ran out of 20 000 steps, and the
    k_f = 0.01 runs lost 5 % of their volume by t = 3400; N = 24 is the scene's benchmark resolution.)"""
    from pathlib import Path

    import equinox as eqx

    from capjax.integrate import SolveOptions, simulate
    from capjax.scene import Scene

    scene = Scene.from_toml(Path(__file__).resolve().parents[1] / "examples" / "dc_sigma10_Ca0.4_kf1.toml")
    scene = scene.replace(shape={"n": 24})
    model, tol = scene.build(), scene.run.steady_tol
    finals = []
    for solver in (diffrax.Tsit5(), ChargeImplicitRos34PW2()):
        options = SolveOptions(solver=solver, steady_tol=tol, max_steps=5000)
        traj = eqx.filter_jit(simulate)(model, 2000.0, None, options=options)
        assert traj.status() == "steady_state", (solver, traj.diagnosis())
        finals.append(np.concatenate([np.asarray(traj.state_final.r), np.asarray(traj.state_final.y)]))
    assert np.max(np.abs(finals[0] - finals[1])) < 100 * tol
