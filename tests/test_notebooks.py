"""Every notebook in notebooks/ (jupytext percent-format .py files) runs as a plain script at
small resolution and produces its figures and results.

Each `notebooks/*.py` is found automatically and run in a subprocess with
CAPJAX_NOTEBOOK_N=12 and CAPJAX_NOTEBOOK_OUT=<a temporary folder>, from another working
directory (a notebook must find the repository's files itself). For every notebook: exit code
0, at least one figure, every figure a non-empty PNG, and, if it writes `<name>.json`, valid
JSON. Notebooks listed in `CHECKS` are checked further: their figures by name, their marker
line `NOTEBOOK OK <name>`, and the physics of the numbers in their JSON (with margins around
the values measured at N = 12, given with each check).

Cost: each notebook takes 1-3 minutes on two shared cores (compilation dominates)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted(p for p in (ROOT / "notebooks").glob("*.py") if not p.name.startswith("_"))
N_CI = 12
TIMEOUT_S = 900
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _run(nb: Path, out: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.update(CAPJAX_NOTEBOOK_N=str(N_CI), CAPJAX_NOTEBOOK_OUT=str(out), MPLBACKEND="Agg")
    # capjax and inverse come from the installed packages (pyproject.toml), as for a user
    return subprocess.run(
        [sys.executable, str(nb)], cwd=out.parent, env=env, capture_output=True, text=True, timeout=TIMEOUT_S
    )


def _finite_numbers(obj, path="") -> list[str]:
    """Paths of the non-finite numbers in a JSON tree (JSON has no NaN: they would be 'NaN' tokens)."""
    bad = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            bad += _finite_numbers(v, f"{path}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            bad += _finite_numbers(v, f"{path}[{i}]")
    elif isinstance(obj, float) and not math.isfinite(obj):
        bad.append(path)
    return bad


# ---------------------------------------------------------------------------------------------
# notebook-specific checks: (figures expected, function(results json, stdout, out folder))


def _check_forward(res: dict, stdout: str, out: Path) -> None:
    ok = ("end_time", "steady_state", "steady_at_floor")
    assert res["N"] == N_CI and res["N_discocyte"] >= 20  # the discocyte scenes are held at N >= 20
    # Ca_f = 0.1 opens into a stretched prolate shape (paper fig:c1 g-i). Measured at N = 20,
    # t = 40: D = 0.517, area change -12.9 % on the way (paper: about 13 %), -9.6 % at the end,
    # volume drift 2.1e-2 (the pointed shape is under-resolved at this N).
    a = res["extensional_Ca0.1"]
    assert a["status"] in ok
    assert a["D_rest"] < -0.4
    assert 0.35 < a["D_final"] < 0.7
    assert a["dimple_final"] < 0.02  # the poles have opened
    assert -16.0 < a["area_change_percent_extreme"] < -9.0
    assert a["volume_drift_max"] < 0.05
    assert a["max_tension_final"] > 0.0
    # Ca_f = 0.015 stays biconcave to t = 40 (paper fig:c1 a-b). Measured: D = -0.150,
    # dimple 0.44, area change -7.6 %, volume drift 7.6e-4.
    b = res["extensional_Ca0.015"]
    assert b["status"] in ok
    assert b["D_rest"] < b["D_final"] < 0.0  # flattened, still oblate
    assert b["dimple_final"] > 0.2  # still biconcave
    assert b["volume_drift_max"] < 5e-3
    # the flow field is finite off the membrane, O(Ca_f) speeds on the plotted grid (measured 0.78)
    f = res["flow_field"]
    assert f["finite_fraction"] > 0.6
    assert 0.1 < f["max_speed"] < 5.0
    # RBC in the AC field: pulled along the axis, |V_m| largest at the poles, zero at the equator
    c = res["ac_field"]
    assert c["status"] in ok
    assert -0.5 < c["D_final"] < 0.0
    assert c["volume_drift_max"] < 5e-3
    assert 0.1 < c["vm_amplitude_pole_final"] <= c["vm_amplitude_max"] < 1.5  # below the sphere's 3/2 E0 a
    assert c["vm_amplitude_equator_final"] < 1e-6
    # the NetCDF result of the main run opens with plain xarray and carries the scene
    import xarray as xr

    with xr.open_dataset(out / "discocyte_extensional.nc") as ds:
        assert ds.sizes["node"] == res["N_discocyte"] + 1
        assert float(ds["deformation"].values[-1]) == pytest.approx(a["D_final"], rel=1e-12)
        assert "scene" in ds.attrs


def _check_fit(res: dict, stdout: str, out: Path) -> None:
    # truth: Ca_f = 0.02, C = 1, E_s = 20 uN/m (mu = 1 mPa s, e = 100 1/s, a = 4 um).
    # Measured at N = 12: E_s = 20.054 +/- 0.070 uN/m (0.35 %), chi2/(M-k) = 0.89, 5 LM steps.
    f = res["fit_Ca_f"]
    assert f["success"]
    es, se = f["E_s_uN_per_m"], f["E_s_stderr_uN_per_m"]
    assert math.isfinite(es) and se > 0.0 and 1e-4 < se / es < 0.02
    assert (
        abs(es - 20.0) < 3.0 * se + 0.05
    )  # 3 standard errors, plus margin for the N = 12 bias (~1e-5) and LM tolerance
    assert 0.3 < f["reduced_chi2"] < 3.0
    assert f["rms_distance_um"] < 0.05  # of the order of the 0.02 um edge noise
    assert f"E_s = {es:.3f} +/- {se:.3f} uN/m" in stdout
    assert res["fitted_shape"]["status"] == "steady_state"
    assert abs(res["fitted_shape"]["D"] - res["observation"]["deformation"]) < 0.01
    assert abs(res["observation"]["radius_um"] - 4.0) < 0.01
    # both free: Ca_f and C confounded (measured rho = -0.974, C = 1.08 +/- 32 %), with the warning
    b = res["fit_Ca_f_C"]
    assert b["correlation"] < -0.9
    assert b["C_rel_stderr"] > 0.1
    assert any("correlated" in w for w in b["warnings"])
    assert "correlated" in stdout
    full = json.loads((out / "fit_Ca_f.json").read_text())
    assert full["physical"]["E_s"]["units"] == "uN/m"


def _check_design(res: dict, stdout: str, out: Path) -> None:
    # the design for D* = 0.15 in extensional flow, verified by a plain forward run (no Newton
    # polish, steady_tol 1e-5: D within ~1e-4 of the root, measured 5e-5 at N = 12); the
    # max-tension designs hit 10 mN/m in their forward checks (measured within 0.1 %; 1 % allowed)
    d = res["design_deformation"]
    assert d["success"]
    assert abs(d["achieved_D"] - d["target_D"]) < 1e-6
    assert abs(d["forward_check_D"] - d["target_D"]) < 1e-3
    assert d["dD_dlogCa"] > 0.0  # softer (larger Ca_f) deforms more
    t = res["tension_designs"]
    assert all(abs(v / 10.0 - 1.0) < 0.01 for v in t["forward_check_max_tension_mN_per_m"])
    assert all(b > a for a, b in zip(t["E_s_min_mN_per_m"], t["E_s_min_mN_per_m"][1:]))  # faster flow: stiffer


CHECKS = {
    "forward_paper_figures": (
        ["shapes_extensional", "deformation_history", "tensions_pressure", "streamlines", "ac_field_vm"],
        _check_forward,
    ),
    "fit_shear_modulus": (["observed_contour", "observed_vs_fitted", "ca_c_correlation"], _check_fit),
    "design_stiffness": (["design_deformation", "design_tension"], _check_design),
}


def check_notebook(nb: Path, tmp_path: Path):
    out = tmp_path / "out"
    proc = _run(nb, out)
    tail = f"\n--- stdout ---\n{proc.stdout[-4000:]}\n--- stderr ---\n{proc.stderr[-4000:]}"
    assert proc.returncode == 0, f"{nb.name} exited with {proc.returncode}{tail}"
    pngs = sorted(out.glob("*.png"))
    assert pngs, f"{nb.name} wrote no figure to CAPJAX_NOTEBOOK_OUT{tail}"
    for p in pngs:
        data = p.read_bytes()
        assert len(data) > 1000 and data.startswith(PNG_SIGNATURE), f"{p.name} is not a non-empty PNG"
    res = None
    if (out / f"{nb.stem}.json").exists():
        res = json.loads((out / f"{nb.stem}.json").read_text())
        assert not _finite_numbers(res), f"non-finite numbers in {nb.stem}.json: {_finite_numbers(res)}"
    if nb.stem in CHECKS:
        names, check = CHECKS[nb.stem]
        assert f"NOTEBOOK OK {nb.stem}" in proc.stdout, tail
        missing = [n for n in names if not (out / f"{n}.png").exists()]
        assert not missing, f"missing figures {missing}{tail}"
        assert res is not None, f"{nb.stem}.json not written{tail}"
        check(res, proc.stdout, out)


# notebooks run only with the slow tests (`-m slow`): the longest tests of the suite, more than its 15-minute
# budget allows (measured in a fresh-clone CI run, 2 workers: fit_shear_modulus 196 s, forward_paper_figures
# 140 s; the population fit, 8 cells as one batch, 3-8 minutes); their physics is tested elsewhere
# (test_inverse*, test_dynamics, test_electric*). design_stiffness (87 s) stays in the default suite.
SLOW = {"fit_population", "fit_shear_modulus", "forward_paper_figures"}


def _notebook_class(nb: Path) -> type:
    """A test class of its own per notebook: `--dist loadscope` gives each class to one worker, so the
    notebooks (minutes each) run side by side instead of one after another on a single worker."""

    def test_runs_and_produces_its_results(self, tmp_path: Path):
        check_notebook(nb, tmp_path)

    if nb.stem in SLOW:
        test_runs_and_produces_its_results = pytest.mark.slow(test_runs_and_produces_its_results)

    return type(
        f"TestNotebook_{nb.stem}", (), {"test_runs_and_produces_its_results": test_runs_and_produces_its_results}
    )


# the longest first (measured: fit_shear_modulus ~3x forward_paper_figures ~1.5x design_stiffness)
for _nb in sorted(NOTEBOOKS, key=lambda p: (p.stem != "fit_shear_modulus", p.stem != "forward_paper_figures")):
    globals()[f"TestNotebook_{_nb.stem}"] = _notebook_class(_nb)
