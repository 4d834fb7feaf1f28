"""Accuracy-driven resolution (`capjax.integrate.accuracy`, `run.accuracy`): the spectral resampling it
rests on, the policy's rules, and a run that refines N by itself.

Independent references: resampling against the closed-form values of trigonometric polynomials; the
refined run against a fixed-N run at its final N from the start (the accuracy stated is what the two
must agree to)."""

from __future__ import annotations

import json
import math

import jax.numpy as jnp
import numpy as np
import pytest

from capjax.capsule import State, resample_state
from capjax.electrostatics.charging import ChargeState
from capjax.geometry import shapes, spectral
from capjax.integrate import SolveOptions
from capjax.integrate.accuracy import ERROR_PER_TAIL, LADDER, AccuracyTarget, shape_tail
from capjax.run import run_scene
from capjax.scene import Scene

EPS = np.finfo(float).eps


def _odd(th):
    return np.sin(th) + 0.3 * np.sin(3 * th) - 0.01 * np.sin(6 * th)


def _even(th):
    return np.cos(th) + 0.2 * np.cos(2 * th) + 0.05 * np.cos(5 * th)


@pytest.mark.parametrize("n, m", [(8, 12), (16, 24), (12, 32)])
def test_resample_is_exact_for_resolved_fields(n, m):
    # degree 6 < n: the interpolant on n intervals is the function itself, so its values at the m-interval
    # nodes are the closed form's (to rounding: ~n eps), and resampling back to n returns the nodal values
    th, th2 = spectral.nodes(n), spectral.nodes(m)
    up_odd = np.asarray(spectral.resample(_odd(th), spectral.ODD, m))
    up_even = np.asarray(spectral.resample(_even(th), spectral.EVEN, m))
    assert np.max(np.abs(up_odd - _odd(th2))) < 50 * EPS
    assert np.max(np.abs(up_even - _even(th2))) < 50 * EPS
    assert up_odd[0] == 0.0 and up_odd[-1] == 0.0
    back = np.asarray(spectral.resample(up_even, spectral.EVEN, n))
    assert np.max(np.abs(back - _even(th))) < 50 * EPS


def test_resample_state_keeps_parities_and_charge():
    n, m = 12, 24
    th = spectral.nodes(n)
    charge = ChargeState(outer_charge=jnp.cos(th), free_charge=0.5 * jnp.cos(2 * th))
    up = resample_state(State(r=_odd(th), y=_even(th), charge=charge), m)
    th2 = spectral.nodes(m)
    assert up.r.shape == (m + 1,) and isinstance(up.charge, ChargeState)
    assert np.max(np.abs(np.asarray(up.charge.free_charge) - 0.5 * np.cos(2 * th2))) < 50 * EPS
    assert np.max(np.abs(np.asarray(up.y) - _even(th2))) < 50 * EPS
    plain = resample_state(State(r=_odd(th), y=_even(th), charge=np.cos(th)), m)  # V_m of the simplified law
    assert np.max(np.abs(np.asarray(plain.charge) - np.cos(th2))) < 50 * EPS


def _bulged(n):
    """A body of revolution whose meridian is no finite trigonometric polynomial (tail 1e-4 at N = 12,
    1e-9 at N = 24)."""
    th = spectral.nodes(n)
    return np.sin(th) * np.exp(0.8 * np.cos(2 * th)), np.cos(th)


def test_start_from_the_rest_shape():
    # the sphere and the Evans-Fung shape are finite trigonometric polynomials in theta: resolved at any N
    assert AccuracyTarget(1e-9).start(shapes.sphere) == 16
    assert AccuracyTarget(1e-9).start(shapes.evans_fung) == 16
    # otherwise the first rung whose rest tail is below a quarter of the accuracy
    tight = AccuracyTarget(1e-8, min_n=8)
    n = tight.start(_bulged)
    assert n == 24 and shape_tail(*_bulged(n)) <= 0.25e-8 < shape_tail(*_bulged(16))


def test_tolerances_tighten_and_never_loosen():
    target = AccuracyTarget(1e-4)
    opts = target.tolerances(SolveOptions(rtol=1e-3, atol=1e-6, steady_tol=1e-3))
    assert (opts.rtol, opts.atol, opts.steady_tol) == pytest.approx((1e-6, 1e-8, 5e-6))
    strict = target.tolerances(SolveOptions(rtol=1e-9, atol=1e-12, steady_tol=1e-9))
    assert (strict.rtol, strict.atol, strict.steady_tol) == (1e-9, 1e-12, 1e-9)


def test_when_a_segment_misses_the_target():
    target = AccuracyTarget(1e-4)
    assert target.exceeded(2.4e-5, 1e-7, 1.0, 100.0) is None  # 4 tau <= a: ERROR_PER_TAIL
    assert "spectral tail" in target.exceeded(2.6e-5, 0.0, 1.0, 100.0)
    assert "spectral tail" in target.exceeded(math.nan, 0.0, 1.0, 100.0)
    # a leak of 3a over the whole run moves the shape by a: 3e-6 per unit time here
    assert target.exceeded(0.0, 2.9e-6, 1.0, 100.0) is None
    assert "volume" in target.exceeded(0.0, -3.1e-6, 1.0, 100.0)


def test_refinement_rungs():
    target = AccuracyTarget(1e-4, max_n=96)
    assert target.rungs() == (16, 24, 32, 48, 64, 96)
    assert target.refined(32, 1.1e-4) == 48  # just over: the next rung
    # tau = 1e-2 at N = 32 decays as exp(-sigma 3N/4): a/2 needs N ln(5e-5)/ln(1e-2) = 69 -> capped at 2N = 64
    assert target.refined(32, 1e-2) == 64
    assert target.refined(96, 1.0) is None
    assert target.refined(48, math.nan) == 64
    assert set(target.rungs()) - {target.min_n, target.max_n} <= set(LADDER)


@pytest.mark.parametrize(
    "run, match",
    [
        ({"accuracy": 0.0}, r"run.accuracy: got 0; valid range is \[1e-10, 0.1\]"),
        ({"accuracy": 1e-3, "max_n": 50 + 1}, "run.max_n: must be an even integer in"),
        ({"accuracy": 1e-3, "max_n": 12}, r"run.max_n: must be an even integer in \[16, 256\]"),
    ],
)
def test_bad_accuracy_refused(run, match):
    with pytest.raises(ValueError, match=match):
        Scene.from_dict({"shape": {"kind": "sphere"}, "membrane": {"law": "skalak"}, "run": run})


def test_fixed_resolution_tools_refuse_an_accuracy_scene():
    scene = Scene.from_dict(
        {"shape": {"kind": "sphere", "n": 8}, "membrane": {"law": "skalak"}, "run": {"accuracy": 1e-3}}
    )
    with pytest.raises(ValueError, match="run.accuracy: a sweep runs every model at the scene's shape.n = 8"):
        scene.check_fixed_resolution("a sweep")


# a sphere in extensional flow deforming to D ~ 0.3 in t = 6: its tail passes 1e-3 at N = 16 by t ~ 5
STRETCHED = {
    "scene": {"name": "stretched"},
    "shape": {"kind": "sphere", "n": 16},
    "membrane": {"law": "skalak", "C": 1.0},
    "flow": {"kind": "extensional", "Ca_f": 0.1},
    "run": {"t_end": 6.0, "save_every": 1.0, "solver": "tsit5", "rtol": 1e-4, "atol": 1e-6},
}


def test_a_run_refines_n_by_itself_and_meets_its_accuracy(tmp_path):
    accuracy = 1e-3
    res = run_scene(Scene.from_dict(STRETCHED).replace(run={"accuracy": accuracy}), tmp_path)
    ds = res.dataset
    refinements = json.loads(ds.attrs["refinements"])
    assert res.status == "end_time"
    assert refinements and refinements[0]["from_n"] == 16 and "spectral tail" in refinements[0]["reason"]
    n_final = int(ds.attrs["resolution_final"])
    assert n_final > 16 and ds.sizes["node"] == n_final + 1
    n_col = ds["resolution"].values
    assert n_col[0] == 16 and n_col[-1] == n_final and np.all(np.diff(n_col) >= 0)
    assert ds.attrs["accuracy_reached"] == 1 and ds.attrs["accuracy_estimate"] <= accuracy
    # every stored snapshot, at the N it was integrated at
    assert np.all(ERROR_PER_TAIL * ds["spectral_tail"].values <= accuracy)
    assert (ds.attrs["rtol"], ds.attrs["atol"]) == pytest.approx((1e-5, 1e-7))  # a/100, a/1e4
    # independent: the same scene at the final N from the start, with the same tolerances
    fixed = Scene.from_dict(STRETCHED).replace(shape={"n": n_final}, run={"rtol": 1e-5, "atol": 1e-7})
    ref = run_scene(fixed).dataset
    err = max(np.max(np.abs(ds[v].values[-1] - ref[v].values[-1])) for v in ("r", "y"))
    assert err <= accuracy, err
    # resumed with a later end time: carries on at the final N, keeping the record of its refinements
    later = run_scene(
        Scene.from_dict(STRETCHED).replace(run={"accuracy": accuracy, "t_end": 7.0}), tmp_path, resume=True
    )
    assert later.dataset.sizes["node"] == n_final + 1 and later.dataset["time"].values[-1] == pytest.approx(7.0)
    assert json.loads(later.dataset.attrs["refinements"])[: len(refinements)] == refinements


def test_cli_refuses_n_with_an_accuracy(tmp_path):
    from typer.testing import CliRunner

    from capjax import cli

    scene = tmp_path / "s.toml"
    scene.write_text('[shape]\nkind = "sphere"\n[membrane]\nlaw = "skalak"\n')
    res = CliRunner().invoke(cli.app, ["run", str(scene), "--n", "16", "--accuracy", "1e-3", "--out", str(tmp_path)])
    assert res.exit_code == 2
    assert "--n: an accuracy-driven run (--accuracy or run.accuracy) chooses N" in res.output
    res = CliRunner().invoke(cli.app, ["run", str(scene), "--accuracy", "0.5", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "run.accuracy: got 0.5; valid range is [1e-10, 0.1]" in res.output
