"""`capjax fit SCENE.toml OBS...`: the forward model from a scene file (`inverse.scenes`).

Default tests check the mapping (flow and field scenes, physical units, the held bending modulus,
the physical `--free` names) and that every bad combination is refused before any compile (the
fit's solvers are replaced by a function that fails if called); the end-to-end fit is slow."""

import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

import capjax
from capjax import cli
from capjax.units import EPS0
from inverse import scenes

EXAMPLES = Path(__file__).parent.parent / "examples"
CONTOUR = EXAMPLES / "observed_contour_sphere_Ca0.02_C1.csv"
runner = CliRunner()


def test_flow_scene_in_physical_units_gives_the_stress_scale_and_holds_bending():
    sc = capjax.Scene.from_toml(EXAMPLES / "rbc_extensional_physical.toml")
    capillary, mu, rate, kappa = scenes.forcing(sc)
    assert (capillary, mu, rate, kappa) == ("Ca_f", pytest.approx(1.6e-3), pytest.approx(75.0), pytest.approx(2e-19))
    fit = scenes.scene_fit(sc, n=12)
    # the start is the scene's own E_s: Ca_f = mu e a / E_s = 1.6e-3 * 75 * 5e-6 / 6.1e-6
    assert fit.start["Ca_f"] == pytest.approx(1.6e-3 * 75 * 5e-6 / 6.1e-6, rel=1e-12)
    assert fit.problem.n == 12 and fit.problem.base_model.bending is not None


def test_field_scene_rate_is_the_maxwell_stress_over_the_viscosity():
    sc = capjax.Scene.from_toml(EXAMPLES / "rbc_ac_physical.toml")
    capillary, mu, rate, kappa = scenes.forcing(sc)
    phys = dict(sc.physical.si)
    tau = phys["permittivity_out"] * EPS0 * phys["field_strength"] ** 2
    assert capillary == "Ca_e" and kappa is None
    assert mu * rate == pytest.approx(tau, rel=1e-12)
    # E_s = tau a / Ca_e gives back the scene's Young modulus at its own radius
    assert mu * rate * phys["radius"] / sc.electric.Ca_e == pytest.approx(phys["young_modulus"], rel=1e-9)


@pytest.mark.parametrize(
    "free, expected",
    [
        ("young_modulus", ("Ca_e",)),
        ("shear_modulus,C", ("Ca_e", "C")),
        ("E_s,G,C", ("Ca_e", "C")),
        ("young_modulus,bending_modulus", ("Ca_e", "bending_modulus")),
    ],
)
def test_free_names_are_physical(free, expected):
    assert scenes.free_names(free, "Ca_e") == expected


@pytest.mark.parametrize(
    "free, match",
    [
        ("bending_modulus", "must include the modulus"),
        ("viscosity", "'viscosity' is not a quantity of this scene"),
        ("C", "must include the modulus"),
    ],
)
def test_bad_free_names_are_refused(free, match):
    with pytest.raises(ValueError, match=match):
        scenes.free_names(free, "Ca_f")


@pytest.mark.parametrize(
    "scene, extra, match",
    [
        ("rbc_extensional_physical.toml", ("--viscosity", "1e-3"), "--viscosity: the scene file"),
        ("rbc_extensional_physical.toml", ("--kappa-b", "0.01"), "--kappa-b: the scene file"),
        ("rbc_extensional_physical.toml", ("--free", "bending_modulus"), "must include the modulus"),
        ("rbc_ac_physical.toml", ("--free", "Ca_f"), "'Ca_f' is not a quantity of this scene"),
        ("dc_sigma10_Ca0.5.toml", (), "electric.periodic: the fit takes a field scene"),
        ("missing.toml", (), "no such scene file"),
    ],
)
def test_bad_scene_fits_are_refused_before_any_compile(tmp_path, no_fit_compile, scene, extra, match):
    res = runner.invoke(cli.app, ["fit", str(EXAMPLES / scene), str(CONTOUR), *extra, "--out", str(tmp_path)])
    assert res.exit_code == 2, res.output
    assert match in " ".join(res.output.split()), res.output


def test_a_scene_without_observations_is_refused(tmp_path, no_fit_compile):
    res = runner.invoke(cli.app, ["fit", str(EXAMPLES / "rbc_ac_physical.toml"), "--out", str(tmp_path)])
    assert res.exit_code == 2 and "give the observations after the scene file" in res.output


@pytest.mark.slow
def test_fit_of_a_scene_file_recovers_the_example_modulus(tmp_path):
    """The shipped contour (E_s = 20 uN/m: Ca_f = 0.02 at mu = 1e-3 Pa s, e = 100/s, a = 4 um) fitted
    with the shipped scene in physical units (examples/capsule_extensional_physical.toml), which starts
    from E_s = 10 uN/m: E_s within 3 se of 20 (the README's command)."""
    toml = EXAMPLES / "capsule_extensional_physical.toml"
    res = runner.invoke(cli.app, ["fit", str(toml), str(CONTOUR), "--sigma-edge", "0.02", "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    import json

    d = json.loads((tmp_path / "o" / "observed_contour_sphere_Ca0.02_C1_fit.json").read_text())
    assert d["options"]["scene"] == str(toml) and d["all_converged"]
    es = d["cells"][0]["physical"]["E_s"]
    assert math.isfinite(es["value"]) and abs(es["value"] / 20.0 - 1.0) < 3 * es["rel_stderr"] + 1e-3
