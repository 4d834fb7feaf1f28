"""Steady-state detection against the discretisation's floor (`capjax.integrate.floor`).

A capsule at N = 12 (sphere, C = 1, Ca_f = 0.02: `tests/test_dynamics.py`'s `_model(12)`) relaxes to its
steady shape by t of about 40 and then keeps moving with its volume leak, max |dx/dt| = 1.7e-6 at a
leak rate of 1.1e-6: a `steady_tol` of 1e-7 is below what N = 12 resolves. The runs share one compiled
`simulate` (the end time is traced).
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import capjax
from capjax.integrate import SolveOptions, Status, simulate
from capjax.integrate import floor as floor_test

BELOW_FLOOR = SolveOptions(steady_tol=1e-7)
SAVES = 20


def _model(kinematic_factor=1.0):
    # k_f (a traced array: one compiled solve) scales time, x'(t) = k_f u(x): k_f = 1.5e-2 makes t = 200
    # the t = 3 of k_f = 1, still within the relaxation
    r, y = capjax.sphere(12)
    law, flow = capjax.Skalak.from_young(1.0, 1.0), capjax.Extensional(0.02)
    return capjax.CapsuleModel.create(r, y, law, flow, kinematic_factor=jnp.asarray(kinematic_factor))


def _run(kinematic_factor=1.0, t_end=200.0):
    ts = jnp.linspace(t_end / SAVES, t_end, SAVES)
    return eqx.filter_jit(simulate)(_model(kinematic_factor), t_end, ts, options=BELOW_FLOOR)


@pytest.fixture(scope="module")
def on_floor():
    return _run()


def _volumes_and_areas(traj):
    geos = [capjax.geometry(traj.states.r[k], traj.states.y[k]) for k in range(SAVES)]
    return np.array([float(capjax.volume(g)) for g in geos]), np.array([float(capjax.area(g)) for g in geos])


def test_a_run_on_the_leak_floor_is_steady_at_the_floor_of_its_volume_leak(on_floor):
    traj = on_floor
    assert traj.status() == Status.steady_at_floor and traj.status().ok
    assert float(traj.t_final) == 200.0  # it ran to its end time: the event (1e-7) never fired
    f = traj.floor
    # the leak measured independently, from the trajectory's volumes (an exact Stokes solver conserves
    # them): |dV/dt|/A over the last save interval
    ts = np.asarray(traj.ts)[:SAVES]
    v, a = _volumes_and_areas(traj)
    leak = abs(v[-1] - v[-2]) / (a[-1] * (ts[-1] - ts[-2]))
    # the flux through the discrete membrane at the end state is the volume's rate by the divergence
    # theorem, up to the quadrature of both and the leak's drift over the interval (measured 0.5 %)
    assert float(f.leak_rate) == pytest.approx(leak, rel=2e-2)
    # on the leak floor max |dx/dt| is the leak's size: measured 1.54 times it (K = 10 is the test's factor)
    assert leak < float(f.rate) < floor_test.FLOOR_FACTOR * leak
    assert float(f.rate) > BELOW_FLOOR.steady_tol
    # the diagnosis names the floor and its number, and the cause
    d = traj.diagnosis()
    assert "discretisation floor" in d and f"{float(f.rate):.2g}" in d and "volume leak" in d and "1e-07" in d


def test_the_result_file_path_finds_the_same_floor_from_its_snapshots(on_floor):
    # capjax run's test (`integrate.floor.from_record`) reads the stored snapshots on the host: the
    # volumes, areas and positions of the saved states, t = 0 first; it agrees with the solve's own
    traj, model = on_floor, _model()
    v, a = _volumes_and_areas(traj)
    v0, a0 = float(model.rest_volume), float(capjax.area(capjax.geometry(model.rest.r, model.rest.y)))
    times = np.concatenate([[0.0], np.asarray(traj.ts)[:SAVES]])
    rec = floor_test.from_record(
        times,
        np.concatenate([np.asarray(model.rest.r)[None], np.asarray(traj.states.r)[:SAVES]]),
        np.concatenate([np.asarray(model.rest.y)[None], np.asarray(traj.states.y)[:SAVES]]),
        np.concatenate([[v0], v]),
        np.concatenate([[a0], a]),
        np.full(SAVES + 1, float(traj.floor.rate)),
        BELOW_FLOOR.rtol,
        BELOW_FLOOR.atol,
    )
    assert rec.reached(BELOW_FLOOR.steady_tol)
    # same states, so the same shape rates to round-off; the leak from volumes vs the end state's flux
    np.testing.assert_allclose(float(rec.shape_rate), float(traj.floor.shape_rate), rtol=1e-12)
    np.testing.assert_allclose(float(rec.start_rate), float(traj.floor.start_rate), rtol=1e-12)
    np.testing.assert_allclose(float(rec.leak_rate), float(traj.floor.leak_rate), rtol=2e-2)
    assert set(rec.attrs()) >= {"steady_floor", "volume_leak_rate", "shape_rate"}


def test_a_run_still_relaxing_ends_at_end_time():
    # t = 3 of the k_f = 1 run is within the relaxation (D grows towards 0.216 until t of about 40):
    # there the shape moved at 3.5e-2, 88 % of its rate over the first interval, a million times the leak
    traj = _run(kinematic_factor=1.5e-2)
    assert traj.status() == Status.end_time and traj.diagnosis() == Status.end_time.message
    assert float(traj.floor.shape_rate) > 0.1 * float(traj.floor.start_rate)


def test_the_decoder_puts_events_and_failures_before_the_floor():
    none = np.zeros(len(capjax.integrate.EVENTS), dtype=bool)
    ok, steps = capjax.integrate.status.diffrax.RESULTS.successful, capjax.integrate.status.diffrax.RESULTS
    assert Status.decode(none, ok, at_floor=True) is Status.steady_at_floor
    assert Status.decode(none, ok) is Status.end_time
    assert Status.decode(Status.volume_lost.event_mask(), ok, at_floor=True) is Status.volume_lost
    assert Status.decode(none, steps.max_steps_reached, at_floor=True) is Status.max_steps
    assert Status.decode(none, ok, finished=False, at_floor=True) is None  # a segment, not the run's end
    assert Status.steady_at_floor.ok and Status.steady_at_floor.diffrax_result() == ok
    # a rate already below the tolerance is the event's, and unmeasured rates are never a floor
    nan = float("nan")
    assert not floor_test.SteadyFloor(1e-8, 1e-6, 1e-8, 1e-9, 1e-2, 1e-4).reached(1e-7)
    assert not floor_test.SteadyFloor(1e-6, 1e-6, nan, nan, nan, nan).reached(1e-7)
    # the N = 12 run's numbers on the floor, and the same with the volume drifted by 2 %: unresolved
    assert floor_test.SteadyFloor(1.7e-6, 1.1e-6, 1.7e-6, 1.4e-7, 2.8e-2, 7.0e-4).reached(1e-7)
    assert not floor_test.SteadyFloor(1.7e-6, 1.1e-6, 1.7e-6, 1.4e-7, 2.8e-2, 2e-2).reached(1e-7)


CAPSULE = {
    "scene": {"name": "capsule"},
    "shape": {"kind": "sphere", "n": 12},
    "membrane": {"law": "skalak", "C": 1.0},
    "flow": {"Ca_f": 0.02},
    "run": {"t_end": 200.0, "save_every": 10.0, "steady_tol": 1e-7},
}


@pytest.mark.slow  # two run_scene compiles (~40 s on 2 cores)
def test_capjax_run_reports_the_floor_and_keeps_the_old_steady_shape(tmp_path):
    from capjax import run as run_mod
    from capjax.scene import Scene

    scene = Scene.from_dict(CAPSULE)
    res = run_mod.run_scene(scene, tmp_path)
    assert res.status == Status.steady_at_floor and res.ok
    assert res.trajectory.status() == Status.steady_at_floor
    ds = res.dataset
    assert ds.attrs["status"] == "steady_at_floor" and ds.attrs["diagnosis"] == res.diagnosis
    assert "discretisation floor" in res.diagnosis and "steady_tol 1e-07 is below it" in res.diagnosis
    # the leak attribute against the stored volumes' rate over the last interval (the same numbers:
    # from_record reads them), and the floor within K of it (measured 1.5 times)
    v, a, t = ds["volume"].values, ds["area"].values, ds["time"].values
    leak = abs(v[-1] - v[-2]) / (a[-1] * (t[-1] - t[-2]))
    assert ds.attrs["volume_leak_rate"] == pytest.approx(leak, rel=1e-12)
    assert leak < ds.attrs["steady_floor"] < floor_test.FLOOR_FACTOR * leak
    # a steady_tol above the floor stops at the steady event as before (the event is unchanged); the
    # floor run's end shape differs from that one by the leak's drift after it, at most the floor rate
    # times the time between (x2: the rate over the run, not at its end) plus the event's own stop
    # error, steady_tol times the relaxation time (about 10 t_H)
    old = run_mod.run_scene(scene.replace(run={"steady_tol": 1e-5}), tmp_path / "old")
    assert old.status == Status.steady_state
    drift = 2.0 * ds.attrs["steady_floor"] * (200.0 - old.t_final) + 1e-5 * 10.0
    gap = max(
        np.max(np.abs(res.state_final.r - old.state_final.r)), np.max(np.abs(res.state_final.y - old.state_final.y))
    )
    assert gap < drift


def test_the_floor_test_is_off_where_the_shape_oscillates():
    # an AC field integrated in time moves the shape at 2 omega: over a save interval of whole
    # periods it returns to itself, which the secant test would read as stopped
    from types import SimpleNamespace

    from capjax.electrostatics import ElectricField, MembraneElectrics

    def field(**kw):
        return ElectricField(0.3, MembraneElectrics(10.0, 50.0), **kw)

    assert floor_test.applies(SimpleNamespace(electric=None))
    assert floor_test.applies(SimpleNamespace(electric=field()))  # DC
    assert not floor_test.applies(SimpleNamespace(electric=field(omega=1.0)))
    assert floor_test.applies(SimpleNamespace(electric=field(omega=1.0, periodic=True)))  # amplitudes: steady
