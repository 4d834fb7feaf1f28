"""A capsule in an electric field: the coupled charging + Stokes + membrane dynamics.

References: the DC small-deformation slope `theory.capsule_dc_steady_deformation_slope`
(linear membrane statics under the steady Maxwell traction of a screened sphere), and the
paper's statement that a sphere's steady deformation does not depend on sigma_r.
"""

import equinox as eqx
import jax.numpy as jnp
import pytest

import capjax
from capjax import theory
from capjax.electrostatics.applied import ElectricField
from capjax.electrostatics.charging import ChargeState, MembraneElectrics
from capjax.integrate.solve import simulate


def _model(ca_e, sigma_r, n=12, capacitance=50.0, **field):
    r, y = capjax.sphere(n)
    ef = ElectricField(ca_e, MembraneElectrics(sigma_r, capacitance, 1.0, 0.0), **field)
    return capjax.CapsuleModel.create(r, y, capjax.Skalak.from_young(1.0, 1.0), electric=ef)


def _steady(model, t1=300.0):
    traj = eqx.filter_jit(simulate)(model, t1, None, rtol=1e-8, atol=1e-10, steady_tol=1e-4 * float(model.electric.capillary),
                                    max_steps=50000)
    assert traj.status() == "steady_state", traj.diagnosis()
    return traj


def test_dc_steady_deformation_against_small_deformation_theory_for_any_sigma_r():
    # quasi-static DC steady state at every shape (periodic mode, omega = 0)
    slopes = {}
    for sigma_r in (0.1, 10.0):
        d = [float(capjax.deformation(*(lambda s: (s.r, s.y))(_steady(_model(ca, sigma_r, periodic=True)).state_final)))
             for ca in (0.01, 0.02)]
        slopes[sigma_r] = 2 * d[0] / 0.01 - d[1] / 0.02  # Richardson: removes the O(Ca_e^2) term
    expected = theory.capsule_dc_steady_deformation_slope(0.5)  # Skalak C = 1: nu = 1/2
    # spectral error at N = 12 on a near-sphere ~1e-8; steady tolerance 1e-4 Ca_e on a rate ~0.1:
    # ~1e-3 relative in D; the O(Ca_e^3) remainder after extrapolation ~ (D ~ 0.015)^2: allow 1 %
    for s in slopes.values():
        assert abs(s / expected - 1) < 1e-2, (slopes, expected)
    # the screened sphere's steady state does not depend on sigma_r (paper, conclusions)
    assert abs(slopes[0.1] / slopes[10.0] - 1) < 1e-3


def test_integrated_charging_reaches_the_quasi_static_dc_state():
    # a fast-charging membrane (C_m = 2: t_cap = 1.2 t_e) so that the coupled solve is short
    ca = 0.02
    full = _steady(_model(ca, 10.0, capacitance=2.0, charging="full"), t1=500.0)
    quasi = _steady(_model(ca, 10.0, capacitance=2.0, periodic=True))
    assert isinstance(full.state_final.charge, ChargeState)
    d_full = float(capjax.deformation(full.state_final.r, full.state_final.y))
    d_quasi = float(capjax.deformation(quasi.state_final.r, quasi.state_final.y))
    # both stop at |rate| < 1e-4 Ca_e; D ~ 0.015 relaxing at rate ~0.1: agree to ~1e-3 relative
    assert abs(d_full / d_quasi - 1) < 3e-3, (d_full, d_quasi)
    # at steady state the membrane carries no normal current: E_ne = G_m V_m = 0
    tr = full.state_final
    model = _model(ca, 10.0, capacitance=2.0, charging="full")
    fields = model.tractions(tr).fields
    assert float(jnp.max(jnp.abs(fields.normal_field_out))) < 1e-2 * float(jnp.max(jnp.abs(fields.tangential_field_out)))


def test_simplified_and_full_charging_share_the_steady_state():
    ca = 0.02
    simp = _steady(_model(ca, 10.0, capacitance=2.0, charging="simplified"), t1=500.0)
    full = _steady(_model(ca, 10.0, capacitance=2.0, charging="full"), t1=500.0)
    d = [float(capjax.deformation(t.state_final.r, t.state_final.y)) for t in (simp, full)]
    assert abs(d[0] / d[1] - 1) < 3e-3, d


def test_a_flow_scene_carries_no_charge_and_compiles_no_electrostatics():
    r, y = capjax.sphere(8)
    model = capjax.CapsuleModel.create(r, y, capjax.Skalak.from_young(1.0, 1.0), capjax.Extensional(0.05))
    assert model.initial_state().charge is None
    import jax

    jaxpr = str(jax.make_jaxpr(lambda s: model.vector_field(0.0, s))(model.initial_state()))
    e_model = _model(0.05, 10.0, n=8, charging="full")
    e_jaxpr = str(jax.make_jaxpr(lambda s: e_model.vector_field(0.0, s))(e_model.initial_state()))
    # the electric solve adds dense Laplace operators and a block solve: a much longer program
    assert len(e_jaxpr) > 1.3 * len(jaxpr)


def test_bad_electric_parameters_are_named():
    with pytest.raises(ValueError, match="electric.sigma_r"):
        ElectricField(0.1, MembraneElectrics(-1.0, 50.0))
    with pytest.raises(ValueError, match="electric.charging"):
        ElectricField(0.1, MembraneElectrics(1.0, 50.0), charging="fast")
    with pytest.raises(ValueError, match="electric.Cm"):
        ElectricField(0.1, MembraneElectrics(1.0, 0.0))
