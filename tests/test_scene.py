"""Scene files: examples, physical units, derived groups, and the error messages for bad input."""

import dataclasses
import json
import math
import os
import re
from pathlib import Path

import jax
import numpy as np
import pytest

import capjax
from capjax import info, units
from capjax.scene import Scene

EXAMPLES = sorted((Path(__file__).parent.parent / "examples").glob("*.toml"))
RBC = {"radius": "5 um", "young_modulus": "6.1 uN/m", "viscosity_out": "1.6 mPa*s", "strain_rate": "75 1/s"}


def _scene(tmp_path, text: str) -> Scene:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return Scene.from_toml(p)


def test_examples_cover_the_papers_extensional_setups():
    scenes = [Scene.from_toml(p) for p in EXAMPLES]
    have = {
        (
            s.shape.kind,
            s.membrane.law,
            s.membrane.C if s.membrane.law == "skalak" else None,
            round(s.flow.Ca_f, 6),
            s.shape.epsilon,
        )
        for s in scenes
        if s.flow.kind == "extensional"
    }
    for c, ca in [(1.0, 0.015), (1.0, 0.017), (1.0, 0.1), (10.0, 0.03), (10.0, 0.05)]:
        assert ("evans_fung", "skalak", c, ca, 0.0) in have
    for eps, ks in [(-0.3, 30), (-0.3, 60), (-0.5, 15)]:
        assert ("legendre_p2", "neo_hookean", None, round(1 / ks, 6), eps) in have
    assert any(s.physical is not None for s in scenes)
    assert len({s.name for s in scenes}) == len(scenes)  # distinct output names


def test_examples_cover_the_papers_electric_setups():
    scenes = [Scene.from_toml(p) for p in EXAMPLES]
    el = [s for s in scenes if s.electric]
    assert all(
        s.flow.kind == "quiescent"
        and s.shape.kind == "evans_fung"
        and s.membrane.law == "skalak"
        and s.membrane.kappa_b == 1e-3
        for s in el
    )
    dc = {(s.electric.sigma_r, s.electric.Ca_e, s.kinematic_factor_used()) for s in el if s.electric.omega == 0}
    for case in [
        (0.1, 0.02, 1.0),
        (0.1, 0.05, 1.0),
        (10.0, 0.3, 1.0),
        (10.0, 0.5, 1.0),
        (10.0, 0.4, 1.0),
        (10.0, 0.4, 0.01),
    ]:
        assert case in dc, case
    for s in el:
        e = s.electric
        if e.omega == 0:  # the paper's DC set-up: C_m = 50, G_m = 0, full charging in time, t_e units
            assert (e.Cm, e.Gm, e.charging, e.periodic, e.eps_r, s.flow.viscosity_ratio) == (
                50.0,
                0.0,
                "full",
                False,
                1.0,
                1.0,
            )
            assert s.time_unit == "t_e"
        else:  # the paper's RBC procedure: omega = 2.5 in 1/(C_m t_e), periodic, simplified, t_H units
            assert (e.omega, e.omega_unit, e.charging, e.periodic, e.eps_r) == (2.5, "Cm_t_e", "simplified", True, 0.6)
            assert s.time_unit == "t_H" and math.isclose(e.omega_te() * e.Cm, 2.5)
    ac = {
        (s.membrane.C, s.electric.Ca_e, s.electric.sigma_r) for s in el if s.electric.omega > 0 and s.physical is None
    }
    assert ac == {(1.0, 0.5, 1.054), (1.0, 1.0, 1.054), (10.0, 0.5, 1.054), (10.0, 1.0, 1.054), (1.0, 0.5, 10.0)}
    assert all(s.flow.viscosity_ratio == 1.0 for s in el if s.physical is None)  # the paper's "lambda = 1" for speed


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_every_example_parses_builds_and_steps(path):
    # building and a few explicit Euler steps of the eager vector field at N = 8:
    # running every example to its end is a job for `capjax run`, not for CI
    scene = Scene.from_toml(path).replace(shape={"n": 8})
    assert scene.name == path.stem
    model = scene.build()
    assert (model.bending is not None) == (scene.membrane.kappa_b > 0)
    state = model.initial_state()
    d0 = float(capjax.deformation(state.r, state.y))
    v0 = float(capjax.volume(capjax.geometry(state.r, state.y)))
    dt = 0.02
    for _ in range(3):
        v = model.vector_field(0.0, state)
        state = jax.tree.map(lambda x, dx: x + dt * dx, state, v)
    assert np.all(np.isfinite(state.r)) and np.all(np.isfinite(state.y))
    d1 = float(capjax.deformation(state.r, state.y))
    assert abs(float(capjax.volume(capjax.geometry(state.r, state.y))) / v0 - 1) < 1e-2
    assert (model.electric is not None) == (scene.electric is not None)  # no electrostatics in a flow scene
    if not scene.electric:
        assert d1 > d0  # a uniaxial extension (Ca_f > 0) stretches along the axis
    elif scene.electric.periodic:
        # the RBC's periodic state at omega C_m = 2.5: compressive at the equator, the axis lengthens
        assert d1 > d0 and state.charge is None
    else:
        # DC from an uncharged membrane: the charge builds up (after 0.06 t_e, before t_MW, the shape
        # has barely felt the field: no sign to check)
        q = np.concatenate([np.ravel(x) for x in jax.tree.leaves(state.charge)])
        assert np.all(np.isfinite(q)) and np.max(np.abs(q)) > 1e-3


def test_physical_units_give_the_nondimensional_groups():
    s = Scene.from_dict(
        {
            "physical": {
                **RBC,
                "bending_modulus": "2e-19 J",
                "duration": "130 ms",
                "save_interval": "2.5 ms",
                "viscosity_in": "8 mPa*s",
            }
        }
    )
    mu, a, rate, e_s = 1.6e-3, 5e-6, 75.0, 6.1e-6
    t_h = mu * a / e_s
    assert math.isclose(s.flow.Ca_f, mu * a * rate / e_s, rel_tol=1e-12)
    assert math.isclose(s.membrane.kappa_b, 2e-19 / (a**2 * e_s), rel_tol=1e-12)
    assert math.isclose(s.flow.viscosity_ratio, 5.0, rel_tol=1e-12)
    assert math.isclose(s.run.t_end, 0.130 / t_h, rel_tol=1e-12)
    assert math.isclose(s.run.save_every, 2.5e-3 / t_h, rel_tol=1e-12)
    assert math.isclose(s.time_unit_s(), t_h, rel_tol=1e-12)
    origin = {name: how for name, _, how in info.groups(s)}
    assert origin["flow.Ca_f"] == "= mu_out a strain_rate / E_s"
    assert origin["membrane.C"] == "given"


def test_unit_spellings_and_the_shear_modulus_by_law():
    # the same quantity in other units, with the micro sign, gives the same groups
    a = Scene.from_dict({"physical": RBC})
    b = Scene.from_dict(
        {
            "physical": {
                "radius": "0.005 mm",
                "young_modulus": "6.1e-6 N/m",
                "viscosity_out": "0.0016 Pa*s",
                "strain_rate": "4500 1/min",
            }
        }
    )
    c = Scene.from_dict({"physical": {**RBC, "radius": "5 µm"}})
    assert math.isclose(a.flow.Ca_f, b.flow.Ca_f, rel_tol=1e-12) and math.isclose(
        a.flow.Ca_f, c.flow.Ca_f, rel_tol=1e-12
    )
    # E_s from G: Skalak 2G(1+2C)/(1+C), neo-Hookean 3G
    g = {k: v for k, v in RBC.items() if k != "young_modulus"} | {"shear_modulus": "2 uN/m"}
    for law, C, e_s in [("skalak", 1.0, 6e-6), ("skalak", 10.0, 2 * 2e-6 * 21 / 11), ("neo_hookean", 1.0, 6e-6)]:
        s = Scene.from_dict({"membrane": {"law": law, "C": C}, "physical": g})
        assert math.isclose(s.physical.scale("E_s"), e_s, rel_tol=1e-12)
        assert math.isclose(s.flow.Ca_f, 1.6e-3 * 5e-6 * 75 / e_s, rel_tol=1e-12)
    drop = Scene.from_dict(
        {
            "membrane": {"law": "drop"},
            "physical": {
                "radius": "5 um",
                "viscosity_out": "1 mPa*s",
                "strain_rate": "10 1/s",
                "surface_tension": "5 mN/m",
            },
        }
    )
    assert math.isclose(drop.flow.Ca_f, 1e-3 * 5e-6 * 10 / 5e-3, rel_tol=1e-12)


def test_run_conserve_volume_reaches_the_model_and_the_resolved_scene(tmp_path):
    sc = _scene(tmp_path, "[shape]\nn = 12\n[run]\nconserve_volume = true\n")
    assert sc.build().conserve_volume and sc.resolved()["nondimensional"]["conserve_volume"] is True
    assert not _scene(tmp_path, "[shape]\nn = 12\n").build().conserve_volume  # off by default


def test_resolved_scene_round_trips_through_json():
    s = Scene.from_dict(
        {"scene": {"name": "rbc"}, "membrane": {"C": 10.0}, "physical": {**RBC, "bending_modulus": "2e-19 J"}}
    )
    d = json.loads(s.to_json())
    assert d["physical"]["inputs"]["radius"] == "5 um"
    assert d["physical"]["derived"]["Ca_f"]["formula"] == "mu_out a strain_rate / E_s"
    assert math.isclose(d["physical"]["scales"]["t_H"]["value"], 1.6e-3 * 5e-6 / 6.1e-6)
    assert d["nondimensional"]["Ca_f"] == s.flow.Ca_f and d["nondimensional"]["C"] == 10.0
    assert Scene.from_resolved(s.to_json()) == s
    plain = Scene.from_toml(EXAMPLES[0])
    assert Scene.from_resolved(plain.resolved()) == plain


def test_a_new_quantity_is_one_registry_entry(monkeypatch):
    # a quantity is one QUANTITIES entry (dimension, range), a group one GROUPS entry
    q = dict(units.QUANTITIES)
    q["membrane_viscosity"] = units.Quantity("N*s/m", 0.0, 1.0, "membrane surface viscosity mu_s", "N*s/m")
    groups = units.GROUPS + (
        units.Group(
            "Bq",
            "membrane",
            "membrane_viscosity",
            ("membrane_viscosity", "mu", "a"),
            "mu_s / (mu_out a)",
            lambda v: v["membrane_viscosity"] / (v["mu"] * v["a"]),
        ),
    )
    monkeypatch.setattr(units, "QUANTITIES", q)
    monkeypatch.setattr(units, "GROUPS", groups)
    p = units.resolve({"radius": "5 um", "viscosity_out": "1 mPa*s", "membrane_viscosity": "1e-8 N*s/m"})
    assert math.isclose(p.group_values()["Bq"], 1e-8 / (1e-3 * 5e-6), rel_tol=1e-12)
    with pytest.raises(ValueError, match=r"physical.membrane_viscosity: .* wrong for this key.*N\*s/m"):
        units.resolve({"membrane_viscosity": "1e-8 N/m"})
    # the electric quantities are such entries
    p = units.resolve(
        {
            "radius": "5 um",
            "young_modulus": "6.1 uN/m",
            "conductivity_out": "0.74 S/m",
            "conductivity_in": "780 mS/m",
            "permittivity_out": 70,
            "viscosity_out": "1 mPa*s",
            "membrane_capacitance": "3.5 uF/cm^2",
            "field_strength": "1.5 kV/cm",
        },
        time_unit="t_e",
    )
    assert math.isclose(dict(p.si)["membrane_capacitance"], 0.035, rel_tol=1e-12)
    assert math.isclose(dict(p.si)["field_strength"], 1.5e5, rel_tol=1e-12)
    assert math.isclose(p.group_values()["sigma_r"], 0.78 / 0.74, rel_tol=1e-12)
    with pytest.raises(ValueError, match=r"physical.membrane_capacitance: .* wrong for this key.*F/m\^2"):
        units.resolve({"membrane_capacitance": "0.035 F/m"})


BAD = [
    # (what, scene text, fragments the message must contain)
    ("unknown key", '[physical]\nradius_um = "5 um"\n', ["unknown key physical.radius_um", "radius", "strain_rate"]),
    ("unknown table", "[flows]\nCa_f = 0.1\n", ["unknown table [flows]", "flow"]),
    ("unknown group key", "[flow]\nCaf = 0.1\n", ["unknown key flow.Caf", "Ca_f"]),
    (
        "missing unit",
        '[physical]\nradius = "5"\n',
        ["physical.radius", "missing unit", "[length]", "valid range", "um"],
    ),
    ("number, no string", "[physical]\nradius = 5\n", ["physical.radius", "missing number or unit", 'radius = "5 um"']),
    ("wrong dimension", '[physical]\nradius = "5 s"\n', ["physical.radius", "[time]", "[length]", "valid range"]),
    (
        "out of range",
        '[physical]\nradius = "5 km"\n',
        ["physical.radius", "valid range is [0.001, 1e+06] um", "'5 km'"],
    ),
    ("unreadable unit", '[physical]\nradius = "5 furlongs_per_fortnight"\n', ["physical.radius", "cannot read"]),
    ("malformed TOML", '[physical]\nradius = "5 um\n', ["malformed TOML"]),
    (
        "derived out of range",
        '[physical]\nradius = "5 um"\nyoung_modulus = "6.1 uN/m"\nviscosity_out = "1.6 mPa*s"\n'
        'strain_rate = "1e5 1/s"\n',
        ["flow.Ca_f", "derived from [physical]", "valid range is [-10, 10]"],
    ),
    (
        "given twice",
        '[flow]\nCa_f = 0.1\n[physical]\nradius = "5 um"\nyoung_modulus = "6.1 uN/m"\n'
        'viscosity_out = "1.6 mPa*s"\nstrain_rate = "75 1/s"\n',
        ["flow.Ca_f is given and also derived", "give one"],
    ),
    (
        "incomplete",
        '[physical]\nstrain_rate = "75 1/s"\n',
        ["physical.strain_rate", "also needs", "viscosity_out", "radius"],
    ),
    ("two tension units", '[physical]\nyoung_modulus = "6 uN/m"\nshear_modulus = "2 uN/m"\n', ["one tension unit"]),
    ("units in a group", '[flow]\nCa_f = "0.1 1/s"\n', ["flow.Ca_f", "nondimensional number", "[physical]"]),
    ("group range", "[flow]\nCa_f = 20.0\n", ["flow.Ca_f", "valid range is [-10, 10]"]),
    ("odd n", "[shape]\nn = 31\n", ["shape.n", "even integer"]),
    ("bad name", '[scene]\nname = "a/b"\n', ["scene.name"]),
    # issue 17: names that are no file stem, huge text, step budgets, time grids, contour files
    ("name '..'", '[scene]\nname = ".."\n', ["scene.name", "starting with a letter, digit or '_'", "'..'"]),
    ("name empty", '[scene]\nname = ""\n', ["scene.name", "1 to 200"]),
    ("name too long", f'[scene]\nname = "{"a" * 201}"\n', ["scene.name", "1 to 200", "(203 characters)"]),
    (
        "description too long",
        f'[scene]\ndescription = "{"x" * 10_001}"\n',
        ["scene.description", "at most 10000 characters", "(10003 characters)"],
    ),
    ("max_steps zero", "[run]\nmax_steps = 0\n", ["run.max_steps", "integer in [1, 1000000000]", "got 0"]),
    ("max_steps negative", "[run]\nmax_steps = -5\n", ["run.max_steps", "got -5"]),
    ("max_steps huge", "[run]\nmax_steps = 10000000000\n", ["run.max_steps", "[1, 1000000000]"]),
    ("dt negative", "[run]\ndt = -1.0\n", ["run.dt", "valid range is (0, inf)"]),
    ("dt beyond t_end", "[run]\nt_end = 5.0\ndt = 10.0\n", ["run.dt", "more than run.t_end = 5"]),
    ("volume_limit", "[run]\nvolume_limit = 2.0\n", ["run.volume_limit", "valid range is (0, 1]"]),
    (
        "too many snapshots",
        "[run]\nt_end = 100.0\nsave_every = 1e-9\n",
        ["run.save_every", "1e+11 snapshots", "at most 100000", "save_every >= 0.001"],
    ),
    (
        "too many snapshots, derived",
        '[physical]\nradius = "5 um"\nyoung_modulus = "6.1 uN/m"\nviscosity_out = "1.6 mPa*s"\n'
        'duration = "10 s"\nsave_interval = "1 ns"\n',
        ["run.save_every (= save_interval / t_H, derived from [physical])", "at most 100000"],
    ),
    (
        "contour file missing",
        '[shape]\nkind = "contour"\nfile = "nope.txt"\n',
        ["shape.file", "nope.txt: no such file"],
    ),
    ("contour file a folder", '[shape]\nkind = "contour"\nfile = "."\n', ["shape.file", "a folder"]),
    (
        "contour file not numbers",
        '[shape]\nkind = "contour"\nfile = "s.toml"\n',
        ["shape.file", "s.toml: not a table of numbers"],
    ),
    ("empty file", "", ["s.toml: no tables", "[shape]", "[run]", "docs/guide/scenes.md"]),
    ("comments only", "# a scene\n\n", ["s.toml: no tables"]),
    ("nan in an unused key", "[shape]\nepsilon = nan\n", ["shape.epsilon", "expected a finite number, got nan"]),
    ("key outside a table", "n = 8\n", ["n: a key outside any table, got 8", "'shape'"]),
    # electric scenes
    (
        "negative sigma_r",
        "[electric]\nCa_e = 0.1\nsigma_r = -1.0\nCm = 50.0\n",
        ["electric.sigma_r", "got -1", "valid range is (1e-06, 1e+06]"],
    ),
    (
        "unknown electric key",
        "[electric]\nCa_e = 0.1\nsigmar = 1.0\n",
        ["unknown key electric.sigmar", "sigma_r", "omega_unit"],
    ),
    ("electric without Ca_e", "[electric]\nsigma_r = 1.0\nCm = 50.0\n", ["electric.Ca_e", "physical.field_strength"]),
    ("electric without Cm", "[electric]\nCa_e = 0.1\nsigma_r = 1.0\n", ["electric.Cm", "membrane_capacitance"]),
    (
        "electric number with a unit",
        '[electric]\nCa_e = 0.1\nsigma_r = 1.0\nCm = "0.035 F/m^2"\n',
        ["electric.Cm", "nondimensional number", "[physical]", "membrane_capacitance"],
    ),
    (
        "bad omega_unit",
        '[electric]\nCa_e = 0.1\nsigma_r = 1.0\nCm = 50.0\nomega = 2.5\nomega_unit = "MHz"\n',
        ["electric.omega_unit", "'t_e', 't_cap', 'Cm_t_e'", "'MHz'"],
    ),
    (
        "bad charging",
        '[electric]\nCa_e = 0.1\nsigma_r = 1.0\nCm = 50.0\ncharging = "fast"\n',
        ["electric.charging", "'full', 'simplified'"],
    ),
    (
        "periodic not a bool",
        '[electric]\nCa_e = 0.1\nsigma_r = 1.0\nCm = 50.0\nperiodic = "yes"\n',
        ["electric.periodic", "true or false"],
    ),
    ("conserve_volume not a bool", "[run]\nconserve_volume = 1\n", ["run.conserve_volume", "true or false"]),
    (
        "negative t_H",
        "[electric]\nCa_e = 0.1\nsigma_r = 1.0\nCm = 50.0\nt_H = -1.0\n",
        ["electric.t_H", "valid range is (0, inf)"],
    ),
    (
        "k_f and t_H disagree",
        "[flow]\nkinematic_factor = 0.5\n[electric]\nCa_e = 0.1\nsigma_r = 1.0\nCm = 50.0\nt_H = 100.0\n",
        ["flow.kinematic_factor = 0.5 contradicts electric.t_H = 100", "give one"],
    ),
    (
        "conductivity missing unit",
        '[physical]\nconductivity_out = "0.74"\n',
        ["physical.conductivity_out", "missing unit", "S/m", "valid range"],
    ),
    (
        "C_m wrong dimension",
        '[physical]\nmembrane_capacitance = "0.035 F/m"\n',
        ["physical.membrane_capacitance", "wrong for this key", "F/m^2", "valid range [1e-06, 10] F/m^2"],
    ),
    (
        "G_m wrong dimension",
        '[physical]\nmembrane_conductance = "0.1 S/m"\n',
        ["physical.membrane_conductance", "wrong for this key", "S/m^2"],
    ),
    (
        "field in V",
        '[physical]\nfield_strength = "100 V"\n',
        ["physical.field_strength", "wrong for this key", "kV/cm"],
    ),
    (
        "permittivity with a unit",
        '[physical]\npermittivity_out = "6.2e-10 F/m"\n',
        ["physical.permittivity_out", "plain number", "eps0"],
    ),
    (
        "permittivity range",
        "[physical]\npermittivity_out = 0.5\n",
        ["physical.permittivity_out", "valid range is [1, 10000]"],
    ),
    ("frequency in rad/s", '[physical]\nfrequency = "1e7 rad/s"\n', ["physical.frequency", "angular_frequency", "Hz"]),
    (
        "angular frequency in Hz",
        '[physical]\nangular_frequency = "10 MHz"\n',
        ["physical.angular_frequency", "physical.frequency"],
    ),
    (
        "two frequencies",
        '[physical]\nfrequency = "1 MHz"\nangular_frequency = "1e6 rad/s"\n',
        ["one of frequency", "angular_frequency"],
    ),
    (
        "k_f needs t_H",
        "[electric]\nCa_e = 0.1\nsigma_r = 1.0\nCm = 50.0\n[physical]\npermittivity_out = 80\n"
        'conductivity_out = "1 S/m"\n',
        ["physical.conductivity_out", "electric.t_H", "also needs", "viscosity_out"],
    ),
    (
        "field without permittivity",
        '[physical]\nradius = "5 um"\nyoung_modulus = "6.1 uN/m"\nfield_strength = "1 kV/cm"\n',
        ["physical.field_strength", "electric.Ca_e", "also needs", "permittivity_out"],
    ),
    (
        "derived Ca_e out of range",
        '[electric]\nsigma_r = 1.0\nCm = 50.0\n[physical]\nradius = "5 um"\nyoung_modulus = "6.1 uN/m"\n'
        'permittivity_out = 70\nfield_strength = "1000 kV/cm"\n',
        ["electric.Ca_e (= eps_e eps0 a E0^2 / E_s, derived from [physical])", "valid range is [0, 1000]"],
    ),
    (
        "sigma_r given twice",
        '[electric]\nCa_e = 0.1\nsigma_r = 1.0\nCm = 50.0\n[physical]\nconductivity_out = "1 S/m"\n'
        'conductivity_in = "1 S/m"\nradius = "5 um"\nyoung_modulus = "6.1 uN/m"\nviscosity_out = "1 mPa*s"\n'
        "permittivity_out = 80\n",
        ["electric.sigma_r is given and also derived", "give one"],
    ),
    (
        "omega unit with a physical frequency",
        '[electric]\nCa_e = 0.1\nsigma_r = 1.0\nCm = 50.0\nomega_unit = "t_cap"\n'
        "periodic = true\n"
        '[physical]\nfrequency = "1 MHz"\npermittivity_out = 80\nconductivity_out = "1 S/m"\n',
        ["electric.omega_unit", "1/t_e"],
    ),
    ("scene not a table", "scene = 5\n", ["[scene] must be a table", "5"]),
    ("integer beyond float64", "[flow]\nCa_f = 1" + "0" * 400 + "\n", ["flow.Ca_f", "finite number", "401 digits"]),
]


@pytest.mark.parametrize("what,text,fragments", BAD, ids=[b[0] for b in BAD])
def test_bad_scenes_are_refused_with_the_field_unit_and_range(tmp_path, what, text, fragments):
    with pytest.raises(ValueError) as e:
        _scene(tmp_path, text)
    for f in fragments:
        assert f in str(e.value), (f, str(e.value))


# the flat record a result file written before the scene became nested specs holds (capjax 0.1.0)
LEGACY = (
    '{"nondimensional": {"C": 1.0, "Ca_e": 0.4, "Ca_f": 0.1, "Cm": 50.0, "Gm": 0.0, "atol": 1e-08, "c0": 0.0, '
    '"charging": "full", "conserve_volume": false, "description": "an old DC run", "eps_r": 1.0, "epsilon": 0.0, '
    '"flow": "quiescent", "kappa_b": 0.001, "kinematic_factor": 1.0, "law": "skalak", "max_steps": 400000, "n": 32, '
    '"name": "dc_old", "omega": 0.0, "omega_unit": "t_e", "periodic": false, "rtol": 1e-06, "save_every": 100.0, '
    '"shape": "evans_fung", "sigma_r": 10.0, "solver": "tsit5", "steady_tol": 1e-05, "t_H": 100.0, '
    '"t_end": 40000.0, "tension": 1.0, "viscosity_ratio": 1.0, "volume_limit": 0.05, "young_modulus": 1.0}, '
    '"physical": null}'
)


def test_nested_specs_keys_types_and_the_flat_record():
    # the known keys and their types are the specs' fields; each table builds its part
    from capjax.scene import KNOWN, TABLES

    for table, spec in TABLES.items():
        assert set(KNOWN[table]) == {f.name for f in dataclasses.fields(spec)}
    assert KNOWN["shape"]["n"] is int and KNOWN["run"]["conserve_volume"] is bool and KNOWN["electric"]["Ca_e"] is float
    assert KNOWN["scene"] == {"name": str, "description": str}
    # an old result file's flat record reads back, and is written again the same
    old = Scene.from_resolved(LEGACY)
    assert old.electric.Ca_e == 0.4 and old.electric.t_H == 100.0 and old.shape.kind == "evans_fung"
    # ... with the keys added since at their defaults (the accuracy-driven N: off)
    expected = json.loads(LEGACY)
    expected["nondimensional"].update(max_n=256)  # (a key that is None, as run.accuracy here, is left out)
    assert old.to_json() == json.dumps(expected, sort_keys=True)
    # replace by table; a changed key is a difference under its flat name
    s = Scene.from_toml(EXAMPLES[0])
    t = s.replace(shape={"n": 16}, run={"t_end": 7.0}, scene={"description": "x"})
    assert (t.shape.n, t.run.t_end, t.description) == (16, 7.0, "x") and t.membrane == s.membrane
    assert t.differences(s) == ["n", "t_end"]
    with pytest.raises(ValueError, match="shape.n"):
        s.replace(shape={"n": 31})


def test_valid_ranges_come_from_the_physics_modules_under_the_scene_keys(tmp_path):
    # the Modules check the ranges (Bending: kappa_b in (0, inf), 0 meaning none; Extensional: Ca_f;
    # MembraneElectrics: sigma_r; the boundary integral: lambda); the scene's message names the key
    for text, fragments in [
        ("[membrane]\nkappa_b = -1.0\n", ["membrane.kappa_b (0: no bending)", "valid range is (0, inf)"]),
        ("[flow]\nviscosity_ratio = 0.0\n", ["flow.viscosity_ratio", "valid range is [0.001, 1000]"]),
        ("[flow]\nkinematic_factor = 0.0\n", ["flow.kinematic_factor", "valid range is (0, inf)"]),
        ("[membrane]\nC = 0.0\n", ["membrane.C", "valid range is (0, 10000]"]),
        ('[shape]\nkind = "legendre_p2"\nepsilon = 2.5\n', ["shape.epsilon", "[-0.95, 1.9]"]),
        ("[run]\nrtol = 2.0\n", ["run.rtol", "valid range is [1e-14, 1]"]),
        ('[run]\nsolver = "rk4"\n', ["run.solver", "'tsit5'"]),
        ('[run]\nsolver = "euler"\n', ["run.dt"]),
        ("[electric]\nCa_e = 0.1\nsigma_r = 1.0\nCm = 50.0\nomega = 2e6\n", ["electric.omega", "[0, 1e+06]"]),
        (
            '[electric]\nCa_e = 0.1\nsigma_r = 1.0\nCm = 50.0\nomega = 1e8\nomega_unit = "Cm_t_e"\n',
            ["electric.omega (in 1/t_e)", "got 2e+06"],
        ),
        (
            '[physical]\nradius = "5 um"\nyoung_modulus = "6.1 uN/m"\nviscosity_in = "1e-6 mPa*s"\n'
            'viscosity_out = "1 mPa*s"\n',
            ["flow.viscosity_ratio (= mu_in / mu_out, derived from [physical])", "valid range"],
        ),
    ]:
        with pytest.raises(ValueError) as e:
            _scene(tmp_path, text)
        for f in fragments:
            assert f in str(e.value), (f, str(e.value))
    # a large bending rigidity is physical (a vesicle with a small E_s); 0 builds no bending
    assert _scene(tmp_path, "[membrane]\nkappa_b = 5.0\n[shape]\nn = 8\n").build().bending.rigidity == 5.0
    assert _scene(tmp_path, "[membrane]\nkappa_b = 0.0\nc0 = 500.0\n").membrane.bending() is None


def test_scene_files_that_are_not_toml_text_are_refused_by_name(tmp_path):
    # issue 17: binary, a folder, a FIFO (reading it would wait for ever), too large; and a
    # contour file whose rows are single numbers or whose meridian is refused by `from_contour`
    binary = tmp_path / "binary.toml"
    binary.write_bytes(bytes(range(256)) * 4)
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    big = tmp_path / "big.toml"
    big.write_text("# " + "x" * 1_000_000 + "\n")
    for path, fragment in [
        (binary, "binary.toml: not a text file (UTF-8)"),
        (tmp_path, f"{tmp_path}: a folder"),
        (fifo, "fifo.toml: not a regular file"),
        (big, "big.toml: larger than the limit of 1 MB"),
        (tmp_path / "missing.toml", "missing.toml: no such file"),
    ]:
        with pytest.raises(ValueError, match=re.escape(fragment)):
            Scene.from_toml(path)
    (tmp_path / "one.txt").write_text("0\n1\n2\n")
    (tmp_path / "open.txt").write_text("".join(f"{np.sin(t)} {np.cos(t)}\n" for t in np.linspace(0.1, 3.0, 20)))
    for name, fragment in [
        ("one.txt", "needs two columns (r, y)"),
        ("open.txt", "the meridian must start and end on the axis"),
    ]:
        with pytest.raises(ValueError, match=re.escape(f"shape.file: {tmp_path / name}: {fragment}")):
            _scene(tmp_path, f'[shape]\nkind = "contour"\nfile = "{name}"\n')


def test_solve_options_check_every_field_before_tracing():
    # issue 17: the step budget, the first step and the events' limits (the scene renames them run.*)
    for kw, fragment in [
        ({"max_steps": 0}, "max_steps: must be an integer in [1, 1000000000], got 0"),
        ({"dt0": 0.0}, "dt0: got 0; valid range is (0, inf)"),
        ({"dt0": math.nan}, "dt0: got NaN"),
        ({"pole_gap": -0.1}, "pole_gap: got -0.1; valid range is [0, 1]"),
        ({"spacing_ratio": 2.0}, "spacing_ratio: got 2; valid range is [0, 1]"),
        ({"volume_limit": 0.0}, "volume_limit: got 0; valid range is (0, 1]"),
    ]:
        with pytest.raises(ValueError, match=re.escape(fragment)):
            capjax.SolveOptions(**kw)


def test_a_save_interval_beyond_the_end_saves_the_end_and_info_says_so(tmp_path):
    sc = _scene(tmp_path, "[run]\nt_end = 5.0\nsave_every = 10.0\n")
    assert "only the rest shape and the end state are saved" in "\n".join(info.report(sc))
