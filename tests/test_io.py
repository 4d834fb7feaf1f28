"""Incremental NetCDF output, resume, the generic dataset writer, atomic writes.

The runs use one small scene (a drop at N = 16 in biaxial compression, which
stays smooth, though under-resolved, until its poles meet near t = 3.2), so that every run in this file
and in test_cli.py shares one compiled segment function (about 20 s to compile
on two cores; each run after it takes about a second).
"""

import dataclasses
import json
import math
import re

import equinox as eqx
import numpy as np
import pytest
import xarray as xr
from jaxtyping import Array

import capjax
from capjax import run as run_mod
from capjax.diagnostics import Snapshot
from capjax.io import netcdf
from capjax.scene import Scene

DROP = {
    "scene": {"name": "drop"},
    "shape": {"kind": "evans_fung", "n": 16},
    "membrane": {"law": "drop", "tension": 0.2},
    "flow": {"Ca_f": -0.5},
    "run": {"t_end": 2.0, "save_every": 0.5, "volume_limit": 0.5},
}
# (volume_limit: at N = 16 this drop's volume drifts by 22 % by t = 2; these are tests of the
# output, not of the physics, so the default 5 % stop is relaxed)


class Stop(Exception):
    pass


def _stop_after(k):
    def hook(segment, t):
        if segment == k:
            raise Stop

    return hook


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """An uninterrupted run, with its result file."""
    out = tmp_path_factory.mktemp("full")
    return run_mod.run_scene(Scene.from_dict(DROP), out)


def test_run_writes_a_file_plain_xarray_opens_with_the_resolved_scene(full):
    assert full.status == "end_time" and full.ok
    with xr.open_dataset(full.path) as ds:  # plain xarray, default engine
        np.testing.assert_allclose(ds["time"].values, [0.0, 0.5, 1.0, 1.5, 2.0])
        for f in dataclasses.fields(Snapshot):  # every Snapshot field a flow scene has, whatever it is now
            assert (f.name in ds) == (f.default is not None), f.name
        assert ds["r"].dims == ("time", "node") and ds["deformation"].dims == ("time",)
        assert ds["tension_s"].attrs["long_name"] == "meridional tension T_s"
        assert ds["segment_steps"].values[1:].min() >= 1
        attrs = dict(ds.attrs)
    scene = Scene.from_resolved(attrs["scene"])
    assert scene == Scene.from_dict(DROP)
    assert json.loads(attrs["scene"])["nondimensional"]["Ca_f"] == -0.5
    assert attrs["capjax_version"] == capjax.__version__
    assert attrs["status"] == "end_time" and "end time" in attrs["diagnosis"]
    assert attrs["num_steps"] > 0 and attrs["num_vector_field_evaluations"] > 7 * attrs["num_steps"]
    # run.solver = "auto" (the default): a drop of tension 0.2 at N = 16 is not stiff, and the estimate is kept
    assert attrs["solver"] == "tsit5" and 0 < attrs["stiffness_spectral_radius"] < 3.0 / 0.1
    assert attrs["segments"] == 4 and attrs["wall_time_s"] > 0
    assert 0 < attrs["error_estimate_spectral_tail"] < 1  # N = 16 under-resolves the flattened drop: ~0.2
    # the drop flattens: D < 0 and growing in size
    d = full.dataset["deformation"].values
    assert np.all(np.diff(d[:3]) < 0)


def test_the_segment_function_compiles_once(full, tmp_path):
    assert full.segments == 4
    assert full.compiles_after_first_segment == 0
    again = run_mod.run_scene(Scene.from_dict(DROP).replace(run={"t_end": 2.5, "save_every": 0.25}), tmp_path)
    assert again.segments == 10 and again.compiles == 0 and again.dataset.attrs["compiles"] == 0


def test_interrupted_run_resumed_gives_the_same_final_state(full, tmp_path):
    scene = Scene.from_dict(DROP)
    with pytest.raises(Stop):
        run_mod.run_scene(scene, tmp_path, on_segment=_stop_after(2))
    with xr.open_dataset(tmp_path / "drop.nc") as ds:  # everything computed so far is on disk
        assert ds.attrs["status"] == "interrupted" and "--resume" in ds.attrs["diagnosis"]
        np.testing.assert_allclose(ds["time"].values, [0.0, 0.5, 1.0])
    res = run_mod.run_scene(scene, tmp_path, resume=True)
    assert res.status == "end_time" and res.segments == 2
    a, b = full.dataset, res.dataset
    np.testing.assert_array_equal(a["time"].values, b["time"].values)
    # Each segment is a pure function of (state, t0, t1) and the state is stored in float64,
    # so the resumed run takes exactly the steps of the uninterrupted one: we expect bitwise
    # equality (measured: 0.0) and allow only for round-off.
    for v in ("r", "y", "deformation", "tension_s"):
        np.testing.assert_allclose(b[v].values, a[v].values, rtol=0, atol=1e-13)
    assert b.attrs["num_steps"] == a.attrs["num_steps"] and b.attrs["segments"] == 4


def test_the_file_on_disk_grows_as_the_run_goes(tmp_path):
    seen = []

    def look(segment, t):  # the file between segments, as another process would see it
        with xr.open_dataset(tmp_path / "drop.nc") as ds:
            seen.append((ds.attrs["status"], ds.sizes["time"], float(ds["time"].values[-1])))

    run_mod.run_scene(Scene.from_dict(DROP), tmp_path, on_segment=look, io_fraction=math.inf)
    assert seen == [("running", 2, 0.5), ("running", 3, 1.0), ("running", 4, 1.5), ("running", 5, 2.0)]


def test_progress_bar_reports_simulated_time(tmp_path, capsys):
    run_mod.run_scene(Scene.from_dict(DROP), tmp_path, progress=True)
    err = capsys.readouterr().err
    assert "drop:" in err and "t=2/2" in err and "steps=" in err


def test_resume_extends_a_finished_run_or_refuses_a_changed_scene(full, tmp_path):
    scene = Scene.from_dict(DROP).replace(run={"t_end": 1.5})
    run_mod.run_scene(scene, tmp_path)
    done = run_mod.run_scene(scene, tmp_path, resume=True)  # nothing left to do
    assert done.segments == 0 and done.status == "end_time"
    longer = run_mod.run_scene(scene.replace(run={"t_end": 2.0}), tmp_path, resume=True)
    assert longer.segments == 1 and longer.dataset["time"].values[-1] == 2.0
    with pytest.raises(ValueError, match="differs from the one in the result file in Ca_f"):
        run_mod.run_scene(scene.replace(flow={"Ca_f": -0.4}), tmp_path, resume=True)
    with pytest.raises(ValueError, match="no such result file"):
        run_mod.run_scene(scene, tmp_path / "elsewhere", resume=True)


class _FakeSnapshot(eqx.Module):
    r: Array
    y: Array
    pressure_in: Array
    brand_new: Array
    spectrum: Array


def test_writer_takes_every_snapshot_field_by_its_shape(tmp_path):
    k, n1 = 3, 9
    snaps = _FakeSnapshot(
        r=np.ones((k, n1)),
        y=np.zeros((k, n1)),
        pressure_in=np.arange(k * n1, dtype=float).reshape(k, n1),
        brand_new=np.arange(k, dtype=float),
        spectrum=np.ones((k, 4)),
    )
    scales = {"a": 5e-6, "E_s": 6.1e-6, "t_H": 1.3e-3}
    ds = netcdf.to_dataset(
        np.array([0.0, 1.0, np.inf]), snaps, {"scene": {"x": 1}, "flag": True, "none": None}, scales=scales
    )
    assert ds.sizes["time"] == 2  # the +inf padding is dropped
    assert ds["pressure_in"].dims == ("time", "node")
    assert ds["brand_new"].dims == ("time",) and ds["brand_new"].attrs["long_name"] == "brand new"
    assert ds["spectrum"].dims == ("time", "spectrum_dim1")
    assert ds["pressure_in"].attrs["long_name"].startswith("pressure inside")
    assert (
        math.isclose(ds["pressure_in"].attrs["si_factor"], 6.1e-6 / 5e-6)
        and ds["pressure_in"].attrs["si_units"] == "Pa"
    )
    assert math.isclose(ds["time"].attrs["si_factor"], 1.3e-3)
    path = tmp_path / "x.nc"
    netcdf.write(ds, path)
    with xr.open_dataset(path) as back:
        np.testing.assert_array_equal(back["pressure_in"].values, snaps.pressure_in[:2])
        assert json.loads(back.attrs["scene"]) == {"x": 1} and back.attrs["flag"] == 1


def test_write_is_atomic(tmp_path, monkeypatch):
    ds = netcdf.from_columns(np.array([0.0]), {"r": np.ones((1, 5)), "y": np.zeros((1, 5))}, {"status": "old"})
    path = tmp_path / "x.nc"
    netcdf.write(ds, path)

    def broken(self, target, *a, **kw):
        open(target, "wb").write(b"half a file")
        raise OSError("disk full")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", broken)
    with pytest.raises(OSError):
        netcdf.write(ds.assign_attrs(status="new"), path)
    monkeypatch.undo()
    assert netcdf.load(path).attrs["status"] == "old"  # the old file is intact
    assert [p.name for p in tmp_path.iterdir()] == ["x.nc"]  # no temporary left behind


def _result(path, status="old", scene="{}"):
    """A small stand-in result file (r, y over time) with the given `status` and `scene` attributes."""
    ds = netcdf.from_columns(
        np.arange(3.0), {"r": np.ones((3, 5)), "y": np.zeros((3, 5))}, {"status": status, "scene": scene}
    )
    netcdf.write(ds, path)
    return path.read_bytes()


def test_load_refuses_corrupted_and_foreign_files_by_name(tmp_path, capsys):
    # issue 17: random bytes, an empty or truncated file, flipped bytes (h5py and h5netcdf then raise
    # KeyError, RuntimeError, OSError; h5netcdf's half-made File warned as it was collected), a
    # NetCDF file that is not a capjax result, a folder: a ValueError naming the file, nothing else
    good = _result(tmp_path / "good.nc")
    rng = np.random.default_rng(0)
    files = {"random.nc": rng.bytes(4000), "empty.nc": b"", "truncated.nc": good[: len(good) // 2]}
    for k in range(40):
        bad = np.frombuffer(good, np.uint8).copy()
        bad[rng.integers(0, bad.size, 4)] = rng.integers(0, 256, 4)
        files[f"flipped{k}.nc"] = bad.tobytes()
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
        try:
            netcdf.load(tmp_path / name, needs=("r", "y"))
        except ValueError as e:
            assert str(e).startswith(str(tmp_path / name)), e
    for k in ("random", "empty", "truncated"):
        with pytest.raises(ValueError, match="cannot read it as NetCDF-4"):
            netcdf.load(tmp_path / f"{k}.nc")
    xr.Dataset({"x": ("a", np.arange(3.0))}).to_netcdf(tmp_path / "other.nc", engine="h5netcdf")
    with pytest.raises(ValueError, match=r"other.nc: not a capjax result \(no r, y\)"):
        netcdf.load(tmp_path / "other.nc", needs=("r", "y"))
    with pytest.raises(ValueError, match="a folder"):
        netcdf.load(tmp_path)
    assert capsys.readouterr().err == ""


def test_a_result_that_cannot_be_resumed_is_refused_before_compiling(tmp_path):
    # issue 17: a scene attribute that is no capjax scene, an unknown status (before: a KeyError traceback)
    scene = Scene.from_dict(DROP)
    for attrs, fragment in [
        ({"scene": '{"x": 1}'}, "--resume: cannot read the scene of the result file"),
        ({"scene": "not json"}, "--resume: cannot read the scene of the result file"),
        ({"scene": scene.to_json(), "status": "dancing"}, "--resume: the result file's status 'dancing'"),
    ]:
        _result(tmp_path / "drop.nc", **attrs)
        with pytest.raises(ValueError, match=re.escape(fragment)):
            run_mod.run_scene(scene, tmp_path, resume=True)


def test_an_existing_result_is_kept_until_the_first_segment(tmp_path, monkeypatch):
    # issue 17: a run over an existing file that fails before its first segment leaves the file as
    # it was (before: replaced by the rest state as soon as the run started)
    old = _result(tmp_path / "drop.nc")

    def fails(*args, **kwargs):
        raise Stop

    monkeypatch.setattr(run_mod, "_integrate_segment", fails)
    with pytest.raises(Stop):
        run_mod.run_scene(Scene.from_dict(DROP), tmp_path)
    assert (tmp_path / "drop.nc").read_bytes() == old and [p.name for p in tmp_path.iterdir()] == ["drop.nc"]


def test_the_output_folder_is_checked_before_compiling(tmp_path, monkeypatch):
    scene = Scene.from_dict(DROP)
    (tmp_path / "file").write_text("")
    for out, fragment in [
        (tmp_path / "file", "--out: " + str(tmp_path / "file") + " is a file, not a folder"),
        (tmp_path / "file" / "sub", "--out: cannot make the folder"),
    ]:
        with pytest.raises(ValueError, match=re.escape(fragment)):
            run_mod.run_scene(scene, out)

    def refused(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr("tempfile.TemporaryFile", refused)
    with pytest.raises(ValueError, match=re.escape(f"--out: cannot write in {tmp_path} (Permission denied)")):
        run_mod.run_scene(scene, tmp_path)


def test_a_failed_write_names_the_file(tmp_path, monkeypatch):
    def full(self, target, *a, **kw):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", full)
    ds = netcdf.from_columns(np.array([0.0]), {"r": np.ones((1, 5)), "y": np.zeros((1, 5))}, {})
    with pytest.raises(OSError) as e:
        netcdf.write(ds, tmp_path / "x.nc")
    assert e.value.filename == str(tmp_path / "x.nc") and "No space left" in str(e.value.strerror)


def test_a_flow_grid_that_cannot_be_drawn_is_refused_before_evaluating():
    from capjax.io.streamlines import flow_on_grid

    model = capjax.CapsuleModel  # never reached: the grid is checked first
    for kw, fragment in [
        ({"shape": (1, 5)}, "shape[0] (n_y): must be an integer in [2, 2000], got 1"),
        ({"shape": (10**6, 5)}, "shape[0] (n_y): must be an integer in [2, 2000]"),
        ({"extent": (1.0, -1.0, 2.0)}, "extent: need y_min < y_max and r_max > 0"),
        ({"extent": (-1.0, 1.0, math.nan)}, "extent[2]: got NaN"),
    ]:
        with pytest.raises(ValueError, match=re.escape(fragment)):
            flow_on_grid(model, None, **kw)
