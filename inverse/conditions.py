r"""The physical conditions of a stiffness design: the forcing and its tension scale $S$.

The capillary number is the stiffness in a given forcing, $E_s=S/Ca$, with
$S=\mu e a$ in uniaxial extensional flow (`FlowConditions`) and
$S=\varepsilon_e\varepsilon_0 a E_0^2$ in a uniform electric field (`FieldConditions`).
"""

from __future__ import annotations

import dataclasses
import math

from capjax.units import EPS0  # F/m, the vacuum permittivity (CODATA 2022 via scipy)


def check_positive(name, v):
    """A `ValueError` naming `name` unless `v` is a positive finite number."""
    try:
        ok = math.isfinite(float(v)) and float(v) > 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"{name}: must be a positive finite number, got {v!r}")


@dataclasses.dataclass(frozen=True)
class _Conditions:
    """Every field is a positive finite number (checked on construction, naming the field)."""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            check_positive(f.name, getattr(self, f.name))


@dataclasses.dataclass(frozen=True)
class FlowConditions(_Conditions):
    r"""Uniaxial extensional flow: outer viscosity $\mu$ (Pa s), strain rate $e$ (1/s), equivalent
    radius $a$ (µm). Tension scale $S=\mu e a$ (N/m); $E_s=S/Ca_f$."""

    viscosity: float
    strain_rate: float
    radius_um: float
    capillary_name = "Ca_f"

    @property
    def tension_scale(self) -> float:
        """mu e a in N/m."""
        return self.viscosity * self.strain_rate * self.radius_um * 1e-6

    def describe(self) -> dict:
        return {
            "viscosity": {"value": self.viscosity, "units": "Pa s"},
            "strain_rate": {"value": self.strain_rate, "units": "1/s"},
            "radius": {"value": self.radius_um, "units": "um"},
            "tension_scale": {"value": self.tension_scale * 1e6, "units": "uN/m", "formula": "mu e a"},
        }


@dataclasses.dataclass(frozen=True)
class FieldConditions(_Conditions):
    r"""Uniform electric field: relative permittivity $\varepsilon_e$ of the outer medium, field
    strength $E_0$ (V/m), radius $a$ (µm). Tension scale $S=\varepsilon_e\varepsilon_0 a E_0^2$; $E_s=S/Ca_e$."""

    permittivity: float
    field_strength: float
    radius_um: float
    capillary_name = "Ca_e"

    @property
    def tension_scale(self) -> float:
        return self.permittivity * EPS0 * self.radius_um * 1e-6 * self.field_strength**2

    def describe(self) -> dict:
        return {
            "permittivity": {"value": self.permittivity, "units": "1 (relative)"},
            "field_strength": {"value": self.field_strength, "units": "V/m"},
            "radius": {"value": self.radius_um, "units": "um"},
            "tension_scale": {"value": self.tension_scale * 1e6, "units": "uN/m", "formula": "eps_e eps0 a E0^2"},
        }


__all__ = ["EPS0", "FieldConditions", "FlowConditions", "check_positive"]
