"""A capsule in an electric field: the coupled charging + Stokes + membrane dynamics.

References: the DC small-deformation slope `theory.capsule_dc_steady_deformation_slope`
(linear membrane statics under the steady Maxwell traction of a screened sphere), and the
paper's statement that a sphere's steady deformation does not depend on sigma_r.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import capjax
from capjax import theory
from capjax.electrostatics.applied import ElectricField
from capjax.electrostatics.charging import ChargeState, FullCharging, MembraneElectrics, SimplifiedCharging
from capjax.integrate import SolveOptions, simulate
from capjax.scene import Scene


def _model(ca_e, sigma_r, n=12, capacitance=50.0, **field):
    # Ca_e and sigma_r as arrays: traced, so one compiled solve serves every value
    r, y = capjax.sphere(n)
    ca_e, sigma_r = jnp.asarray(ca_e, dtype=jnp.float64), jnp.asarray(sigma_r, dtype=jnp.float64)
    ef = ElectricField(ca_e, MembraneElectrics(sigma_r, capacitance, 1.0, 0.0), **field)
    return capjax.CapsuleModel.create(r, y, capjax.Skalak.from_young(1.0, 1.0), electric=ef)


_simulate = eqx.filter_jit(simulate)


def _steady(model, t1=300.0, steady_tol=None):
    """The steady state, stopped at max|rate| < `steady_tol` (default 1e-4 Ca_e)."""
    tol = 1e-4 * float(model.electric.capillary) if steady_tol is None else steady_tol
    traj = _simulate(model, t1, None, options=SolveOptions(rtol=1e-8, atol=1e-10, steady_tol=tol, max_steps=50000))
    assert traj.status() == "steady_state", traj.diagnosis()
    return traj


def test_dc_steady_deformation_against_small_deformation_theory_for_any_sigma_r():
    # quasi-static DC steady state at every shape (periodic mode, omega = 0)
    slopes = {}
    for sigma_r in (0.1, 10.0):
        d = [
            float(
                capjax.deformation(
                    *(lambda s: (s.r, s.y))(_steady(_model(ca, sigma_r, periodic=True), steady_tol=1e-6).state_final)
                )
            )
            for ca in (0.01, 0.02)
        ]
        slopes[sigma_r] = 2 * d[0] / 0.01 - d[1] / 0.02  # Richardson: removes the O(Ca_e^2) term
    expected = theory.capsule_dc_steady_deformation_slope(0.5)  # Skalak C = 1: nu = 1/2
    # spectral error at N = 12 on a near-sphere ~1e-8; steady tolerance 1e-6 (<= 1e-4 Ca_e; one value, so one
    # compile serves all four runs) on a rate ~0.1: ~1e-3 relative in D; the O(Ca_e^3) remainder after
    # extrapolation ~ (D ~ 0.015)^2: allow 1 %
    for s in slopes.values():
        assert abs(s / expected - 1) < 1e-2, (slopes, expected)
    # the screened sphere's steady state does not depend on sigma_r (paper, conclusions)
    assert abs(slopes[0.1] / slopes[10.0] - 1) < 1e-3


def test_integrated_charging_reaches_the_quasi_static_dc_state():
    # a fast-charging membrane (C_m = 2: t_cap = 1.2 t_e) so that the coupled solve is short
    ca = 0.02
    full = _steady(_model(ca, 10.0, capacitance=2.0, charging=FullCharging()), t1=500.0)
    quasi = _steady(_model(ca, 10.0, capacitance=2.0, periodic=True))
    assert isinstance(full.state_final.charge, ChargeState)
    d_full = float(capjax.deformation(full.state_final.r, full.state_final.y))
    d_quasi = float(capjax.deformation(quasi.state_final.r, quasi.state_final.y))
    # both stop at |rate| < 1e-4 Ca_e; D ~ 0.015 relaxing at rate ~0.1: agree to ~1e-3 relative
    assert abs(d_full / d_quasi - 1) < 3e-3, (d_full, d_quasi)
    # at steady state the membrane carries no normal current: E_ne = G_m V_m = 0
    tr = full.state_final
    model = _model(ca, 10.0, capacitance=2.0, charging=FullCharging())
    fields = model.tractions(tr).fields
    assert float(jnp.max(jnp.abs(fields.normal_field_out))) < 1e-2 * float(
        jnp.max(jnp.abs(fields.tangential_field_out))
    )


def test_simplified_and_full_charging_share_the_steady_state():
    ca = 0.02
    simp = _steady(_model(ca, 10.0, capacitance=2.0, charging=SimplifiedCharging()), t1=500.0)
    full = _steady(_model(ca, 10.0, capacitance=2.0, charging=FullCharging()), t1=500.0)
    d = [float(capjax.deformation(t.state_final.r, t.state_final.y)) for t in (simp, full)]
    assert abs(d[0] / d[1] - 1) < 3e-3, d


def test_a_flow_scene_carries_no_charge_and_compiles_no_electrostatics():
    r, y = capjax.sphere(8)
    model = capjax.CapsuleModel.create(r, y, capjax.Skalak.from_young(1.0, 1.0), capjax.Extensional(0.05))
    assert model.initial_state().charge is None
    jaxpr = str(jax.make_jaxpr(lambda s: model.vector_field(0.0, s))(model.initial_state()))
    e_model = _model(0.05, 10.0, n=8, charging=FullCharging())
    e_jaxpr = str(jax.make_jaxpr(lambda s: e_model.vector_field(0.0, s))(e_model.initial_state()))
    # the electric solve adds dense Laplace operators and a block solve: a much longer program
    assert len(e_jaxpr) > 1.3 * len(jaxpr)


def test_bad_electric_parameters_are_named():
    with pytest.raises(ValueError, match="electric.sigma_r"):
        ElectricField(0.1, MembraneElectrics(-1.0, 50.0))
    # the names are for scene files; in the test run the jaxtyping hook's annotation check answers
    # first (naming parameter 'charging'), elsewhere the Module's own "electric.charging: ..." message
    with pytest.raises(TypeError, match="charging"):
        ElectricField(0.1, MembraneElectrics(1.0, 50.0), charging="fast")
    with pytest.raises(ValueError, match="electric.Cm"):
        ElectricField(0.1, MembraneElectrics(1.0, 0.0))
    with pytest.raises(ValueError, match="a DC field has omega=None"):
        ElectricField(0.1, MembraneElectrics(1.0, 50.0), omega=0.0)


def test_dc_and_ac_fields_keep_their_variant_under_jit_and_vmap_over_omega():
    # DC or AC is the field's structure (omega None or a number), not a value: traced, a DC field
    # stays DC. Before, a traced omega = 0 took the AC branch and halved the Maxwell traction (a
    # steady D of 0.0038 instead of 0.0075 at C = 1, Ca_e = 0.01).
    r, y = capjax.sphere(8)
    params = MembraneElectrics(10.0, 50.0, 1.0, 0.0)
    law = capjax.Skalak.from_young(1.0, 1.0)
    dc = Scene.from_dict(
        {
            "shape": {"kind": "sphere", "n": 8},
            "membrane": {"kappa_b": 0.0},
            "electric": {"Ca_e": 0.01, "sigma_r": 10.0, "Cm": 50.0, "omega": 0.0, "periodic": True},
        }
    ).build()
    assert dc.electric.dc and dc.electric.omega is None  # the scene's omega = 0, read once
    state = dc.initial_state()

    def traction(model):  # the load at the rest shape: the Maxwell traction alone
        return model.tractions(state).jump

    eager = traction(dc)
    traced = jax.tree.map(lambda x: jnp.asarray(x) if isinstance(x, float) and not isinstance(x, bool) else x, dc)
    np.testing.assert_allclose(eqx.filter_jit(traction)(traced), eager, rtol=0, atol=1e-15)
    # an AC field vmapped over omega equals the concrete fields one by one, and tends to half the DC
    # traction as omega -> 0 (<cos^2> = 1/2)
    omegas = jnp.asarray([1e-9, 0.05, 2.0])

    def ac(w):
        return capjax.CapsuleModel.create(r, y, law, electric=ElectricField(0.01, params, omega=w, periodic=True))

    batched = jax.jit(jax.vmap(lambda w: traction(ac(w))))(omegas)
    for w, b in zip(omegas, batched):
        np.testing.assert_allclose(b, traction(ac(float(w))), rtol=0, atol=1e-15)
    np.testing.assert_allclose(batched[0], 0.5 * eager, rtol=0, atol=1e-12 * float(jnp.max(jnp.abs(eager))))
    assert float(jnp.max(jnp.abs(batched[2] - batched[0]))) > 1e-3 * float(jnp.max(jnp.abs(eager)))  # omega acts
