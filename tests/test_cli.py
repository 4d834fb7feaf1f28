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
    # issue 17: the finished result is refused, not replaced, without --resume or --overwrite
    done = (out / "drop.nc").read_bytes()
    again = _invoke("run", _scene(tmp_path, 1.0), "--out", out, "--no-figure")
    assert again.exit_code == 2 and (out / "drop.nc").read_bytes() == done
    assert f"{out / 'drop.nc'} exists: continue it with --resume or replace it with --overwrite" in again.output
    res = _invoke("run", _scene(tmp_path, 2.0), "--out", out, "--no-figure", "--resume")
    assert res.exit_code == 0, res.output
    assert "segments = 2" in res.output
    np.testing.assert_allclose(netcdf.load(out / "drop.nc")["time"].values, [0, 0.5, 1.0, 1.5, 2.0])
    bad = _invoke("run", _scene(tmp_path, 2.0), "--out", tmp_path / "none", "--resume")
    assert bad.exit_code == 2 and "no such result file" in bad.output
    # --overwrite replaces it (here with the shorter run)
    res = _invoke("run", _scene(tmp_path, 1.0), "--out", out, "--no-figure", "--overwrite")
    assert res.exit_code == 0, res.output
    np.testing.assert_allclose(netcdf.load(out / "drop.nc")["time"].values, [0, 0.5, 1.0])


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
    assert res.exit_code == 0 and all(c in res.output for c in ("run", "plot", "info", "Exit codes", "--debug"))
    run_help = _invoke("run", "--help").output
    for opt in ("--out", "--n", "--progress / --no-progress", "--figure / --no-figure", "--resume", "--overwrite"):
        assert opt in run_help
    assert cli.main(["info", str(EXAMPLES / "discocyte_extensional.toml")]) == 0
    assert cli.main(["info", str(tmp_path / "missing.toml")]) == 2
    exe = shutil.which("capjax") or pytest.skip("capjax entry point not installed")
    p = subprocess.run(
        [exe, "info", str(EXAMPLES / "discocyte_extensional.toml")], capture_output=True, text=True, timeout=120
    )
    assert p.returncode == 0 and "flow.Ca_f" in p.stdout


# --------------------------------------------------------------------------------------------
# issue 17: every ordinary mistake is one line and exit 2 before anything compiles; an existing
# result is never replaced by accident; an unexpected error is one line (a traceback with --debug)


def test_an_existing_result_or_figure_is_refused_and_the_flags_exclude_each_other(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "drop.png").write_bytes(b"a figure")
    res = _invoke("run", _scene(tmp_path), "--out", out)
    assert res.exit_code == 2 and f"{out / 'drop.png'} exists: continue it with --resume" in res.output
    both = _invoke("run", _scene(tmp_path), "--out", out, "--resume", "--overwrite")
    assert both.exit_code == 2 and "give one of them" in both.output
    assert (out / "drop.png").read_bytes() == b"a figure" and [p.name for p in out.iterdir()] == ["drop.png"]
    (out / "drop.nc").mkdir()
    res = _invoke("run", _scene(tmp_path), "--out", out, "--overwrite")
    assert res.exit_code == 2 and f"{out / 'drop.nc'} is not a file, and the output is written there" in res.output


def test_an_interrupted_overwrite_before_the_first_segment_keeps_the_old_result(tmp_path, monkeypatch):
    from capjax import run as run_mod

    out = tmp_path / "out"
    out.mkdir()
    netcdf.write(_fake_dataset(False), out / "drop.nc")
    old = (out / "drop.nc").read_bytes()

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(run_mod, "_integrate_segment", interrupt)
    res = _invoke("run", _scene(tmp_path), "--out", out, "--overwrite", "--no-progress")
    assert res.exit_code == 130
    assert f"interrupted before the first segment; {out / 'drop.nc'} is as it was" in res.output
    assert (out / "drop.nc").read_bytes() == old


def test_bad_files_and_options_of_run_and_info_exit_2_before_compiling(tmp_path):
    (tmp_path / "file").write_text("")
    (tmp_path / "empty.toml").write_text("")
    contour = tmp_path / "contour.toml"
    contour.write_text('[shape]\nkind = "contour"\nfile = "nope.txt"\n')
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "drop.nc").write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(500))
    for args, fragment in [
        (("run", contour), f"shape.file: {tmp_path / 'nope.txt'}: no such file"),
        (("info", contour), f"shape.file: {tmp_path / 'nope.txt'}: no such file"),
        (("run", tmp_path / "empty.toml"), "empty.toml: no tables"),
        (("info", tmp_path / "empty.toml"), "empty.toml: no tables"),
        (("run", _scene(tmp_path), "--out", tmp_path / "file"), "--out: " + str(tmp_path / "file") + " is a file"),
        (("run", _scene(tmp_path), "--out", tmp_path / "file" / "x"), "--out: cannot make the folder"),
        (("run", _scene(tmp_path), "--out", junk, "--resume"), f"{junk / 'drop.nc'}: cannot read it as NetCDF-4"),
    ]:
        res = _invoke(*args)
        assert res.exit_code == 2 and res.output.startswith("capjax: error: ") and fragment in res.output, (
            args,
            res.output,
        )


def test_plot_checks_the_file_the_figure_path_and_the_times_before_drawing(tmp_path, monkeypatch):
    nc = tmp_path / "r.nc"
    netcdf.write(_fake_dataset(False), nc)
    (tmp_path / "empty.nc").write_bytes(b"")
    (tmp_path / "random.nc").write_bytes(np.random.default_rng(1).bytes(3000))
    (tmp_path / "truncated.nc").write_bytes(nc.read_bytes()[:2000])
    xr.Dataset({"x": ("a", np.arange(3.0))}).to_netcdf(tmp_path / "other.nc", engine="h5netcdf")

    def drawn(*args, **kwargs):
        raise AssertionError("drew a figure before checking its input")

    monkeypatch.setattr(figures, "summary_figure", drawn)
    for args, fragment in [
        ((tmp_path / "empty.nc",), "empty.nc: cannot read it as NetCDF-4"),
        ((tmp_path / "random.nc",), "random.nc: cannot read it as NetCDF-4"),
        ((tmp_path / "truncated.nc",), "truncated.nc: cannot read it as NetCDF-4"),
        ((tmp_path / "other.nc",), "other.nc: not a capjax result (no r, y)"),
        ((nc, "--out", tmp_path / "none" / "f.png"), f"--out: {tmp_path / 'none' / 'f.png'}: no folder"),
        ((nc, "--out", tmp_path / "f.xyz"), "unknown figure format .xyz; one of"),
        ((nc, "--out", tmp_path / "f"), "unknown figure format (no extension)"),
        ((nc, "--out", tmp_path), f"--out: {tmp_path} is a folder"),
        ((nc, "--times", "1,x"), "--times: expected numbers separated by commas, got '1,x'"),
        ((nc, "--times", "7"), "--times: 7 is outside the stored times [0, 3] t_H"),
        ((nc, "--times", "nan"), "--times: nan is outside the stored times"),
        ((nc, "--times", ",".join(["1"] * 13)), "--times: at most 12 times, got 13"),
    ]:
        res = _invoke("plot", *args)
        assert res.exit_code == 2 and res.output.startswith("capjax: error: ") and fragment in res.output, (
            args,
            res.output,
        )


def test_plot_draws_what_the_file_has(tmp_path):
    # issue 17: a result without the tensions (before: a KeyError traceback) gets the panels it can
    nc = tmp_path / "thin.nc"
    netcdf.write(_fake_dataset(False).drop_vars(["tension_s", "tension_phi", "tension_mean"]), nc)
    res = _invoke("plot", nc, "--out", tmp_path / "thin.pdf")
    assert res.exit_code == 0 and (tmp_path / "thin.pdf").read_bytes().startswith(b"%PDF")
    netcdf.write(_fake_dataset(False)[["r", "y"]], nc)
    assert _invoke("plot", nc).exit_code == 0 and _png_ok(tmp_path / "thin_summary.png")


def test_main_turns_unexpected_errors_into_one_line_and_debug_shows_the_traceback(tmp_path, monkeypatch, capsys):
    from capjax import info

    scene = str(EXAMPLES / "discocyte_extensional.toml")

    def broken(*args, **kwargs):
        raise RuntimeError("a bug\non two lines")

    assert cli.main(["run"]) == 2  # a usage error is one line too
    assert capsys.readouterr().err == "capjax: error: Missing argument 'SCENE'. (see capjax run --help)\n"
    monkeypatch.setattr(info, "report", broken)
    assert cli.main(["info", scene]) == 1
    err = capsys.readouterr().err
    assert err == (
        "capjax: internal error: RuntimeError: a bug on two lines "
        "(rerun with --debug for the traceback; please report it)\n"
    )
    with pytest.raises(RuntimeError, match="a bug"):
        cli.main(["--debug", "info", scene])
    monkeypatch.setenv("CAPJAX_DEBUG", "1")
    with pytest.raises(RuntimeError, match="a bug"):
        cli.main(["info", scene])
    monkeypatch.delenv("CAPJAX_DEBUG")

    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device", "out/x.nc")

    monkeypatch.setattr(info, "report", disk_full)
    assert cli.main(["info", scene]) == 2
    assert capsys.readouterr().err == "capjax: error: out/x.nc: No space left on device\n"

    # a command another package registers (as `inverse` does `fit` and `design`) is covered too
    @cli.app.command("broken")
    def _broken():
        broken()

    try:
        assert cli.main(["broken"]) == 1 and "internal error: RuntimeError" in capsys.readouterr().err
    finally:
        cli.app.registered_commands.pop()
