"""The forward-mode derivative path of the fits (`inverse.tangents.jacobian_in_primal`): the same
derivative as `jax.jacfwd` through a diffrax solve, the closed-form sensitivity of a linear ODE,
and a linearisation whose linear map no longer re-runs the solve (what makes an LM Jacobian cost
one pass; benchmarks/reports/gradient_cost.md). A scalar ODE keeps the compiles to a few seconds;
the capsule's trajectory derivatives against central differences are in test_inverse.py and
test_inverse_series.py (slow)."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import inverse
from inverse import series as S
from inverse.tangents import jacobian_in_primal

T1 = 2.0


def relaxation(theta, y0):
    r"""$\dot y=-\theta_0y+\theta_1$ from $y_0$ to $T_1$ (adaptive Tsit5, forward mode): (y(T_1), the
    step count)."""
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(lambda t, y, args: -theta[0] * y + theta[1]),
        diffrax.Tsit5(),
        0.0,
        T1,
        1e-3,
        y0,
        stepsize_controller=diffrax.PIDController(rtol=1e-10, atol=1e-12, dtmin=None),
        adjoint=diffrax.ForwardMode(),
        max_steps=4096,
    )
    return sol.ys[-1], sol.stats["num_steps"]


def closed_form_jacobian(theta, y0):
    r"""$\partial y(T)/\partial\theta$ of $y=\theta_1/\theta_0+(y_0-\theta_1/\theta_0)e^{-\theta_0T}$."""
    a, b = theta
    e = np.exp(-a * T1)
    return np.array([-b / a**2 * (1 - e) - (y0 - b / a) * T1 * e, (1 - e) / a])


def test_jacobian_in_primal_is_jacfwd_and_the_closed_form_sensitivity_and_its_linear_map_has_no_solve():
    theta, y0 = jnp.asarray([1.3, 0.4]), jnp.asarray(2.0)
    fast = jacobian_in_primal(relaxation)
    direction = jnp.asarray([0.7, -0.2])

    @jax.jit
    def derivatives(theta, y0):
        (y, steps), lin = jax.linearize(lambda t: fast(t, y0), theta)
        cols = jax.vmap(lambda e: lin(e)[0])(jnp.eye(2))
        return {
            "plain": jax.jacfwd(lambda t: relaxation(t, y0)[0])(theta),
            "wrapped": jax.jacfwd(lambda t: fast(t, y0)[0])(theta),
            "linearized": cols,
            "product": lin(direction)[0],
            "y": y,
            "steps": steps,
        }

    d = jax.tree.map(np.asarray, derivatives(theta, y0))
    # the same operations batched: equal to rounding (a few eps of the 1e-1 entries; measured 0)
    np.testing.assert_allclose(d["wrapped"], d["plain"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(d["linearized"], d["plain"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(d["product"], d["plain"] @ np.asarray(direction), rtol=0, atol=1e-15)
    # against the ODE's exact sensitivity: the discrete solution's error is ~ rtol = 1e-10 of y ~ 0.5
    # accumulated over the solve's 57 steps, and so is its derivative's (measured 1.3e-11)
    np.testing.assert_allclose(d["wrapped"], closed_form_jacobian(np.asarray(theta), 2.0), rtol=0, atol=1e-9)
    assert d["steps"] > 3  # an adaptive solve, not one step

    # the cost claim, structurally: the linear map of the wrapped solve is a matrix product (no while
    # loop), that of the plain forward-mode solve re-runs the solve (a while loop)
    def has_loop(f):
        _, lin = jax.linearize(f, theta)
        return "while" in str(jax.make_jaxpr(lin)(direction))

    assert not has_loop(lambda t: fast(t, y0)[0])
    assert has_loop(lambda t: relaxation(t, y0)[0])


def test_jacobian_in_primal_refuses_a_tangent_on_another_argument_and_a_non_vector_theta():
    fast = jacobian_in_primal(lambda theta, a: {"x": jnp.sin(theta[0] * a) * theta[1], "n": jnp.asarray(3)})
    theta, a = jnp.asarray([0.3, 1.7]), jnp.arange(3.0)
    with pytest.raises(ValueError, match="args: jacobian_in_primal differentiates its first argument"):
        jax.jacfwd(lambda aa: fast(theta, aa)["x"])(a)
    with pytest.raises(ValueError, match="theta: jacobian_in_primal differentiates a 1-D"):
        fast(jnp.ones((2, 2)), a)
    # integer outputs get a float0 tangent and do not break the derivative of the others; reverse mode
    # transposes the rule's product J theta_dot
    j = jax.jacfwd(lambda t: fast(t, a)["x"])(theta)
    np.testing.assert_allclose(j[:, 1], np.sin(0.3 * np.arange(3.0)), rtol=1e-15)
    np.testing.assert_allclose(jax.jacrev(lambda t: fast(t, a)["x"])(theta), j, rtol=1e-15)


@pytest.mark.slow
def test_the_series_fit_jacobian_as_lm_takes_it_matches_central_differences_and_plain_forward_mode():
    # The LM path of `fit_series` (`jacobian_in_primal` + jax.linearize, materialised) at N = 12, two frames
    # of the transient at rtol 1e-10: against the plain jacfwd through diffrax.ForwardMode (the same
    # operations: rounding, 1e-10 relative allowed for the longer sums of a 2-column solve; measured 0) and
    # against central differences of the solve (h = 1e-4: truncation ~h^2 = 1e-8, solver noise rtol/h = 1e-6:
    # 1e-6 relative; measured 6.5e-9 and 8.5e-9 for the two columns, 2e-8 and 9e-8 at h = 1e-3).
    scene = inverse.ExtensionalFlowScene.create("sphere", 12)
    # the frames' times as constants (simulate's t1 is a float: concrete under the test's type checks)
    strain = 0.02 * np.asarray([2.0, 5.0])
    p = jnp.log(jnp.asarray([0.02, 1.0]))

    def states(q, sc):
        r, y, ok = S.transient_states(sc, jnp.exp(q), strain, rtol=1e-10, atol=1e-12)
        return jnp.concatenate([r.reshape(-1), y.reshape(-1)]), ok

    fast = jacobian_in_primal(states)

    @jax.jit
    def lm_way(q, sc):
        (x, ok), lin = jax.linearize(lambda z: fast(z, sc), q)
        return jax.vmap(lambda e: lin(e)[0], out_axes=1)(jnp.eye(2)), ok

    j, ok = lm_way(p, scene)
    assert bool(ok)
    plain = jax.jit(lambda q, sc: jax.jacfwd(lambda z: states(z, sc)[0])(q))(p, scene)
    np.testing.assert_allclose(np.asarray(j), np.asarray(plain), rtol=0, atol=1e-10 * float(jnp.abs(plain).max()))
    f = jax.jit(lambda q, sc: states(q, sc)[0])
    h = 1e-4
    for k in range(2):
        e = jnp.zeros(2).at[k].set(h)
        fd = (np.asarray(f(p + e, scene)) - np.asarray(f(p - e, scene))) / (2 * h)
        assert np.abs(np.asarray(j[:, k]) - fd).max() < 1e-6 * np.abs(fd).max()
