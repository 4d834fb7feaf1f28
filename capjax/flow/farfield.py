r"""Imposed far-field flows, components ordered (radial, axial)."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._checks import check_range


class AbstractFarField(eqx.Module):
    def velocity(self, r: Array, y: Array) -> Float[Array, "n1 2"]:
        raise NotImplementedError


class Quiescent(AbstractFarField):
    """Fluid at rest at infinity."""

    def velocity(self, r, y):
        return jnp.zeros(r.shape + (2,), dtype=r.dtype)


class Extensional(AbstractFarField):
    r"""Uniaxial extension $\mathbf u^\infty=Ca_f\,\mathrm{diag}(2,-1,-1)\,\mathbf x$ with the
    stretching direction along the symmetry axis $y$ (the paper's eq. 1): $u_r=-Ca_f\,r$,
    $u_y=2Ca_f\,y$. In capjax's units $Ca_f=\mu e a/E_s$ is the strain rate; $Ca_f<0$ is
    biaxial extension (compression along the axis)."""

    rate: Float[Array, ""] | float

    def __check_init__(self):
        check_range("Ca_f", self.rate, -10.0, 10.0)

    def velocity(self, r, y):
        return jnp.stack([-self.rate * r, 2.0 * self.rate * y], -1)
