r"""The P2 shape mode of a sphere and its Taylor deformation.

A small-deformation shape is $R(\theta) = a\,[1 + f P_2(\cos\theta)]$ ($R$ the distance from the
centre, $\theta$ the polar angle from the $+y$ axis), $P_2(c) = (3c^2-1)/2$; its Taylor deformation
$D = (L-B)/(L+B)$ is $3f/(4+f)$ exactly for $-1/4 < f < 2/7$ (docs/method/small_deformation.md, §4).
"""

from __future__ import annotations

import numpy as np

from ._numeric import float_or_array

__all__ = ["legendre_p2", "p2_from_taylor_deformation", "taylor_deformation_from_p2"]


def legendre_p2(c):
    """``P2(c) = (3 c^2 - 1)/2``."""
    c = np.asarray(c, dtype=float)
    return float_or_array(0.5 * (3.0 * c * c - 1.0))


def taylor_deformation_from_p2(f):
    """Taylor deformation of the surface ``R = a (1 + f P2(cos theta))``.

    $$D = \\frac{L - B}{L + B} = \\frac{3 f}{4 + f},$$

    since ``L = 2a(1 + f)`` (poles) and ``B = 2a(1 - f/2)`` (equator).  This is
    **exact** for ``-1/4 < f < 2/7``, the range in which the poles carry the
    largest axial extent and the equator the largest diameter (see
    docs/method/small_deformation.md).  To first order ``D = 3f/4``.
    """
    f = np.asarray(f, dtype=float)
    return float_or_array(3.0 * f / (4.0 + f))


def p2_from_taylor_deformation(D):
    """Inverse of :func:`taylor_deformation_from_p2`: ``f = 4 D/(3 - D)``."""
    D = np.asarray(D, dtype=float)
    return float_or_array(4.0 * D / (3.0 - D))
