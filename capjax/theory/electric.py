r"""Electrostatics of a spherical cell with a thin capacitive membrane (Schwan 1957; Grosse & Schwan 1992;
Kotnik, Bobanović & Miklavčič 1997).

Nondimensional as in `capjax.electrostatics`: lengths by the length unit, fields by E0's unit,
time by $t_e = \epsilon_e\epsilon_0/\sigma_e$; $\sigma_r = \sigma_i/\sigma_e$, $\epsilon_r = \epsilon_i/\epsilon_e$,
$\hat C_m = C_m L/(\epsilon_e\epsilon_0)$, $\hat G_m = G_m L/\sigma_e$. Sphere of radius $a$ centred at
the origin, field $E_0\mathbf e_y$, coordinates $(r, y)$ with $R = \sqrt{r^2 + y^2}$ and the polar angle
$\theta$ from the $+y$ axis (the field direction). Only the $l = 1$ mode is excited:
$V_m = v\cos\theta$, free charge $q = Q\cos\theta$, and inside/outside

$$V_i = \alpha R\cos\theta,\qquad V_e = (-E_0R + \beta a^3/R^2)\cos\theta.$$

The steady DC amplitude is Schwan's $\frac32E_0a/(1 + \hat G_m a(\frac12 + \sigma_r^{-1}))$; the AC
amplitude follows with complex admittances; with charge relaxation in both fluids the response is a
2x2 linear ODE in the outer-face and net free charges (:func:`sphere_charging_system`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._numeric import float_or_array

__all__ = [
    "SphereMembraneFields",
    "schwan_ac_amplitude",
    "schwan_charging_time",
    "schwan_steady_amplitude",
    "schwan_transient_amplitude",
    "sphere_charge_readout",
    "sphere_charging_system",
    "sphere_field_coefficients",
    "sphere_full_transient",
    "sphere_maxwell_stress",
    "sphere_membrane_fields",
    "sphere_potential",
]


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
    ``E_ne - ratio E_ni = Q cos(theta)`` on ``R = a``:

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


def sphere_potential(r, y, vm_amplitude, ratio, e0=1.0, source_amplitude=0.0, a=1.0):
    """Potential at points ``(r, y)`` (distance from the axis, axial) inside and outside the sphere:
    ``V_i = alpha y`` for ``|x| < a`` and ``V_e = (-E0 + beta a^3/|x|^3) y`` outside
    (coefficients of :func:`sphere_field_coefficients`)."""
    r = np.asarray(r, dtype=float)
    y = np.asarray(y, dtype=float)
    alpha, beta = sphere_field_coefficients(vm_amplitude, ratio, e0, source_amplitude, a)
    dist = np.sqrt(r * r + y * y)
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

    en_e, et_e, en_i, et_i = f.normal_field_out, f.tangential_field_out, f.normal_field_in, f.tangential_field_in
    outer = prod(en_e, en_e) - prod(et_e, et_e)
    inner = prod(en_i, en_i) - prod(et_i, et_i)
    return 0.5 * (outer - eps_r * inner), prod(en_e, et_e) - eps_r * prod(en_i, et_i)


def schwan_steady_amplitude(sigma_r, conductance=0.0, a=1.0, e0=1.0):
    """Steady DC transmembrane potential ``V_m = A cos(theta)`` of a sphere (Schwan 1957):

    $$A=\\frac{\\tfrac32E_0a}{1+\\hat G_m a\\,(\\tfrac12+\\sigma_r^{-1})}$$

    (dimensionally ``1.5 E a cos / (1 + a G_m (1/sigma_i + 1/(2 sigma_e)))``, Kotnik et al. 1997)."""
    k = a * (0.5 + 1.0 / np.asarray(sigma_r, dtype=float))
    return float_or_array(1.5 * e0 * a / (1.0 + conductance * k))


def schwan_charging_time(capacitance, sigma_r, conductance=0.0, a=1.0):
    """Membrane charging time of a sphere (quasi-steady fluids), in units of ``t_e``:

    $$\\tau=\\frac{\\hat C_m a(\\tfrac12+\\sigma_r^{-1})}{1+\\hat G_m a(\\tfrac12+\\sigma_r^{-1})};$$

    with ``G_m = 0``, ``a = 1`` it is the paper's ``t_cap = C_m (1/2 + 1/sigma_r)``
    (Grosse & Schwan 1992)."""
    k = a * (0.5 + 1.0 / np.asarray(sigma_r, dtype=float))
    return float_or_array(capacitance * k / (1.0 + conductance * k))


def schwan_transient_amplitude(t, capacitance, sigma_r, conductance=0.0, a=1.0, e0=1.0, v0=0.0):
    """``V_m(t) = A(t) cos(theta)`` after a DC field is applied at ``t = 0`` to a sphere with
    ``V_m(0) = v0 cos(theta)``, fluids quasi-steady (``sigma_r E_ni = E_ne = C_m dV_m/dt + G_m V_m``):

    $$A(t)=A_\\infty+(v_0-A_\\infty)\\,e^{-t/\\tau}$$

    (:func:`schwan_steady_amplitude`, :func:`schwan_charging_time`)."""
    t = np.asarray(t, dtype=float)
    a_inf = schwan_steady_amplitude(sigma_r, conductance, a, e0)
    tau = schwan_charging_time(capacitance, sigma_r, conductance, a)
    return float_or_array(a_inf + (v0 - a_inf) * np.exp(-t / tau))


def schwan_ac_amplitude(omega, capacitance, sigma_r, conductance=0.0, eps_r=None, a=1.0, e0=1.0):
    """Complex amplitude of ``V_m = Re(A e^{i omega t}) cos(theta)`` in the field
    ``E0 cos(omega t)`` (omega in units of ``1/t_e``).

    With ``eps_r=None`` the fluids are quasi-steady (the paper's simplified RBC model):

    $$A=\\frac{\\tfrac32E_0a}{1+a(\\hat G_m+i\\omega\\hat C_m)(\\tfrac12+\\sigma_r^{-1})};$$

    otherwise with complex conductivities ``1 + i omega`` and ``sigma_r + i omega eps_r``
    (Grosse & Schwan 1992; Kotnik, Bobanović & Miklavčič 1997, thin-membrane limit):

    $$A=\\frac{\\tfrac32E_0a}{1+a(\\hat G_m+i\\omega\\hat C_m)
    \\big(\\frac{1}{2(1+i\\omega)}+\\frac{1}{\\sigma_r+i\\omega\\epsilon_r}\\big)}.$$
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
        capacitance + 2.0 * eps_r / (a * (2.0 + eps_r))
    )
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


def sphere_full_transient(
    t, sigma_r, eps_r, capacitance, conductance=0.0, a=1.0, e0=1.0, outer_charge0=0.0, free_charge0=0.0
):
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
    return float_or_array(v), float_or_array(qe), float_or_array(q)
