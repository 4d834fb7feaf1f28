"""Time integration: conservation, failure events, batching and gradients."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import capjax
from capjax.integrate import Ros34PW2, SolveOptions, simulate, solver_from_name


def _model(n=12, ca=0.02, C=1.0, shape="sphere", law=None, lam=1.0, bending=None, conserve_volume=False):
    r, y = capjax.sphere(n) if shape == "sphere" else capjax.evans_fung(n)
    law = capjax.Skalak.from_young(1.0, C) if law is None else law
    return capjax.CapsuleModel.create(
        r, y, law, capjax.Extensional(ca), bending, viscosity_ratio=lam, conserve_volume=conserve_volume
    )


def test_volume_conserved_discocyte():
    # lambda = 1: the single layer is divergence free, so without the net-flux correction the
    # volume drift measures the quadrature error only. Discocyte, Ca_f = 0.1, t in [0, 5]:
    # measured 1.3e-5 at N = 48 (4e-4 at N = 24, where the rim is under-resolved).
    model = _model(48, 0.1, shape="discocyte", bending=capjax.Bending(1e-3), conserve_volume=False)
    traj = eqx.filter_jit(simulate)(model, 5.0, jnp.array([1.0, 2.5]), options=SolveOptions(steady_tol=None))
    assert traj.status() == "end_time"
    v0 = float(capjax.volume(capjax.geometry(model.rest.r, model.rest.y)))
    v1 = float(capjax.volume(capjax.geometry(traj.state_final.r, traj.state_final.y)))
    assert abs(v1 / v0 - 1) < 5e-5


def test_poles_merging_is_a_named_event_with_trajectory_kept():
    # a drop (no elastic resistance) in biaxial compression flattens until its poles meet. At
    # N = 16 its volume drifts by 21 % before they do (1.4 % with conserve_volume=True), so with
    # the default volume limit it would stop as volume_lost; the limit is raised to test the pole event
    r, y = capjax.evans_fung(16)
    model = capjax.CapsuleModel.create(r, y, capjax.ConstantTension(0.2), capjax.Extensional(-0.5))
    traj = eqx.filter_jit(simulate)(model, 50.0, jnp.linspace(0.1, 50.0, 20), options=SolveOptions(volume_limit=0.5))
    assert traj.status() == "poles_merging"
    assert "poles approached" in traj.diagnosis()
    valid = np.isfinite(np.asarray(traj.ts))
    assert valid.sum() >= 2 and not valid.all()
    assert np.all(np.isfinite(np.asarray(traj.states.r)[valid]))
    assert float(traj.state_final.y[0] - traj.state_final.y[-1]) < 0.06


def test_batch_of_capillary_numbers_is_one_vmapped_solve():
    cas = jnp.array([0.01, 0.02, 0.04])

    def final_d(ca):
        model = _model(12, ca)
        traj = simulate(model, 3.0, None, options=SolveOptions(steady_tol=None))
        return capjax.deformation(traj.state_final.r, traj.state_final.y)

    batch = jax.jit(jax.vmap(final_d))(cas)
    single = jnp.array([jax.jit(final_d)(c) for c in cas])
    np.testing.assert_allclose(batch, single, rtol=1e-9)
    assert np.all(np.diff(np.asarray(batch)) > 0)


def test_fixed_step_euler_baseline_agrees():
    model = _model(12, 0.02)
    tsit = simulate(model, 2.0, None, options=SolveOptions(steady_tol=None, rtol=1e-9, atol=1e-11))
    euler = simulate(
        model, 2.0, None, options=SolveOptions(solver=solver_from_name("euler"), dt0=2e-3, steady_tol=None)
    )
    d_t = float(capjax.deformation(tsit.state_final.r, tsit.state_final.y))
    d_e = float(capjax.deformation(euler.state_final.r, euler.state_final.y))
    # first-order Euler at dt = 2e-3: relative error O(dt / tau) ~ 1e-3
    assert abs(d_e - d_t) < 3e-3 * abs(d_t)


def _check_gradient_of_deformation(n: int, t1: float, adjoint, differentiate, solver=None, rtol=1e-10, h_rel=1e-4):
    """The derivative of D(t1) in (Ca_f, C) = (0.02, 2) by `differentiate` (jax.jacfwd or jax.grad)
    through `adjoint`, against central differences with h = `h_rel` relative: at the defaults truncation
    ~1e-8, solver noise at rtol 1e-10 ~1e-10 / h = 1e-6 relative: assert 1e-4."""

    def d_of(params):
        ca, c = params
        options = SolveOptions(
            solver=diffrax.Tsit5() if solver is None else solver,
            steady_tol=None,
            rtol=rtol,
            atol=1e-2 * rtol,
            max_steps=4000,
        )
        traj = simulate(_model(n, ca, C=c), t1, None, options=options, adjoint=adjoint)
        return capjax.deformation(traj.state_final.r, traj.state_final.y)

    p = jnp.array([0.02, 2.0])
    grad = jax.jit(differentiate(d_of))(p)
    f = jax.jit(d_of)
    for k in range(2):
        h = h_rel * p[k]
        e = jnp.zeros(2).at[k].set(h)
        fd = (f(p + e) - f(p - e)) / (2 * h)
        assert np.isfinite(float(grad[k]))
        assert abs(float(grad[k] - fd)) < 1e-4 * abs(float(fd)), (k, float(grad[k]), float(fd))


def test_forward_mode_gradient_of_deformation_matches_central_differences():
    # the fits' mode: jax.jacfwd through diffrax.ForwardMode, N = 8, t = 10
    _check_gradient_of_deformation(8, 10.0, diffrax.ForwardMode(), jax.jacfwd)


@pytest.mark.slow  # 80 s, nearly all compiling the tangent of the W-step (its Jacobian branch and stage loop)
def test_forward_mode_gradient_through_rosenbrock_w_steps():
    # the Rosenbrock-W solver (its Jacobian held constant under differentiation: a W-method's order does not
    # depend on it), N = 8 to t = 0.5 at rtol 1e-8; h = 1e-3: truncation ~1e-6, solver noise 1e-8/h = 1e-5.
    _check_gradient_of_deformation(8, 0.5, diffrax.ForwardMode(), jax.jacfwd, Ros34PW2(), rtol=1e-8, h_rel=1e-3)


@pytest.mark.slow  # minutes of compiling the reverse pass; the default suite checks forward mode (above)
def test_gradient_of_deformation_matches_central_differences():
    # reverse mode (RecursiveCheckpointAdjoint) at N = 12, t = 40 (steady to ~1e-5 at Ca_f = 0.02)
    _check_gradient_of_deformation(12, 40.0, None, jax.grad)


def test_bad_run_controls_are_named():
    model = _model(12)
    with pytest.raises(ValueError, match="t1"):
        simulate(model, -1.0)
    with pytest.raises(ValueError, match="solver"):
        solver_from_name("rk4")
    with pytest.raises(ValueError, match="dt0"):
        SolveOptions(solver=solver_from_name("euler"))


def test_lost_resolution_is_detected_by_the_spectral_tail():
    from capjax.integrate import Status, events

    r, y = capjax.sphere(24)
    conds = events.make_conditions(lambda t, s, a: s, 1e-6, 0.05, 0.05)
    unresolved = conds[Status.resolution_lost]
    theta = jnp.pi * jnp.arange(25) / 24
    smooth = capjax.State(r=r, y=y)
    # a node-scale wrinkle (the k = N - 2 mode) of 1 % amplitude has a top quarter ~1e-2 of the
    # leading coefficient (above a 0.5 % limit); the sphere's is ~1e-16. The default limit (75 %, a
    # flat spectrum) is only reached by a shape that has lost resolution outright: the collapsing
    # drop of the test above reaches 0.62 as its poles merge, and is reported as poles merging
    wrinkled = capjax.State(r=r * (1 + 0.01 * jnp.cos(22 * theta)), y=y)
    assert not bool(unresolved(0.0, smooth, None))
    assert bool(
        events.make_conditions(lambda t, s, a: s, 1e-6, 0.05, 0.05, resolution_limit=5e-3)[Status.resolution_lost](
            0.0, wrinkled, None
        )
    )
    assert Status.resolution_lost.message


def test_lost_volume_is_a_named_stop():
    from capjax.integrate import Status, events

    r, y = capjax.sphere(16)
    v0 = 4.0 * np.pi / 3.0
    cond = events.make_conditions(lambda t, s, a: s, 1e-6, 0.05, 0.05, volume0=v0)[Status.volume_lost]
    # the volume is conserved by the physics: the default limit, 5 %, lies between the drift of
    # resolved runs (1e-5 to 1e-2) and that of under-resolved ones that still look plausible
    # (14-38 %, benchmarks/reports/stiff_matrix.md)
    assert not bool(cond(0.0, capjax.State(r=r * 1.02, y=y), None))  # V = 1.0404 V0
    assert bool(cond(0.0, capjax.State(r=r * 1.03, y=y), None))  # V = 1.0609 V0
    assert "volume" in Status.volume_lost.message


def test_under_resolved_run_stops_as_volume_lost_not_a_wrong_shape():
    # benchmarks/reports/stiff_matrix.md: a sphere at Ca_f = 0.1 at N = 16 ran to its end time with the volume
    # 14 % up (a plausible, wrong shape); N = 24 is steady with a drift of 2.4e-4. Without the
    # net-flux correction the volume stop names the failure (N = 12)...
    model = _model(12, 0.1, conserve_volume=False)
    traj = eqx.filter_jit(simulate)(model, 60.0, jnp.linspace(1.0, 60.0, 12), options=SolveOptions(max_steps=4000))
    assert traj.status() == "volume_lost", traj.status()
    v = capjax.volume(capjax.geometry(traj.state_final.r, traj.state_final.y))
    assert abs(float(v) / model.rest_volume - 1.0) > 0.05


def test_net_flux_correction_keeps_an_under_resolved_run_on_the_resolved_answer():
    # ... and with it (`conserve_volume=True`) the same N = 16 scene with bending is steady, its volume
    # conserved, and its D within 0.3 % of the N = 24 value 0.4692 (measured 0.4686 at t = 27.6;
    # without the correction: no steady state, D = 0.457 and +5 % volume at t = 300)
    model = _model(16, 0.1, bending=capjax.Bending(1e-3), conserve_volume=True)
    traj = eqx.filter_jit(simulate)(model, 300.0, None, options=SolveOptions(steady_tol=1e-5, max_steps=6000))
    assert traj.status() == "steady_state"
    g = capjax.geometry(traj.state_final.r, traj.state_final.y)
    assert abs(float(capjax.volume(g)) / model.rest_volume - 1.0) < 1e-3
    assert abs(float(capjax.deformation(traj.state_final.r, traj.state_final.y)) / 0.4692 - 1.0) < 3e-3
