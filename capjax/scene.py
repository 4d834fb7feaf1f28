r"""Scenes: one physical set-up (rest shape, membrane law, bending, flow, electric field, run controls).

A scene is read from TOML and validated before anything compiles: every error
names the field, its unit and its valid range. Each physical quantity may be
given as a nondimensional group (`[flow] Ca_f = 0.1`) or, in a `[physical]`
table, as a string with units (`strain_rate = "10 1/s"`, see `capjax.units`),
from which the group is derived; giving both is an error. `Scene.resolved()`
is the fully resolved scene (physical inputs, scales, derived groups and every
nondimensional field) that goes into each output. `Scene.build()` returns the
`CapsuleModel` with only the physics the scene uses (no bending terms at
$\kappa_b=0$, no double layer at $\lambda=1$, no electrostatics without `[electric]`).

**Electric scenes.** An `[electric]` table adds a uniform field along the axis
(`capjax.electrostatics.applied.ElectricField`)::

    [electric]
    Ca_e = 0.3          # eps_e eps0 a E0^2 / E_s
    sigma_r = 10.0      # sigma_i / sigma_e
    eps_r = 1.0         # eps_i / eps_e                         (default 1)
    Cm = 50.0           # a C_m / (eps_e eps0)
    Gm = 0.0            # a G_m / sigma_e                       (default 0)
    omega = 0.0         # angular frequency of E0 cos(omega t)  (default 0: DC)
    omega_unit = "t_e"  # omega in 1/t_e (default), 1/t_cap, t_cap = Cm (1/2 + 1/sigma_r) t_e
                        # (paper section 2.3), or 1/(Cm t_e) ("Cm_t_e": the paper's RBC section,
                        # "t_cap = 282 t_e", in which its omega = 2.5 is written)
    charging = "full"   # "full" current continuity or "simplified" (RBC) form  (default "full")
    periodic = false    # true: AC periodic state at each shape, cycle-averaged traction
    t_H = 1.0           # (mu a / E_s) / t_e; k_f = 1/t_H       (default 1, the paper's t_H = t_e)

With `periodic = false` the membrane charge is a state variable and time is in
$t_e=\epsilon_e\epsilon_0/\sigma_e$ (`run.t_end`, `run.save_every` too); the shape moves with
$k_f=1/t_H$. With `periodic = true` time is the hydrodynamic $t_H$ ($k_f$ is
`flow.kinematic_factor`, default 1) and `t_H` only places the electric time scales
against the flow's (`capjax info` checks $t_{cap}\ll t_H$). A scene with `[electric]`
and no `[flow] kind` (nor `Ca_f`) has a quiescent far field; both may combine.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import tomllib
from pathlib import Path

import numpy as np

from . import units
from .electrostatics.applied import CHARGING, ElectricField
from .electrostatics.charging import MembraneElectrics
from ._checks import check_range
from .capsule import Bending, CapsuleModel
from .flow.farfield import Extensional, Quiescent
from .geometry import shapes
from .membrane.laws import ConstantTension, NeoHookean, Skalak

SHAPES = ("sphere", "legendre_p2", "evans_fung", "contour")
LAWS = ("skalak", "neo_hookean", "drop")
FLOWS = ("extensional", "quiescent")
OMEGA_UNITS = ("t_e", "t_cap", "Cm_t_e")
ELECTRIC_FIELDS = ("Ca_e", "sigma_r", "eps_r", "Cm", "Gm", "omega", "omega_unit", "charging", "periodic", "t_H")
_ELECTRIC_DEFAULTS = {"eps_r": 1.0, "Gm": 0.0, "omega": 0.0, "omega_unit": "t_e", "charging": "full", "periodic": False}
_ELECTRIC_REQUIRED = {"Ca_e": "physical.field_strength", "sigma_r": "physical.conductivity_in and conductivity_out",
                      "Cm": "physical.membrane_capacitance"}
_KNOWN = {
    "scene": {"name", "description"},
    "shape": {"kind", "n", "epsilon", "file"},
    "membrane": {"law", "C", "young_modulus", "shear_modulus", "tension", "kappa_b", "c0"},
    "flow": {"kind", "Ca_f", "viscosity_ratio", "kinematic_factor"},
    "electric": set(ELECTRIC_FIELDS),
    "run": {"t_end", "save_every", "solver", "rtol", "atol", "dt", "steady_tol", "max_steps", "volume_limit",
            "conserve_volume"},
    "physical": set(units.QUANTITIES),
}
# TOML (table, key) -> Scene field, where the names differ
_FIELD = {("shape", "kind"): "shape", ("membrane", "law"): "law", ("flow", "kind"): "flow",
          ("shape", "file"): "contour_file", ("scene", "name"): "name"}
# run controls that may change between a run and its resume
RESUMABLE_CHANGES = ("t_end", "max_steps")


_NAME = re.compile(r"^[A-Za-z0-9_.+-]+$")


def _typed(where: str, field: str, v):
    """Check a TOML value's type against the Scene field's; ints are accepted for floats."""
    kind = _TYPES.get(field, float)
    if kind is str:
        if not isinstance(v, str):
            raise ValueError(f"{where}: expected a string, got {v!r}")
        return v
    if kind is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise ValueError(f"{where}: expected an integer, got {v!r}")
        return v
    if kind is bool:
        if not isinstance(v, bool):
            raise ValueError(f"{where}: expected true or false, got {v!r}")
        return v
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        hint = ""
        if isinstance(v, str):
            hint = ("; quantities with units go in the [physical] table, e.g. strain_rate = \"10 1/s\" "
                    f"(keys: {', '.join(sorted(units.QUANTITIES))})")
        raise ValueError(f"{where}: expected a nondimensional number, got {v!r}{hint}")
    return float(v)


@dataclasses.dataclass(frozen=True)
class Scene:
    name: str = "scene"
    shape: str = "evans_fung"
    n: int = 32
    epsilon: float = 0.0
    contour_file: str | None = None
    law: str = "skalak"
    C: float = 1.0
    young_modulus: float = 1.0
    shear_modulus: float | None = None
    tension: float = 1.0
    kappa_b: float = 0.0
    c0: float = 0.0
    flow: str | None = None  # None: "extensional", or "quiescent" in an electric scene
    Ca_f: float = 0.1
    viscosity_ratio: float = 1.0
    kinematic_factor: float = 1.0
    t_end: float = 100.0
    save_every: float = 5.0
    solver: str = "tsit5"
    rtol: float = 1e-6
    atol: float = 1e-8
    dt: float | None = None
    steady_tol: float = 1e-5
    max_steps: int = 20000
    volume_limit: float = 0.05  # stop as `volume_lost` beyond this relative volume drift
    conserve_volume: bool = False  # remove the net normal flux (`capsule.remove_net_flux`)
    # [electric]: all None in a scene without a field (see the module docstring)
    Ca_e: float | None = None
    sigma_r: float | None = None
    eps_r: float | None = None
    Cm: float | None = None
    Gm: float | None = None
    omega: float | None = None
    omega_unit: str | None = None
    charging: str | None = None
    periodic: bool | None = None
    t_H: float | None = None
    description: str = ""
    physical: units.Physical | None = dataclasses.field(default=None, compare=True)

    def _name(self, table_key: str) -> str:
        """`table.key` for messages; a group derived from [physical] says so, with its formula."""
        field = table_key.split(".", 1)[1]
        f = None if self.physical is None else self.physical.formula(field)
        return table_key if f is None else f"{table_key} (= {f}, derived from [physical])"

    @property
    def electric(self) -> bool:
        """Whether the scene has an applied electric field."""
        return any(getattr(self, f) is not None for f in ELECTRIC_FIELDS)

    @property
    def charge_state(self) -> bool:
        """Whether the membrane charge is a state variable (an electric scene, not periodic): time in t_e."""
        return self.electric and not self.periodic

    @property
    def time_unit(self) -> str:
        """The unit of the scene's time: "t_e" with a membrane charge state, else "t_H"."""
        return "t_e" if self.charge_state else "t_H"

    def _post_init_electric(self):
        n = self._name
        for f, v in _ELECTRIC_DEFAULTS.items():
            if getattr(self, f) is None:
                object.__setattr__(self, f, v)
        for f, how in _ELECTRIC_REQUIRED.items():
            if getattr(self, f) is None:
                raise ValueError(f"electric.{f}: an electric scene needs it (or {how} in [physical])")
        if self.charging not in CHARGING:
            raise ValueError(f"electric.charging: must be one of {CHARGING}, got {self.charging!r}")
        if self.omega_unit not in OMEGA_UNITS:
            raise ValueError(f"electric.omega_unit: must be one of {OMEGA_UNITS} (omega in 1/t_e, 1/t_cap with "
                             f"t_cap = Cm (1/2 + 1/sigma_r) t_e, or 1/(Cm t_e)), got {self.omega_unit!r}")
        if not isinstance(self.periodic, bool):
            raise ValueError(f"electric.periodic: expected true or false, got {self.periodic!r}")
        check_range(n("electric.Ca_e"), self.Ca_e, 0.0, 1e3)
        check_range(n("electric.sigma_r"), self.sigma_r, 1e-6, 1e6, lo_open=True)
        check_range(n("electric.eps_r"), self.eps_r, 0.0, 1e6, lo_open=True)
        check_range(n("electric.Cm"), self.Cm, 0.0, 1e9, lo_open=True)
        check_range(n("electric.Gm"), self.Gm, 0.0, 1e9)
        check_range(n("electric.omega"), self.omega, 0.0, None)
        check_range("electric.omega (in 1/t_e)", self.omega_te(), 0.0, 1e6)
        if self.t_H is not None:
            check_range(n("electric.t_H"), self.t_H, 0.0, None, lo_open=True)
        if self.charge_state and self.t_H is not None and self.kinematic_factor != 1.0 \
                and not math.isclose(self.kinematic_factor, 1.0 / self.t_H, rel_tol=1e-12):
            raise ValueError(f"flow.kinematic_factor = {self.kinematic_factor:g} contradicts electric.t_H = {self.t_H:g} "
                             "(k_f = 1/t_H with a membrane charge state): give one of them")

    def __post_init__(self):
        n = self._name
        if self.electric:
            self._post_init_electric()
        if self.flow is None:
            object.__setattr__(self, "flow", "quiescent" if self.electric else "extensional")
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise ValueError(f"scene.name: must be letters, digits or '._+-' (it names the output files), got {self.name!r}")
        if self.shape not in SHAPES:
            raise ValueError(f"shape.kind: must be one of {SHAPES}, got {self.shape!r}")
        if self.law not in LAWS:
            raise ValueError(f"membrane.law: must be one of {LAWS}, got {self.law!r}")
        if self.flow not in FLOWS:
            raise ValueError(f"flow.kind: must be one of {FLOWS}, got {self.flow!r}")
        if self.solver not in ("tsit5", "kvaerno5", "euler"):
            raise ValueError(f"run.solver: must be one of ('tsit5', 'kvaerno5', 'euler'), got {self.solver!r}")
        if not isinstance(self.n, int) or self.n < 8 or self.n > 256 or self.n % 2:
            raise ValueError(f"shape.n: must be an even integer in [8, 256], got {self.n!r}")
        if self.shape == "legendre_p2":
            check_range("shape.epsilon", self.epsilon, -0.95, 1.9)
        if self.shape == "contour" and not self.contour_file:
            raise ValueError("shape.file: a contour scene needs the path of an (r, y) text file")
        check_range("membrane.C", self.C, 0.0, 1e4, lo_open=True)
        check_range("membrane.young_modulus", self.young_modulus, 0.0, None, lo_open=True)
        if self.shear_modulus is not None:
            check_range("membrane.shear_modulus", self.shear_modulus, 0.0, None, lo_open=True)
        check_range("membrane.tension", self.tension, 0.0, None, lo_open=True)
        check_range(n("membrane.kappa_b"), self.kappa_b, 0.0, 1.0)
        check_range(n("membrane.c0"), self.c0, -100.0, 100.0)
        check_range(n("flow.Ca_f"), self.Ca_f, -10.0, 10.0)
        check_range(n("flow.viscosity_ratio"), self.viscosity_ratio, 1e-3, 1e3)
        check_range("flow.kinematic_factor", self.kinematic_factor, 0.0, None, lo_open=True)
        check_range(n("run.t_end"), self.t_end, 0.0, None, lo_open=True)
        check_range(n("run.save_every"), self.save_every, 0.0, None, lo_open=True)
        check_range("run.rtol", self.rtol, 1e-14, 1.0)
        check_range("run.atol", self.atol, 0.0, 1.0, lo_open=True)
        check_range("run.steady_tol", self.steady_tol, 0.0, None, lo_open=True)
        check_range("run.volume_limit", self.volume_limit, 0.0, 1.0, lo_open=True)
        if self.dt is not None:
            check_range("run.dt", self.dt, 0.0, self.t_end, lo_open=True)
        if self.solver == "euler" and self.dt is None:
            raise ValueError("run.dt: the fixed-step Euler solver needs a time step")

    @classmethod
    def from_toml(cls, path: str | Path) -> "Scene":
        """Read a scene file; `[scene] name` defaults to the file's stem (it names the outputs)."""
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as e:
            raise ValueError(f"{path}: cannot read the scene file ({e.strerror or e})") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"{path}: malformed TOML: {e}") from None
        data.setdefault("scene", {}).setdefault("name", path.stem)
        return cls.from_dict(data, base=path.parent)

    @classmethod
    def from_dict(cls, data: dict, base: Path | None = None) -> "Scene":
        kw = {}
        for table, values in data.items():
            if table not in _KNOWN:
                raise ValueError(f"unknown table [{table}]; expected one of {sorted(_KNOWN)}")
            if not isinstance(values, dict):
                raise ValueError(f"[{table}] must be a table, got {values!r}")
            if table == "physical":
                continue
            for key, v in values.items():
                if key not in _KNOWN[table]:
                    raise ValueError(f"unknown key {table}.{key}; expected one of {sorted(_KNOWN[table])}")
                name = _FIELD.get((table, key), key)
                kw[name] = _typed(f"{table}.{key}", name, v)
                if (table, key) == ("shape", "file") and base is not None:
                    kw[name] = str((base / v).resolve())
        phys_table = data.get("physical", {})
        electric = "electric" in data or (isinstance(phys_table, dict) and any(k in phys_table for k in units.ELECTRIC_KEYS))
        if "physical" in data:
            time_unit = "t_e" if electric and not kw.get("periodic", False) else "t_H"
            phys = units.resolve(data["physical"], law=kw.get("law", cls.law), C=kw.get("C", cls.C), time_unit=time_unit)
            for field, value in phys.group_values().items():
                if field in kw:
                    table = units.group_table(field)
                    raise ValueError(f"{table}.{field} is given and also derived from [physical] "
                                     f"({field} = {phys.formula(field)}): give one of them")
                kw[field] = value
            if "omega" in phys.group_values() and kw.get("omega_unit", "t_e") != "t_e":
                raise ValueError(f"electric.omega_unit = {kw['omega_unit']!r}: omega derived from [physical] is in 1/t_e; "
                                 "leave omega_unit out")
            kw["physical"] = phys
        if electric:
            for f in ELECTRIC_FIELDS:  # marks the scene electric even if no group was written
                kw.setdefault(f, None)
            kw.setdefault("periodic", False)
            if "flow" not in kw:  # a field alone: quiescent fluid; a strain rate given: extensional flow
                kw["flow"] = "extensional" if "Ca_f" in kw else "quiescent"
        return cls(**kw)

    def as_dict(self) -> dict:
        """The nondimensional fields (what `build` uses), without the [physical] record."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None and k != "physical"}

    def resolved(self) -> dict:
        """The fully resolved scene: every nondimensional field, and the physical inputs,
        scales and derived groups where the scene had a [physical] table. JSON-ready."""
        return {"nondimensional": self.as_dict(),
                "physical": None if self.physical is None else self.physical.as_dict()}

    def to_json(self) -> str:
        return json.dumps(self.resolved(), sort_keys=True)

    @classmethod
    def from_resolved(cls, d: dict | str) -> "Scene":
        """Rebuild a scene from `resolved()` (or its JSON, e.g. a result file's `scene` attribute)."""
        d = json.loads(d) if isinstance(d, str) else d
        names = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d["nondimensional"].items() if k in names}
        if d.get("physical"):
            kw["physical"] = units.Physical.from_dict(d["physical"])
        return cls(**kw)

    def differences(self, other: "Scene", ignore=()) -> list[str]:
        """Fields that differ between two scenes (for resuming a run with a changed scene)."""
        a, b = self.as_dict(), other.as_dict()
        return sorted(k for k in set(a) | set(b) if k not in ignore and k != "description" and a.get(k) != b.get(k))

    def time_unit_s(self) -> float | None:
        """The scene's time unit in seconds (t_H = mu a / E_s, or t_e = eps_e eps0 / sigma_e with a
        membrane charge state), where the scene gave physical units."""
        return None if self.physical is None else self.physical.scale(self.time_unit)

    # -- electric helpers --------------------------------------------------------------
    def charging_time(self) -> float:
        r"""The paper's §2.3 $t_{cap}=\hat C_m(\frac12+\sigma_r^{-1})$, in $t_e$."""
        return self.Cm * (0.5 + 1.0 / self.sigma_r)

    def omega_te(self) -> float:
        """The angular frequency in 1/t_e, converted from `omega_unit`."""
        if not self.electric:
            return 0.0
        per = {"t_e": 1.0, "t_cap": self.charging_time(), "Cm_t_e": self.Cm}[self.omega_unit]
        return self.omega / per

    def t_H_in_te(self) -> float | None:
        """t_H / t_e: electric.t_H, else 1 / k_f with a membrane charge state (default 1), else unknown."""
        if self.t_H is not None:
            return self.t_H
        return 1.0 / self.kinematic_factor if self.charge_state else None

    def kinematic_factor_used(self) -> float:
        """k_f the model gets: 1/t_H with a membrane charge state (t_H default 1), else flow.kinematic_factor."""
        if self.charge_state and self.t_H is not None:
            return 1.0 / self.t_H
        return self.kinematic_factor

    def electric_field(self) -> ElectricField | None:
        """The `ElectricField` of an electric scene (None without [electric])."""
        if not self.electric:
            return None
        m = MembraneElectrics(conductivity_ratio=self.sigma_r, capacitance=self.Cm, permittivity_ratio=self.eps_r,
                              conductance=self.Gm)
        return ElectricField(capillary=self.Ca_e, membrane=m, omega=self.omega_te(), charging=self.charging,
                             periodic=self.periodic)

    def groups(self) -> list[tuple[str, float, str]]:
        """The nondimensional groups this scene uses: (name, value, origin), origin being
        "given" or the [physical] formula it was derived with."""
        out = []

        def add(name, value, table, origin=None):
            f = None if self.physical is None else self.physical.formula(name)
            out.append((f"{table}.{name}", value, origin or ("given" if f is None else f"= {f}")))

        if self.flow == "extensional":
            add("Ca_f", self.Ca_f, "flow")
        add("viscosity_ratio", self.viscosity_ratio, "flow")
        if self.kinematic_factor != 1.0:
            add("kinematic_factor", self.kinematic_factor, "flow")
        if self.law == "skalak":
            add("C", self.C, "membrane")
        if self.law == "drop":
            add("tension", self.tension, "membrane")
        elif self.shear_modulus is not None:
            add("shear_modulus", self.shear_modulus, "membrane")
        elif self.young_modulus != 1.0:
            add("young_modulus", self.young_modulus, "membrane")
        if self.kappa_b > 0:
            add("kappa_b", self.kappa_b, "membrane")
            add("c0", self.c0, "membrane")
        if self.shape == "legendre_p2":
            add("epsilon", self.epsilon, "shape")
        if self.electric:
            for f in ("Ca_e", "sigma_r", "eps_r", "Cm", "Gm"):
                add(f, getattr(self, f), "electric")
            if self.omega_unit == "t_e":
                add("omega", self.omega, "electric", None if self.omega else "given (DC)")
            else:
                add("omega", self.omega, "electric", f"given, in 1/({'t_cap' if self.omega_unit == 't_cap' else 'Cm t_e'})")
                out.append(("electric.omega (1/t_e)", self.omega_te(),
                            "= omega / t_cap" if self.omega_unit == "t_cap" else "= omega / Cm"))
            if self.t_H is not None:
                add("t_H", self.t_H, "electric", None if self.charge_state else
                    ("given (periodic mode: places the time scales only)" if self.physical is None
                     or self.physical.formula("t_H") is None else None))
            if self.charge_state:
                why = "" if self.t_H is not None else (" (electric.t_H not given: t_H = t_e)" if self.kinematic_factor == 1.0
                                                       else " (flow.kinematic_factor)")
                out.append(("k_f = 1 / t_H", self.kinematic_factor_used(), "kinematic factor" + why))
        return out

    def time_scales(self) -> list[tuple[str, float | None, float | None]]:
        """(description, value in the scene's time unit `time_unit` or None where unknown, seconds or None)."""
        unit = self.time_unit
        t_e_s = None if self.physical is None else self.physical.scale("t_e")
        t_h_s = None if self.physical is None else self.physical.scale("t_H")
        th_te = self.t_H_in_te()

        def in_units(value, of):  # a duration `value` in units `of` ("t_e" or "t_H") -> (scene unit, seconds)
            if of == unit:
                v = value
            elif of == "t_e":  # scene in t_H
                v = None if th_te is None else value / th_te
            else:  # of t_H, scene in t_e
                v = value * th_te
            sec_unit = t_e_s if of == "t_e" else t_h_s
            return v, (None if sec_unit is None else value * sec_unit)

        out = []
        tension = "E_s" if self.law != "drop" else "the interfacial tension"
        out.append((f"t_H = mu a / {tension}" + (" (time unit)" if unit == "t_H" else ""), *in_units(1.0, "t_H")))
        if self.electric:
            out.append(("t_e = eps_e eps0 / sigma_e" + (" (time unit)" if unit == "t_e" else ""), *in_units(1.0, "t_e")))
            out.append(("t_cap = Cm (1/2 + 1/sigma_r) t_e (paper 2.3)", *in_units(self.charging_time(), "t_e")))
            out.append(("Cm t_e (the paper's RBC 't_cap')", *in_units(self.Cm, "t_e")))
            out.append(("t_MW = (2 + eps_r)/(2 + sigma_r) t_e", *in_units((2 + self.eps_r) / (2 + self.sigma_r), "t_e")))
            w = self.omega_te()
            if w > 0:
                out.append(("1 / omega", *in_units(1.0 / w, "t_e")))
                out.append(("period 2 pi / omega", *in_units(2 * math.pi / w, "t_e")))
        if self.flow == "extensional" and self.Ca_f != 0:
            out.append(("1 / strain rate = t_H / |Ca_f|", *in_units(1.0 / abs(self.Ca_f), "t_H")))
        if not self.charge_state and self.kinematic_factor != 1.0:
            out.append(("t_H / k_f (membrane response)", *in_units(1.0 / self.kinematic_factor, "t_H")))
        out.append(("run.t_end", *in_units(self.t_end, unit)))
        out.append(("run.save_every", *in_units(self.save_every, unit)))
        return out

    def notes(self) -> list[str]:
        """Remarks on the scene's regime (printed by `capjax info`)."""
        out = []
        if self.electric and self.periodic:
            if self.t_H is None:
                out.append("periodic mode assumes the membrane charges much faster than the shape moves "
                           "(t_cap << t_H); not checked: give electric.t_H (= t_H / t_e) or physical units")
            else:
                ratio = self.charging_time() / self.t_H
                ok = "holds" if ratio < 1e-2 else "DOES NOT hold: integrate the charge (periodic = false)"
                out.append(f"periodic mode assumes t_cap << t_H: t_cap / t_H = {ratio:.3g}, the assumption {ok}")
        t_e_s = None if self.physical is None else self.physical.scale("t_e")
        if self.electric and self.omega_te() > 0 and t_e_s is not None:
            w = self.omega_te() / t_e_s
            out.append(f"AC field: angular frequency omega = {w:.4g} rad/s, frequency f = omega / 2 pi = {w / (2 * math.pi):.4g} Hz")
        if self.charge_state and self.omega_te() > 0:
            out.append("an AC field integrated in time: the solver resolves every period "
                       f"(2 pi / omega = {2 * math.pi / self.omega_te():.4g} t_e); periodic = true averages it")
        return out

    def build(self) -> CapsuleModel:
        r, y = self.rest_shape()
        far = Extensional(rate=self.Ca_f) if self.flow == "extensional" else Quiescent()
        bend = Bending(self.kappa_b, self.c0) if self.kappa_b > 0 else None
        return CapsuleModel.create(
            r, y, self.membrane_law(), far, bend,
            viscosity_ratio=self.viscosity_ratio, kinematic_factor=self.kinematic_factor_used(),
            electric=self.electric_field(), conserve_volume=self.conserve_volume,
        )

    def rest_shape(self) -> tuple[np.ndarray, np.ndarray]:
        if self.shape == "sphere":
            return shapes.sphere(self.n)
        if self.shape == "legendre_p2":
            return shapes.legendre_p2(self.n, self.epsilon)
        if self.shape == "evans_fung":
            return shapes.evans_fung(self.n)
        data = np.loadtxt(self.contour_file, comments="#", delimiter=None, ndmin=2)
        if data.shape[1] < 2:
            raise ValueError(f"shape.file: {self.contour_file} needs two columns (r, y)")
        r, y, _ = shapes.from_contour(data[:, 0], data[:, 1], self.n)
        return r, y

    def membrane_law(self):
        if self.law == "skalak":
            if self.shear_modulus is not None:
                return Skalak(shear_modulus=self.shear_modulus, dilatation=self.C)
            return Skalak.from_young(self.young_modulus, self.C)
        if self.law == "neo_hookean":
            g = self.shear_modulus if self.shear_modulus is not None else self.young_modulus / 3.0
            return NeoHookean(shear_modulus=g)
        return ConstantTension(tension=self.tension)

    def save_times(self) -> np.ndarray:
        return np.arange(self.save_every, self.t_end + 1e-12, self.save_every)


_TYPES = {"name": str, "description": str, "shape": str, "contour_file": str, "law": str, "flow": str,
          "solver": str, "n": int, "max_steps": int, "omega_unit": str, "charging": str, "periodic": bool,
          "conserve_volume": bool}
