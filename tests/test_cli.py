"""The command line: run, plot, info, exit codes, and what they write.

In-process through typer's CliRunner, so the runs share test_io's compiled
segment function (same drop scene); one subprocess test checks the installed
entry point.
"""

import shutil
import subprocess
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from capjax import cli
from capjax.io import figures, netcdf

EXAMPLES = Path(__file__).parent.parent / "examples"
DROP = """
[scene]
name = "drop"
[shape]
kind = "evans_fung"
n = 16
[membrane]
law = "drop"
tension = 0.2
[flow]
Ca_f = -0.5
[run]
t_end = {t_end}
save_every = 0.5
volume_limit = 0.5  # under-resolved at N = 16: the volume drifts by more than the default 5 %
"""
runner = CliRunner()


def _invoke(*args):
    return runner.invoke(cli.app, [str(a) for a in args])


def _scene(tmp_path, t_end=1.0):
    p = tmp_path / "drop.toml"
    p.write_text(DROP.format(t_end=t_end))
    return p


def _png_ok(path):
    assert path.exists() and path.stat().st_size > 10_000
    return mpimg.imread(path).shape


def test_run_writes_the_result_and_the_shape_figure(tmp_path):
    res = _invoke("run", _scene(tmp_path), "--out", tmp_path / "out", "--no-progress")
    assert res.exit_code == 0, res.output
    assert "status: end_time" in res.output and "after the first segment 0" in res.output
    nc, png = tmp_path / "out" / "drop.nc", tmp_path / "out" / "drop.png"
    assert f"wrote {nc}" in res.output
    with xr.open_dataset(nc) as ds:
        np.testing.assert_allclose(ds["time"].values, [0.0, 0.5, 1.0])
        for v in (
            "r",
            "y",
            "arc_length",
            "tension_s",
            "tension_phi",
            "tension_mean",
            "deformation",
            "area_change_percent",
            "volume_drift",
            "spectral_tail",
        ):
            assert v in ds and np.all(np.isfinite(ds[v].values)), v
        assert ds.attrs["status"] == "end_time" and '"law": "drop"' in ds.attrs["scene"]
    _png_ok(png)


def test_run_resume_continues_a_run_with_a_later_end_time(tmp_path):
    out = tmp_path / "out"
    assert _invoke("run", _scene(tmp_path, 1.0), "--out", out, "--no-figure").exit_code == 0
    assert not (out / "drop.png").exists()
    res = _invoke("run", _scene(tmp_path, 2.0), "--out", out, "--no-figure", "--resume")
    assert res.exit_code == 0, res.output
    assert "segments = 2" in res.output
    np.testing.assert_allclose(netcdf.load(out / "drop.nc")["time"].values, [0, 0.5, 1.0, 1.5, 2.0])
    bad = _invoke("run", _scene(tmp_path, 2.0), "--out", tmp_path / "none", "--resume")
    assert bad.exit_code == 2 and "no such result file" in bad.output


def test_numerical_failure_exits_3_and_keeps_the_partial_result(tmp_path):
    res = _invoke("run", _scene(tmp_path, 50.0), "--out", tmp_path, "--no-figure")
    assert res.exit_code == 3, res.output
    assert "status: poles_merging" in res.output and "poles approached" in res.output
    ds = netcdf.load(tmp_path / "drop.nc")
    assert ds.attrs["status"] == "poles_merging"
    assert 2 <= ds.sizes["time"] and ds["time"].values[-1] < 50.0
    assert np.all(np.isfinite(ds["r"].values))


def test_bad_input_exits_2_naming_the_field(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('[physical]\nradius = "5 s"\n')
    for cmd in ("run", "info"):
        res = _invoke(cmd, p)
        assert res.exit_code == 2
        assert "physical.radius" in res.output and "[length]" in res.output
    assert _invoke("run", tmp_path / "missing.toml").exit_code == 2
    assert _invoke("run", _scene(tmp_path), "--n", "7").exit_code == 2


def test_info_prints_groups_and_time_scales():
    res = _invoke("info", EXAMPLES / "rbc_extensional_physical.toml")
    assert res.exit_code == 0, res.output
    out = res.output
    assert "flow.Ca_f                0.0983607    = mu_out a strain_rate / E_s" in out
    assert "membrane.kappa_b" in out and "= kappa_b / (a^2 E_s)" in out
    assert "t_H = mu a / E_s (time unit)" in out and "= 0.001311 s" in out
    assert "run.t_end" in out and "= 0.13 s" in out
    assert "radius                   5 um" in out
    plain = _invoke("info", EXAMPLES / "discocyte_extensional.toml").output
    assert "flow.Ca_f                0.1          given" in plain and "1 / strain rate = t_H / |Ca_f|" in plain
    assert "electric" not in plain and "t_e =" not in plain  # a flow scene says nothing of fields
    # an electric scene: its groups, the time unit t_e and the electric time scales
    dc = _invoke("info", EXAMPLES / "dc_sigma0.1_Ca0.02.toml").output
    for text in (
        "DC electric field",
        "electric.Ca_e            0.02         given",
        "electric.sigma_r         0.1",
        "time scales (time unit t_e",
        "t_cap = Cm (1/2 + 1/sigma_r) t_e (paper 2.3)          525 t_e",
        "t_MW = (2 + eps_r)/(2 + sigma_r) t_e",
    ):
        assert text in dc, text


def _fake_dataset(pressure: bool, vm: bool = False):
    k, n1 = 4, 17
    th = np.linspace(0, np.pi, n1)
    cols = {
        "r": np.stack([np.sin(th)] * k),
        "y": np.stack([(1 + 0.1 * i) * np.cos(th) for i in range(k)]),
        "arc_length": np.stack([th] * k),
        "tension_s": np.stack([0.1 * i * np.cos(th) for i in range(k)]),
        "tension_phi": np.zeros((k, n1)),
        "tension_mean": np.zeros((k, n1)),
        "deformation": np.linspace(0, 0.1, k),
        "area_change_percent": np.linspace(0, 2, k),
    }
    if pressure:
        cols |= {"pressure_in": np.ones((k, n1)), "pressure_out": np.stack([np.cos(th)] * k)}
    if vm:
        cols |= {"transmembrane_potential": np.stack([1.5 * np.cos(th) * (1 - np.exp(-i)) for i in range(k)])}
    return netcdf.from_columns(np.arange(k, dtype=float), cols, {"status": "end_time"})


def test_plot_writes_the_summary_figure_with_pressure_when_present(tmp_path):
    heights = {}
    for pressure in (False, True):
        nc = tmp_path / f"p{int(pressure)}.nc"
        netcdf.write(_fake_dataset(pressure), nc)
        res = _invoke("plot", nc, "--times", "1,3")
        assert res.exit_code == 0, res.output
        png = tmp_path / f"p{int(pressure)}_summary.png"
        assert f"wrote {png}" in res.output
        heights[pressure] = _png_ok(png)[0]
    assert heights[True] > 1.3 * heights[False]  # the extra row of pressure panels
    nc = tmp_path / "vm.nc"
    netcdf.write(_fake_dataset(True, vm=True), nc)
    assert _invoke("plot", nc).exit_code == 0
    assert _png_ok(tmp_path / "vm_summary.png")[0] > 1.2 * heights[True]  # and one of V_m panels
    res = _invoke("plot", tmp_path / "p0.nc", "--out", tmp_path / "s.png", "--shapes-only")
    assert res.exit_code == 0 and _png_ok(tmp_path / "s.png")
    assert figures.time_indices(_fake_dataset(False), [0.9, 3.2]) == [1, 3]
    assert _invoke("plot", tmp_path / "nothing.nc").exit_code == 2
    assert _invoke("plot", tmp_path / "p0.nc", "--times", "a,b").exit_code == 2


def test_help_and_the_installed_entry_point(tmp_path):
    res = _invoke("--help")
    assert res.exit_code == 0 and all(c in res.output for c in ("run", "plot", "info", "Exit codes"))
    run_help = _invoke("run", "--help").output
    for opt in ("--out", "--n", "--progress / --no-progress", "--figure / --no-figure", "--resume"):
        assert opt in run_help
    assert cli.main(["info", str(EXAMPLES / "discocyte_extensional.toml")]) == 0
    assert cli.main(["info", str(tmp_path / "missing.toml")]) == 2
    exe = shutil.which("capjax") or pytest.skip("capjax entry point not installed")
    p = subprocess.run(
        [exe, "info", str(EXAMPLES / "discocyte_extensional.toml")], capture_output=True, text=True, timeout=120
    )
    assert p.returncode == 0 and "flow.Ca_f" in p.stdout
