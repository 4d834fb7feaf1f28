r"""Linearised 2D membrane constants: Poisson ratio, Young and area moduli over the shear modulus.

Linear 2D isotropic elasticity with shear modulus $G_s$ and Poisson ratio $\nu_s$:

$$E_s = 2G_s(1+\nu_s),\qquad K_s = G_s\,\frac{1+\nu_s}{1-\nu_s}.$$

Skalak et al. (1973), in the form of Barthès-Biesel, Diaz & Dhenin (2002, *J. Fluid Mech.* 460),
linearises to $K_s = G_s(1+2C)$, $\nu_s = C/(1+C)$; neo-Hookean to $K_s = 3G_s$, $\nu_s = 1/2$.
"""

from __future__ import annotations

import numpy as np

from ._numeric import float_or_array

__all__ = [
    "NEO_HOOKEAN_POISSON",
    "NEO_HOOKEAN_YOUNG_OVER_SHEAR",
    "area_over_shear",
    "skalak_area_over_shear",
    "skalak_poisson",
    "skalak_young_over_shear",
    "young_over_shear",
]


#: Linearised neo-Hookean membrane (``T1 = G/(l1 l2) (l1^2 - 1/(l1 l2)^2)``):
#: ``T1 ~ G (4 e1 + 2 e2)`` so ``K_s = 3 G_s``, ``nu_s = 1/2``.
NEO_HOOKEAN_POISSON = 0.5

#: Linearised neo-Hookean membrane: ``E_s = 2 G_s (1 + 1/2) = 3 G_s``.
NEO_HOOKEAN_YOUNG_OVER_SHEAR = 3.0


def skalak_poisson(C):
    """2D Poisson ratio of the linearised Skalak law.

    Skalak et al. (1973), in the form of Barthès-Biesel, Diaz & Dhenin (2002,
    *J. Fluid Mech.* 460):
    ``T1 = G_s/(l1 l2) [l1^2 (l1^2 - 1) + C (l1 l2)^2 ((l1 l2)^2 - 1)]``.
    Linearising (``l_i = 1 + e_i``) gives ``T1 = 2 G_s (1 + C) e1 + 2 G_s C e2``,
    hence ``K_s = G_s (1 + 2C)`` and

    $$\\nu_s = \\frac{K_s - G_s}{K_s + G_s} = \\frac{C}{1 + C}.$$

    ``C -> inf`` is the area-incompressible limit ``nu_s -> 1``; ``C = 1`` has
    the same linear response as neo-Hookean (``nu_s = 1/2``).
    """
    C = np.asarray(C, dtype=float)
    with np.errstate(invalid="ignore"):
        out = np.where(np.isinf(C), 1.0, C / (1.0 + C))
    return float_or_array(out)


def skalak_young_over_shear(C):
    """``E_s/G_s = 2(1 + 2C)/(1 + C)`` for the linearised Skalak law
    (Barthès-Biesel, Diaz & Dhenin 2002); tends to 4 as ``C -> inf``."""
    return young_over_shear(skalak_poisson(C))


def skalak_area_over_shear(C):
    """``K_s/G_s = 1 + 2C`` for the linearised Skalak law."""
    return float_or_array(1.0 + 2.0 * np.asarray(C, dtype=float))


def young_over_shear(nu_s):
    """``E_s/G_s = 2 (1 + nu_s)`` (2D isotropic linear elasticity)."""
    return float_or_array(2.0 * (1.0 + np.asarray(nu_s, dtype=float)))


def area_over_shear(nu_s):
    """``K_s/G_s = (1 + nu_s)/(1 - nu_s)`` (infinite for ``nu_s = 1``)."""
    nu = np.asarray(nu_s, dtype=float)
    with np.errstate(divide="ignore"):
        return float_or_array((1.0 + nu) / (1.0 - nu))
