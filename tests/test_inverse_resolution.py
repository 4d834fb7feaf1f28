"""A fit warns where its model's discretisation error could bias the estimate by more than a
standard error (`inverse.resolution`): the bound delta sqrt(M) / sigma (Cauchy-Schwarz) on both sides."""

from __future__ import annotations

import math

import numpy as np
import pytest

from capjax.geometry import shapes, spectral
from capjax.integrate.accuracy import ERROR_PER_TAIL, shape_tail
from inverse.resolution import discretisation_bias_bound, under_resolution_warning


def _bulged(n):
    th = spectral.nodes(n)
    return np.sin(th) * np.exp(0.8 * np.cos(2 * th)), np.cos(th)


def test_bound_is_error_times_sqrt_m_over_sigma():
    r, y = _bulged(12)
    error, bound = discretisation_bias_bound(r, y, 1e-3, 400)
    assert error == ERROR_PER_TAIL * shape_tail(r, y)
    assert math.isclose(bound, error * 20 / 1e-3)


def test_resolved_shape_passes_and_coarse_one_is_named():
    # a sphere is two modes: resolved at any N, whatever the noise
    assert under_resolution_warning(*shapes.sphere(12), 12, 1e-6, 1000) is None
    r, y = _bulged(12)  # tail 1e-4 at N = 12: 4e-4 a against noise 1e-3 a, sqrt(400) = 20 -> 8 se
    msg = under_resolution_warning(r, y, 12, 1e-3, 400)
    assert msg is not None and "N = 12" in msg and "--n 16" in msg
    assert under_resolution_warning(r, y, 12, 1.0, 400) is None  # 0.008 se with coarse data


def test_problem_at_another_resolution_is_the_one_made_there():
    """`at_resolution`: the discocyte and the sphere are trigonometric polynomials of low degree, so
    their rest shapes on the finer nodes are the shapes made there (to rounding); the controls,
    bending and viscosity ratio are kept."""
    import capjax
    import inverse

    p = inverse.ExtensionalFlowScene.create("discocyte", n=16, bending=capjax.Bending(1e-3), viscosity_ratio=5.0)
    q = p.at_resolution(24)
    r, y = shapes.evans_fung(24)
    assert q.n == 24 and q.base_model.plan.n == 24
    np.testing.assert_allclose(np.asarray(q.rest_r), r, atol=1e-13)
    np.testing.assert_allclose(np.asarray(q.rest_y), y, atol=1e-13)
    assert float(q.base_model.viscosity_ratio) == 5.0 and float(q.base_model.bending.rigidity) == 1e-3
    assert q.options == p.options and q.t1 == p.t1


@pytest.mark.slow
def test_measured_bias_predicts_how_far_the_estimate_moves_on_the_finer_model():
    """A capsule in extensional flow observed as the N = 32 steady shape (Ca_f = 0.05, 0.002 um noise):
    fitted at N = 12 and at N = 16 (no refinement: max_n = N), the estimate moves by what
    `measured_bias` predicts from the N = 12 fit (Gauss-Newton, first order: within 15 % of the move;
    measured -2.85 se predicted against -2.74 se); and with the refinement on, the N = 12 fit is redone
    at a finer N and says so."""
    import jax.numpy as jnp

    import inverse
    from inverse import misfit, observe
    from inverse.derivative import steady_jit
    from inverse.resolution import RESOLVED_SE, measured_bias

    truth = inverse.ExtensionalFlowScene.create("sphere", n=32)
    st = steady_jit(truth, jnp.asarray([0.05, 1.0]))
    x, y = inverse.synthetic_contour(np.asarray(st.r), np.asarray(st.y), 240, noise_um=0.002, seed=4)
    obs = observe.meridian_from_contour(observe.contour_from_arrays(x, y, "um"), 0.002)
    res = {}
    for n in (12, 16):
        res[n] = inverse.fit.fit(obs, inverse.ExtensionalFlowScene.create("sphere", n=n), free=("Ca_f",), max_n=n)
    coarse = inverse.ExtensionalFlowScene.create("sphere", n=12)
    theta = jnp.asarray([res[12].values["Ca_f"], 1.0])
    st12 = steady_jit(coarse, theta)
    data = misfit.ObservedPoints.of(obs)
    m = int(np.asarray(obs.r).size)
    jac = np.asarray(jax_jacobian_log_ca(coarse, theta, data))[:m]
    cov = np.linalg.inv(jac.T @ jac)
    bias, _ = measured_bias(coarse, theta, st12, data, jac, cov, m, 16)
    move = np.log(res[16].values["Ca_f"] / res[12].values["Ca_f"]) / np.sqrt(cov[0, 0])
    assert abs(move) > 3 * RESOLVED_SE  # the test sees a bias
    assert float(bias[0]) == pytest.approx(move, rel=0.15)
    refined = inverse.fit.fit(obs, coarse, free=("Ca_f",), max_n=24)
    assert refined.n_nodes > 12 and any("refined from N = 12" in s for s in refined.notes)


def jax_jacobian_log_ca(scene, theta, data, h=1e-5):
    """d residuals / d ln Ca_f by central differences of the steady residuals (an independent derivative)."""
    import jax.numpy as jnp

    from inverse import misfit
    from inverse.derivative import steady_jit

    cols = []
    for s in (1.0, -1.0):
        th = theta.at[0].multiply(np.exp(s * h))
        st = steady_jit(scene, th)
        cols.append(np.asarray(misfit.observation_residuals(st.r, st.y, data)))
    return jnp.asarray(((cols[0] - cols[1]) / (2 * h))[:, None])
