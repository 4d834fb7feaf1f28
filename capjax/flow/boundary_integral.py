r"""Interfacial velocity from the boundary integral equation (see `kernels.stokes`).

$\lambda=1$ needs the single layer only. Otherwise the second-kind equation
$\left(I-\frac{\kappa}{4\pi}D\right)\mathbf u=\frac{2}{1+\lambda}\mathbf u^\infty-\frac{1}{4\pi(1+\lambda)}S\Delta\mathbf f$,
$\kappa=(1-\lambda)/(1+\lambda)$, is solved densely (its condition number stays
below $(1+|\kappa|)/(1-|\kappa|)$, 21 at $\lambda=10$).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..geometry.meridian import Geometry
from ..kernels import stokes
from ..kernels.quadrature import QuadraturePlan


def is_unit_ratio(lam) -> bool:
    """True when `lam` is a concrete 1 (then the double layer is not compiled at all)."""
    try:
        return float(lam) == 1.0
    except Exception:
        return False


def interface_velocity(
    plan: QuadraturePlan,
    geo: Geometry,
    traction_jump: Float[Array, "n1 2"],
    u_inf: Float[Array, "n1 2"],
    viscosity_ratio=1.0,
) -> Float[Array, "n1 2"]:
    r"""Membrane velocity for the traction jump $\Delta\mathbf f$ (units of the outer viscosity)."""
    g = stokes.ring_geometry(plan, geo, density=traction_jump)
    sl = stokes.single_layer(plan, g)
    lam = viscosity_ratio
    if is_unit_ratio(lam):
        u = u_inf - sl / (8.0 * np.pi)
    else:
        rhs = 2.0 / (1.0 + lam) * u_inf - sl / (4.0 * np.pi * (1.0 + lam))
        kappa = (1.0 - lam) / (1.0 + lam)
        D = stokes.double_layer_matrix(plan, g)
        n1 = geo.r.shape[0]
        A = jnp.eye(2 * n1) - (kappa / (4.0 * np.pi)) * D.reshape(2 * n1, 2 * n1)
        u = jnp.linalg.solve(A, rhs.reshape(-1)).reshape(n1, 2)
    # radial velocity vanishes on the axis
    return u.at[0, 0].set(0.0).at[-1, 0].set(0.0)
