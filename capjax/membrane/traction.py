r"""Membrane tractions: the jump $\Delta\mathbf f=\mathbf f^{out}-\mathbf f^{in}$ of the hydrodynamic
traction that the membrane sustains.

Membrane equilibrium gives $\Delta\mathbf f=\delta E/\delta\mathbf x$ per unit area: minus the
force the membrane exerts on the fluids. For the elastic tensions
(Pozrikidis 2003, *Modeling and Simulation of Capsules and Biological Cells*, ch. 2)

$$\Delta\mathbf f^{el}=-\nabla_s\cdot\mathbf T=(k_sT_s+k_\phi T_\phi)\,\mathbf n
-\Big(\frac{dT_s}{ds}+\frac{r_s}{r}(T_s-T_\phi)\Big)\mathbf t,$$

the negative of the paper's $\tau^{el}$ (its eq. 4; the paper writes
$\Delta\mathbf f^H=-\Delta\mathbf f^{el}$). For the Helfrich energy
$E_b=\frac{\kappa_b}{2}\int(2H-c_0)^2dA$ the first variation is
(Zhong-can & Helfrich 1989, in the convention $H>0$ on a sphere)

$$\Delta\mathbf f^{b}=-\kappa_b\left[2\Delta_sH+(2H-c_0)(2H^2-2K_G+c_0H)\right]\mathbf n .$$

Both signs are checked against the variation of the energies in the tests.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ..geometry import spectral
from ..geometry.meridian import Geometry, laplace_beltrami, pole_mask, safe_divide
from ..geometry.spectral import EVEN


class RestShape(eqx.Module):
    """The stress-free reference meridian (material coordinates of the nodes)."""

    r: Float[Array, " n1"]
    y: Float[Array, " n1"]
    s_t: Float[Array, " n1"]

    @classmethod
    def from_geometry(cls, geo: Geometry) -> "RestShape":
        return cls(r=geo.r, y=geo.y, s_t=geo.s_t)


def stretches(geo: Geometry, rest: RestShape) -> tuple[Array, Array]:
    r"""Principal stretches $\lambda_s=s_\theta/S_\theta$, $\lambda_\phi=r/R$ ($\to\lambda_s$ at the poles)."""
    pole = jnp.asarray(pole_mask(geo.n))
    ls = geo.s_t / rest.s_t
    lp = safe_divide(geo.r, rest.r, pole, ls)
    return ls, lp


def elastic_traction(geo: Geometry, t_s: Array, t_p: Array) -> tuple[Array, Array]:
    r"""Normal and tangential components of $-\nabla_s\cdot\mathbf T$ for principal tensions $T_s,T_\phi$."""
    pole = jnp.asarray(pole_mask(geo.n))
    f_n = geo.k_s * t_s + geo.k_phi * t_p
    dts = spectral.derivative(t_s, EVEN) / geo.s_t
    hoop = safe_divide(geo.t_r * (t_s - t_p), geo.r, pole, jnp.zeros_like(t_s))
    f_t = -(dts + hoop)
    return f_n, f_t


def bending_traction(geo: Geometry, kappa, c0: ArrayLike = 0.0) -> Array:
    r"""Normal component of the Helfrich traction $-\kappa_b[2\Delta_sH+(2H-c_0)(2H^2-2K_G+c_0H)]$."""
    h = geo.mean_curvature
    kg = geo.gaussian_curvature
    return -kappa * (2.0 * laplace_beltrami(geo, h) + (2.0 * h - c0) * (2.0 * h**2 - 2.0 * kg + c0 * h))


def to_components(geo: Geometry, f_n: Array, f_t: Array) -> Float[Array, "n1 2"]:
    """(radial, axial) components of $f_n\\mathbf n+f_t\\mathbf t$."""
    return jnp.stack([f_n * geo.n_r + f_t * geo.t_r, f_n * geo.n_y + f_t * geo.t_y], -1)


def elastic_energy(geo: Geometry, rest: RestShape, law) -> Array:
    r"""$W=\int w(\lambda_s,\lambda_\phi)\,dA_{ref}$ (used to verify the tractions)."""
    ls, lp = stretches(geo, rest)
    w = jnp.asarray(spectral.odd_integral_weights(geo.n))
    return 2.0 * np.pi * jnp.sum(w * law.energy_density(ls, lp) * rest.r * rest.s_t)


def bending_energy(geo: Geometry, kappa, c0=0.0) -> Array:
    r"""$E_b=\frac{\kappa_b}{2}\int(2H-c_0)^2\,dA$."""
    w = jnp.asarray(spectral.odd_integral_weights(geo.n))
    h = geo.mean_curvature
    return np.pi * kappa * jnp.sum(w * (2.0 * h - c0) ** 2 * geo.r * geo.s_t)
