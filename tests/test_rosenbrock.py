"""The Rosenbrock–W solver (`capjax.integrate.rosenbrock.Ros34PW2`) against independent references.

- Order: a W-method is of order 3 for *any* matrix in place of the Jacobian; the fixed-step error
  on a nonlinear non-autonomous ODE against a Tsit5 reference at rtol 1e-13 falls by 2^3 per halving
  with the Jacobian formed every step and with it formed once at t = 0 (never refreshed).
- Dense output: of order 3 within the step, so its error at mid-step falls by at least 2^3 per halving
  (the local error of an order-3 interpolant is O(h^4), summed over the steps before it O(h^3)).
- L-stability: a linear system with a decay rate of 1e6 beside one of 1 is integrated in steps set by
  the slow mode's accuracy, to the slow mode's exact solution within the tolerance.
- Failure: a vector field that turns NaN stops the solve with a named status (`max_steps`: the step
  size collapses) and keeps the finite states before it.
"""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from capjax.integrate import Ros34PW2
from capjax.integrate.rosenbrock import DENSE, B

jax.config.update("jax_enable_x64", True)

T = 2.0
Y0 = jnp.array([1.0, 0.5])


def nonlinear(t, y, args):
    return jnp.stack([-y[0] + y[1] ** 2 + jnp.sin(t), -2.0 * y[1] + jnp.cos(t) * y[0]])


@pytest.fixture(scope="module")
def reference():
    ts = jnp.linspace(0.0, T, 81)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(nonlinear),
        diffrax.Tsit5(),
        0.0,
        T,
        1e-3,
        Y0,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(rtol=1e-13, atol=1e-13),
        max_steps=100_000,
    )
    return ts, sol.ys


@jax.jit
def _solve(solver, dt, ts):
    return diffrax.diffeqsolve(
        diffrax.ODETerm(nonlinear), solver, 0.0, T, dt, Y0, saveat=diffrax.SaveAt(ts=ts), max_steps=1000
    ).ys


def _fixed_steps(solver, steps, ts):
    # rtol = atol = 1: the retry test always passes, so the Jacobian is refreshed only by age (one compile per
    # solver and save grid: the step is traced)
    return _solve(solver, jnp.asarray(T / steps), ts)


def test_tableau_consistency():
    """The published coefficients: the weights sum to 1, the dense output ends on the step's weights."""
    assert abs(B.sum() - 1.0) < 1e-14
    np.testing.assert_allclose(DENSE.sum(axis=1), B, atol=1e-14)


@pytest.mark.parametrize("refresh_every", [1, 10**6])
def test_order_three_for_any_jacobian(reference, refresh_every):
    ts, ref = reference
    solver = Ros34PW2(refresh_every=refresh_every, rtol=1.0, atol=1.0)
    errs = [float(jnp.max(jnp.abs(_fixed_steps(solver, s, ts)[-1] - ref[-1]))) for s in (10, 20, 40, 80)]
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    # measured 2.82-2.96 (exact Jacobian), 3.02-3.11 (the t = 0 one): order 3 approached from either side
    assert np.all(rates > 2.7) and np.all(rates < 3.3), rates


def test_dense_output_order(reference):
    ts, ref = reference
    solver = Ros34PW2(rtol=1.0, atol=1.0)
    # steps of T/10 and T/20: ts (81 points) holds every mid-step of both
    mid = lambda steps: np.arange(steps) * 2 * (80 // (2 * steps)) + 80 // (2 * steps)  # noqa: E731
    errs = []
    for steps in (10, 20):
        ys = _fixed_steps(solver, steps, ts)
        errs.append(float(jnp.max(jnp.abs(ys[mid(steps)] - ref[mid(steps)]))))
    assert errs[0] / errs[1] > 2**2.7, errs


def test_l_stable_on_a_stiff_linear_system():
    a = jnp.array([[-1e6, 0.0], [1.0, -1.0]])
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(lambda t, y, args: a @ y),
        Ros34PW2(rtol=1e-6, atol=1e-8),
        0.0,
        10.0,
        1e-3,
        jnp.array([1.0, 1.0]),
        stepsize_controller=diffrax.PIDController(rtol=1e-6, atol=1e-8),
        max_steps=2000,
    )
    assert sol.ys is not None
    # an explicit method would need > 1e6 * 10 / 3.5 steps; the slow mode's accuracy needs ~500
    assert int(sol.stats["num_steps"]) < 1000
    exact = np.exp(-10.0) * (1.0 + 1.0 / (1e6 - 1.0))  # the slow mode, the fast one long decayed
    assert abs(float(sol.ys[-1, 1]) - exact) < 1e-6 * 1.0 + 1e-8 * 10  # rtol x initial size + atol x steps' worth
    assert abs(float(sol.ys[-1, 0])) < 1e-12


def test_nan_vector_field_ends_with_a_named_stop():
    def vf(t, y, args):
        return jnp.where(t > 1.0, jnp.nan, -y)

    ts = jnp.array([0.5, 0.9, 2.0])
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(vf),
        Ros34PW2(rtol=1e-6, atol=1e-8),
        0.0,
        2.0,
        1e-2,
        jnp.array([1.0]),
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(rtol=1e-6, atol=1e-8),
        max_steps=500,
        throw=False,
    )
    assert sol.result == diffrax.RESULTS.max_steps_reached and sol.ys is not None
    np.testing.assert_allclose(np.asarray(sol.ys[:2, 0]), np.exp(-np.asarray(ts[:2])), rtol=1e-5)


def _sphere(n, C):
    import capjax

    r, y = capjax.sphere(n)
    return capjax.CapsuleModel.create(
        r, y, capjax.Skalak.from_young(1.0, jnp.asarray(C)), capjax.Extensional(0.05), capjax.Bending(1e-3)
    )


def test_spectral_radius_against_the_dense_jacobian():
    """The power-iteration estimate that `solver = "auto"` uses, against the eigenvalues of the Jacobian formed
    by forward-mode differentiation (independent of the finite-difference products), N = 8: within 5 %
    (measured 1.8 % at C = 1 and 0.06 % at C = 50). It grows with the area modulus, and the rule follows it."""
    import equinox as eqx
    from jax.flatten_util import ravel_pytree

    from capjax.integrate import StiffnessRule, spectral_radius

    @eqx.filter_jit
    def jacobian(model):
        v0, unravel = ravel_pytree(model.initial_state())
        return jax.jacfwd(lambda v: ravel_pytree(model.vector_field(0.0, unravel(v)))[0])(v0)

    rule = StiffnessRule()
    for C in (1.0, 50.0):  # C is an array: one compile of each program for both
        model = _sphere(8, C)
        jac = jacobian(model)
        dense = float(np.max(np.abs(np.linalg.eigvals(np.asarray(jac)))))
        rho = spectral_radius(model)
        assert abs(rho / dense - 1.0) < 0.05, (C, rho, dense)
    assert isinstance(rule.choose(1.0 / rule.accuracy_step, 1e-6), diffrax.Tsit5)  # rho h_acc = 1
    assert isinstance(rule.choose(100.0 / rule.accuracy_step, 1e-6), Ros34PW2)  # rho h_acc = 100


def _stiff_matrix_sphere():
    import capjax

    r, y = capjax.sphere(16)
    return capjax.CapsuleModel.create(
        r, y, capjax.Skalak.from_young(1.0, 10.0), capjax.Extensional(0.05), capjax.Bending(1e-3)
    ), 1e-5


def _main_job():
    from pathlib import Path

    from capjax.scene import Scene

    scene = Scene.from_toml(Path(__file__).resolve().parents[1] / "examples" / "discocyte_extensional.toml")
    scene = scene.replace(shape={"n": 24})
    return scene.build(), scene.run.steady_tol


@pytest.mark.parametrize(
    "build",
    [
        _stiff_matrix_sphere,  # C = 10, N = 16 (benchmarks/reports/stiff_solver.md: 2.4e-5)
        pytest.param(_main_job, marks=pytest.mark.slow),  # the main job at N = 24, steady_tol 1e-4 (2.6e-5)
    ],
)
def test_same_steady_shape_as_tsit5(build):
    """Both solvers to the same steady tolerance reach the same shape: two states with |dx/dt| < tol differ by
    at most ~tol / (the slowest relaxation rate, >= 0.05 per t_H here): asserted 20 tol."""
    import equinox as eqx

    from capjax.integrate import SolveOptions, simulate

    model, tol = build()
    finals = []
    for solver in (diffrax.Tsit5(), Ros34PW2()):
        options = SolveOptions(solver=solver, steady_tol=tol, max_steps=20000)
        traj = eqx.filter_jit(simulate)(model, 500.0, None, options=options)
        assert traj.status() == "steady_state", (solver, traj.diagnosis())
        finals.append(np.concatenate([np.asarray(traj.state_final.r), np.asarray(traj.state_final.y)]))
    assert np.max(np.abs(finals[0] - finals[1])) < 20 * tol


def test_a_stiff_scene_runs_on_the_w_solver_by_itself(tmp_path):
    """`capjax run` with run.solver = "auto" (the default) on the stiff matrix's sphere at C = 100: the
    estimate is above the rule's threshold, the W-solver is taken, and the run is steady (Tsit5 runs into its
    step budget there: tests/test_stiff_matrix.py; N = 16 as in benchmarks/reports/stiff_solver.md)."""
    from capjax import run as run_mod
    from capjax.scene import Scene

    scene = Scene.from_dict(
        {
            "scene": {"name": "stiff_sphere"},
            "shape": {"kind": "sphere", "n": 16},
            "membrane": {"law": "skalak", "C": 100.0, "kappa_b": 1e-3},
            "flow": {"Ca_f": 0.05},
            "run": {"t_end": 200.0, "save_every": 50.0, "steady_tol": 1e-5},
        }
    )
    res = run_mod.run_scene(scene, tmp_path)
    attrs = res.dataset.attrs
    assert attrs["solver"] == "ros34pw2", attrs["stiffness_spectral_radius"]
    assert res.status == "steady_state", res.diagnosis
