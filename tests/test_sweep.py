"""`capjax sweep`: a batch of scenes as one vmapped solve (capjax.sweep).

One tiny sweep (a spherical capsule in extensional flow, N = 8, three save segments and a
stop, three values of Ca_f of which Ca_f = 10 fails) is integrated once per module in chunks
of two, and every check reads it: the batch against the serial `run_scene` of the same case,
the compiles, the failed case's isolation, the file, and the same sweep on two Dask workers.
The CLI's input errors are refused before anything compiles.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from capjax import cli
from capjax.integrate.status import Status
from capjax.run import run_scene
from capjax.scene import Scene
from capjax.sweep import Vary, sweep

TINY = """
[scene]
name = "tiny"
[shape]
kind = "sphere"
n = 8
[membrane]
law = "skalak"
C = 1.0
[flow]
kind = "extensional"
Ca_f = 0.05
[run]
t_end = 0.75
save_every = 0.25
max_steps = 400
"""
VALUES = [0.05, 0.1, 10.0]  # Ca_f = 10: the capsule blows up, stopped by the volume-drift event
FIELDS = ("r", "y", "deformation", "tension_s", "tension_phi", "pressure_in", "area", "volume", "speed")


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("scene") / "tiny.toml"
    p.write_text(TINY)
    return p


@pytest.fixture(scope="module")
def swept(scene_file, tmp_path_factory):
    """The sweep in this process, in chunks of 2 (the second padded): written to a folder."""
    out = tmp_path_factory.mktemp("out")
    return sweep(Scene.from_toml(scene_file), [Vary("Ca_f", VALUES)], out, batch_size=2)


def test_the_batch_takes_the_serial_runs_steps_and_the_bad_case_stops_alone(swept, scene_file):
    """Case 0 of the batch (with the failing case beside it) against `run_scene` of the same scene:
    the same steps, status and times; states equal to a few ulp. Not bitwise: Ca_f is a compile-time
    constant in `run_scene` and a traced (batched) array here, and XLA rounds the two programs'
    products differently in the last bit (measured: 2.2e-16 in r, y and D, 4e-15 in the tensions
    and pressures, which are derivatives of the shape); the tolerance is 100 eps of each field's scale."""
    ref = run_scene(Scene.from_toml(scene_file))
    ds = swept.dataset
    assert [str(s) for s in swept.status[:2]] == ["end_time", "end_time"]
    assert ref.status == Status.end_time
    assert int(ds.num_steps[0]) == int(ref.dataset.attrs["num_steps"])
    assert float(ds.t_final[0]) == ref.t_final
    n = ref.dataset.sizes["time"]
    np.testing.assert_array_equal(ds.snapshot_time.values[0, :n], ref.dataset.time.values)
    for name in FIELDS:
        a, b = ds[name].values[0, :n], ref.dataset[name].values
        scale = max(1.0, float(np.max(np.abs(b))))
        assert np.max(np.abs(a - b)) <= 100 * np.finfo(float).eps * scale, name
    # the failing case: an event, its own stop time, its last good state, NaN after it
    bad = 2
    assert swept.status[bad] == Status.volume_lost and not swept.ok
    t_bad, last = float(ds.t_final[bad]), int(ds.snapshot_index_final[bad])
    assert 0 < t_bad < 0.75 and ds.snapshot_time.values[bad, last] == t_bad
    assert np.all(np.isfinite(ds.r.values[bad, : last + 1])) and np.all(np.isnan(ds.r.values[bad, last + 1 :]))
    assert np.isnan(ds.snapshot_time.values[bad, last + 1 :]).all()
    # the larger strain rate deforms more (the good cases ran on, unaffected)
    d = swept.final("deformation")
    assert 0 < d[0] < d[1]


def test_one_compile_serves_every_chunk(swept):
    """The vmapped segment and snapshot compile once, in the first chunk (of two); the second
    chunk (a padded one) compiles nothing: the same program for every case."""
    per_chunk = json.loads(swept.dataset.attrs["compiles_per_chunk"])
    assert swept.chunks == 2 and len(per_chunk) == 2
    # the first: the batch's segment and snapshot, and the two scalar ops diffrax evaluates while tracing
    assert 1 <= per_chunk[0] <= 4 and per_chunk[1] == 0, per_chunk


def test_the_file_has_a_case_dimension_with_the_varied_values(swept):
    with xr.open_dataset(swept.path, engine="h5netcdf") as ds:
        ds = ds.load()
    assert swept.path.name == "tiny_sweep.nc"
    assert ds.sizes["case"] == 3 and ds.sizes["time"] == 4 and ds.sizes["node"] == 9
    np.testing.assert_array_equal(ds.Ca_f.values, VALUES)
    np.testing.assert_array_equal(ds.time.values, [0.0, 0.25, 0.5, 0.75])
    assert list(ds.status.values) == ["end_time", "end_time", "volume_lost"]
    assert ds.attrs["status"] == "some_failed" and ds.attrs["cases_failed"] == 1
    assert Scene.from_resolved(ds.attrs["scene"]).flow.Ca_f == 0.05
    np.testing.assert_array_equal(ds.deformation.values, swept.dataset.deformation.values)


def test_two_dask_workers_give_the_in_process_numbers(swept, scene_file):
    """The same chunks on a LocalCluster of 2 worker processes: bitwise the in-process results
    (the same program, compiled per worker or loaded from the shared cache, on the same inputs)."""
    res = sweep(Scene.from_toml(scene_file), [Vary("flow.Ca_f", VALUES)], workers=2, batch_size=2)
    assert [str(s) for s in res.status] == [str(s) for s in swept.status]
    for name in (*FIELDS, "snapshot_time", "t_final", "num_steps"):
        np.testing.assert_array_equal(res.dataset[name].values, swept.dataset[name].values, err_msg=name)
    assert res.dataset.attrs["workers"] == 2


def _cli(capsys, *args) -> tuple[int, str]:
    code = cli.main(["sweep", *map(str, args)])
    cap = capsys.readouterr()
    return code, cap.out + cap.err


def test_the_command_prints_a_line_per_case_exits_3_and_refuses_an_existing_result(swept, scene_file, capsys):
    out = swept.path.parent
    code, text = _cli(capsys, scene_file, "--vary", "Ca_f=0.05,0.1,10", "--out", out, "--batch-size", 2)
    assert code == 2 and "tiny_sweep.nc exists" in text and "--overwrite" in text
    code, text = _cli(capsys, scene_file, "--vary", "Ca_f=0.05,0.1,10", "--out", out, "--batch-size", 2, "--overwrite")
    assert code == 3, text
    lines = [s for s in text.splitlines() if s.startswith("case ")]
    assert len(lines) == 3 and "volume_lost" in lines[2] and "flow.Ca_f = 10" in lines[2]
    assert f"D = {swept.final('deformation')[0]:.6g}" in lines[0]


@pytest.mark.parametrize(
    "vary, message",
    [
        ("Ca_f", "--vary: expected NAME=start:stop:count"),
        ("Ca_f=0:1", "--vary Ca_f: expected start:stop:count"),
        ("Ca_f=0:1:0", "--vary Ca_f: count must be an integer in 1.."),
        ("Ca_f=log:0:1:3", "--vary Ca_f: log spacing needs start and stop > 0"),
        ("Ca_f=0.1,,0.2", "--vary Ca_f: an empty value"),
        ("Ca_f=a,b", "--vary flow.Ca_f: expected a finite number, got 'a'"),
        ("nope=1,2", "--vary nope: unknown parameter"),
        ("flow.nope=1,2", "--vary flow.nope: unknown parameter"),
        ("kind=sphere", "--vary kind: ambiguous, give the table: shape.kind or flow.kind"),
        ("run.t_end=1,2", "--vary run.t_end: [run] is shared by every case"),
        ("electric.Ca_e=1,2", "--vary electric.Ca_e: the scene has no [electric] table"),
        ("Ca_f=0.1,20", "the case flow.Ca_f = 20.0: flow.Ca_f: got 20; valid range is [-10, 10]"),
        ("flow.viscosity_ratio=1,2", "--vary flow.viscosity_ratio: the values 1.0 and 2.0 give models that differ"),
        ("membrane.kappa_b=0,0.01", "--vary membrane.kappa_b: the values 0.0 and 0.01 give models that differ"),
        ("shape.n=8,10", "--vary shape.n: the values 8 and 10 give models that differ in model.plan"),
        ("flow.kind=extensional,quiescent", "--vary flow.kind: the values 'extensional' and 'quiescent'"),
    ],
)
def test_bad_vary_exits_2_naming_the_parameter(scene_file, capsys, tmp_path, vary, message):
    code, text = _cli(capsys, scene_file, "--vary", vary, "--out", tmp_path)
    assert code == 2 and message in text, text
    assert not (tmp_path / "tiny_sweep.nc").exists()


def test_vary_forms_and_the_outer_product():
    assert Vary.parse("Ca_f=0.1:0.3:3").values == pytest.approx((0.1, 0.2, 0.3), rel=1e-15)
    assert Vary.parse("Ca_f=log:0.01:1:3").values == pytest.approx((0.01, 0.1, 1.0), rel=1e-15)
    assert Vary.parse("Ca_f=0.01:1:3", log=True).values == pytest.approx((0.01, 0.1, 1.0), rel=1e-15)
    from capjax.sweep import cases

    got = cases(Scene.from_dict({"shape": {"n": 8}}), [Vary("Ca_f", [0.1, 0.2]), Vary("membrane.C", [1, 10])])
    assert [c.values for c in got] == [
        (("flow.Ca_f", 0.1), ("membrane.C", 1.0)),
        (("flow.Ca_f", 0.1), ("membrane.C", 10.0)),
        (("flow.Ca_f", 0.2), ("membrane.C", 1.0)),
        (("flow.Ca_f", 0.2), ("membrane.C", 10.0)),
    ]
    assert math.isclose(got[3].scene(Scene()).membrane.C, 10.0)


class _EntryPoint:
    def __init__(self, fn):
        self.fn, self.value, self.name = fn, "stub:steady_sweep", "stub"

    def load(self):
        return self.fn


def test_steady_dispatches_to_the_capjax_steady_entry_point(scene_file, capsys, tmp_path, monkeypatch):
    import importlib.metadata

    calls = []

    def steady_sweep(scene, vary, out, *, overwrite, progress):
        calls.append((scene.name, {k: list(v) for k, v in vary.items()}, out, overwrite, progress))
        return 3

    monkeypatch.setattr(
        importlib.metadata,
        "entry_points",
        lambda group: [_EntryPoint(steady_sweep)] if group == "capjax.steady" else [],
    )
    code, _ = _cli(capsys, scene_file, "--steady", "--vary", "Ca_f=0.1:0.2:3", "--out", tmp_path, "--no-progress")
    assert code == 3
    assert calls == [("tiny", {"flow.Ca_f": pytest.approx([0.1, 0.15, 0.2])}, tmp_path, False, False)]
    code, text = _cli(capsys, scene_file, "--steady", "--vary", "Ca_f=0.1,0.2", "--workers", "2")
    assert code == 2 and "--steady traces one branch" in text
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group: [])
    code, text = _cli(capsys, scene_file, "--steady", "--vary", "Ca_f=0.1,0.2", "--out", tmp_path)
    assert code == 2 and "--steady: no steady-state continuation is installed" in text


def test_steady_reaches_the_installed_continuation(scene_file, capsys, tmp_path):
    """The installed entry point is `inverse.continuation.steady_sweep`; it is called (and refuses an
    existing branch file before it computes anything)."""
    from importlib.metadata import entry_points

    from inverse.continuation import steady_sweep

    (ep,) = [e for e in entry_points(group="capjax.steady") if e.name == "inverse"]
    assert ep.load() is steady_sweep
    (tmp_path / "tiny_branch.nc").write_text("")
    code, text = _cli(capsys, scene_file, "--steady", "--vary", "Ca_f=0.01:0.03:3", "--out", tmp_path)
    assert code == 2 and "tiny_branch.nc exists" in text
