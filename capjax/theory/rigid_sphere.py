r"""Stokes flow past a rigid sphere held fixed in a straining flow (Lamb; Happel & Brenner; Kim & Karrila).

In $\mathbf u^\infty = \mathbf E\cdot\mathbf x$ ($\mathbf E$ symmetric and traceless) the sphere
$R = |\mathbf x| = a$ disturbs the flow by a stresslet and a potential quadrupole:

$$\mathbf u = \mathbf E\cdot\mathbf x\Big(1 - \frac{a^5}{R^5}\Big)
  - \frac52\,\mathbf x\,(\mathbf x\cdot\mathbf E\cdot\mathbf x)\Big(\frac{a^3}{R^5} - \frac{a^5}{R^7}\Big),\qquad
  p = -5\mu a^3\,\frac{\mathbf x\cdot\mathbf E\cdot\mathbf x}{R^5},$$

with surface traction $\mathbf f = \boldsymbol\sigma\cdot\mathbf n = 5\mu\,\mathbf E\cdot\mathbf n$, zero net
force and stresslet $\frac{20}{3}\pi\mu a^3\mathbf E$ (docs/method/small_deformation.md, §1). The
axisymmetric forms take uniaxial extension along the $y$ axis, $u_y = 2ey$, $u_r = -er$, in $(r, y)$
coordinates with the polar angle $\theta$ from $+y$: $\mathbf n = (\sin\theta, \cos\theta)$,
$\mathbf e_\theta = (\cos\theta, -\sin\theta)$.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = [
    "RigidSphereTraction",
    "rigid_sphere_flow",
    "rigid_sphere_flow_extensional",
    "rigid_sphere_stresslet_coefficient",
    "rigid_sphere_surface_pressure_extensional",
    "rigid_sphere_traction_extensional",
]


class RigidSphereTraction(NamedTuple):
    """Traction on a fixed rigid sphere in ``u = e(-r, 2y)``."""

    f_r: np.ndarray  #: cylindrical-radial component
    f_y: np.ndarray  #: axial component
    f_n: np.ndarray  #: normal component (n . f)
    f_theta: np.ndarray  #: meridional component (e_theta . f)
    p: np.ndarray  #: (disturbance = total) pressure on the surface


def rigid_sphere_traction_extensional(theta, mu=1.0, e=1.0, part="total"):
    """Traction ``f = sigma . n`` exerted by the fluid on a sphere held fixed
    at the origin of ``u_inf = e (-r, 2y)`` (``n`` outward, into the fluid;
    pressure 0 at infinity).

    ``part="total"`` (default): the full stress, ``f = 5 mu E . n``:

    $$f_r = -5\\mu e\\sin\\theta,\\quad f_y = 10\\mu e\\cos\\theta,\\quad
      f_n = 10\\mu e P_2(\\cos\\theta),\\quad
      f_\\theta = -15\\mu e\\sin\\theta\\cos\\theta .$$

    ``part="disturbance"``: ``f - 2 mu E . n = 3 mu E . n`` (the undisturbed
    flow's stress ``2 mu E`` removed).  In the single-layer representation of
    a rigid particle, ``u(x0) = u_inf(x0) - (1/8 pi mu) int G . f dS``, ``f`` is
    the **total** traction.

    The surface pressure is ``p = -5 mu (x.E.x)/a^2 = -10 mu e P2(cos theta)``
    in both cases (the undisturbed pressure is zero).  Independent of ``a``.
    Net force 0; stresslet ``int x f dS = (20/3) pi mu a^3 E``.
    """
    theta = np.asarray(theta, dtype=float)
    if part == "total":
        k = 5.0
    elif part == "disturbance":
        k = 3.0
    else:
        raise ValueError("part must be 'total' or 'disturbance'")
    c, s = np.cos(theta), np.sin(theta)
    f_y = k * mu * e * 2.0 * c
    f_r = -k * mu * e * s
    f_n = f_y * c + f_r * s
    f_t = -f_y * s + f_r * c
    p = -5.0 * mu * e * (3.0 * c * c - 1.0)
    return RigidSphereTraction(f_r, f_y, f_n, f_t, p)


def rigid_sphere_surface_pressure_extensional(theta, mu=1.0, e=1.0):
    """``p = -5 mu (x.E.x)/a^2 = -5 mu e (3 cos^2 theta - 1)`` on ``R = a``."""
    theta = np.asarray(theta, dtype=float)
    return -5.0 * mu * e * (3.0 * np.cos(theta) ** 2 - 1.0)


def rigid_sphere_flow(points, E, mu=1.0, a=1.0):
    """Stokes flow past a fixed sphere in ``u_inf = E . x`` (E symmetric,
    traceless), Cartesian ``points`` of shape ``(..., 3)``:

    $$\\mathbf u = \\mathbf E\\cdot\\mathbf x\\Big(1 - \\frac{a^5}{R^5}\\Big)
      - \\frac52\\,\\mathbf x\\,(\\mathbf x\\cdot\\mathbf E\\cdot\\mathbf x)
      \\Big(\\frac{a^3}{R^5} - \\frac{a^5}{R^7}\\Big),\\qquad
      p = -5\\mu a^3\\,\\frac{\\mathbf x\\cdot\\mathbf E\\cdot\\mathbf x}{R^5}.$$

    Returns ``(u, p)``.  (Uniaxial extension along ``y``: ``E = e diag(-1, 2, -1)``.)
    """
    X = np.asarray(points, dtype=float)
    E = np.asarray(E, dtype=float)
    r2 = np.sum(X * X, axis=-1)
    r = np.sqrt(r2)
    Ex = X @ E.T
    q = np.sum(X * Ex, axis=-1)
    a3r5 = a**3 / r**5
    a5r5 = a**5 / r**5
    a5r7 = a**5 / r**7
    u = Ex * (1.0 - a5r5)[..., None] - 2.5 * X * (q * (a3r5 - a5r7))[..., None]
    p = -5.0 * mu * q * a3r5
    return u, p


def rigid_sphere_flow_extensional(r, y, mu=1.0, e=1.0, a=1.0):
    """Axisymmetric version of :func:`rigid_sphere_flow` for uniaxial extension
    along ``y``: returns ``(u_r, u_y, p)`` at ``(r, y)``, with ``R^2 = r^2 + y^2``::

        q   = e (2 y^2 - r^2)
        u_r = -e r (1 - a^5/R^5) - 5/2 r q (a^3/R^5 - a^5/R^7)
        u_y = 2 e y (1 - a^5/R^5) - 5/2 y q (a^3/R^5 - a^5/R^7)
        p   = -5 mu a^3 q / R^5
    """
    r = np.asarray(r, dtype=float)
    y = np.asarray(y, dtype=float)
    dist = np.sqrt(y * y + r * r)
    q = e * (2 * y * y - r * r)
    a5r5 = a**5 / dist**5
    w = 2.5 * q * (a**3 / dist**5 - a**5 / dist**7)
    uy = 2 * e * y * (1 - a5r5) - y * w
    ur = -e * r * (1 - a5r5) - r * w
    p = -5.0 * mu * a**3 * q / dist**5
    return ur, uy, p


def rigid_sphere_stresslet_coefficient():
    """``S = (20/3) pi mu a^3 E`` for a rigid sphere: returns ``20 pi/3``."""
    return 20.0 * math.pi / 3.0
