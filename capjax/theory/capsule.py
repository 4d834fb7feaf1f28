r"""First-order deformation of an initially spherical capsule (no bending, no prestress).

Capsule: sphere of radius $a$, outer viscosity $\mu$, inner $\lambda\mu$, linearised 2D membrane
($G_s$, $\nu_s$, $E_s = 2G_s(1+\nu_s)$, `capjax.theory.membrane`); capillary number
$\mathrm{Ca}_f = \mu e a/E_s$. In any linear flow with rate of strain $\mathbf E$ the steady
first-order shape is (Barthès-Biesel & Rallison 1981, *J. Fluid Mech.* 113:251)

$$\frac{R(\mathbf n)}{a} = 1 + 5(2+\nu_s)\,\frac{\mu a}{E_s}\,\mathbf n\cdot\mathbf E\cdot\mathbf n,$$

independent of $\lambda$ (the steady membrane is at rest, so the inner fluid is at rest). In
uniaxial extension $u_y = 2ey$, $u_r = -er$ this is $R = a(1 + fP_2(\cos\theta))$ with
$f = 10(2+\nu_s)\mathrm{Ca}_f$ and $D = \tfrac{15}{2}(2+\nu_s)\mathrm{Ca}_f$; in a DC field
$D = \tfrac{9}{64}(5+\nu_s)\mathrm{Ca}_e$. Derivations: docs/method/small_deformation.md, §2.

Material points: reference polar angle $\theta$ from the $+y$ axis, normal $\mathbf n = (\sin\theta,
\cos\theta)$ and meridional tangent $\mathbf e_\theta = (\cos\theta, -\sin\theta)$ in $(r, y)$.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._numeric import checked_poisson, float_or_array
from .shape import legendre_p2

__all__ = [
    "CapsuleFirstOrder",
    "capsule_dc_steady_deformation_slope",
    "capsule_deformation_extensional",
    "capsule_deformation_shear",
    "capsule_displacement_extensional",
    "capsule_first_order_extensional",
    "capsule_linear_flow_coefficient",
    "capsule_material_positions_extensional",
    "capsule_p2_amplitude_extensional",
    "capsule_shape_extensional",
    "capsule_strains_extensional",
    "capsule_tensions_extensional",
]


def capsule_linear_flow_coefficient(nu_s):
    """First-order capsule shape in **any** linear flow with rate of strain E.

    $$\\frac{R(\\mathbf n)}{a} = 1 + 5(2+\\nu_s)\\,\\frac{\\mu a}{E_s}\\,
    \\mathbf n\\cdot\\mathbf E\\cdot\\mathbf n
    = 1 + \\frac{5}{2}\\,\\frac{2+\\nu_s}{1+\\nu_s}\\,\\frac{\\mu a}{G_s}\\,
    \\mathbf n\\cdot\\mathbf E\\cdot\\mathbf n .$$

    Returns ``5 (2 + nu_s)``.  (Vorticity only rotates/tank-treads the
    capsule at this order; see docs.)
    """
    nu = checked_poisson(nu_s)
    return float_or_array(5.0 * (2.0 + nu))


def capsule_p2_amplitude_extensional(Ca_f, nu_s):
    """P2 amplitude ``f`` of the steady first-order capsule shape in uniaxial
    extension, ``R(theta) = a (1 + f P2(cos theta))``:

    $$f = 10\\,(2 + \\nu_s)\\,\\mathrm{Ca}_f, \\qquad
    \\mathrm{Ca}_f = \\frac{\\mu e a}{E_s}.$$

    Equivalently ``f = 5 (2 + nu_s)/(1 + nu_s) * mu e a/G_s``.  Independent of
    the viscosity ratio (the steady membrane is at rest, so the inner fluid is
    at rest).  Derivation: docs/method/small_deformation.md, section 2.
    """
    nu = checked_poisson(nu_s)
    return float_or_array(10.0 * (2.0 + nu) * np.asarray(Ca_f, dtype=float))


def capsule_deformation_extensional(Ca_f, nu_s):
    """Steady first-order Taylor deformation of an initially spherical capsule
    in uniaxial extension ``u = e (-r, 2y)``:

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
    docs/method/small_deformation.md.
    """
    return float_or_array(0.75 * np.asarray(capsule_p2_amplitude_extensional(Ca_f, nu_s)))


def capsule_deformation_shear(Ca_shear, nu_s):
    """First-order Taylor deformation (in the shear plane) of a capsule in
    simple shear ``u = gammadot y e_x``, with ``Ca_shear = mu gammadot a/E_s``:

    $$D = \\frac{5}{2}(2+\\nu_s)\\,\\frac{\\mu\\dot\\gamma a}{E_s}
        = \\frac{5}{4}\\frac{2+\\nu_s}{1+\\nu_s}\\,\\frac{\\mu\\dot\\gamma a}{G_s}$$

    (Barthès-Biesel & Rallison 1981).  neo-Hookean: ``25/4 * mu gammadot a/E_s
    = 25/12 * mu gammadot a/G_s``.  Follows from
    :func:`capsule_linear_flow_coefficient` with the shear rate of strain
    (eigenvalues ``+-gammadot/2``).  (Simple shear is not axisymmetric: ``x, y`` here
    are Cartesian axes of the shear plane.)
    """
    return float_or_array(0.5 * capsule_linear_flow_coefficient(nu_s) * np.asarray(Ca_shear, dtype=float))


def capsule_shape_extensional(theta, Ca_f, nu_s, a=1.0):
    """First-order steady capsule contour ``R(theta) = a (1 + f P2(cos theta))``
    with ``f = 10 (2 + nu_s) Ca_f``.  Returns ``(r, y)`` of the contour."""
    theta = np.asarray(theta, dtype=float)
    f = capsule_p2_amplitude_extensional(Ca_f, nu_s)
    radius = a * (1.0 + f * legendre_p2(np.cos(theta)))
    return radius * np.sin(theta), radius * np.cos(theta)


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
    nu = float(checked_poisson(nu_s))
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
    nu = checked_poisson(nu_s)
    Ca = np.asarray(Ca_f, dtype=float)
    f = 10.0 * (2.0 + nu) * Ca
    g = 5.0 * (1.0 + nu) * Ca
    c, s = np.cos(theta), np.sin(theta)
    return a * f * 0.5 * (3 * c * c - 1), -3.0 * a * g * s * c


def capsule_material_positions_extensional(theta, Ca_f, nu_s, a=1.0):
    """Position ``(r, y)`` (first order) of the material point that sits
    at ``a (sin theta, cos theta)`` on the unstressed sphere:
    ``a n + w_n n + w_theta e_theta``."""
    theta = np.asarray(theta, dtype=float)
    wn, wt = capsule_displacement_extensional(theta, Ca_f, nu_s, a)
    c, s = np.cos(theta), np.sin(theta)
    return a * s + wn * s + wt * c, a * c + wn * c - wt * s


def capsule_strains_extensional(theta, Ca_f, nu_s):
    """Linear meridional and azimuthal strains ``(eps_thth, eps_phph)``:

    $$\\varepsilon_{\\theta\\theta} = g P_2'' + f P_2,\\qquad
      \\varepsilon_{\\varphi\\varphi} = g \\cot\\theta\\,P_2' + f P_2,$$
    with ``P2'' = -3 cos 2theta`` and ``cot(theta) P2' = -3 cos^2 theta``.
    """
    theta = np.asarray(theta, dtype=float)
    nu = checked_poisson(nu_s)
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
