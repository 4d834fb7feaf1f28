"""Closed-form small-deformation predictions for validating capjax.

Pure ``numpy``/``math``: this module imports nothing from JAX (or from the
rest of capjax) so that it can be used standalone as an oracle in tests.
The derivations are in ``docs/small_deformation.md``.

## Conventions (used throughout)

* Axisymmetric coordinates ``(x, sigma)``: ``x`` along the symmetry axis,
  ``sigma`` the distance from it.  The polar angle ``theta`` is measured from
  the **+x** axis, so a point of the sphere ``r = a`` is
  ``(x, sigma) = a (cos theta, sin theta)``, the outward normal is
  ``n = (cos theta, sin theta)`` and the meridional tangent is
  ``e_theta = (-sin theta, cos theta)``.
* Uniaxial extensional flow ``u_inf = E . x`` with ``E = e diag(2, -1, -1)``,
  i.e. ``u_x = 2 e x``, ``u_sigma = -e sigma``; the undisturbed pressure is 0.
* Taylor deformation ``D = (L - B)/(L + B)`` (``L`` axial length, ``B``
  equatorial diameter).
* Capsule: sphere of radius ``a``; outer viscosity ``mu``; inner ``lambda mu``;
  linearised 2D membrane with shear modulus ``G_s``, 2D Poisson ratio
  ``nu_s``, area modulus ``K_s = G_s (1 + nu_s)/(1 - nu_s)`` and surface Young
  modulus ``E_s = 2 G_s (1 + nu_s)``; no bending stiffness, no prestress.
  Capillary number ``Ca_f = mu e a / E_s``.
* Drop: constant tension ``gamma``, ``Ca = mu e a / gamma``.
* Small-deformation shapes are written ``r(theta) = a (1 + f P2(cos theta))``.

All functions broadcast over numpy arrays and return floats/arrays.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = [
    "NEO_HOOKEAN_POISSON",
    "NEO_HOOKEAN_YOUNG_OVER_SHEAR",
    "skalak_poisson",
    "skalak_young_over_shear",
    "skalak_area_over_shear",
    "young_over_shear",
    "area_over_shear",
    "legendre_p2",
    "taylor_deformation_from_p2",
    "p2_from_taylor_deformation",
    "capsule_linear_flow_coefficient",
    "capsule_p2_amplitude_extensional",
    "capsule_deformation_extensional",
    "capsule_deformation_shear",
    "capsule_shape_extensional",
    "CapsuleFirstOrder",
    "capsule_first_order_extensional",
    "capsule_displacement_extensional",
    "capsule_material_positions_extensional",
    "capsule_strains_extensional",
    "capsule_tensions_extensional",
    "drop_linear_flow_coefficient",
    "drop_p2_amplitude_extensional",
    "drop_deformation_extensional",
    "drop_deformation_shear",
    "drop_relaxation_rate",
    "drop_steady_interface_velocity_extensional",
    "spherical_drop_velocity_extensional",
    "RigidSphereTraction",
    "rigid_sphere_traction_extensional",
    "rigid_sphere_surface_pressure_extensional",
    "rigid_sphere_flow",
    "rigid_sphere_flow_extensional",
    "rigid_sphere_stresslet_coefficient",
]


# ---------------------------------------------------------------------------
# Membrane constitutive constants (linearised)
# ---------------------------------------------------------------------------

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
    return _scalar(out)


def skalak_young_over_shear(C):
    """``E_s/G_s = 2(1 + 2C)/(1 + C)`` for the linearised Skalak law
    (Barthès-Biesel, Diaz & Dhenin 2002); tends to 4 as ``C -> inf``."""
    return young_over_shear(skalak_poisson(C))


def skalak_area_over_shear(C):
    """``K_s/G_s = 1 + 2C`` for the linearised Skalak law."""
    return _scalar(1.0 + 2.0 * np.asarray(C, dtype=float))


def young_over_shear(nu_s):
    """``E_s/G_s = 2 (1 + nu_s)`` (2D isotropic linear elasticity)."""
    return _scalar(2.0 * (1.0 + np.asarray(nu_s, dtype=float)))


def area_over_shear(nu_s):
    """``K_s/G_s = (1 + nu_s)/(1 - nu_s)`` (infinite for ``nu_s = 1``)."""
    nu = np.asarray(nu_s, dtype=float)
    with np.errstate(divide="ignore"):
        return _scalar((1.0 + nu) / (1.0 - nu))


# ---------------------------------------------------------------------------
# Geometry
# ---------------------------------------------------------------------------


def legendre_p2(c):
    """``P2(c) = (3 c^2 - 1)/2``."""
    c = np.asarray(c, dtype=float)
    return _scalar(0.5 * (3.0 * c * c - 1.0))


def taylor_deformation_from_p2(f):
    """Taylor deformation of the surface ``r = a (1 + f P2(cos theta))``.

    $$D = \\frac{L - B}{L + B} = \\frac{3 f}{4 + f},$$

    since ``L = 2a(1 + f)`` (poles) and ``B = 2a(1 - f/2)`` (equator).  This is
    **exact** for ``-1/4 < f < 2/7``, the range in which the poles carry the
    largest axial extent and the equator the largest diameter (see
    docs/small_deformation.md).  To first order ``D = 3f/4``.
    """
    f = np.asarray(f, dtype=float)
    return _scalar(3.0 * f / (4.0 + f))


def p2_from_taylor_deformation(D):
    """Inverse of :func:`taylor_deformation_from_p2`: ``f = 4 D/(3 - D)``."""
    D = np.asarray(D, dtype=float)
    return _scalar(4.0 * D / (3.0 - D))


# ---------------------------------------------------------------------------
# Capsule (no bending, no prestress), first order in Ca
# ---------------------------------------------------------------------------

def capsule_linear_flow_coefficient(nu_s):
    """First-order capsule shape in **any** linear flow with rate of strain E.

    $$\\frac{r(\\mathbf n)}{a} = 1 + 5(2+\\nu_s)\\,\\frac{\\mu a}{E_s}\\,
    \\mathbf n\\cdot\\mathbf E\\cdot\\mathbf n
    = 1 + \\frac{5}{2}\\,\\frac{2+\\nu_s}{1+\\nu_s}\\,\\frac{\\mu a}{G_s}\\,
    \\mathbf n\\cdot\\mathbf E\\cdot\\mathbf n .$$

    Returns ``5 (2 + nu_s)``.  (Vorticity only rotates/tank-treads the
    capsule at this order; see docs.)
    """
    nu = _check_nu(nu_s)
    return _scalar(5.0 * (2.0 + nu))


def capsule_p2_amplitude_extensional(Ca_f, nu_s):
    """P2 amplitude ``f`` of the steady first-order capsule shape in uniaxial
    extension, ``r(theta) = a (1 + f P2(cos theta))``:

    $$f = 10\\,(2 + \\nu_s)\\,\\mathrm{Ca}_f, \\qquad
    \\mathrm{Ca}_f = \\frac{\\mu e a}{E_s}.$$

    Equivalently ``f = 5 (2 + nu_s)/(1 + nu_s) * mu e a/G_s``.  Independent of
    the viscosity ratio (the steady membrane is at rest, so the inner fluid is
    at rest).  Derivation: docs/small_deformation.md, section 2.
    """
    nu = _check_nu(nu_s)
    return _scalar(10.0 * (2.0 + nu) * np.asarray(Ca_f, dtype=float))


def capsule_deformation_extensional(Ca_f, nu_s):
    """Steady first-order Taylor deformation of an initially spherical capsule
    in uniaxial extension ``u = e (2x, -sigma)``:

    $$D = \\frac{15}{2}\\,(2 + \\nu_s)\\,\\mathrm{Ca}_f
        = \\frac{15}{4}\\,\\frac{2+\\nu_s}{1+\\nu_s}\\,\\frac{\\mu e a}{G_s},
    \\qquad \\mathrm{Ca}_f = \\frac{\\mu e a}{E_s}.$$

    * neo-Hookean (``nu_s = 1/2``, ``E_s = 3 G_s``):
      ``D = 75/4 Ca_f = 25/4 (mu e a/G_s)``;
    * Skalak: ``nu_s = C/(1+C)`` (:func:`skalak_poisson`);
    * area-incompressible (``nu_s -> 1``): ``D = 45/2 Ca_f = 45/8 mu e a/G_s``.

    Valid as ``Ca_f -> 0`` (relative error O(Ca_f)); independent of the
    viscosity ratio lambda (steady membrane at rest => interior fluid at rest).
    Obtained from the simple-shear result of Barthès-Biesel & Rallison (1981,
    *J. Fluid Mech.* 113:251), ``D = (5/4)(2+nu_s)/(1+nu_s) mu gammadot a/G_s``,
    by the linear-flow argument, and derived directly in
    docs/small_deformation.md.
    """
    return _scalar(0.75 * np.asarray(capsule_p2_amplitude_extensional(Ca_f, nu_s)))


def capsule_deformation_shear(Ca_shear, nu_s):
    """First-order Taylor deformation (in the shear plane) of a capsule in
    simple shear ``u = gammadot y e_x``, with ``Ca_shear = mu gammadot a/E_s``:

    $$D = \\frac{5}{2}(2+\\nu_s)\\,\\frac{\\mu\\dot\\gamma a}{E_s}
        = \\frac{5}{4}\\frac{2+\\nu_s}{1+\\nu_s}\\,\\frac{\\mu\\dot\\gamma a}{G_s}$$

    (Barthès-Biesel & Rallison 1981).  neo-Hookean: ``25/4 * mu gammadot a/E_s
    = 25/12 * mu gammadot a/G_s``.  Follows from
    :func:`capsule_linear_flow_coefficient` with the shear rate of strain
    (eigenvalues ``+-gammadot/2``).
    """
    return _scalar(0.5 * capsule_linear_flow_coefficient(nu_s) * np.asarray(Ca_shear, dtype=float))


def capsule_shape_extensional(theta, Ca_f, nu_s, a=1.0):
    """First-order steady capsule contour ``r(theta) = a (1 + f P2(cos theta))``
    with ``f = 10 (2 + nu_s) Ca_f``.  Returns ``(x, sigma)`` of the contour."""
    theta = np.asarray(theta, dtype=float)
    f = capsule_p2_amplitude_extensional(Ca_f, nu_s)
    r = a * (1.0 + f * legendre_p2(np.cos(theta)))
    return r * np.cos(theta), r * np.sin(theta)


class CapsuleFirstOrder(NamedTuple):
    """Coefficients of the first-order capsule solution in uniaxial extension.

    Displacement of the material point at reference polar angle ``theta``::

        w = a [ f P2(cos theta) n + g dP2/dtheta e_theta ],  dP2/dtheta = -3 sin cos

    Tensions (exact at this order, independent of the moduli)::

        T_thth = t_thth * E_s,  T_phph = E_s * t_phph_0 * (3 cos^2 theta - 2)
    """

    D: float  #: Taylor deformation, 15/2 (2+nu) Ca_f
    f: float  #: normal (P2) amplitude, 10 (2+nu) Ca_f
    g: float  #: tangential amplitude, 5 (1+nu) Ca_f
    area_dilatation: float  #: tr(eps) = area_dilatation * P2, = 10 (1-nu) Ca_f
    t_thth: float  #: T_thth/E_s = 5 Ca_f (uniform)
    t_phph_0: float  #: T_phph/E_s = t_phph_0 (3 cos^2 - 2), t_phph_0 = 5 Ca_f


def capsule_first_order_extensional(Ca_f, nu_s) -> CapsuleFirstOrder:
    """All first-order coefficients (see :class:`CapsuleFirstOrder`).

    $$f = 10(2+\\nu_s)\\mathrm{Ca}_f,\\quad g = 5(1+\\nu_s)\\mathrm{Ca}_f,\\quad
    D = \\tfrac{3}{4} f,\\quad \\operatorname{tr}\\varepsilon = 10(1-\\nu_s)
    \\mathrm{Ca}_f\\,P_2,$$
    $$T_{\\theta\\theta} = 5\\mu e a,\\qquad T_{\\varphi\\varphi} = 5\\mu e a\\,
    (3\\cos^2\\theta - 2).$$

    Note ``T_phph < 0`` for ``|cos theta| < sqrt(2/3)``: the equatorial band is
    in compression at small Ca (the buckling found by Lac et al. 2004).
    """
    nu = float(_check_nu(nu_s))
    Ca = float(Ca_f)
    return CapsuleFirstOrder(
        D=7.5 * (2.0 + nu) * Ca,
        f=10.0 * (2.0 + nu) * Ca,
        g=5.0 * (1.0 + nu) * Ca,
        area_dilatation=10.0 * (1.0 - nu) * Ca,
        t_thth=5.0 * Ca,
        t_phph_0=5.0 * Ca,
    )


def capsule_displacement_extensional(theta, Ca_f, nu_s, a=1.0):
    """First-order membrane displacement ``(w_n, w_theta)`` of the material
    point at reference angle ``theta`` (normal and meridional components):

    $$w_n = a f P_2(\\cos\\theta),\\qquad
      w_\\theta = a g \\frac{dP_2}{d\\theta} = -3 a g \\sin\\theta\\cos\\theta,$$
    with ``f = 10 (2+nu_s) Ca_f`` and ``g = 5 (1+nu_s) Ca_f``.
    (``w_theta < 0`` in the upper hemisphere: material moves towards the poles.)
    """
    theta = np.asarray(theta, dtype=float)
    nu = _check_nu(nu_s)
    Ca = np.asarray(Ca_f, dtype=float)
    f = 10.0 * (2.0 + nu) * Ca
    g = 5.0 * (1.0 + nu) * Ca
    c, s = np.cos(theta), np.sin(theta)
    return a * f * 0.5 * (3 * c * c - 1), -3.0 * a * g * s * c


def capsule_material_positions_extensional(theta, Ca_f, nu_s, a=1.0):
    """Position ``(x, sigma)`` (first order) of the material point that sits
    at ``a (cos theta, sin theta)`` on the unstressed sphere."""
    theta = np.asarray(theta, dtype=float)
    wn, wt = capsule_displacement_extensional(theta, Ca_f, nu_s, a)
    c, s = np.cos(theta), np.sin(theta)
    return a * c + wn * c - wt * s, a * s + wn * s + wt * c


def capsule_strains_extensional(theta, Ca_f, nu_s):
    """Linear meridional and azimuthal strains ``(eps_thth, eps_phph)``:

    $$\\varepsilon_{\\theta\\theta} = g P_2'' + f P_2,\\qquad
      \\varepsilon_{\\varphi\\varphi} = g \\cot\\theta\\,P_2' + f P_2,$$
    with ``P2'' = -3 cos 2theta`` and ``cot(theta) P2' = -3 cos^2 theta``.
    """
    theta = np.asarray(theta, dtype=float)
    nu = _check_nu(nu_s)
    Ca = np.asarray(Ca_f, dtype=float)
    f = 10.0 * (2.0 + nu) * Ca
    g = 5.0 * (1.0 + nu) * Ca
    c = np.cos(theta)
    p2 = 0.5 * (3 * c * c - 1)
    return g * (-3.0 * np.cos(2 * theta)) + f * p2, g * (-3.0 * c * c) + f * p2


def capsule_tensions_extensional(theta, mu=1.0, e=1.0, a=1.0):
    """First-order membrane tensions ``(T_thth, T_phph)`` on the steady
    capsule in uniaxial extension (statically determinate: independent of the
    membrane law):

    $$T_{\\theta\\theta} = 5\\mu e a,\\qquad
      T_{\\varphi\\varphi} = 5\\mu e a\\,(3\\cos^2\\theta - 2).$$

    They satisfy ``(T_thth + T_phph)/a = 10 mu e P2`` (normal balance) and
    ``dT_thth/dtheta + cot(theta)(T_thth - T_phph) + a q_theta = 0`` with
    ``q_theta = -15 mu e sin cos`` (tangential balance).
    """
    theta = np.asarray(theta, dtype=float)
    c = np.cos(theta)
    T0 = 5.0 * mu * e * a
    return T0 * np.ones_like(c), T0 * (3.0 * c * c - 2.0)


# ---------------------------------------------------------------------------
# Drop with constant tension, first order in Ca (Taylor 1932, 1934)
# ---------------------------------------------------------------------------


def drop_linear_flow_coefficient(lam):
    """First-order steady drop shape in any linear flow (Taylor 1932):

    $$\\frac{r}{a} = 1 + \\frac{19\\lambda + 16}{8(\\lambda + 1)}\\,
      \\frac{\\mu a}{\\gamma}\\,\\mathbf n\\cdot\\mathbf E\\cdot\\mathbf n .$$

    Returns ``(19 lam + 16)/(8 (lam + 1))`` (``19/8`` as ``lam -> inf``).
    """
    lam = np.asarray(lam, dtype=float)
    with np.errstate(invalid="ignore"):
        out = np.where(np.isinf(lam), 19.0 / 8.0, (19.0 * lam + 16.0) / (8.0 * (lam + 1.0)))
    return _scalar(out)


def drop_p2_amplitude_extensional(Ca, lam):
    """``f = (19 lam + 16)/(4 (lam + 1)) * Ca`` with ``Ca = mu e a/gamma``."""
    return _scalar(2.0 * np.asarray(drop_linear_flow_coefficient(lam)) * np.asarray(Ca, dtype=float))


def drop_deformation_extensional(Ca, lam):
    """Taylor's first-order steady deformation of a drop in uniaxial
    extension ``u = e (2x, -sigma)``, ``Ca = mu e a/gamma``:

    $$D = \\frac{3\\,(19\\lambda + 16)}{16\\,(\\lambda + 1)}\\,\\mathrm{Ca}.$$

    Limits: ``lam = 0`` (bubble) ``D = 3 Ca``; ``lam = 1``: ``105/32 Ca``;
    ``lam -> inf``: ``57/16 Ca`` (no rotational limit in this irrotational
    flow, unlike simple shear).  It is three times Taylor's shear value
    ``D = Ca_shear (19 lam + 16)/(16 lam + 16)`` with ``gammadot -> e``:
    the first-order shape is ``r = a [1 + c (mu a/gamma) n.E.n]`` in any
    linear flow, so ``D = c (mu a/gamma) (E_max - E_min)/2`` with ``E_max,
    E_min`` the extreme principal rates of strain in the plane where ``D``
    is measured: ``(2e, -e)`` here, ``(gammadot/2, -gammadot/2)`` in shear.
    Derived independently from the Lamb solution in
    docs/small_deformation.md, section 3.
    """
    return _scalar(0.75 * np.asarray(drop_p2_amplitude_extensional(Ca, lam)))


def drop_deformation_shear(Ca_shear, lam):
    """Taylor (1932/1934): ``D = Ca (19 lam + 16)/(16 lam + 16)`` in simple
    shear, ``Ca = mu gammadot a/gamma`` (first order; for ``lam >> 1`` valid
    only when ``Ca << 1/lam``)."""
    return _scalar(0.5 * np.asarray(drop_linear_flow_coefficient(lam)) * np.asarray(Ca_shear, dtype=float))


def drop_relaxation_rate(lam, gamma=1.0, mu=1.0, a=1.0):
    """Decay rate of the P2 shape mode of a drop:
    ``df/dt = 10 e/(2 lam + 3) - s f`` with
    ``s = 40 (lam + 1) gamma / ((2 lam + 3)(19 lam + 16) mu a)``."""
    lam = np.asarray(lam, dtype=float)
    return _scalar(40.0 * (lam + 1.0) * gamma / ((2 * lam + 3.0) * (19 * lam + 16.0) * mu * a))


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
      \\quad\\text{on } r = a,$$
    i.e. ``u_n = 10 a e P2/(2 lam + 3)``, ``u_theta = -15 a e sin cos/(2 lam+3)``.
    For ``lam = 1`` the drop is invisible (``u = u_inf`` everywhere).
    """
    theta = np.asarray(theta, dtype=float)
    k = 5.0 / (2.0 * lam + 3.0)
    c, s = np.cos(theta), np.sin(theta)
    return k * a * e * (3 * c * c - 1), -3.0 * k * a * e * s * c


# ---------------------------------------------------------------------------
# Rigid sphere held fixed in a straining flow (Lamb; Happel & Brenner)
# ---------------------------------------------------------------------------


class RigidSphereTraction(NamedTuple):
    """Traction on a fixed rigid sphere in ``u = e(2x, -sigma)``."""

    f_x: np.ndarray  #: axial component
    f_sigma: np.ndarray  #: cylindrical-radial component
    f_n: np.ndarray  #: normal component (n . f)
    f_theta: np.ndarray  #: meridional component (e_theta . f)
    p: np.ndarray  #: (disturbance = total) pressure on the surface


def rigid_sphere_traction_extensional(theta, mu=1.0, e=1.0, part="total"):
    """Traction ``f = sigma . n`` exerted by the fluid on a sphere held fixed
    at the origin of ``u_inf = e (2x, -sigma)`` (``n`` outward, into the fluid;
    pressure 0 at infinity).

    ``part="total"`` (default): the full stress, ``f = 5 mu E . n``:

    $$f_x = 10\\mu e\\cos\\theta,\\quad f_\\sigma = -5\\mu e\\sin\\theta,\\quad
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
    f_x = k * mu * e * 2.0 * c
    f_s = -k * mu * e * s
    f_n = f_x * c + f_s * s
    f_t = -f_x * s + f_s * c
    p = -5.0 * mu * e * (3.0 * c * c - 1.0)
    return RigidSphereTraction(f_x, f_s, f_n, f_t, p)


def rigid_sphere_surface_pressure_extensional(theta, mu=1.0, e=1.0):
    """``p = -5 mu (x.E.x)/a^2 = -5 mu e (3 cos^2 theta - 1)`` on ``r = a``."""
    theta = np.asarray(theta, dtype=float)
    return -5.0 * mu * e * (3.0 * np.cos(theta) ** 2 - 1.0)


def rigid_sphere_flow(points, E, mu=1.0, a=1.0):
    """Stokes flow past a fixed sphere in ``u_inf = E . x`` (E symmetric,
    traceless), Cartesian ``points`` of shape ``(..., 3)``:

    $$\\mathbf u = \\mathbf E\\cdot\\mathbf x\\Big(1 - \\frac{a^5}{r^5}\\Big)
      - \\frac52\\,\\mathbf x\\,(\\mathbf x\\cdot\\mathbf E\\cdot\\mathbf x)
      \\Big(\\frac{a^3}{r^5} - \\frac{a^5}{r^7}\\Big),\\qquad
      p = -5\\mu a^3\\,\\frac{\\mathbf x\\cdot\\mathbf E\\cdot\\mathbf x}{r^5}.$$

    Returns ``(u, p)``.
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


def rigid_sphere_flow_extensional(x, sigma, mu=1.0, e=1.0, a=1.0):
    """Axisymmetric version of :func:`rigid_sphere_flow` for
    ``E = e diag(2, -1, -1)``: returns ``(u_x, u_sigma, p)`` at ``(x, sigma)``::

        q   = e (2 x^2 - sigma^2)
        u_x = 2 e x (1 - a^5/r^5)   - 5/2 x q (a^3/r^5 - a^5/r^7)
        u_s = -e sigma (1 - a^5/r^5) - 5/2 sigma q (a^3/r^5 - a^5/r^7)
        p   = -5 mu a^3 q / r^5
    """
    x = np.asarray(x, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    r = np.sqrt(x * x + sigma * sigma)
    q = e * (2 * x * x - sigma * sigma)
    a5r5 = a**5 / r**5
    w = 2.5 * q * (a**3 / r**5 - a**5 / r**7)
    ux = 2 * e * x * (1 - a5r5) - x * w
    us = -e * sigma * (1 - a5r5) - sigma * w
    p = -5.0 * mu * a**3 * q / r**5
    return ux, us, p


def rigid_sphere_stresslet_coefficient():
    """``S = (20/3) pi mu a^3 E`` for a rigid sphere: returns ``20 pi/3``."""
    return 20.0 * math.pi / 3.0


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------


def _scalar(x):
    x = np.asarray(x, dtype=float)
    return float(x) if x.ndim == 0 else x


def _check_nu(nu_s):
    nu = np.asarray(nu_s, dtype=float)
    if np.any(nu <= -1.0) or np.any(nu > 1.0):
        raise ValueError("2D Poisson ratio must satisfy -1 < nu_s <= 1")
    return nu


# ---------------------------------------------------------------------------
# Electrostatics of a spherical cell with a thin capacitive membrane
# (Schwan 1957; Grosse & Schwan 1992; Kotnik, Bobanović & Miklavčič 1997)
# ---------------------------------------------------------------------------
#
# Nondimensional as in capjax.electrostatics: lengths by the length unit, fields
# by E0's unit, time by t_e = eps_e eps0/sigma_e; sigma_r = sigma_i/sigma_e,
# eps_r = eps_i/eps_e, C_m-hat = C_m L/(eps_e eps0), G_m-hat = G_m L/sigma_e.
# Sphere of radius ``a`` centred at the origin, field E0 e_y, polar angle theta
# from the +y axis (the field direction).  Only the l = 1 mode is excited:
# V_m = v cos(theta), free charge q = Q cos(theta), and inside/outside
#
#     V_i = alpha r cos(theta),   V_e = (-E0 r + beta a^3/r^2) cos(theta).


class SphereMembraneFields(NamedTuple):
    """Potentials and fields on both faces of a sphere's membrane (real or phasor)."""

    potential_in: np.ndarray
    potential_out: np.ndarray
    transmembrane_potential: np.ndarray
    normal_field_in: np.ndarray
    normal_field_out: np.ndarray
    tangential_field_in: np.ndarray
    tangential_field_out: np.ndarray


def sphere_field_coefficients(vm_amplitude, ratio, e0=1.0, source_amplitude=0.0, a=1.0):
    """``(alpha, beta)`` of the l = 1 solution with ``V_i - V_e = v cos(theta)`` and
    ``E_ne - ratio E_ni = Q cos(theta)`` on ``r = a``:

    $$\\alpha=\\frac{Q-3E_0+2v/a}{2+\\kappa},\\qquad \\beta=\\alpha+E_0-v/a.$$

    (``ratio = sigma_r, Q = 0``: quasi-steady ohmic current; ``ratio = eps_r``, ``Q``: Gauss' law
    with free charge; complex ``ratio`` and amplitudes: AC phasors.)"""
    v = np.asarray(vm_amplitude)
    alpha = (source_amplitude - 3.0 * e0 + 2.0 * v / a) / (2.0 + ratio)
    beta = alpha + e0 - v / a
    return alpha, beta


def sphere_membrane_fields(theta, vm_amplitude, ratio, e0=1.0, source_amplitude=0.0, a=1.0) -> SphereMembraneFields:
    """Fields on the membrane of a sphere carrying ``V_m = v cos(theta)`` (see
    :func:`sphere_field_coefficients`):

    $$V_i=\\alpha a\\cos\\theta,\\ V_e=(\\beta-E_0)a\\cos\\theta,\\ E_{n,i}=-\\alpha\\cos\\theta,\\
    E_{n,e}=(E_0+2\\beta)\\cos\\theta,\\ E_{t,i}=\\alpha\\sin\\theta,\\ E_{t,e}=(\\beta-E_0)\\sin\\theta,$$

    normal outward, tangential along increasing ``theta`` (north to south)."""
    theta = np.asarray(theta, dtype=float)
    alpha, beta = sphere_field_coefficients(vm_amplitude, ratio, e0, source_amplitude, a)
    c, s = np.cos(theta), np.sin(theta)
    return SphereMembraneFields(
        potential_in=alpha * a * c,
        potential_out=(beta - e0) * a * c,
        transmembrane_potential=np.asarray(vm_amplitude) * c,
        normal_field_in=-alpha * c,
        normal_field_out=(e0 + 2.0 * beta) * c,
        tangential_field_in=alpha * s,
        tangential_field_out=(beta - e0) * s,
    )


def sphere_potential(rho, y, vm_amplitude, ratio, e0=1.0, source_amplitude=0.0, a=1.0):
    """Potential at points ``(rho, y)`` (distance from the axis, axial) inside and outside the sphere:
    ``V_i = alpha y`` for ``|x| < a`` and ``V_e = (-E0 + beta a^3/|x|^3) y`` outside
    (coefficients of :func:`sphere_field_coefficients`)."""
    rho = np.asarray(rho, dtype=float)
    y = np.asarray(y, dtype=float)
    alpha, beta = sphere_field_coefficients(vm_amplitude, ratio, e0, source_amplitude, a)
    dist = np.sqrt(rho * rho + y * y)
    inside = dist < a
    safe = np.where(inside, a, dist)
    return np.where(inside, alpha * y, (-e0 + beta * a**3 / safe**3) * y)


def sphere_maxwell_stress(fields: SphereMembraneFields, eps_r, averaged: bool = False):
    """Normal and tangential Maxwell traction jump ``n.(tau_e - tau_i)`` (paper eq. estress):

    $$\\tau_n=\\tfrac12[(E_{n,e}^2-E_{t,e}^2)-\\epsilon_r(E_{n,i}^2-E_{t,i}^2)],\\qquad
    \\tau_t=E_{n,e}E_{t,e}-\\epsilon_rE_{n,i}E_{t,i};$$

    with ``averaged=True`` the fields are phasors and the cycle average
    ``<Re(A e^{iwt}) Re(B e^{iwt})> = Re(A B*)/2`` is returned."""
    f = fields
    if averaged:
        def prod(u, v):
            return 0.5 * np.real(u * np.conj(v))
    else:
        def prod(u, v):
            return u * v
    tau_n = 0.5 * (prod(f.normal_field_out, f.normal_field_out) - prod(f.tangential_field_out, f.tangential_field_out)
                   - eps_r * (prod(f.normal_field_in, f.normal_field_in) - prod(f.tangential_field_in, f.tangential_field_in)))
    tau_t = prod(f.normal_field_out, f.tangential_field_out) - eps_r * prod(f.normal_field_in, f.tangential_field_in)
    return tau_n, tau_t


def schwan_steady_amplitude(sigma_r, conductance=0.0, a=1.0, e0=1.0):
    """Steady DC transmembrane potential ``V_m = A cos(theta)`` of a sphere (Schwan 1957):

    $$A=\\frac{\\tfrac32E_0a}{1+\\hat G_m a\\,(\\tfrac12+\\sigma_r^{-1})}$$

    (dimensionally ``1.5 E a cos / (1 + a G_m (1/sigma_i + 1/(2 sigma_e)))``, Kotnik et al. 1997)."""
    k = a * (0.5 + 1.0 / np.asarray(sigma_r, dtype=float))
    return _scalar(1.5 * e0 * a / (1.0 + conductance * k))


def schwan_charging_time(capacitance, sigma_r, conductance=0.0, a=1.0):
    """Membrane charging time of a sphere (quasi-steady fluids), in units of ``t_e``:

    $$\\tau=\\frac{\\hat C_m a(\\tfrac12+\\sigma_r^{-1})}{1+\\hat G_m a(\\tfrac12+\\sigma_r^{-1})};$$

    with ``G_m = 0``, ``a = 1`` it is the paper's ``t_cap = C_m (1/2 + 1/sigma_r)``
    (Grosse & Schwan 1992)."""
    k = a * (0.5 + 1.0 / np.asarray(sigma_r, dtype=float))
    return _scalar(capacitance * k / (1.0 + conductance * k))


def schwan_transient_amplitude(t, capacitance, sigma_r, conductance=0.0, a=1.0, e0=1.0, v0=0.0):
    """``V_m(t) = A(t) cos(theta)`` after a DC field is applied at ``t = 0`` to a sphere with
    ``V_m(0) = v0 cos(theta)``, fluids quasi-steady (``sigma_r E_ni = E_ne = C_m dV_m/dt + G_m V_m``):

    $$A(t)=A_\\infty+(v_0-A_\\infty)\\,e^{-t/\\tau}$$

    (:func:`schwan_steady_amplitude`, :func:`schwan_charging_time`)."""
    t = np.asarray(t, dtype=float)
    a_inf = schwan_steady_amplitude(sigma_r, conductance, a, e0)
    tau = schwan_charging_time(capacitance, sigma_r, conductance, a)
    return _scalar(a_inf + (v0 - a_inf) * np.exp(-t / tau))


def schwan_ac_amplitude(omega, capacitance, sigma_r, conductance=0.0, eps_r=None, a=1.0, e0=1.0):
    """Complex amplitude of ``V_m = Re(A e^{i omega t}) cos(theta)`` in the field
    ``E0 cos(omega t)`` (omega in units of ``1/t_e``).

    With ``eps_r=None`` the fluids are quasi-steady (the paper's simplified RBC model):

    $$A=\\frac{\\tfrac32E_0a}{1+a(\\hat G_m+i\\omega\\hat C_m)(\\tfrac12+\\sigma_r^{-1})};$$

    otherwise with complex conductivities ``1 + i omega`` and ``sigma_r + i omega eps_r``
    (Grosse & Schwan 1992; Kotnik, Bobanović & Miklavčič 1997, thin-membrane limit):

    $$A=\\frac{\\tfrac32E_0a}{1+a(\\hat G_m+i\\omega\\hat C_m)\\big(\\frac{1}{2(1+i\\omega)}+\\frac{1}{\\sigma_r+i\\omega\\epsilon_r}\\big)}.$$
    """
    w = np.asarray(omega, dtype=float)
    y = conductance + 1j * w * capacitance
    if eps_r is None:
        z = 0.5 + 1.0 / sigma_r
    else:
        z = 0.5 / (1.0 + 1j * w) + 1.0 / (sigma_r + 1j * w * eps_r)
    out = 1.5 * e0 * a / (1.0 + a * y * z)
    return complex(out) if np.ndim(out) == 0 else out


def sphere_charge_readout(outer_charge, free_charge, e0, eps_r, capacitance, a=1.0):
    """``(v, E_ni, E_ne)`` (cos-theta amplitudes) of a sphere whose membrane carries the outer-face
    charge ``q_e = E_ne - C_m V_m = outer_charge cos`` and the net free charge
    ``q = E_ne - eps_r E_ni = free_charge cos``:

    $$v=\\frac{\\frac{3\\epsilon_rE_0+2Q}{2+\\epsilon_r}-q_e}{\\hat C_m+\\frac{2\\epsilon_r}{a(2+\\epsilon_r)}},\\quad
    \\alpha=\\frac{Q-3E_0+2v/a}{2+\\epsilon_r},\\quad E_{n,i}=-\\alpha,\\quad E_{n,e}=3E_0+2\\alpha-2v/a.$$"""
    v = ((3.0 * eps_r * e0 + 2.0 * free_charge) / (2.0 + eps_r) - outer_charge) / (
        capacitance + 2.0 * eps_r / (a * (2.0 + eps_r)))
    alpha = (free_charge - 3.0 * e0 + 2.0 * v / a) / (2.0 + eps_r)
    return v, -alpha, 3.0 * e0 + 2.0 * alpha - 2.0 * v / a


def sphere_charging_system(sigma_r, eps_r, capacitance, conductance=0.0, a=1.0):
    """The l = 1 charging ODE of a sphere with charge relaxation in both fluids (the full
    current continuity, paper eq. currentcont), ``d/dt (q_e, Q) = J (q_e, Q) + b E0(t)`` with

    $$\\dot q_e=\\hat G_mv-E_{n,e},\\qquad \\dot Q=\\sigma_rE_{n,i}-E_{n,e}$$

    (charge on the outer face; net free charge) and the readout of
    :func:`sphere_charge_readout`. Returns ``(J, b)``."""

    def rate(qe, q, e):
        v, eni, ene = sphere_charge_readout(qe, q, e, eps_r, capacitance, a)
        return np.array([conductance * v - ene, sigma_r * eni - ene])

    J = np.stack([rate(1.0, 0.0, 0.0), rate(0.0, 1.0, 0.0)], axis=1)
    return J, rate(0.0, 0.0, 1.0)


def _expm2(J, t):
    """``exp(J t)`` of a 2x2 matrix (Cayley-Hamilton with eigenvalues ``tr/2 +- d``; also repeated)."""
    t = np.asarray(t, dtype=float)[..., None, None]
    tr = 0.5 * np.trace(J)
    d = np.sqrt(complex(tr * tr - np.linalg.det(J)))
    e1, e2 = np.exp((tr + d) * t), np.exp((tr - d) * t)
    cosh = 0.5 * (e1 + e2)
    small = abs(d) * np.max(np.abs(t)) < 1e-6 if np.size(t) else True
    sinhc = np.exp(tr * t) * t * (1.0 + (d * t) ** 2 / 6.0) if small else (e1 - e2) / (2.0 * d)
    return np.real(cosh * np.eye(2) + sinhc * (J - tr * np.eye(2)))


def sphere_full_transient(t, sigma_r, eps_r, capacitance, conductance=0.0, a=1.0, e0=1.0, outer_charge0=0.0,
                          free_charge0=0.0):
    """Exact l = 1 response of a sphere to a DC field switched on at ``t = 0``, with charge
    relaxation in both fluids. Returns ``(v, q_e, Q)`` amplitudes at times ``t``.

    The face charges are continuous at the switch-on, so from an uncharged membrane the potential
    jumps to the capacitive-divider value ``v(0+) = 3 eps_r E0/((2+eps_r) C_m + 2 eps_r/a)`` and then
    relaxes with the two rates of :func:`sphere_charging_system` (charge relaxation, fast;
    membrane charging, ~ ``1/t_cap``): ``x(t) = x_inf + exp(J t) (x0 - x_inf)``,
    ``x_inf = -J^{-1} b E0``."""
    J, b = sphere_charging_system(sigma_r, eps_r, capacitance, conductance, a)
    x_inf = -np.linalg.solve(J, b * e0)
    x0 = np.array([outer_charge0, free_charge0], dtype=float)
    x = x_inf + np.einsum("...ij,j->...i", _expm2(J, t), x0 - x_inf)
    qe, q = x[..., 0], x[..., 1]
    v, _, _ = sphere_charge_readout(qe, q, e0, eps_r, capacitance, a)
    return _scalar(v), _scalar(qe), _scalar(q)


__all__ += [
    "SphereMembraneFields",
    "sphere_field_coefficients",
    "sphere_membrane_fields",
    "sphere_potential",
    "sphere_maxwell_stress",
    "schwan_steady_amplitude",
    "schwan_charging_time",
    "schwan_transient_amplitude",
    "schwan_ac_amplitude",
    "sphere_charge_readout",
    "sphere_charging_system",
    "sphere_full_transient",
]


def capsule_dc_steady_deformation_slope(poisson_ratio: float) -> float:
    r"""$dD/dCa_e$ at $Ca_e\to0$ of a spherical elastic capsule (2D Young modulus $E_s$, Poisson
    ratio $\nu$) at steady state in a DC field, non-conducting membrane ($\hat G_m=0$).

    At steady state the charged membrane screens the interior ($\mathbf E_i=0$) and the outer
    field is that of an insulating sphere, $E_{n,e}=0$, $E_{t,e}=\frac32\sin\theta$, so the Maxwell
    traction is purely normal, $\tau_n=-\frac98\sin^2\theta=-\frac34+\frac34P_2(\cos\theta)$, whatever
    $\sigma_r,\epsilon_r,\hat C_m$ (hence the paper's "independent of $\sigma_r$"). The fluids are at rest;
    linear membrane statics on the unit sphere with displacement $wP_2\mathbf e_r+vP_2'\mathbf e_\theta$
    and a normal load $AP_2$ ($A=\frac34Ca_e$, the constant part taken up by the pressure):
    tangential balance $T_\theta'+\cot\theta(T_\theta-T_\phi)=0$ gives $v=A(1+\nu)/4E_s$, normal balance
    $T_\theta+T_\phi=AP_2$ gives $w=A(5+\nu)/4E_s$; $D=\frac34w$, so

    $$\frac{D}{Ca_e}=\frac{9}{64}\,(5+\nu).$$

    (Derived here; cf. Karyappa, Deshmukh & Thaokar 2014, J. Fluid Mech. 754, for capsules in DC
    fields.) Skalak: $\nu=C/(1+C)$."""
    return 9.0 / 64.0 * (5.0 + poisson_ratio)
