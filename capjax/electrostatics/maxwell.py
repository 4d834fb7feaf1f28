r"""Maxwell traction on the membrane (paper eq. estress).

With the Maxwell tensor $\boldsymbol\tau^E=\epsilon\epsilon_0(\mathbf E\mathbf E-\frac12E^2\mathbf I)$ the net electric
force per area on the membrane is
$\Delta\mathbf f^E=\mathbf n\cdot(\boldsymbol\tau^E_e-\boldsymbol\tau^E_i)=\tau_n\mathbf n+\tau_t\mathbf t$,
in units of $\epsilon_e\epsilon_0E_0^2$:

$$\tau_n=\tfrac12\big[(E_{n,e}^2-E_{t,e}^2)-\epsilon_r(E_{n,i}^2-E_{t,i}^2)\big],\qquad
\tau_t=E_{n,e}E_{t,e}-\epsilon_rE_{n,i}E_{t,i}$$

(Melcher & Taylor 1969; Vlahovska et al. 2009). Multiplied by $Ca_e$ it enters the traction balance as
$\Delta\mathbf f^H=-(\nabla_s\cdot\mathbf T+Ca_e\Delta\mathbf f^E+\ldots)$ (paper eq. fbel); in capjax's sign convention
(`membrane.traction`: the jump $\Delta\mathbf f$ passed to the Stokes solver is the membrane load
$-\nabla_s\cdot\mathbf T$) the jump is `elastic_jump - Ca_e * maxwell_traction(...)`.

For an AC periodic state with phasors $\hat E$ the cycle average is
$\langle\mathrm{Re}(\hat Ae^{i\omega t})\mathrm{Re}(\hat Be^{i\omega t})\rangle=\frac12\mathrm{Re}(\hat A\hat B^*)$.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ..geometry.meridian import Geometry
from ..membrane.traction import to_components
from .potential import MembraneFields


def _stress(f: MembraneFields, eps_r, prod):
    tau_n = 0.5 * (
        prod(f.normal_field_out, f.normal_field_out)
        - prod(f.tangential_field_out, f.tangential_field_out)
        - eps_r * (prod(f.normal_field_in, f.normal_field_in) - prod(f.tangential_field_in, f.tangential_field_in))
    )
    tau_t = prod(f.normal_field_out, f.tangential_field_out) - eps_r * prod(f.normal_field_in, f.tangential_field_in)
    return tau_n, tau_t


def maxwell_stress(fields: MembraneFields, eps_r) -> tuple[Float[Array, " n1"], Float[Array, " n1"]]:
    r"""Normal and tangential components $(\tau_n,\tau_t)$ of
    $\mathbf n\cdot(\boldsymbol\tau^E_e-\boldsymbol\tau^E_i)$."""
    return _stress(fields, eps_r, lambda a, b: a * b)


def cycle_averaged_maxwell_stress(phasors: MembraneFields, eps_r) -> tuple[Float[Array, " n1"], Float[Array, " n1"]]:
    r"""$(\langle\tau_n\rangle,\langle\tau_t\rangle)$ over a period, from the complex amplitudes of a periodic state."""
    return _stress(phasors, eps_r, lambda a, b: 0.5 * jnp.real(a * jnp.conj(b)))


def maxwell_traction(geo: Geometry, fields: MembraneFields, eps_r) -> Float[Array, "n1 2"]:
    r"""$\Delta\mathbf f^E=\tau_n\mathbf n+\tau_t\mathbf t$ as (radial, axial) components at the nodes."""
    return to_components(geo, *maxwell_stress(fields, eps_r))


def cycle_averaged_maxwell_traction(geo: Geometry, phasors: MembraneFields, eps_r) -> Float[Array, "n1 2"]:
    r"""$\langle\Delta\mathbf f^E\rangle$ (radial, axial) of a periodic state (complex amplitudes)."""
    return to_components(geo, *cycle_averaged_maxwell_stress(phasors, eps_r))


__all__ = ["cycle_averaged_maxwell_stress", "cycle_averaged_maxwell_traction", "maxwell_stress", "maxwell_traction"]
