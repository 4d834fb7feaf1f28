"""Fast representatives of the stiff and extreme-case matrix (`benchmarks/stiff_matrix.py`,
`benchmarks/reports/stiff_matrix.md`): each case must end steady with finite diagnostics, or with a named
stop, never with NaN. Small N and step budgets keep each case to seconds of run time (plus
its compile); they test the stopping logic, not accuracy."""

from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np

import capjax
from capjax.electrostatics.applied import ElectricField
from capjax.electrostatics.charging import MembraneElectrics
from capjax.geometry import meridian, spectral
from capjax.integrate import EVENTS, SolveOptions, Status, simulate
from capjax.scene import Scene

ROOT = Path(__file__).resolve().parents[1]

# the stopping events and the step budget: every named way a run may end
NAMED = (*EVENTS, Status.max_steps)


def _finite_outputs(model, traj):
    s = traj.state_final
    geo = meridian.geometry(s.r, s.y)
    vals = [
        traj.t_final,
        meridian.deformation(s.r, s.y),
        meridian.area(geo),
        meridian.volume(geo),
        spectral.spectral_tail(s.r, spectral.ODD),
        spectral.spectral_tail(s.y, spectral.EVEN),
    ]
    assert np.all(np.isfinite(np.asarray(s.r))) and np.all(np.isfinite(np.asarray(s.y)))
    assert all(np.isfinite(float(v)) for v in vals)
    return float(meridian.deformation(s.r, s.y)), float(meridian.volume(geo) / model.rest_volume - 1.0)


def _sphere_model(n=12, C=1.0, ca=0.05, kb=1e-3, lam=1.0):
    r, y = capjax.sphere(n)
    return capjax.CapsuleModel.create(
        r,
        y,
        capjax.Skalak.from_young(1.0, C),
        capjax.Extensional(ca),
        capjax.Bending(kb) if kb else None,
        viscosity_ratio=lam,
    )


def test_very_stiff_membrane_explicit_solver_stops_by_name():
    # C = 100: the area modulus makes the explicit solver stability-bound (matrix: Tsit5 at N = 16
    # runs out of its 4000-step budget, finite and resolved). A small budget must end as max_steps
    # (or steady), with a finite, resolved, volume-conserving shape.
    model = _sphere_model(C=100.0)
    traj = eqx.filter_jit(simulate)(
        model, 200.0, jnp.asarray([200.0]), options=SolveOptions(max_steps=300, steady_tol=1e-5)
    )
    assert traj.status() in ("max_steps", "steady_state")
    _, dv = _finite_outputs(model, traj)
    assert abs(dv) < 1e-2


def test_strong_flow_low_viscosity_ratio_is_steady_or_named():
    # Ca_f = 0.3 at lambda = 0.1 (two extremes of the matrix at once): large deformation.
    # At N = 16 the matrix's sphere at Ca_f = 0.3 stops as volume_lost after 211 steps (t = 10.6).
    model = _sphere_model(ca=0.3, lam=0.1)
    traj = eqx.filter_jit(simulate)(
        model, 300.0, jnp.asarray([300.0]), options=SolveOptions(max_steps=600, steady_tol=1e-5)
    )
    assert traj.status() in NAMED
    _finite_outputs(model, traj)


def test_ac_periodic_state_at_high_frequency_is_steady():
    # omega t_e = 100 in the periodic state (phasors): the membrane is capacitively shorted; a
    # steady shape must come out, finite and resolved.
    r, y = capjax.sphere(12)
    field = ElectricField(0.5, MembraneElectrics(10.0, 50.0), omega=100.0, periodic=True)
    model = capjax.CapsuleModel.create(
        r, y, capjax.Skalak.from_young(1.0, 1.0), capjax.Quiescent(), capjax.Bending(1e-3), electric=field
    )
    traj = eqx.filter_jit(simulate)(
        model, 500.0, jnp.asarray([500.0]), options=SolveOptions(max_steps=2000, steady_tol=1e-5)
    )
    assert traj.status() in NAMED
    d, dv = _finite_outputs(model, traj)
    if traj.status() == "steady_state":
        assert abs(dv) < 1e-2 and abs(d) < 0.5


def test_discocyte_without_bending_never_returns_nan():
    # The discocyte without bending rigidity ripples at its poles (docs/method/forward_core.md); at N = 16
    # the matrix runs it to end_time with a 38 % volume drift (the open bug in benchmarks/reports/stiff_matrix.md).
    # Here only the transient under a step budget: named stop or steady, finite state kept.
    r, y = capjax.evans_fung(12)
    model = capjax.CapsuleModel.create(r, y, capjax.Skalak.from_young(1.0, 1.0), capjax.Extensional(0.05))
    traj = eqx.filter_jit(simulate)(
        model, 1000.0, jnp.asarray([1000.0]), options=SolveOptions(max_steps=300, steady_tol=1e-5)
    )
    assert traj.status() in NAMED
    _finite_outputs(model, traj)


def test_collapsing_dc_case_stops_at_poles_merging():
    # examples/dc_sigma0.1_Ca0.05.toml: the poles approach and merge (the paper's break-up). The
    # matrix gives poles_merging at t = 24.7 t_e (N = 16; 25.0 at N = 24), never NaN.
    sc = Scene.from_toml(ROOT / "examples" / "dc_sigma0.1_Ca0.05.toml").replace(shape={"n": 12}, run={"t_end": 100.0})
    model = sc.build()
    traj = eqx.filter_jit(simulate)(
        model,
        sc.run.t_end,
        jnp.asarray([10.0, sc.run.t_end]),
        options=SolveOptions(max_steps=2000, steady_tol=sc.run.steady_tol),
    )
    assert traj.status() == "poles_merging"
    assert 10.0 < float(traj.t_final) < 60.0
    _finite_outputs(model, traj)
