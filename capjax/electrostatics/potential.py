r"""Potentials and fields on a capacitive membrane from second-kind boundary integral equations.

Nondimensional leaky-dielectric electrostatics (lengths by $a$, potentials by $E_0a$, fields by
$E_0$): $\nabla^2V_{i,e}=0$ inside and outside, $V_e\to V^\infty=-E_0y$ far away, and on the membrane

$$V_i-V_e=V_m\quad\text{(transmembrane potential, given)},\qquad
E_{n,e}-\kappa\,E_{n,i}=g\quad\text{(a normal-flux condition)},$$

with $E_n=-\partial_nV$. The quasi-steady ohmic current condition $\sigma_rE_{n,i}=E_{n,e}$ is
$\kappa=\sigma_r$, $g=0$; the Gauss law for a free charge $q=E_{n,e}-\epsilon_rE_{n,i}$ is
$\kappa=\epsilon_r$, $g=q$; complex $\kappa$ gives the AC phasor problem.

**Representation.** A double layer of density $-V_m$ carries the potential jump exactly and a
single layer $\mu$ the flux jump:

$$V=V^\infty+S[\mu]+D[-V_m]\;\Rightarrow\;
V_{e}=V^\infty+S\mu-KV_m-\tfrac12V_m,\quad V_i=V_e+V_m,$$
$$\partial_nV_{i,e}=b+K'\mu\pm\tfrac12\mu,\qquad b=\partial_nV^\infty-HV_m,$$

(operators of `electrostatics.laplace`). The flux condition is then the second-kind equation

$$\Big[\frac{\kappa+1}{2}I+(\kappa-1)K'\Big]\mu=g-(\kappa-1)\,b,$$

whose eigenvalues on a sphere are $\frac{l\kappa+l+1}{2l+1}$ (between $1$ and $\frac{\kappa+1}2$), so
it is well conditioned for any finite positive (or complex, $\mathrm{Re}\,\kappa>0$) $\kappa$: no
first-kind single-layer inversion, as the paper's direct Green formulation (eqs. ponieeqns) needs.
$\int\mu\,dS=\int g\,dS$: with $g=0$ the membrane carries no net charge. Tangential fields are spectral arc derivatives,
$E_t=-dV/ds$ (along $\mathbf t$, north to south), zero at the poles.

The same unknowns with an unknown $V_m$ and a membrane law $E_{n,e}-cV_m=h$ give the coupled
block system used by the charging and phasor solvers (`coupled_fields`). References: Kress,
*Linear Integral Equations* (2014) §6; Schwalbe, Vlahovska & Miksis, Phys. Fluids 23, 041701
(2011); McConnell, Vlahovska & Miksis, Soft Matter 11, 4840 (2015).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Shaped

from ..geometry import spectral
from ..geometry.meridian import geometry
from ..kernels.quadrature import QuadraturePlan, build_plan
from .laplace import LaplaceOperators, laplace_operators


class MembraneFields(eqx.Module):
    r"""Potentials and fields on both faces of the membrane, at the nodes.

    Real for an instantaneous state; complex phasor amplitudes ($\mathrm{Re}(\hat F e^{i\omega t})$)
    for an AC periodic state. Normal components along the outward $\mathbf n$, tangential
    along $\mathbf t=(r_\theta,y_\theta)/s_\theta$."""

    potential_in: Shaped[Array, " n1"]
    potential_out: Shaped[Array, " n1"]
    transmembrane_potential: Shaped[Array, " n1"]
    normal_field_in: Shaped[Array, " n1"]
    normal_field_out: Shaped[Array, " n1"]
    tangential_field_in: Shaped[Array, " n1"]
    tangential_field_out: Shaped[Array, " n1"]

    def free_charge(self, eps_r) -> Shaped[Array, " n1"]:
        r"""Net free surface charge $q=E_{n,e}-\epsilon_rE_{n,i}$ (units $\epsilon_e\epsilon_0E_0$)."""
        return self.normal_field_out - eps_r * self.normal_field_in

    def outer_face_charge(self, capacitance) -> Shaped[Array, " n1"]:
        r"""Charge on the outer face of the membrane, $q_e=E_{n,e}-\hat C_mV_m$."""
        return self.normal_field_out - capacitance * self.transmembrane_potential

    def current_mismatch(self, sigma_r) -> Shaped[Array, " n1"]:
        r"""$\sigma_rE_{n,i}-E_{n,e}$: the rate of accumulation of free charge (0 in the quasi-steady ohmic limit)."""
        return sigma_r * self.normal_field_in - self.normal_field_out


def _fields(ops: LaplaceOperators, mu, vm, e0) -> MembraneFields:
    geo = ops.geo
    b = -e0 * geo.n_y - ops.hypersingular @ vm
    k_mu = ops.adjoint_double_layer @ mu
    v_out = -e0 * geo.y + ops.single_layer @ mu - ops.double_layer @ vm - 0.5 * vm
    v_in = v_out + vm
    return MembraneFields(
        potential_in=v_in,
        potential_out=v_out,
        transmembrane_potential=vm,
        normal_field_in=-(b + k_mu + 0.5 * mu),
        normal_field_out=-(b + k_mu - 0.5 * mu),
        tangential_field_in=-(ops.arc_derivative @ v_in),
        tangential_field_out=-(ops.arc_derivative @ v_out),
    )


def _flux_operator(ops: LaplaceOperators, ratio):
    n1 = ops.n + 1
    return 0.5 * (ratio + 1.0) * jnp.eye(n1) + (ratio - 1.0) * ops.adjoint_double_layer


def fields_given_potential(
    ops: LaplaceOperators,
    vm: Shaped[Array, " n1"],
    ratio,
    e0: ArrayLike = 1.0,
    source: ArrayLike = 0.0,
) -> MembraneFields:
    r"""Fields for a given transmembrane potential $V_m$ under $E_{n,e}-\kappa E_{n,i}=g$.

    Solves $\big[\frac{\kappa+1}2I+(\kappa-1)K'\big]\mu=g+(\kappa-1)(E_0n_y+HV_m)$ (module docstring).
    `ratio` is $\kappa$ ($\sigma_r$ for the ohmic condition, $\epsilon_r$ with `source` $=q$ for Gauss'
    law; complex for phasors), `e0` the applied field ($V^\infty=-E_0y$)."""
    geo = ops.geo
    rhs = source + (ratio - 1.0) * (e0 * geo.n_y + ops.hypersingular @ vm)
    rhs = jnp.broadcast_to(rhs, geo.y.shape)
    mu = jnp.linalg.solve(_flux_operator(ops, ratio), rhs)
    return _fields(ops, mu, vm, e0)


def coupled_fields(
    ops: LaplaceOperators,
    ratio,
    admittance,
    e0: ArrayLike = 1.0,
    source: ArrayLike = 0.0,
    membrane_source: ArrayLike = 0.0,
    gauge: bool = False,
) -> MembraneFields:
    r"""Fields when $V_m$ is unknown too, fixed by a membrane law $E_{n,e}-c\,V_m=h$.

    Unknowns $(\mu,V_m)$ of the block system

    $$\begin{pmatrix}\frac{\kappa+1}2I+(\kappa-1)K' & -(\kappa-1)H\\ K'-\frac12I & cI-H\,[+P]\end{pmatrix}
    \begin{pmatrix}\mu\\V_m\end{pmatrix}=\begin{pmatrix}g+(\kappa-1)E_0n_y\\E_0n_y-h\end{pmatrix},$$

    the first row the flux condition $E_{n,e}-\kappa E_{n,i}=g$, the second $E_{n,e}=E_0n_y+HV_m-(K'-\frac12)\mu$
    inserted in the membrane law. Uses:

    * charge state: $\kappa=\epsilon_r$, $c=\hat C_m$, $g=q$, $h=q_e$ (`charging.fields_from_charge`);
    * quasi-steady AC phasor: $\kappa=\sigma_r$, $c=\hat G_m+i\omega\hat C_m$;
    * AC phasor with charge relaxation: $\kappa=\frac{\sigma_r+i\omega\epsilon_r}{1+i\omega}$,
      $c=\frac{\hat G_m+i\omega\hat C_m}{1+i\omega}$.

    At $c=0$ (DC steady state of a non-conducting membrane) two modes of $V_m$ are invisible to the
    membrane row: the uniform mode ($H\mathbf 1=0$; physically its integral is conserved, 0 from an
    uncharged start) and the grid's Nyquist mode $\cos N\theta$ (every nodal derivative of it vanishes).
    `gauge=True` adds $P=P_0+P_N$, the projectors on these two modes, to the membrane row. When $g=h=0$
    the integral of that row gives $(c+1)\int V_m\,dS=0$ (no net flux), so $P_0$ changes nothing for
    $c\neq0$, and $P_N$ only rescales the unresolved Nyquist coefficient, by $c/(c+1)$."""
    geo = ops.geo
    n1 = ops.n + 1
    eye = jnp.eye(n1)
    H = ops.hypersingular
    kp = ops.adjoint_double_layer
    lower_right = admittance * eye - H
    if gauge:
        w = ops.area_weights
        mean = jnp.ones((n1, 1)) * (w / jnp.sum(w))[None, :]
        nyquist_coef = jnp.asarray(spectral.even_coefficients_matrix(ops.n)[-1])
        nyquist = jnp.asarray((-1.0) ** np.arange(n1))[:, None] * nyquist_coef[None, :]
        lower_right = lower_right + mean + nyquist
    A = jnp.block([[_flux_operator(ops, ratio), -(ratio - 1.0) * H], [kp - 0.5 * eye, lower_right]])
    top = jnp.broadcast_to(source + (ratio - 1.0) * e0 * geo.n_y, (n1,))
    bottom = jnp.broadcast_to(e0 * geo.n_y - membrane_source, (n1,))
    sol = jnp.linalg.solve(A, jnp.concatenate([top, bottom]))
    mu, vm = sol[:n1], sol[n1:]
    return _fields(ops, mu, vm, e0)


def membrane_fields_from_operators(ops: LaplaceOperators, vm: Float[Array, " n1"], sigma_r, e0=1.0) -> MembraneFields:
    r"""Quasi-steady fields for a given $V_m$ under ohmic current continuity $\sigma_rE_{n,i}=E_{n,e}$
    (prebuilt operators: the form to call inside a vector field)."""
    return fields_given_potential(ops, vm, sigma_r, e0)


def membrane_fields(
    r: Float[ArrayLike, " n1"],
    y: Float[ArrayLike, " n1"],
    vm: Float[ArrayLike, " n1"],
    sigma_r,
    e0=1.0,
    plan: QuadraturePlan | None = None,
) -> MembraneFields:
    r"""Potentials and fields on the membrane $(r,y)$ (nodes $\theta_j=\pi j/N$, north to south) carrying
    the transmembrane potential `vm` ($V_m=V_i-V_e$, an even nodal field) in the uniform applied
    field $E_0\mathbf e_y$, with conductivity ratio $\sigma_r=\sigma_i/\sigma_e$ and the quasi-steady
    current condition $\sigma_rE_{n,i}=E_{n,e}$ (leaky dielectric; the charge-relaxation terms belong
    to the charging ODE, `electrostatics.charging`).

    Example: a sphere with an uncharged membrane, `membrane_fields(*sphere(32), 0*r, 1.0)`, gives
    $V_i=V_e=-y$ (a membrane of matching fluids is invisible)."""
    r = jnp.asarray(r, dtype=jnp.float64)
    y = jnp.asarray(y, dtype=jnp.float64)
    plan = build_plan(r.shape[0] - 1) if plan is None else plan
    # compiled once per N and kind of sigma_r/e0 (a first eager call at N = 32 compiles ~100 small ops)
    return _membrane_fields(r, y, jnp.asarray(vm, dtype=jnp.float64), sigma_r, e0, plan)


@eqx.filter_jit
def _membrane_fields(r, y, vm, sigma_r, e0, plan: QuadraturePlan) -> MembraneFields:
    return membrane_fields_from_operators(laplace_operators(plan, geometry(r, y)), vm, sigma_r, e0)


def operators_for(r, y, plan: QuadraturePlan | None = None) -> LaplaceOperators:
    """`LaplaceOperators` of the meridian `(r, y)` (builds the quadrature plan if not given)."""
    r = jnp.asarray(r, dtype=jnp.float64)
    y = jnp.asarray(y, dtype=jnp.float64)
    plan = build_plan(r.shape[0] - 1) if plan is None else plan
    return _operators(plan, r, y)


@eqx.filter_jit
def _operators(plan: QuadraturePlan, r, y) -> LaplaceOperators:
    return laplace_operators(plan, geometry(r, y))


__all__ = [
    "MembraneFields",
    "coupled_fields",
    "fields_given_potential",
    "membrane_fields",
    "membrane_fields_from_operators",
    "operators_for",
]
