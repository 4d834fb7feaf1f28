r"""First-order deformation and interface velocity of a drop with constant tension (Taylor 1932, 1934).

Drop: sphere of radius $a$, tension $\gamma$, outer viscosity $\mu$, inner $\lambda\mu$,
$\mathrm{Ca} = \mu e a/\gamma$. In any linear flow with rate of strain $\mathbf E$ the steady
first-order shape is (Taylor 1932)

$$\frac{R}{a} = 1 + \frac{19\lambda + 16}{8(\lambda + 1)}\,\frac{\mu a}{\gamma}\,
  \mathbf n\cdot\mathbf E\cdot\mathbf n,$$

so in uniaxial extension $u_y = 2ey$, $u_r = -er$ it is $D = \frac{3(19\lambda+16)}{16(\lambda+1)}\mathrm{Ca}$
and in simple shear Taylor's $D = \mathrm{Ca}\,\frac{19\lambda+16}{16\lambda+16}$. A spherical drop
moves with $\mathbf u = \frac{5}{2\lambda+3}\mathbf E\cdot\mathbf x$ on $R = a$ (Rallison 1984, eq. 2.6).
$\theta$ is the polar angle from the $+y$ axis. Derivation: docs/method/small_deformation.md, §3.
"""

from __future__ import annotations

import numpy as np

from ._numeric import float_or_array

__all__ = [
    "drop_deformation_extensional",
    "drop_deformation_shear",
    "drop_linear_flow_coefficient",
    "drop_p2_amplitude_extensional",
    "drop_relaxation_rate",
    "drop_steady_interface_velocity_extensional",
    "spherical_drop_velocity_extensional",
]


def drop_linear_flow_coefficient(lam):
    """First-order steady drop shape in any linear flow (Taylor 1932):

    $$\\frac{R}{a} = 1 + \\frac{19\\lambda + 16}{8(\\lambda + 1)}\\,
      \\frac{\\mu a}{\\gamma}\\,\\mathbf n\\cdot\\mathbf E\\cdot\\mathbf n .$$

    Returns ``(19 lam + 16)/(8 (lam + 1))`` (``19/8`` as ``lam -> inf``).
    """
    lam = np.asarray(lam, dtype=float)
    with np.errstate(invalid="ignore"):
        out = np.where(np.isinf(lam), 19.0 / 8.0, (19.0 * lam + 16.0) / (8.0 * (lam + 1.0)))
    return float_or_array(out)


def drop_p2_amplitude_extensional(Ca, lam):
    """``f = (19 lam + 16)/(4 (lam + 1)) * Ca`` with ``Ca = mu e a/gamma``."""
    return float_or_array(2.0 * np.asarray(drop_linear_flow_coefficient(lam)) * np.asarray(Ca, dtype=float))


def drop_deformation_extensional(Ca, lam):
    """Taylor's first-order steady deformation of a drop in uniaxial
    extension ``u = e (-r, 2y)``, ``Ca = mu e a/gamma``:

    $$D = \\frac{3\\,(19\\lambda + 16)}{16\\,(\\lambda + 1)}\\,\\mathrm{Ca}.$$

    Limits: ``lam = 0`` (bubble) ``D = 3 Ca``; ``lam = 1``: ``105/32 Ca``;
    ``lam -> inf``: ``57/16 Ca`` (no rotational limit in this irrotational
    flow, unlike simple shear).  It is three times Taylor's shear value
    ``D = Ca_shear (19 lam + 16)/(16 lam + 16)`` with ``gammadot -> e``:
    the first-order shape is ``R = a [1 + c (mu a/gamma) n.E.n]`` in any
    linear flow, so ``D = c (mu a/gamma) (E_max - E_min)/2`` with ``E_max,
    E_min`` the extreme principal rates of strain in the plane where ``D``
    is measured: ``(2e, -e)`` here, ``(gammadot/2, -gammadot/2)`` in shear.
    Derived independently from the Lamb solution in
    docs/method/small_deformation.md, section 3.
    """
    return float_or_array(0.75 * np.asarray(drop_p2_amplitude_extensional(Ca, lam)))


def drop_deformation_shear(Ca_shear, lam):
    """Taylor (1932/1934): ``D = Ca (19 lam + 16)/(16 lam + 16)`` in simple
    shear, ``Ca = mu gammadot a/gamma`` (first order; for ``lam >> 1`` valid
    only when ``Ca << 1/lam``)."""
    return float_or_array(0.5 * np.asarray(drop_linear_flow_coefficient(lam)) * np.asarray(Ca_shear, dtype=float))


def drop_relaxation_rate(lam, gamma=1.0, mu=1.0, a=1.0):
    """Decay rate of the P2 shape mode of a drop:
    ``df/dt = 10 e/(2 lam + 3) - s f`` with
    ``s = 40 (lam + 1) gamma / ((2 lam + 3)(19 lam + 16) mu a)``."""
    lam = np.asarray(lam, dtype=float)
    return float_or_array(40.0 * (lam + 1.0) * gamma / ((2 * lam + 3.0) * (19 * lam + 16.0) * mu * a))


def drop_steady_interface_velocity_extensional(theta, lam, e=1.0, a=1.0):
    """Meridional interface velocity of the steady (first-order) drop in
    uniaxial extension: ``u_theta = -3 a e sin(2 theta)/(2 (lam + 1))``
    (normal velocity 0).  Tends to 0 as ``lam -> inf``."""
    theta = np.asarray(theta, dtype=float)
    return -3.0 * a * e * np.sin(2 * theta) / (2.0 * (lam + 1.0))


def spherical_drop_velocity_extensional(theta, lam, e=1.0, a=1.0):
    """Interface velocity ``(u_n, u_theta)`` of a **spherical** drop with
    uniform tension (no shape-restoring force) in uniaxial extension, e.g.
    the first step of a simulation started from a sphere (Taylor 1932):

    $$\\mathbf u = \\frac{5}{2\\lambda + 3}\\,\\mathbf E\\cdot\\mathbf x
      \\quad\\text{on } R = a,$$
    i.e. ``u_n = 10 a e P2/(2 lam + 3)``, ``u_theta = -15 a e sin cos/(2 lam+3)``.
    For ``lam = 1`` the drop is invisible (``u = u_inf`` everywhere).
    """
    theta = np.asarray(theta, dtype=float)
    k = 5.0 / (2.0 * lam + 3.0)
    c, s = np.cos(theta), np.sin(theta)
    return k * a * e * (3 * c * c - 1), -3.0 * k * a * e * s * c
