r"""Constitutive laws of the membrane: principal tensions from principal stretches.

Stretches are $\lambda_s=s_\theta/S_\theta$ (meridional) and $\lambda_\phi=r/R$
(azimuthal), against the rest shape $(R, Y)$. Tensions are in units of the
surface Young modulus $E_s$ (nondimensional scenes) or of whatever modulus the
caller passes.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._checks import check_range


class AbstractMembraneLaw(eqx.Module):
    """A 2D isotropic hyperelastic law: `tensions(ls, lp) -> (T_s, T_phi)`."""

    def tensions(self, ls: Array, lp: Array) -> tuple[Array, Array]:
        raise NotImplementedError

    def energy_density(self, ls: Array, lp: Array) -> Array:
        """Strain energy per unit *reference* area, with $T_1=\\lambda_2^{-1}\\partial w/\\partial\\lambda_1$."""
        raise NotImplementedError

    @property
    def is_elastic(self) -> bool:
        return True


class Skalak(AbstractMembraneLaw):
    r"""Skalak et al. (1973):
    $T_1=\frac{G}{\lambda_1\lambda_2}\left[\lambda_1^2(\lambda_1^2-1)+C(\lambda_1\lambda_2)^2((\lambda_1\lambda_2)^2-1)\right]$,
    energy $w=\frac G4[I_1^2+2I_1-2I_2+CI_2^2]$, $I_1=\lambda_1^2+\lambda_2^2-2$, $I_2=\lambda_1^2\lambda_2^2-1$.
    Small-strain Young modulus $E_s=2G(1+2C)/(1+C)$ (Barthès-Biesel et al. 2002)."""

    shear_modulus: Float[Array, ""] | float
    dilatation: Float[Array, ""] | float

    def __check_init__(self):
        check_range("shear_modulus G", self.shear_modulus, 0.0, None, lo_open=True)
        check_range("dilatation C", self.dilatation, 0.0, 1e4, lo_open=True)

    @classmethod
    def from_young(cls, young_modulus, dilatation) -> "Skalak":
        """Skalak law with surface Young modulus $E_s$ and parameter $C$."""
        check_range("young_modulus E_s", young_modulus, 0.0, None, lo_open=True)
        check_range("dilatation C", dilatation, 0.0, 1e4, lo_open=True)
        g = young_modulus * (1.0 + dilatation) / (2.0 * (1.0 + 2.0 * dilatation))
        return cls(shear_modulus=g, dilatation=dilatation)

    @property
    def young_modulus(self):
        c = self.dilatation
        return 2.0 * self.shear_modulus * (1.0 + 2.0 * c) / (1.0 + c)

    def tensions(self, ls, lp):
        g, c = self.shear_modulus, self.dilatation
        j2 = (ls * lp) ** 2
        area = c * j2 * (j2 - 1.0)
        t_s = g / (ls * lp) * (ls**2 * (ls**2 - 1.0) + area)
        t_p = g / (ls * lp) * (lp**2 * (lp**2 - 1.0) + area)
        return t_s, t_p

    def energy_density(self, ls, lp):
        g, c = self.shear_modulus, self.dilatation
        i1 = ls**2 + lp**2 - 2.0
        i2 = (ls * lp) ** 2 - 1.0
        return 0.25 * g * (i1**2 + 2.0 * i1 - 2.0 * i2 + c * i2**2)


class NeoHookean(AbstractMembraneLaw):
    r"""Neo-Hookean (zero-thickness Mooney–Rivlin) membrane, as in Pozrikidis (1990):
    $T_1=\frac{G}{\lambda_1\lambda_2}\left(\lambda_1^2-\frac{1}{(\lambda_1\lambda_2)^2}\right)$,
    $w=\frac G2\left(\lambda_1^2+\lambda_2^2+\lambda_1^{-2}\lambda_2^{-2}-3\right)$; $E_s=3G$."""

    shear_modulus: Float[Array, ""] | float

    def __check_init__(self):
        check_range("shear_modulus G", self.shear_modulus, 0.0, None, lo_open=True)

    @property
    def young_modulus(self):
        return 3.0 * self.shear_modulus

    def tensions(self, ls, lp):
        g = self.shear_modulus
        j = ls * lp
        return g / j * (ls**2 - 1.0 / j**2), g / j * (lp**2 - 1.0 / j**2)

    def energy_density(self, ls, lp):
        g = self.shear_modulus
        return 0.5 * g * (ls**2 + lp**2 + 1.0 / (ls * lp) ** 2 - 3.0)


class ConstantTension(AbstractMembraneLaw):
    r"""A clean fluid–fluid interface (a drop): isotropic tension $\gamma$, no memory of a rest shape.
    Energy $\gamma$ per unit *current* area, i.e. $w=\gamma\lambda_1\lambda_2$ per reference area."""

    tension: Float[Array, ""] | float

    def __check_init__(self):
        check_range("tension gamma", self.tension, 0.0, None, lo_open=True)

    @property
    def is_elastic(self) -> bool:
        return False

    def tensions(self, ls, lp):
        t = self.tension * jnp.ones_like(ls)
        return t, t

    def energy_density(self, ls, lp):
        return self.tension * ls * lp
