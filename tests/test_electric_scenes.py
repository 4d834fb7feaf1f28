"""Electric scenes: the [electric] table, electric quantities in physical units, the paper's RBC
table against capjax's derived groups (docs/method/rbc_parameters.md), `capjax info`, and a short
electric run and plot through the command line."""

import json
import math
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
import xarray as xr
from scipy.constants import epsilon_0
from typer.testing import CliRunner

from capjax import cli, info
from capjax.electrostatics.applied import ElectricField
from capjax.electrostatics.charging import FullCharging, SimplifiedCharging
from capjax.io import netcdf
from capjax.scene import Scene

ROOT = Path(__file__).parent.parent
EXAMPLES = ROOT / "examples"
runner = CliRunner()

# the paper's table (section 3.3, tab:parametertable), SI
A, E_S, MU, EPS_E, EPS_I, SIG_E, SIG_I, C_M, G_M = 5e-6, 6.1e-6, 1.6e-3, 70.0, 42.0, 0.74, 0.78, 0.035, 0.1
T_E = EPS_E * epsilon_0 / SIG_E
T_H = MU * A / E_S


def _invoke(*args):
    return runner.invoke(cli.app, [str(a) for a in args])


def test_rbc_table_gives_the_papers_groups_with_two_documented_exceptions():
    s = Scene.from_toml(EXAMPLES / "rbc_ac_physical.toml")
    e = s.electric
    # what the paper quotes, as capjax computes it from the table
    assert round(e.sigma_r, 3) == 1.054 and math.isclose(e.sigma_r, SIG_I / SIG_E, rel_tol=1e-12)
    assert math.isclose(e.eps_r, 0.6, rel_tol=1e-12)
    assert round(e.Cm) == 282 and math.isclose(e.Cm, A * C_M / (EPS_E * epsilon_0), rel_tol=1e-12)
    assert math.isclose(e.Gm, 6.757e-7, rel_tol=1e-3) and math.isclose(e.Gm, 6.75e-7, rel_tol=2e-3)  # printed truncated
    # lambda = 5: the table has no internal viscosity; the example takes mu_i = 8 mPa s (= 5 mu_e)
    assert math.isclose(s.flow.viscosity_ratio, 5.0, rel_tol=1e-12)
    # Ca_e = 1 at E0 = sqrt(E_s / (eps_e eps0 a)) = 0.444 kV/cm: the paper's "0.45 kV/cm", rounded
    e0 = math.sqrt(E_S / (EPS_E * epsilon_0 * A))
    assert math.isclose(e0 / 1e5, 0.4437, rel_tol=1e-3) and abs(e0 / 1e5 / 0.45 - 1) < 0.015
    assert math.isclose(e.Ca_e, EPS_E * epsilon_0 * A * 0.444e5**2 / E_S, rel_tol=1e-12) and abs(e.Ca_e - 1) < 2e-3
    # omega = 2.5 in 1/(C_m t_e) (the paper's "t_cap = 282 t_e"): 1.06e7 rad/s, f = 1.68 MHz; the
    # paper's "~10 MHz" is that angular frequency read as a frequency
    w = e.omega_te() / T_E
    assert math.isclose(e.omega_te() * e.Cm, 2.5, rel_tol=1e-12)
    assert math.isclose(w, 1.0571e7, rel_tol=1e-3) and math.isclose(w / (2 * math.pi), 1.6825e6, rel_tol=1e-3)
    assert abs(w / 1e7 - 1) < 0.06
    # ... while in the paper's section 2.3 unit, t_cap = C_m (1/2 + 1/sigma_r) = 409 t_e, it would be 7.3e6 1/s
    assert math.isclose(e.charging_time(), 409.05, rel_tol=1e-4)
    # exception: t_H / t_e is 1.566e6, 2.505 times the printed 0.625e6 (docs/method/rbc_parameters.md)
    assert math.isclose(e.t_H, T_H / T_E, rel_tol=1e-12) and math.isclose(e.t_H, 1.5658e6, rel_tol=1e-4)
    assert math.isclose(e.t_H / 0.625e6, 2.5053, rel_tol=1e-3)
    # the scales and the time unit (periodic mode: hydrodynamic time, k_f = 1)
    assert s.time_unit == "t_H" and s.kinematic_factor_used() == 1.0
    assert math.isclose(s.physical.scale("t_e"), 8.3756e-10, rel_tol=1e-4)
    assert math.isclose(s.time_unit_s(), 1.3115e-3, rel_tol=1e-4)
    assert math.isclose(s.run.t_end, 0.4 / T_H, rel_tol=1e-12)
    # the model: simplified charging, periodic, omega in 1/t_e
    ef = s.build().electric
    assert isinstance(ef, ElectricField) and ef.periodic and isinstance(ef.charging, SimplifiedCharging)
    assert math.isclose(float(ef.omega), 2.5 / e.Cm, rel_tol=1e-12)
    # the doc quotes the same numbers
    doc = (ROOT / "docs" / "method" / "rbc_parameters.md").read_text()
    for text in ("1.054", "282.35", "6.757e-7", "1.566e6", "0.625e6", "0.444 kV/cm", "1.057e7", "1.68 MHz", "8 mPa"):
        assert text in doc, text


def test_electric_quantities_in_physical_units():
    # a DC capsule of the paper's section 3.2 "typical set" in physical units: E_s = 0.1 N/m,
    # mu = 0.89 mPa s, sigma_e = 10 mS/m, eps_e = 80, a = 5 um: t_H / t_e = 0.63 ("t_H = t_e = 1")
    phys = {
        "radius": "5 um",
        "young_modulus": "0.1 N/m",
        "viscosity_out": "0.89 mPa*s",
        "permittivity_out": 80,
        "permittivity_in": "80",
        "conductivity_out": "10 mS/m",
        "conductivity_in": "0.1 S/m",
        "membrane_capacitance": "1 uF/cm^2",
        "field_strength": "2000 V/cm",
        "duration": "1 us",
    }
    s = Scene.from_dict({"physical": phys})
    t_e, t_h = 80 * epsilon_0 / 0.01, 0.89e-3 * 5e-6 / 0.1
    e = s.electric
    assert s.electric and s.flow.kind == "quiescent" and not e.periodic and e.charging == "full"
    assert s.time_unit == "t_e" and math.isclose(s.time_unit_s(), t_e, rel_tol=1e-12)
    assert math.isclose(e.t_H, t_h / t_e, rel_tol=1e-12) and math.isclose(e.t_H, 0.628, rel_tol=1e-3)
    assert math.isclose(s.kinematic_factor_used(), t_e / t_h, rel_tol=1e-12)
    assert math.isclose(s.run.t_end, 1e-6 / t_e, rel_tol=1e-12)  # durations in t_e with a charge state
    assert math.isclose(e.sigma_r, 10.0) and e.eps_r == 1.0 and e.Gm == 0.0
    assert math.isclose(e.Cm, 5e-6 * 0.01 / (80 * epsilon_0), rel_tol=1e-12)
    assert math.isclose(e.Ca_e, 80 * epsilon_0 * 5e-6 * 2e5**2 / 0.1, rel_tol=1e-12)
    # frequency in Hz and angular frequency in rad/s: omega t_e = 2 pi f t_e
    f = Scene.from_dict({"physical": phys | {"frequency": "1 MHz"}})
    w = Scene.from_dict({"physical": phys | {"angular_frequency": f"{2 * math.pi * 1e6} rad/s"}})
    assert math.isclose(f.electric.omega, 2 * math.pi * 1e6 * t_e, rel_tol=1e-12)
    assert math.isclose(f.electric.omega, w.electric.omega, rel_tol=1e-12)
    # round trip of the resolved scene, and the groups' origins
    assert Scene.from_resolved(s.to_json()) == s
    d = json.loads(s.to_json())
    assert d["physical"]["scales"]["t_e"]["unit"] == "s" and d["physical"]["scales"]["E_0"]["value"] == 2e5
    origin = {name: how for name, _, how in info.groups(s)}
    assert origin["electric.Ca_e"] == "= eps_e eps0 a E0^2 / E_s" and origin["electric.Cm"] == "= a C_m / (eps_e eps0)"


def test_electric_table_defaults_units_of_omega_and_what_is_built():
    base = {"electric": {"Ca_e": 0.1, "sigma_r": 2.0, "Cm": 10.0}}
    s = Scene.from_dict(base)
    e = s.electric
    assert (e.eps_r, e.Gm, e.omega, e.omega_unit, e.charging, e.periodic, e.t_H) == (
        1.0,
        0.0,
        0.0,
        "t_e",
        "full",
        False,
        None,
    )
    assert s.flow.kind == "quiescent" and s.time_unit == "t_e" and s.kinematic_factor_used() == 1.0
    m = s.build()
    assert (
        m.electric is not None
        and isinstance(m.electric.charging, FullCharging)
        and m.initial_state().charge is not None
    )
    assert m.electric.dc and m.electric.omega is None  # omega = 0 in the scene: a DC field, chosen once here
    # a flow scene builds no field and carries no charge
    flow = Scene.from_dict({"flow": {"Ca_f": 0.05}})
    assert not flow.electric and flow.flow.kind == "extensional" and flow.build().electric is None
    assert "Ca_e" not in flow.as_dict() and flow.time_unit == "t_H"
    # flow and field together: Ca_f alone makes the flow extensional
    both = Scene.from_dict(base | {"flow": {"Ca_f": 0.05}})
    assert both.flow.kind == "extensional" and both.build().electric is not None
    # omega units: 1/t_e, 1/t_cap (section 2.3: C_m (1/2 + 1/sigma_r) = 10 t_e) and 1/(C_m t_e)
    for unit, per in (("t_e", 1.0), ("t_cap", 10.0), ("Cm_t_e", 10.0 * 1.0)):
        e = base["electric"] | {"omega": 2.5, "omega_unit": unit}
        assert math.isclose(Scene.from_dict({"electric": e}).electric.omega_te(), 2.5 / per, rel_tol=1e-12)
    e = base["electric"] | {"sigma_r": 1.0, "omega": 3.0, "omega_unit": "t_cap"}
    assert math.isclose(Scene.from_dict({"electric": e}).electric.omega_te(), 3.0 / 15.0, rel_tol=1e-12)
    # k_f: from t_H, or from flow.kinematic_factor, consistent if both
    assert Scene.from_dict({"electric": base["electric"] | {"t_H": 100.0}}).kinematic_factor_used() == 0.01
    kf = Scene.from_dict(base | {"flow": {"kinematic_factor": 0.01}})
    assert kf.kinematic_factor_used() == 0.01 and kf.t_H_in_te() == 100.0
    # periodic: time in t_H, k_f = flow.kinematic_factor, t_H only places the time scales
    p = Scene.from_dict({"electric": base["electric"] | {"periodic": True, "t_H": 1e6}})
    assert p.time_unit == "t_H" and p.kinematic_factor_used() == 1.0 and p.build().initial_state().charge is None
    assert any("t_cap << t_H" in n and "holds" in n for n in info.notes(p))
    bad = Scene.from_dict({"electric": base["electric"] | {"periodic": True, "t_H": 100.0}})
    assert any("DOES NOT hold" in n for n in info.notes(bad))
    # the field's parameters are the scene's (and a changed Ca_e is a scene difference)
    assert s.replace(electric={"Ca_e": 0.2}).differences(s) == ["Ca_e"]


def test_info_prints_electric_groups_and_time_scales_in_seconds():
    res = _invoke("info", EXAMPLES / "rbc_ac_physical.toml")
    assert res.exit_code == 0, res.output
    out = res.output
    assert "AC electric field (simplified charging, periodic state and cycle-averaged traction" in out
    for text in (
        "electric.sigma_r         1.05405      = sigma_i / sigma_e",
        "electric.Cm              282.352      = a C_m / (eps_e eps0)",
        "electric.Gm              6.75676e-07  = a G_m / sigma_e",
        "electric.Ca_e            1.0015       = eps_e eps0 a E0^2 / E_s",
        "electric.eps_r           0.6          = eps_i / eps_e",
        "flow.viscosity_ratio     5            = mu_in / mu_out",
        "electric.omega           2.5          given, in 1/(Cm t_e)",
        "electric.t_H             1.56583e+06  = (mu_out a / E_s) / (eps_e eps0 / sigma_e)",
        "time scales (time unit t_H",
        "t_H = mu a / E_s (time unit)",
        "= 0.001311 s",
        "t_e = eps_e eps0 / sigma_e",
        "= 8.376e-10 s",
        "t_cap = Cm (1/2 + 1/sigma_r) t_e",
        "= 3.426e-07 s",
        "Cm t_e (the paper's RBC 't_cap')",
        "= 2.365e-07 s",
        "t_MW = (2 + eps_r)/(2 + sigma_r) t_e",
        "= 7.13e-10 s",
        "period 2 pi / omega",
        "note: periodic mode assumes t_cap << t_H: t_cap / t_H = 0.000261",
        "frequency f = omega / 2 pi = 1.682e+06 Hz",
        "membrane_capacitance     0.035 F/m^2",
        "t_e = 8.376e-10 s",
        "E_0 = 4.44e+04 V/m",
    ):
        assert text in out, text
    dc = _invoke("info", EXAMPLES / "dc_sigma10_Ca0.4_kf0.01.toml").output
    for text in (
        "DC electric field (full charging integrated in time)",
        "electric.t_H             100          given",
        "k_f = 1 / t_H            0.01",
        "time scales (time unit t_e",
        "t_e = eps_e eps0 / sigma_e (time unit)",
        "t_H = mu a / E_s                                      100 t_e",
        "t_cap = Cm (1/2 + 1/sigma_r) t_e (paper 2.3)           30 t_e",
    ):
        assert text in dc, text


SCENE = """
[scene]
name = "rbc_ac_short"
[shape]
kind = "evans_fung"
n = 8
[membrane]
law = "skalak"
C = 1.0
kappa_b = 1e-3
[electric]
Ca_e = 1.0
sigma_r = 1.054
eps_r = 0.6
Cm = 282.0
Gm = 6.75e-7
omega = 2.5
omega_unit = "Cm_t_e"
charging = "simplified"
periodic = true
[run]
t_end = 0.5
save_every = 0.5
solver = "euler"
dt = 0.25
"""


def test_a_short_periodic_run_writes_vm_and_plot_draws_it(tmp_path):
    # the cheapest electric run: N = 8, two Euler steps of the AC periodic (quasi-static) mode
    p = tmp_path / "rbc_ac_short.toml"
    p.write_text(SCENE)
    res = _invoke("run", p, "--out", tmp_path, "--no-progress", "--no-figure")
    assert res.exit_code == 0, res.output
    nc = tmp_path / "rbc_ac_short.nc"
    with xr.open_dataset(nc) as ds:
        vm = ds["transmembrane_potential"].values
        assert vm.shape == (2, 9) and np.all(np.isfinite(vm))
        assert ds["transmembrane_potential"].attrs["scaled_by"].startswith("E_0 a")
        assert np.all(vm >= 0) and vm[-1].max() > 0.1  # amplitudes |V_m|
        assert vm[0, 0] == pytest.approx(vm[0, -1], rel=1e-10)  # up-down symmetric
        for v in ("normal_field_in", "normal_field_out"):
            assert v in ds
        scene = json.loads(ds.attrs["scene"])["nondimensional"]
        assert scene["periodic"] is True and scene["Ca_e"] == 1.0
        assert float(ds["deformation"].values[-1]) > float(ds["deformation"].values[0])  # the axis lengthens
    # the summary figure has a V_m row; the same result without V_m has none
    assert _invoke("plot", nc).exit_code == 0
    ds = netcdf.load(nc)
    netcdf.write(ds.drop_vars(["transmembrane_potential"]), tmp_path / "novm.nc")
    assert _invoke("plot", tmp_path / "novm.nc").exit_code == 0
    h_vm = mpimg.imread(tmp_path / "rbc_ac_short_summary.png").shape[0]
    h_no = mpimg.imread(tmp_path / "novm_summary.png").shape[0]
    assert h_vm > 1.2 * h_no
