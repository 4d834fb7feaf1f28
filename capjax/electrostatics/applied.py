r"""A uniform applied field along the symmetry axis, coupled to the capsule.

`ElectricField` bundles what the capsule's vector field needs: the electric capillary
number $Ca_e=\epsilon_e\epsilon_0aE_0^2/E_s$, the membrane's electrical parameters, the
frequency and the charging law. It adds the Maxwell traction to the membrane load,

$$\Delta\mathbf f^H=-\big(\nabla_s\cdot\mathbf T+Ca_e\,\Delta\mathbf f^E+\hat\kappa_b\Delta\mathbf f^b\big)
\qquad\text{(paper eq. fbel)},$$

and, when the membrane charge is a state variable, returns its rate. The variants are fixed by
the field's structure, never by the values it holds (which may be traced under `jit`, `vmap`
or `grad`):

* `omega=None`: a DC field $E_0$; a number: an AC field $E_0\cos\omega t$ (the scene turns its
  `omega = 0` into None once, from the concrete value);
* `charging=FullCharging()`: current continuity with charge relaxation; state `ChargeState` $(q_e,q)$;
* `charging=SimplifiedCharging()`: the RBC form $\hat C_m\dot V_m=E_{n,e}-\hat G_mV_m$; state $V_m$;
* `periodic=True`: no charge state; at every shape the membrane sits in its periodic state
  in $E_0\cos\omega t$ (phasors) and the shape feels the cycle-averaged Maxwell traction (the
  paper's RBC procedure, valid when charging is much faster than the flow). For a DC field it
  is the steady state, $\sigma_rE_{n,i}=E_{n,e}=\hat G_mV_m$, with the full (not averaged)
  traction: note $\lim_{\omega\to0}$ of the AC average is half of it ($\langle\cos^2\rangle=\frac12$).

Time is in $t_e=\epsilon_e\epsilon_0/\sigma_e$ for the charge ($\omega$ in $1/t_e$); the shape
moves with $k_f\mathbf u$, $k_f=t_e/t_H$. In periodic mode time is the hydrodynamic one and
only $\omega$ (in $1/t_e$) enters the electrostatics.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._checks import check_range, check_type, is_concrete
from ..geometry.meridian import Geometry
from ..kernels.quadrature import QuadraturePlan
from .charging import AbstractCharging, ChargeState, FullCharging, MembraneElectrics, steady_state
from .laplace import laplace_operators
from .maxwell import cycle_averaged_maxwell_traction, maxwell_traction
from .potential import MembraneFields


class ElectricField(eqx.Module):
    r"""Uniform field $E_0\mathbf e_y$ (DC, `omega=None`) or $E_0\cos(\omega t)\mathbf e_y$ (AC) acting on the
    capsule."""

    capillary: Float[Array, ""] | float
    membrane: MembraneElectrics
    omega: Float[Array, ""] | float | None = None
    charging: AbstractCharging = FullCharging()
    periodic: bool = eqx.field(static=True, default=False)

    def __check_init__(self):
        check_type(
            "electric.charging",
            self.charging,
            AbstractCharging,
            "a charging law, FullCharging() or SimplifiedCharging() (the names 'full' and 'simplified' are for scene "
            "files)",
        )
        check_type("electric.membrane", self.membrane, MembraneElectrics, "MembraneElectrics(sigma_r, Cm, ...)")
        check_type("electric.periodic", self.periodic, bool, "True or False")
        check_range("electric.Ca_e", self.capillary, 0.0, 1e3)
        if self.omega is not None:
            check_range("electric.omega", self.omega, 0.0, 1e6)
            if is_concrete(self.omega) and float(self.omega) == 0.0:
                raise ValueError(
                    "electric.omega: 0 makes an AC field E0 cos(omega t) constant; a DC field has omega=None"
                )

    @property
    def dc(self) -> bool:
        """Whether the field is steady (DC): fixed by the structure, `omega is None`."""
        return self.omega is None

    def initial_charge(self, n: int):
        """The membrane's charge state when the field is switched on (uncharged), or None in periodic mode."""
        return None if self.periodic else self.charging.initial_charge(n)

    def strength(self, t):
        """$E(t)/E_0$: 1 for DC, $\\cos\\omega t$ for AC."""
        return 1.0 if self.omega is None else jnp.cos(self.omega * t)

    def load(
        self, plan: QuadraturePlan, geo: Geometry, charge, t
    ) -> tuple[Float[Array, "n1 2"], ChargeState | Float[Array, " n1"] | None, MembraneFields]:
        r"""$(Ca_e\Delta\mathbf f^E,\ \dot{\text{charge}},\ \text{fields})$ for the shape `geo` at time `t`.

        The fields are real (instantaneous) with a charge state, complex phasors in periodic mode."""
        ops = laplace_operators(plan, geo)
        m = self.membrane
        if not self.periodic:
            rate, fields = self.charging.rate(ops, charge, self.strength(t), m)
            return self.capillary * maxwell_traction(geo, fields, m.permittivity_ratio), rate, fields
        if self.omega is None:
            fields = steady_state(ops, m)
            return self.capillary * maxwell_traction(geo, fields, m.permittivity_ratio), None, fields
        fields = self.charging.periodic_state(ops, self.omega, m)
        return self.capillary * cycle_averaged_maxwell_traction(geo, fields, m.permittivity_ratio), None, fields


__all__ = ["ElectricField"]
