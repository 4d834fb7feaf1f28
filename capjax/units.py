r"""Physical units for scene files: parse `[physical]` quantities with pint, derive the groups.

A scene gives each physical quantity either as a nondimensional group
(`[flow] Ca_f = 0.1`) or, in a `[physical]` table, as a string with units
(`radius = "5 um"`). Two tables drive this module:

- `QUANTITIES`: key -> `Quantity(unit, lo, hi, description)`. The unit fixes the
  expected pint dimension and is the unit in which the valid range `[lo, hi]` is
  stated and printed.
- `GROUPS`: the nondimensional groups computed from the quantities, each with
  the scene field it sets, the keys it needs, the key that asks for it (its
  `trigger`) and its formula.

The unit system is $a$ (equivalent-sphere radius), $E_s$ (the membrane's surface
Young modulus; a drop's interfacial tension), $\mu$ (outer viscosity) and
$t_H=\mu a/E_s$. Then $Ca_f=\mu a\dot\gamma/E_s$, $\hat\kappa_b=\kappa_b/(a^2E_s)$,
$\lambda=\mu_i/\mu$, $\hat c_0=c_0a$, and run times are durations over $t_H$.

Electric scenes (a `[electric]` table) add the relative permittivities $\epsilon_e,\epsilon_i$
(plain numbers), conductivities $\sigma_{e,i}$ (S/m), membrane capacitance $C_m$ (F/m²) and
conductance $G_m$ (S/m²), the field amplitude $E_0$ (kV/cm or V/m) and the frequency, either
`frequency` $f$ in Hz (cycles per second) or `angular_frequency` $\omega$ in rad/s. With
$t_e=\epsilon_e\epsilon_0/\sigma_e$ they give $Ca_e=\epsilon_e\epsilon_0aE_0^2/E_s$, $\sigma_r=\sigma_i/\sigma_e$,
$\epsilon_r=\epsilon_i/\epsilon_e$, $\hat C_m=aC_m/\epsilon_e\epsilon_0$, $\hat G_m=aG_m/\sigma_e$, $t_H/t_e$ and
$\omega t_e$ ($=2\pi f t_e$). A scene whose membrane charge is a state variable runs in $t_e$, so
there `duration` and `save_interval` are divided by $t_e$ (`resolve(..., time_unit="t_e")`).

Adding a quantity is one `QUANTITIES` entry, plus one `GROUPS` entry for each group it
feeds, e.g.::

    "conductivity_in": Quantity("S/m", 1e-9, 1e3, "internal conductivity sigma_i"),
    Group("sigma_r", "field", trigger="conductivity_in", needs=("conductivity_in", "conductivity_out"),
          formula="sigma_i / sigma_e", fn=lambda v: v["conductivity_in"] / v["conductivity_out"]),

(pint treats the radian as dimensionless, so "1 kHz" and "1 rad/s" are both 1/s: a
frequency in rad/s given as `frequency`, or one in Hz given as `angular_frequency`, is refused.)

`parse_length` reads a length given as a number or a string "value unit" (pixel sizes and edge
noise of observed contours, `inverse.observe`). `EPS0` is the one vacuum permittivity of capjax and
inverse (scipy's CODATA value).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
from collections.abc import Callable

from scipy.constants import epsilon_0 as EPS0  # F/m (CODATA 2022 via scipy): the one vacuum permittivity

from ._checks import check_range


@functools.cache
def ureg():
    """The module's pint registry, created once on first use (scenes without units never import pint)."""
    import pint

    return pint.UnitRegistry()


@dataclasses.dataclass(frozen=True)
class Quantity:
    unit: str  # display unit: fixes the expected dimension, the range is in it
    lo: float | None
    hi: float | None
    description: str
    si: str = ""  # SI unit the groups are computed in (default: base SI units)

    def dimension(self) -> str:
        return "dimensionless" if not self.unit else str(ureg().get_dimensionality(self.unit))


QUANTITIES: dict[str, Quantity] = {
    "radius": Quantity("um", 1e-3, 1e6, "equivalent-sphere radius a (the length unit)", "m"),
    "young_modulus": Quantity(
        "uN/m", 1e-9, 1e9, "membrane surface Young modulus E_s = 2G(1+2C)/(1+C) (the tension unit)", "N/m"
    ),
    "shear_modulus": Quantity(
        "uN/m",
        1e-9,
        1e9,
        "membrane shear modulus G; E_s follows from the law (Skalak: 2G(1+2C)/(1+C), neo-Hookean: 3G)",
        "N/m",
    ),
    "surface_tension": Quantity("mN/m", 1e-9, 1e6, "interfacial tension of a drop (its tension unit)", "N/m"),
    "viscosity_out": Quantity("mPa*s", 1e-6, 1e12, "viscosity mu of the suspending fluid", "Pa*s"),
    "viscosity_in": Quantity("mPa*s", 1e-6, 1e12, "viscosity of the internal fluid (lambda = mu_in / mu_out)", "Pa*s"),
    "strain_rate": Quantity(
        "1/s", -1e9, 1e9, "extensional strain rate G of u = G diag(2,-1,-1) x (negative: biaxial compression)", "1/s"
    ),
    "bending_modulus": Quantity("J", 0.0, 1e-12, "Helfrich bending rigidity kappa_b", "J"),
    "spontaneous_curvature": Quantity("1/um", -1e6, 1e6, "spontaneous curvature c0", "1/m"),
    "duration": Quantity("s", 0.0, 1e9, "simulated time (sets run.t_end = duration / t_H)", "s"),
    "save_interval": Quantity(
        "s", 0.0, 1e9, "time between saved snapshots (sets run.save_every = interval / time unit)", "s"
    ),
    # electric scenes
    "permittivity_out": Quantity(
        "", 1.0, 1e4, "relative permittivity (dielectric constant) eps_e of the suspending fluid"
    ),
    "permittivity_in": Quantity(
        "", 1.0, 1e4, "relative permittivity (dielectric constant) eps_i of the internal fluid"
    ),
    "conductivity_out": Quantity("S/m", 1e-12, 1e4, "electrical conductivity sigma_e of the suspending fluid", "S/m"),
    "conductivity_in": Quantity("S/m", 1e-12, 1e4, "electrical conductivity sigma_i of the internal fluid", "S/m"),
    "membrane_capacitance": Quantity(
        "F/m^2", 1e-6, 10.0, "membrane capacitance per area C_m (1 uF/cm^2 = 0.01 F/m^2)", "F/m^2"
    ),
    "membrane_conductance": Quantity("S/m^2", 0.0, 1e9, "membrane conductance per area G_m", "S/m^2"),
    "field_strength": Quantity(
        "kV/cm", 0.0, 1e3, "amplitude E0 of the applied field (DC: E0; AC: E0 cos(omega t))", "V/m"
    ),
    "frequency": Quantity(
        "Hz", 0.0, 1e13, "AC frequency f in cycles per second (omega = 2 pi f); for rad/s use angular_frequency", "1/s"
    ),
    "angular_frequency": Quantity(
        "rad/s", 0.0, 1e14, "AC angular frequency omega in rad/s (omega = 2 pi f); for Hz use frequency", "1/s"
    ),
}

# frequency keys: the unit spelling they refuse (pint makes rad/s and Hz the same dimension)
_FREQUENCY_REFUSES = {"frequency": ("radian", "angular_frequency"), "angular_frequency": ("hertz", "frequency")}
# the keys that make a scene electric
ELECTRIC_KEYS = (
    "permittivity_out",
    "permittivity_in",
    "conductivity_out",
    "conductivity_in",
    "membrane_capacitance",
    "membrane_conductance",
    "field_strength",
    "frequency",
    "angular_frequency",
)
# scale -> SI unit
SCALE_UNITS = {
    "a": "m",
    "E_s": "N/m",
    "mu": "Pa*s",
    "t_H": "s",
    "t_e": "s",
    "E_0": "V/m",
    "eps_e": "1",
    "sigma_e": "S/m",
}

# the keys that can set the tension unit, by membrane law
_TENSION_KEYS = ("young_modulus", "shear_modulus", "surface_tension")


@dataclasses.dataclass(frozen=True)
class Group:
    field: str  # Scene field it sets
    table: str  # TOML table where the nondimensional form lives
    trigger: str  # the [physical] key that asks for this group
    needs: tuple[str, ...]  # inputs or scales ("a", "E_s", "mu", "t_H", "t_e", "E_0", "T") it needs
    formula: str  # "{T}" stands for the scene's time unit (t_H, or t_e with a membrane charge state)
    fn: Callable[[dict[str, float]], float]
    # derived only where its inputs are given, unless the scene's time unit is t_e (then it sets k_f)
    optional_in_t_H: bool = False


GROUPS: tuple[Group, ...] = (
    Group(
        "Ca_f",
        "flow",
        "strain_rate",
        ("mu", "a", "strain_rate", "E_s"),
        "mu_out a strain_rate / E_s",
        lambda v: v["mu"] * v["a"] * v["strain_rate"] / v["E_s"],
    ),
    Group(
        "kappa_b",
        "membrane",
        "bending_modulus",
        ("bending_modulus", "a", "E_s"),
        "kappa_b / (a^2 E_s)",
        lambda v: v["bending_modulus"] / (v["a"] ** 2 * v["E_s"]),
    ),
    Group(
        "c0",
        "membrane",
        "spontaneous_curvature",
        ("spontaneous_curvature", "a"),
        "c0 a",
        lambda v: v["spontaneous_curvature"] * v["a"],
    ),
    Group(
        "viscosity_ratio",
        "flow",
        "viscosity_in",
        ("viscosity_in", "mu"),
        "mu_in / mu_out",
        lambda v: v["viscosity_in"] / v["mu"],
    ),
    Group("t_end", "run", "duration", ("duration", "T"), "duration / {T}", lambda v: v["duration"] / v["T"]),
    Group(
        "save_every",
        "run",
        "save_interval",
        ("save_interval", "T"),
        "save_interval / {T}",
        lambda v: v["save_interval"] / v["T"],
    ),
    # electric
    Group(
        "Ca_e",
        "electric",
        "field_strength",
        ("eps_e", "a", "E_0", "E_s"),
        "eps_e eps0 a E0^2 / E_s",
        lambda v: v["eps_e"] * EPS0 * v["a"] * v["E_0"] ** 2 / v["E_s"],
    ),
    Group(
        "sigma_r",
        "electric",
        "conductivity_in",
        ("conductivity_in", "sigma_e"),
        "sigma_i / sigma_e",
        lambda v: v["conductivity_in"] / v["sigma_e"],
    ),
    Group(
        "eps_r",
        "electric",
        "permittivity_in",
        ("permittivity_in", "eps_e"),
        "eps_i / eps_e",
        lambda v: v["permittivity_in"] / v["eps_e"],
    ),
    Group(
        "Cm",
        "electric",
        "membrane_capacitance",
        ("membrane_capacitance", "a", "eps_e"),
        "a C_m / (eps_e eps0)",
        lambda v: v["a"] * v["membrane_capacitance"] / (v["eps_e"] * EPS0),
    ),
    Group(
        "Gm",
        "electric",
        "membrane_conductance",
        ("membrane_conductance", "a", "sigma_e"),
        "a G_m / sigma_e",
        lambda v: v["a"] * v["membrane_conductance"] / v["sigma_e"],
    ),
    Group(
        "t_H",
        "electric",
        "conductivity_out",
        ("t_H", "t_e"),
        "(mu_out a / E_s) / (eps_e eps0 / sigma_e)",
        lambda v: v["t_H"] / v["t_e"],
        optional_in_t_H=True,
    ),
    Group(
        "omega",
        "electric",
        "frequency",
        ("frequency", "t_e"),
        "2 pi f eps_e eps0 / sigma_e",
        lambda v: 2.0 * math.pi * v["frequency"] * v["t_e"],
    ),
    Group(
        "omega",
        "electric",
        "angular_frequency",
        ("angular_frequency", "t_e"),
        "omega eps_e eps0 / sigma_e",
        lambda v: v["angular_frequency"] * v["t_e"],
    ),
)

_SCALE_NAMES = {
    "a": "radius",
    "E_s": "young_modulus, shear_modulus or surface_tension",
    "mu": "viscosity_out",
    "t_H": "viscosity_out, radius and a tension unit (t_H = mu a / E_s)",
    "t_e": "permittivity_out and conductivity_out (t_e = eps_e eps0 / sigma_e)",
    "E_0": "field_strength",
    "eps_e": "permittivity_out",
    "sigma_e": "conductivity_out",
}


@dataclasses.dataclass(frozen=True)
class Physical:
    """The resolved `[physical]` table: inputs as written and in SI, unit scales, derived groups."""

    inputs: tuple[tuple[str, str], ...]  # key -> value as written
    si: tuple[tuple[str, float], ...]  # key -> magnitude in its SI unit
    scales: tuple[tuple[str, float], ...]  # name -> value in SCALE_UNITS[name] ("a" [m], "t_H" [s], "t_e" [s], ...)
    groups: tuple[tuple[str, float, str], ...]  # (scene field, value, formula)

    def __post_init__(self):  # canonical order, so that a JSON round trip compares equal
        for name in ("inputs", "si", "scales", "groups"):
            object.__setattr__(self, name, tuple(sorted(getattr(self, name), key=lambda item: item[0])))

    def group_values(self) -> dict[str, float]:
        return {f: v for f, v, _ in self.groups}

    def formula(self, field: str) -> str | None:
        return next((fm for f, _, fm in self.groups if f == field), None)

    def scale(self, name: str) -> float | None:
        return dict(self.scales).get(name)

    def as_dict(self) -> dict:
        return {
            "inputs": dict(self.inputs),
            "si": {k: {"value": v, "unit": QUANTITIES[k].si or "1"} for k, v in self.si},
            "scales": {k: {"value": v, "unit": SCALE_UNITS[k]} for k, v in self.scales},
            "derived": {f: {"value": v, "formula": fm} for f, v, fm in self.groups},
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Physical":
        return cls(
            inputs=tuple(d["inputs"].items()),
            si=tuple((k, float(v["value"])) for k, v in d["si"].items()),
            scales=tuple((k, float(v["value"])) for k, v in d["scales"].items()),
            groups=tuple((f, float(v["value"]), v["formula"]) for f, v in d["derived"].items()),
        )


_NUMBER = re.compile(r"^\s*[-+]?(\d|\.\d)")


def _expect(key: str) -> str:
    q = QUANTITIES[key]
    lo = "-inf" if q.lo is None else f"{q.lo:g}"
    hi = "inf" if q.hi is None else f"{q.hi:g}"
    if not q.unit:
        return (
            f"expected a plain number (a relative permittivity eps / eps0, e.g. {key} = 70); valid range [{lo}, {hi}]"
        )
    return f'expected a quantity of dimension {q.dimension()} such as "1 {q.unit}"; valid range [{lo}, {hi}] {q.unit}'


def _parse_number(key: str, value) -> float:
    """A dimensionless [physical] entry (relative permittivity): a number, or a string holding one."""
    spec = QUANTITIES[key]
    v = value
    if isinstance(value, str):
        try:
            v = float(value)
        except ValueError:
            q = None
            try:
                q = ureg().Quantity(value)
            except Exception:
                pass
            if q is not None and isinstance(q, ureg().Quantity) and not q.dimensionless:
                raise ValueError(
                    f"physical.{key}: {value!r} has dimension {q.dimensionality}; {_expect(key)} "
                    f"(for an absolute permittivity divide by eps0 = {EPS0:.4g} F/m)"
                ) from None
            raise ValueError(f"physical.{key}: cannot read {value!r} as a number; {_expect(key)}") from None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"physical.{key}: got {value!r}; {_expect(key)}")
    check_range(f"physical.{key}", float(v), spec.lo, spec.hi)
    return float(v)


def parse_quantity(key: str, value) -> float:
    """Parse `[physical] key = value`, check dimension and range; return the magnitude in the key's SI unit."""
    if key not in QUANTITIES:
        raise ValueError(f"unknown key physical.{key}; expected one of {sorted(QUANTITIES)}")
    spec = QUANTITIES[key]
    if not spec.unit:
        return _parse_number(key, value)
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise ValueError(f"physical.{key}: got {value!r}; {_expect(key)}")
    if not isinstance(value, str) or not _NUMBER.match(value):
        raise ValueError(
            f"physical.{key}: missing number or unit in {value!r}: write a string with a unit, "
            f'e.g. {key} = "{value if not isinstance(value, str) else 1} {spec.unit}"; {_expect(key)}'
        )
    try:
        q = ureg().Quantity(value)
    except Exception as e:  # pint raises many kinds (UndefinedUnitError, DefinitionSyntaxError, AssertionError, ...)
        why = f" ({type(e).__name__}: {e})" if str(e) else ""
        raise ValueError(
            f"physical.{key}: cannot read {value!r} as a number with a unit{why}; {_expect(key)}"
        ) from None
    if not isinstance(q, ureg().Quantity) or q.dimensionless:
        raise ValueError(f"physical.{key}: missing unit in {value!r}; {_expect(key)}")
    if not q.check(spec.dimension()):
        raise ValueError(
            f"physical.{key}: {value!r} has dimension {q.dimensionality}, wrong for this key; {_expect(key)}"
        )
    if key in _FREQUENCY_REFUSES:
        bad, other = _FREQUENCY_REFUSES[key]
        if bad in str(q.units):
            what = "an angular frequency (rad/s)" if bad == "radian" else "a frequency in cycles per second (Hz)"
            raise ValueError(
                f"physical.{key}: {value!r} is {what}: give it as physical.{other}, "
                f"or write {key} in {spec.unit} ({QUANTITIES[key].description})"
            )
    try:
        check_range(f"physical.{key}", q.to(spec.unit).magnitude, spec.lo, spec.hi, unit=spec.unit)
    except ValueError as e:
        raise ValueError(f"{e} (read from {value!r})") from None
    return float(q.to(spec.si).magnitude)


def tension_unit(si: dict[str, float], law: str, C: float) -> float | None:
    """E_s in N/m from whichever of young_modulus / shear_modulus / surface_tension is given."""
    given = [k for k in _TENSION_KEYS if k in si]
    if len(given) > 1:
        raise ValueError(f"physical: give one tension unit, not {' and '.join(given)}")
    if not given:
        return None
    key = given[0]
    if law == "drop" and key != "surface_tension":
        raise ValueError(
            f"physical.{key}: a drop (membrane.law = 'drop') has no elastic modulus; give physical.surface_tension"
        )
    if law != "drop" and key == "surface_tension":
        raise ValueError(
            f"physical.surface_tension: applies to membrane.law = 'drop', not {law!r}; "
            "give young_modulus or shear_modulus"
        )
    if key == "shear_modulus":
        g = si[key]
        return 3.0 * g if law == "neo_hookean" else 2.0 * g * (1.0 + 2.0 * C) / (1.0 + C)
    return si[key]


def resolve(table: dict, *, law: str = "skalak", C: float = 1.0, time_unit: str = "t_H") -> Physical:
    """Resolve a `[physical]` table: parse every entry, form the unit scales and the groups asked for.

    `time_unit` is the scene's time unit, "t_H" (flow scenes, AC periodic electric scenes) or
    "t_e" (a membrane charge integrated in time): durations are divided by it."""
    if not isinstance(table, dict):
        raise ValueError('[physical] must be a table of key = "value unit" entries')
    if time_unit not in ("t_H", "t_e"):
        raise ValueError(f"time_unit: must be 't_H' or 't_e', got {time_unit!r}")
    si = {k: parse_quantity(k, v) for k, v in table.items()}
    if "frequency" in si and "angular_frequency" in si:
        raise ValueError("physical: give one of frequency (Hz) and angular_frequency (rad/s), not both")
    v: dict[str, float] = dict(si)
    if "radius" in si:
        v["a"] = si["radius"]
    e_s = tension_unit(si, law, C)
    if e_s is not None:
        v["E_s"] = e_s
    if "viscosity_out" in si:
        v["mu"] = si["viscosity_out"]
    if all(k in v for k in ("a", "E_s", "mu")):
        v["t_H"] = v["mu"] * v["a"] / v["E_s"]
    if "permittivity_out" in si:
        v["eps_e"] = si["permittivity_out"]
    if "conductivity_out" in si:
        v["sigma_e"] = si["conductivity_out"]
    if "field_strength" in si:
        v["E_0"] = si["field_strength"]
    if "eps_e" in v and "sigma_e" in v:
        v["t_e"] = v["eps_e"] * EPS0 / v["sigma_e"]
    if time_unit in v:
        v["T"] = v[time_unit]
    names = dict(_SCALE_NAMES, T=_SCALE_NAMES[time_unit] + f" (the time unit {time_unit})")
    groups = []
    for g in GROUPS:
        if g.trigger not in si:
            continue
        formula = g.formula.replace("{T}", time_unit)
        missing = [n for n in g.needs if n not in v]
        if missing and g.optional_in_t_H and time_unit == "t_H":
            continue
        if missing:
            need = "; ".join(f"{n}: physical.{names.get(n, n)}" for n in missing)
            raise ValueError(f"physical.{g.trigger}: deriving {g.table}.{g.field} = {formula} also needs {need}")
        value = float(g.fn(v))
        if not math.isfinite(value):
            raise ValueError(f"physical.{g.trigger}: {g.table}.{g.field} = {formula} is not finite ({value})")
        groups.append((g.field, value, formula))
    scales = tuple((k, v[k]) for k in SCALE_UNITS if k in v)
    return Physical(
        inputs=tuple((k, str(table[k])) for k in table),
        si=tuple(si.items()),
        scales=scales,
        groups=tuple(groups),
    )


def group_table(field: str) -> str | None:
    """The TOML table of a derivable scene field (`"flow"` for `"Ca_f"`), or None."""
    return next((g.table for g in GROUPS if g.field == field), None)
