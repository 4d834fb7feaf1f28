"""inverse/design.py (stiffness design), the `capjax fit` and `capjax design` commands, and the
fit report writers.

The design tests share one compiled Levenberg–Marquardt solve (both objectives use the same
residual function, N = 12 sphere, C fixed) and one compiled forward check; the CLI design test
builds the same scene and reuses both. Compilation dominates: about 1-2 minutes on two shared
cores. The end-to-end `capjax fit` runs compile the fit (another 1-2 minutes) and are slow."""

import csv
import json
import math
import warnings
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from typer.testing import CliRunner

import inverse
from capjax import cli
from capjax.geometry import shapes
from inverse import conditions, design_check, report
from inverse import design as D
from inverse import observe as O

EXAMPLES = Path(__file__).parent.parent / "examples"
CONTOUR = EXAMPLES / "observed_contour_sphere_Ca0.02_C1.csv"
PIXELS = EXAMPLES / "observed_contour_sphere_pixels.csv"
TRANSIENT = EXAMPLES / "observed_transient_sphere_Ca0.02_C1.csv"
# the example files' noise and forcing (water, 100/s) and the fits' resolution
FIT_ARGS = ("--sigma-edge", 0.02, "--viscosity", 1e-3, "--strain-rate", 100, "--n", 12)
runner = CliRunner()

# forward check accuracy: it stops at max |dx/dt| < steady_tol = 1e-5 (a/t_H); the slowest
# relaxation time of the steady shape is below ~100 t_H (85 t_H at Ca_f = 0.02, N = 16:
# docs/method/inverse.md), so its state, and D, is within ~1e-5 x 100 = 1e-3 of the steady state.
FORWARD_D_TOL = 1e-3
# the tension error follows the shape error: 1e-3 in D at D ~ 0.1 is 1 % of the deformation,
# so 1 % of the deformation-induced part of the tension at most (measured: 3e-4)
FORWARD_T_REL_TOL = 1e-2


def _invoke(*args):
    return runner.invoke(cli.app, [str(a) for a in args])


@pytest.fixture(scope="module")
def scene():
    # exactly what `capjax design --n 12` builds, so the CLI test reuses the compiled solves
    return inverse.ExtensionalFlowScene.create("sphere", n=12, viscosity_ratio=1.0, bending=None)


@pytest.fixture(scope="module")
def d_design(scene):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a converged one-parameter design warns about nothing
        return D.design_for_deformation(scene, 0.1, conditions=D.FlowConditions(1e-3, 100.0, 4.0))


# ---------------------------------------------------------------------------------------------
# bad input: refused before anything compiles


@pytest.fixture
def no_compile(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("compiled before the input was validated")

    monkeypatch.setattr(D, "_design_runner", refuse)
    monkeypatch.setattr(design_check, "_forward", refuse)


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(target_D=0.6), r"target_D: 0.6 is out of the reachable range .*< D <= 0.4"),
        (dict(target_D=-0.05), r"target_D: -0.05 is out of the reachable range.*elongates"),
        (dict(target_D=0.0), r"target_D: 0.0 is out of the reachable range.*D_rest"),
        (dict(target_D=float("nan")), r"target_D: nan is out of the reachable range"),
        (dict(target_D="big"), r"target_D: must be a number"),
        (dict(target_D=0.1, free=("E_s",)), r"free: unknown parameter 'E_s'; this scene has \('Ca_f', 'C'\)"),
        (dict(target_D=0.1, free=("C",)), r"free: must include the capillary number 'Ca_f'"),
        (dict(target_D=0.1, free=()), r"free: nothing to design"),
        (dict(target_D=0.1, start={"Ca_f": -1.0}), r"start\['Ca_f'\]: must be a positive finite number"),
        (dict(target_D=0.1, start={"Ca": 0.1}), r"start: unknown parameter 'Ca'"),
        (
            dict(target_D=0.1, conditions=D.FieldConditions(80.0, 1e5, 4.0)),
            r"conditions: FieldConditions gives Ca_e, but this scene's capillary number is Ca_f",
        ),
    ],
)
def test_bad_deformation_design_input_names_the_field_and_range(scene, no_compile, kw, match):
    target = kw.pop("target_D")
    with pytest.raises(ValueError, match=match):
        D.design_for_deformation(scene, target, **kw)


@pytest.mark.parametrize(
    "limit, cond, match",
    [
        (-1e-3, D.FlowConditions(1e-3, 100.0, 4.0), r"limit: the tension limit must be positive and finite \(N/m\)"),
        (0.0, None, r"limit: the tension limit must be positive.*units of the forcing"),
        # 1 uN/m < 5 mu e a = 2 uN/m: even a rigid sphere exceeds it
        (1e-6, D.FlowConditions(1e-3, 100.0, 4.0), r"limit: 1e-06 N/m is out of the reachable range.*0.002 mN/m"),
        (4.9, None, r"limit: 4.9 .* out of the reachable range.*5 \(5 mu e a\)"),
    ],
)
def test_bad_tension_limit_is_refused_with_the_valid_range(scene, no_compile, limit, cond, match):
    with pytest.raises(ValueError, match=match):
        D.design_for_max_tension(scene, limit, conditions=cond)


def test_bad_conditions_are_refused():
    with pytest.raises(ValueError, match=r"strain_rate: must be a positive finite number, got -1"):
        D.FlowConditions(1e-3, -1.0, 4.0)
    with pytest.raises(ValueError, match=r"radius_um: must be a positive finite number"):
        D.FieldConditions(80.0, 1e5, float("inf"))


# ---------------------------------------------------------------------------------------------
# design (one compile of the LM solve and one of the forward check for the whole module)


def test_design_reaches_target_deformation_in_the_forward_check(scene, d_design):
    r = d_design
    assert r.success and r.message == "converged" and r.free == ("Ca_f",) and r.values["C"] == 1.0
    assert abs(r.achieved["deformation"] - 0.1) < 1e-6  # at the Newton-polished steady state
    fc = r.forward_check
    assert fc.status == "steady_state" and fc.max_rate < fc.steady_tol
    assert abs(fc.deformation - 0.1) < FORWARD_D_TOL, fc
    assert fc.target == 0.1 and abs(fc.relative_error) < FORWARD_D_TOL / 0.1
    # first-order theory D = 15/2 (2 + nu) Ca_f underestimates Ca_f by < 30 % at D = 0.1
    ca_lin = 0.1 / (7.5 * 2.5)
    assert 1.0 < r.values["Ca_f"] / ca_lin < 1.4
    # physical units: E_s = mu e a / Ca_f, G = E_s (1 + C) / (2 (1 + 2C)) = E_s / 3 at C = 1
    es = r.physical["E_s"]
    assert es["units"] == "uN/m" and math.isclose(es["value"], 0.4 / r.values["Ca_f"], rel_tol=1e-12)
    assert math.isclose(r.physical["G"]["value"], es["value"] / 3.0, rel_tol=1e-12)
    # the design gradient dD/dlog Ca_f (implicit function theorem) against central differences of
    # two independent forward simulations (their offsets from the steady state nearly cancel)
    h = 0.05
    dp, dm = (D.forward_check(scene, [r.values["Ca_f"] * math.exp(s), 1.0]).deformation for s in (h, -h))
    fd = (dp - dm) / (2 * h)
    assert abs(r.sensitivity["Ca_f"] - fd) < 0.02 * abs(fd), (r.sensitivity, fd)
    # the JSON record carries values with units and the forward check
    d = json.loads(r.to_json())
    assert d["parameters"]["Ca_f"]["designed"] and d["parameters"]["Ca_f"]["units"] == "1 (mu e a / E_s)"
    assert d["forward_check"]["status"] == "steady_state" and "r" not in d["forward_check"]


def test_design_for_max_tension_gives_the_softest_membrane_within_the_limit(scene):
    # RBC-like: lysis at 10 mN/m, a = 4 um in a viscous medium (0.1 Pa s) at 3500 1/s:
    # tension scale S = mu e a = 1.4 mN/m, limit = 7.14 S (rigid sphere: 5 S)
    cond = D.FlowConditions(viscosity=0.1, strain_rate=3.5e3, radius_um=4.0)
    r = D.design_for_max_tension(scene, 10e-3, conditions=cond)
    assert r.success and r.objective == "max_tension"
    assert math.isclose(r.target, 10e-3 / 1.4e-3, rel_tol=1e-12)
    assert math.isclose(r.physical["max_tension"]["value"], 10.0, rel_tol=1e-6)  # mN/m at the Newton root
    assert math.isclose(r.achieved["max_tension_scaled"], r.achieved["max_tension"] / r.values["Ca_f"], rel_tol=1e-12)
    assert r.sensitivity["Ca_f"] > 0  # the tension grows with Ca: a softer membrane exceeds the limit
    fc = r.forward_check
    assert fc.status == "steady_state"
    assert abs(fc.max_tension_mN_per_m - 10.0) < FORWARD_T_REL_TOL * 10.0, fc
    # independent check of "smallest E_s": 10 % stiffer stays below the limit, 10 % softer exceeds it
    stiffer = D.forward_check(scene, [r.values["Ca_f"] / 1.1, 1.0], conditions=cond)
    softer = D.forward_check(scene, [r.values["Ca_f"] * 1.1, 1.0], conditions=cond)
    assert stiffer.max_tension_mN_per_m < 10.0 < softer.max_tension_mN_per_m
    assert math.isclose(r.physical["E_s"]["value"], 1.4e3 / r.values["Ca_f"], rel_tol=1e-12)  # uN/m


# ---------------------------------------------------------------------------------------------
# command line


def test_cli_design_writes_the_design_and_its_forward_check(tmp_path, d_design):
    res = _invoke(
        "design",
        "--target-deformation",
        0.1,
        "--n",
        12,
        "--viscosity",
        1e-3,
        "--strain-rate",
        100,
        "--radius-um",
        4,
        "--out",
        tmp_path,
    )
    assert res.exit_code == 0, res.output
    assert "forward check (steady_state" in res.output and "wrote" in res.output
    d = json.loads((tmp_path / "design.json").read_text())
    assert d["command"] == "design" and d["objective"] == "deformation" and d["target"] == 0.1
    assert d["options"]["n"] == 12 and d["options"]["free"] == ["Ca_f"]
    ca = d["parameters"]["Ca_f"]["value"]
    assert math.isclose(ca, d_design.values["Ca_f"], rel_tol=1e-6)  # same design as the API
    assert d["physical"]["E_s"]["units"] == "uN/m" and math.isclose(
        d["physical"]["E_s"]["value"], 0.4 / ca, rel_tol=1e-9
    )
    assert abs(d["forward_check"]["deformation"] - 0.1) < FORWARD_D_TOL
    assert d["success"] is True and d["achieved"]["deformation"] == pytest.approx(0.1, abs=1e-6)


@pytest.mark.parametrize(
    "args, match",
    [
        ((), "give exactly one of --target-deformation D and --max-tension-mN-per-m T"),
        (("--target-deformation", 0.1, "--max-tension-mN-per-m", 10), "give exactly one of"),
        (("--max-tension-mN-per-m", 10), "--max-tension-mN-per-m: needs --viscosity"),
        (("--target-deformation", 0.1, "--viscosity", 1e-3), "--strain-rate, --radius-um: needed with --viscosity"),
        (("--target-deformation", 0.9, "--n", 12), "--target-deformation: 0.9 is out of the reachable range"),
        (("--target-deformation", 0.1, "--free", "E_s"), "--free: expected Ca_f or Ca_f,C"),
        (("--target-deformation", 0.1, "--n", 13), "--n: the number of intervals N must be even"),
        (
            ("--max-tension-mN-per-m", -1, "--viscosity", 1e-3, "--strain-rate", 100, "--radius-um", 4, "--n", 12),
            "--max-tension-mN-per-m: the tension limit must be positive",
        ),
    ],
)
def test_cli_design_bad_input_exits_2_with_the_problem_named(tmp_path, args, match):
    res = _invoke("design", *args, "--out", tmp_path)
    assert res.exit_code == cli.EXIT_BAD_INPUT, res.output
    assert match in res.output
    assert not (tmp_path / "design.json").exists()


@pytest.mark.parametrize(
    "args, match",
    [
        ((EXAMPLES / "nope.csv", "--sigma-edge", 0.02), "nope.csv: no such file"),
        ((CONTOUR, "--sigma-edge", 0.02, "--start", "Ca_f=-1"), "--start: expected NAME=VALUE pairs"),
        ((CONTOUR, "--sigma-edge", 0.02, "--free", "C"), "--free: must include Ca_f"),
        ((CONTOUR, "--sigma-edge", 0.02, "--viscosity", 1e-3), "--viscosity and --strain-rate: give both"),
        ((CONTOUR, "--sigma-edge", "-1 um"), "sigma_edge: must be a positive length"),
        ((CONTOUR, "--sigma-edge", 0.02, "--axis", "diagonal"), "axis: must be 'major', 'minor' or an angle"),
        ((TRANSIENT, "--sigma-edge", 0.02, "--transient"), "--transient: needs --strain-rate"),
        (
            (PIXELS, "--sigma-edge", 0.02, "--transient", "--viscosity", 1e-3, "--strain-rate", 100),
            "times_s: must be finite, > 0 s",
        ),
    ],
)
def test_cli_fit_bad_input_exits_2_with_the_problem_named(tmp_path, args, match):
    res = _invoke("fit", *args, "--out", tmp_path)
    assert res.exit_code == cli.EXIT_BAD_INPUT, res.output
    assert match in res.output


def test_cli_fit_refuses_a_file_without_units(tmp_path):
    x, y = O.synthetic_contour(*shapes.sphere(16), 40)
    p = tmp_path / "c.csv"
    p.write_text("x,y\n" + "".join(f"{a},{b}\n" for a, b in zip(x, y)))
    res = _invoke("fit", p, "--sigma-edge", 0.02, "--out", tmp_path)
    assert res.exit_code == cli.EXIT_BAD_INPUT and "unit" in res.output


# ---------------------------------------------------------------------------------------------
# command line: contour files, options and earlier results, refused (or accepted) before any compile


class _Reached(Exception):
    """Raised in place of the fit or the design: the command got past all its input checks."""


@pytest.fixture
def reached(monkeypatch):
    """Replace the fits and the designs by a stop that records their arguments."""
    calls = []

    def stop(*args, **kw):
        calls.append(args)
        raise _Reached

    for module, name in (
        (inverse.fit, "fit"),
        (inverse.series, "fit_series"),
        (D, "design_for_deformation"),
        (D, "design_for_max_tension"),
    ):
        monkeypatch.setattr(module, name, stop)
    return calls


FIT = ("fit", CONTOUR, "--sigma-edge", 0.02)
DESIGN = ("design", "--target-deformation", 0.1)
_X, _Y = O.synthetic_contour(*shapes.sphere(16), 200, radius_um=4.0)
_ROWS = [f"{a:.6f},{b:.6f}" for a, b in zip(_X, _Y)]
_UM = "# units: um\n"


def _text(rows):
    return _UM + "\n".join(rows) + "\n"


BAD_FILES = [
    ("binary.csv", bytes(range(128, 256)), "not a text file (byte 0x80 at offset 0 is not UTF-8)"),
    ("dir.csv", None, "cannot read the file"),
    ("header.csv", "x_um,y_um\n", "no data rows (only the header 'x_um,y_um')"),
    ("ragged.csv", _text(_ROWS + ["1,2,3"]), "line 202 has 3 columns, expected 2"),
    ("word.csv", _text(_ROWS[:3] + ["1.0,abc"] + _ROWS[4:]), "line 5: 'abc' is not a number"),
    ("columns.csv", "x,y,z\n1,2,3\n", "columns: unknown column 'z'"),
    ("nan.csv", _text(_ROWS[:3] + ["nan,1"] + _ROWS[4:]), "contour: 1 point(s) are NaN or infinite"),
    ("few.csv", _text(_ROWS[::20]), "too short, 10 points"),
    ("open.csv", _text(_ROWS[:120]), "contour: open curve"),
    ("gap.csv", _text(_ROWS[:50] + _ROWS[90:]), "contour: a gap in the curve"),
    # two cells in one frame, each closed or explicitly closed (first point repeated)
    ("two.csv", _text(_ROWS + [f"{a + 20:.6f},{b:.6f}" for a, b in zip(_X, _Y)]), "found 2 separate outlines"),
    ("two_closed.csv", _text(_ROWS + _ROWS[:1] + [f"{a},{b + 20}" for a, b in zip(_X, _Y)]), "found 2 separate"),
    ("frame.csv", "frame,x_um,y_um\n" + "".join(f"0.5,{r}\n" for r in _ROWS), "frame column must hold whole"),
    (
        "times.csv",
        "frame,time,x_um,y_um\n" + "".join(f"0,{i // 100},{r}\n" for i, r in enumerate(_ROWS)),
        "frame 0 has rows at different times (0 to 1)",
    ),
]


@pytest.mark.parametrize("name, content, match", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_cli_fit_bad_contour_files_exit_2_naming_the_file_and_the_problem(tmp_path, reached, name, content, match):
    path = tmp_path / name
    if content is None:
        path.mkdir()
    elif isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    res = _invoke("fit", path, "--sigma-edge", 0.02, "--out", tmp_path / "out")
    assert res.exit_code == cli.EXIT_BAD_INPUT, res.output
    assert f"capjax: error: {path}" in res.output and match in res.output
    assert not reached and not (tmp_path / "out").exists()


def test_cli_fit_pixel_size_is_in_um_per_pixel_without_a_unit(tmp_path, reached):
    # the help says um; a bare number, on the command line or in the file, is um per pixel
    radii = []
    for size in ("0.05", "0.05 um", "50 nm/px"):
        res = _invoke("fit", PIXELS, "--sigma-edge", 0.02, "--pixel-size", size, "--out", tmp_path)
        assert isinstance(res.exception, _Reached), res.output
        radii.append(reached[-1][0].radius_um)
    assert radii[0] == radii[1] == pytest.approx(radii[2], rel=1e-12) and abs(radii[0] - 2.0) < 0.02
    bare = tmp_path / "bare.csv"
    bare.write_text(PIXELS.read_text().replace("# pixel_size: 0.1 um\n", "# pixel_size: 0.05\n"))
    assert isinstance(_invoke("fit", bare, "--sigma-edge", 0.02, "--out", tmp_path).exception, _Reached)
    assert reached[-1][0].radius_um == radii[0]


@pytest.mark.parametrize(
    "commands, args, match",
    [
        ((FIT, DESIGN), ("--kappa-b", "nan"), "--kappa-b: must be finite and >= 0"),
        ((FIT, DESIGN), ("--kappa-b", "inf"), "--kappa-b: must be finite and >= 0"),
        ((FIT, DESIGN), ("--free", "Ca_f,Ca_f"), "--free: expected Ca_f or Ca_f,C"),
        ((FIT, DESIGN), ("--start", "Ca_f=0.01,Ca_f=0.02"), "--start: expected NAME=VALUE pairs"),
        ((FIT, DESIGN), ("--start", ","), "--start: expected NAME=VALUE pairs"),
        ((FIT,), ("--sigma-edge", "nan"), "sigma_edge: must be a positive length in um"),
        ((FIT,), ("--pixel-size", "-1", "--units", "px"), "pixel_size: must be a positive length in um per pixel"),
    ],
)
def test_cli_fit_and_design_refuse_bad_option_values(tmp_path, reached, commands, args, match):
    for command in commands:
        res = _invoke(*command, *args, "--out", tmp_path)
        assert res.exit_code == cli.EXIT_BAD_INPUT, res.output
        assert match in res.output and not reached


def test_cli_out_must_be_a_folder_that_can_be_made(tmp_path, reached):
    file = tmp_path / "file"
    file.write_text("not a folder")
    for command in (FIT, DESIGN):
        for out, match in ((file, f"--out: {file} is a file, not a folder"), (file / "sub", "--out: ")):
            res = _invoke(*command, "--out", out)
            assert res.exit_code == cli.EXIT_BAD_INPUT, res.output
            assert match in res.output and str(out) in res.output and not reached
    assert file.read_text() == "not a folder"


def test_cli_earlier_results_are_kept_unless_overwrite(tmp_path, reached):
    out = tmp_path / "out"
    out.mkdir()
    for command, name in ((DESIGN, "design.json"), (FIT, f"{CONTOUR.stem}_fit.png")):
        (out / name).write_text("an earlier result")
        res = _invoke(*command, "--out", out)
        assert res.exit_code == cli.EXIT_BAD_INPUT, res.output
        assert f"{out / name} exists: replace it with --overwrite" in res.output
        assert (out / name).read_text() == "an earlier result"
        calls = len(reached)
        assert isinstance(_invoke(*command, "--out", out, "--overwrite").exception, _Reached)
        assert len(reached) == calls + 1
    # without the figure, an earlier figure is not this run's result
    assert isinstance(_invoke(*FIT, "--out", out, "--no-figure").exception, _Reached)


def test_a_large_contour_is_checked_and_binned_in_time_proportional_to_its_size(tmp_path):
    # 2e5 points: the pairwise self-intersection check took hours here; the meridian and the
    # misfit keep MAX_CONTOUR_POINTS / 2 + 1 points, the binned points' noise shrinks accordingly
    k, m = 200_000, O.MAX_CONTOUR_POINTS
    x, y = O.synthetic_contour(*shapes.legendre_p2(16, 0.3), k, radius_um=4.0)
    path = tmp_path / "big.csv"
    np.savetxt(path, np.c_[x, y], fmt="%.9f", delimiter=",", header="units: um")
    (contour,) = O.read_contours(path)
    obs = O.meridian_from_contour(contour, 0.02)
    assert contour.n_points == obs.n_input == k and obs.n_points == m // 2 + 1
    assert obs.sigma * obs.radius_um == pytest.approx(0.02 / math.sqrt(2 * k / m), rel=1e-12)
    few = O.meridian_from_contour(O.contour_from_arrays(x[::100], y[::100], "um"), 0.02)
    assert abs(obs.radius_um - few.radius_um) < 1e-5 and abs(obs.deformation() - few.deformation()) < 1e-4


def test_a_file_of_many_frames_is_grouped_in_k_log_k(tmp_path):
    path = tmp_path / "frames.csv"
    path.write_text("frame,x_um,y_um\n" + "".join(f"{i},{i % 7},{i % 5}\n" for i in range(100_000)))
    with pytest.raises(ValueError, match="frames.csv frame 0: contour: too short, 1 points"):
        O.read_contours(path)


def test_fit_report_csv_json_and_figure_content(tmp_path):
    """The writers of `capjax fit` on a hand-made result (no solve): CSV columns and units,
    JSON units, the figure file."""
    contour = O.read_contour(CONTOUR)
    obs = O.meridian_from_contour(contour, 0.02)
    res = inverse.FitResult(
        names=("Ca_f", "C"),
        values={"Ca_f": 0.02, "C": 1.0},
        rel_stderr={"Ca_f": 0.0035},
        correlation=[[1.0]],
        free=("Ca_f",),
        chi2=50.0,
        n_points=obs.n_points,
        reduced_chi2=0.7,
        rms_distance_um=0.012,
        success=True,
        message="converged",
        n_steps=5,
        wall_s=1.0,
        n_nodes=12,
        method="implicit",
        start={"Ca_f": 0.01, "C": 1.0},
        physical={"E_s": {"value": 20.0, "units": "uN/m", "rel_stderr": 0.0035}},
    )
    r, y = shapes.sphere(12)
    check = D.ForwardCheck(
        deformation=0.0,
        max_tension=0.0,
        max_tension_scaled=0.0,
        status="steady_state",
        t_final=1.0,
        num_steps=1,
        max_rate=0.0,
        steady_tol=1e-5,
        wall_s=0.0,
        r=r,
        y=y,
    )
    rows = [report.csv_row(obs, res, check, frame=None)]
    report.write_csv(tmp_path / "f.csv", rows)
    with open(tmp_path / "f.csv") as fh:
        got = list(csv.DictReader(fh))
    assert tuple(got[0].keys()) == report.CSV_COLUMNS and len(got) == 1
    assert float(got[0]["E_s_uN_per_m"]) == 20.0 and float(got[0]["Ca_f"]) == 0.02 and got[0]["C_rel_stderr"] == ""
    assert abs(float(got[0]["radius_um"]) - 4.0) < 0.01 and got[0]["success"] == "True"
    rec = report.cell_record(obs, res, check)
    report.write_json(tmp_path / "f.json", {"cells": [rec]})
    d = json.loads((tmp_path / "f.json").read_text())["cells"][0]
    assert d["parameters"]["Ca_f"]["units"] == "1 (mu e a / E_s)" and d["observation"]["units"]["radius_um"] == "um"
    png = report.fit_figure(tmp_path / "f.png", [(contour, obs, res, check)])
    img = mpimg.imread(png)
    assert img.shape[0] > 100 and img.std() > 0.01


@pytest.mark.slow
def test_cli_fit_of_the_example_contour_and_of_a_two_frame_pixel_file(tmp_path):
    # the documented command (docs/guide/cli.md), at N = 12 instead of 16
    res = _invoke("fit", CONTOUR, *FIT_ARGS, "--out", tmp_path)
    assert res.exit_code == 0, res.output
    stem = CONTOUR.stem
    d = json.loads((tmp_path / f"{stem}_fit.json").read_text())
    assert d["n_cells"] == 1 and d["all_converged"]
    cell = d["cells"][0]
    assert abs(cell["parameters"]["Ca_f"]["value"] / 0.02 - 1) < 0.02  # truth Ca_f = 0.02, se 0.35 %
    assert abs(cell["physical"]["E_s"]["value"] / 20.0 - 1) < 0.02 and cell["physical"]["E_s"]["units"] == "uN/m"
    assert abs(cell["forward_check"]["deformation"] - cell["observation"]["deformation"]) < 0.01
    with open(tmp_path / f"{stem}_fit.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 1 and abs(float(rows[0]["E_s_uN_per_m"]) / 20 - 1) < 0.02
    assert mpimg.imread(tmp_path / f"{stem}_fit.png").shape[0] > 100
    # many cells: two frames in pixels (frame and time columns) -> two rows
    res = _invoke(
        "fit",
        PIXELS,
        *FIT_ARGS,
        "--out",
        tmp_path,
        "--no-figure",
    )
    assert res.exit_code == 0, res.output
    with open(tmp_path / f"{PIXELS.stem}_fit.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["frame"] for r in rows] == ["0", "1"] and [float(r["time_s"]) for r in rows] == [0.0, 0.5]
    assert all(abs(float(r["Ca_f"]) / 0.02 - 1) < 0.03 for r in rows)
    assert not (tmp_path / f"{PIXELS.stem}_fit.png").exists()


@pytest.mark.slow
def test_cli_transient_fit_of_the_example_frames(tmp_path):
    # the shipped transient (4 frames, truth Ca_f = 0.02, C = 1 at N = 16), both parameters, N = 12:
    # measured Ca_f = 0.019803 +/- 0.8 %, C = 1.157 +/- 9.7 % (docs/method/inverse.md 'Time series')
    res = _invoke(
        "fit",
        TRANSIENT,
        "--transient",
        "--free",
        "Ca_f,C",
        *FIT_ARGS,
        "--out",
        tmp_path,
    )
    assert res.exit_code == 0, res.output
    d = json.loads((tmp_path / f"{TRANSIENT.stem}_fit.json").read_text())
    assert d["n_frames"] == 4 and d["all_converged"] and d["options"]["transient"]
    par = d["transient"]["parameters"]
    assert abs(np.log(par["Ca_f"]["value"] / 0.02)) < 3 * par["Ca_f"]["rel_stderr"] + 5e-3
    assert abs(np.log(par["C"]["value"])) < 3 * par["C"]["rel_stderr"] + 5e-3 and par["C"]["rel_stderr"] < 0.5
    with open(tmp_path / f"{TRANSIENT.stem}_fit.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["time_s"]) for r in rows] == [4e-4, 1e-3, 2e-3, 4e-3]
    # the fitted frames deform as observed (D of noisy points is biased low by ~0.004, see above)
    assert all(abs(float(r["fitted_D_forward"]) - float(r["observed_D"])) < 0.01 for r in rows)
    assert mpimg.imread(tmp_path / f"{TRANSIENT.stem}_fit.png").shape[0] > 100


@pytest.mark.slow
def test_two_parameter_design_lands_on_the_target_curve(scene):
    with pytest.warns(UserWarning, match="the designs form a family"):
        r = D.design_for_deformation(scene, 0.1, free=("Ca_f", "C"), start={"C": 2.0})
    assert r.success and abs(r.achieved["deformation"] - 0.1) < 1e-6
    assert abs(r.forward_check.deformation - 0.1) < FORWARD_D_TOL
    assert set(r.sensitivity) == {"Ca_f", "C"} and r.sensitivity["Ca_f"] > 0


@pytest.mark.slow
def test_field_scene_design_reaches_its_target_in_the_forward_check():
    # DC field (periodic state at omega = 0), sphere, C = 1: D = (9/64)(5 + nu) Ca_e + O(Ca_e^2)
    from capjax.electrostatics.applied import ElectricField
    from capjax.electrostatics.charging import MembraneElectrics

    ef = ElectricField(0.02, MembraneElectrics(0.1, 50.0, 1.0, 0.0), periodic=True)
    scene = inverse.FieldScene.create(ef, rest="sphere", n=12)
    cond = D.FieldConditions(permittivity=80.0, field_strength=1e5, radius_um=4.0)
    r = D.design_for_deformation(scene, 0.03, free=("Ca_e",), conditions=cond)
    assert r.success and r.free == ("Ca_e",) and abs(r.achieved["deformation"] - 0.03) < 1e-6
    assert r.forward_check.status == "steady_state" and abs(r.forward_check.deformation - 0.03) < FORWARD_D_TOL
    slope = 9.0 / 64.0 * 5.5
    assert 0.7 < 0.03 / (slope * r.values["Ca_e"]) < 1.3  # near the small-deformation law
    s = 80.0 * conditions.EPS0 * 4e-6 * 1e10  # eps_e eps0 a E0^2, N/m
    assert math.isclose(r.physical["E_s"]["value"], s / r.values["Ca_e"] * 1e6, rel_tol=1e-9)
