r"""A uniform applied field along the symmetry axis, coupled to the capsule.

`ElectricField` bundles what the capsule's vector field needs: the electric capillary
number $Ca_e=\epsilon_e\epsilon_0aE_0^2/E_s$, the membrane's electrical parameters, the
frequency and the charging law. It adds the Maxwell traction to the membrane load,

$$\Delta\mathbf f^H=-\big(\nabla_s\cdot\mathbf T+Ca_e\,\Delta\mathbf f^E+\hat\kappa_b\Delta\mathbf f^b\big)
\qquad\text{(paper eq. fbel)},$$

and, when the membrane charge is a state variable, returns its rate. Modes:

* `charging="full"`: current continuity with charge relaxation; state `ChargeState` $(q_e,q)$;
* `charging="simplified"`: the RBC form $\hat C_m\dot V_m=E_{n,e}-\hat G_mV_m$; state $V_m$;
* `periodic=True`: no charge state; at every shape the membrane sits in its periodic state
  in $E_0\cos\omega t$ (phasors) and the shape feels the cycle-averaged Maxwell traction (the
  paper's RBC procedure, valid when charging is much faster than the flow). At $\omega=0$ it
  is the DC steady state, $\sigma_rE_{n,i}=E_{n,e}=\hat G_mV_m$, with the full (not averaged)
  traction: note $\lim_{\omega\to0}$ of the AC average is half of it ($\langle\cos^2\rangle=\frac12$).

Time is in $t_e=\epsilon_e\epsilon_0/\sigma_e$ for the charge ($\omega$ in $1/t_e$); the shape
moves with $k_f\mathbf u$, $k_f=t_e/t_H$. In periodic mode time is the hydrodynamic one and
only $\omega$ (in $1/t_e$) enters the electrostatics.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._checks import check_range
from ..geometry.meridian import Geometry
from ..kernels.quadrature import QuadraturePlan
from .charging import ChargeState, MembraneElectrics, charge_rate, periodic_state, steady_state, transmembrane_rate
from .laplace import laplace_operators
from .maxwell import cycle_averaged_maxwell_traction, maxwell_traction
from .potential import MembraneFields

CHARGING = ("full", "simplified")


class ElectricField(eqx.Module):
    r"""Uniform field $E_0\mathbf e_y$ (DC, $\omega=0$) or $E_0\cos(\omega t)\mathbf e_y$ (AC) acting on the capsule."""

    capillary: Float[Array, ""] | float
    membrane: MembraneElectrics
    omega: Float[Array, ""] | float = 0.0
    charging: str = eqx.field(static=True, default="full")
    periodic: bool = eqx.field(static=True, default=False)

    def __check_init__(self):
        if self.charging not in CHARGING:
            raise ValueError(f"electric.charging: must be one of {CHARGING}, got {self.charging!r}")
        check_range("electric.Ca_e", self.capillary, 0.0, 1e3)
        check_range("electric.omega", self.omega, 0.0, 1e6)
        m = self.membrane
        check_range("electric.sigma_r", m.conductivity_ratio, 1e-6, 1e6, lo_open=True)
        check_range("electric.eps_r", m.permittivity_ratio, 0.0, 1e6, lo_open=True)
        check_range("electric.Cm", m.capacitance, 0.0, 1e9, lo_open=True)
        check_range("electric.Gm", m.conductance, 0.0, 1e9)

    def initial_charge(self, n: int):
        """The membrane's charge state when the field is switched on (uncharged), or None in periodic mode."""
        if self.periodic:
            return None
        if self.charging == "full":
            return ChargeState.uncharged(n)
        return jnp.zeros(n + 1)

    def strength(self, t):
        """$E(t)/E_0$: 1 for DC, $\\cos\\omega t$ for AC."""
        if _is_zero(self.omega):
            return 1.0
        return jnp.cos(self.omega * t)

    def load(self, plan: QuadraturePlan, geo: Geometry, charge, t) -> tuple[Float[Array, "n1 2"], object, MembraneFields]:
        r"""$(Ca_e\Delta\mathbf f^E,\ \dot{\text{charge}},\ \text{fields})$ for the shape `geo` at time `t`.

        The fields are real (instantaneous) with a charge state, complex phasors in periodic mode."""
        ops = laplace_operators(plan, geo)
        m = self.membrane
        if self.periodic and _is_zero(self.omega):
            fields = steady_state(ops, m)
            return self.capillary * maxwell_traction(geo, fields, m.permittivity_ratio), None, fields
        if self.periodic:
            fields = periodic_state(ops, self.omega, m, relaxation=self.charging == "full")
            return self.capillary * cycle_averaged_maxwell_traction(geo, fields, m.permittivity_ratio), None, fields
        e0 = self.strength(t)
        if self.charging == "full":
            rate, fields = charge_rate(ops, charge, e0, m)
        else:
            rate, fields = transmembrane_rate(ops, charge, e0, m)
        return self.capillary * maxwell_traction(geo, fields, m.permittivity_ratio), rate, fields


def _is_zero(x) -> bool:
    try:
        return float(x) == 0.0
    except Exception:  # a tracer: keep the general form
        return False


__all__ = ["CHARGING", "ElectricField"]
