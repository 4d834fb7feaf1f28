r"""Interfacial velocity from the boundary integral equation (see `kernels.stokes`).

$\lambda=1$ needs the single layer only. Otherwise the second-kind equation
$\left(I-\frac{\kappa}{4\pi}D\right)\mathbf u=\frac{2}{1+\lambda}\mathbf u^\infty
-\frac{1}{4\pi(1+\lambda)}S\Delta\mathbf f$, $\kappa=(1-\lambda)/(1+\lambda)$, is solved
densely (its condition number stays
below $(1+|\kappa|)/(1-|\kappa|)$, 21 at $\lambda=10$).

Which of the two is compiled is fixed by the structure, never by the value of $\lambda$ (which
may be traced): `viscosity_ratio=None` stands for matched viscosities and compiles the single
layer alone; any other value takes the general form, which holds at $\lambda=1$ too (there
$\kappa=0$) and is differentiable in $\lambda$. `resolve_viscosity_ratio` turns the plain number 1
of a scene or a call into None, once, where the model is built.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._checks import check_range
from ..geometry.meridian import Geometry
from ..kernels import stokes
from ..kernels.quadrature import QuadraturePlan


def resolve_viscosity_ratio(viscosity_ratio):
    r"""$\lambda$ as the boundary integral takes it: None for matched viscosities (None, or a Python
    or NumPy number equal to 1: the single layer alone), else the ratio itself. A JAX array, traced
    or not, is a parameter and always keeps the general form. Checks the range
    $10^{-3}\le\lambda\le10^3$ (`viscosity_ratio lambda`)."""
    if viscosity_ratio is None:
        return None
    check_range("viscosity_ratio lambda", viscosity_ratio, 1e-3, 1e3)
    if isinstance(viscosity_ratio, jax.Array) or float(viscosity_ratio) != 1.0:
        return viscosity_ratio
    return None


def interface_velocity(
    plan: QuadraturePlan,
    geo: Geometry,
    traction_jump: Float[Array, "n1 2"],
    u_inf: Float[Array, "n1 2"],
    viscosity_ratio: float | Float[Array, ""] | None = 1.0,
) -> Float[Array, "n1 2"]:
    r"""Membrane velocity for the traction jump $\Delta\mathbf f$ (units of the outer viscosity);
    `viscosity_ratio` as in `resolve_viscosity_ratio` (1 or None: the single layer alone)."""
    lam = resolve_viscosity_ratio(viscosity_ratio)
    g = stokes.ring_geometry(plan, geo, density=traction_jump)
    sl = stokes.single_layer(plan, g)
    if lam is None:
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
