r"""Axisymmetric Laplace layer operators on the membrane (ring-integrated, singular quadrature).

With $G^E(\mathbf x,\mathbf x_0)=1/(4\pi|\mathbf x-\mathbf x_0|)$ and outward normal $\mathbf n$, the four
surface operators of potential theory, for a target node $\mathbf x_0$ on the surface, are

$$S[\mu]=\int G^E\mu\,dS,\qquad K[\nu]=\int\nu\,\mathbf n\cdot\nabla_{\mathbf x}G^E\,dS,\qquad
K'[\mu]=\int\mu\,\mathbf n_0\cdot\nabla_{\mathbf x_0}G^E\,dS,\qquad H[\nu]=\partial_{n_0}D[\nu],$$

where $D[\nu](\mathbf x)=\int\nu\,\partial_nG^E\,dS$ is the double-layer potential (its normal
derivative is continuous across the surface). The limits on the surface are
(Kellogg 1929; Kress, *Linear Integral Equations*, §6)

$$D[\nu]^{\,i,e}=K[\nu]\mp\tfrac12\nu,\qquad \partial_nS[\mu]^{\,i,e}=K'[\mu]\pm\tfrac12\mu,$$

so that Gauss' identity reads $K[1]=-\tfrac12$ on the surface ($-1$ inside, $0$ outside).

**Ring kernels.** Source ring $(\sigma,x)$ (radial, axial), target $(\sigma_0,x_0)$, $\hat x=x-x_0$,
$\Delta\sigma=\sigma-\sigma_0$, $w=1-\cos\phi$ and $L_{n,k}=\int_0^{2\pi}w^kR^{-n}d\phi$
(`kernels.ring.ring_integrals_w`, free of cancellation next to the target). With
$\mathbf X\cdot\mathbf n=\nu+\beta w$, $\nu=\hat xn_x+\Delta\sigma n_\sigma=O(d^2)$, $\beta=\sigma_0n_\sigma$ (source
normal) and $\mathbf X\cdot\mathbf n_0=\nu_0-\sigma n_{0\sigma}w$, $\nu_0=\hat xn_{0x}+\Delta\sigma n_{0\sigma}$
(target normal), the operators are $\int k\,f\,dl$ over the meridian with

$$k_S=\frac{\sigma L_{1,0}}{4\pi},\qquad k_K=-\frac{\sigma(\nu L_{3,0}+\beta L_{3,1})}{4\pi},\qquad
k_{K'}=\frac{\sigma(\nu_0L_{3,0}-\sigma n_{0\sigma}L_{3,1})}{4\pi}.$$

**Hypersingular operator (Maue's identity).** $\nabla_0D[\nu]=\nabla_0\times\mathbf A$ with
$\mathbf A=\int G^E\,\mathbf n\times\nabla_s\nu\,dS$ (Maue 1949; Nédélec 2001, §3.3). On an
axisymmetric surface $\mathbf n\times\mathbf t=-\mathbf e_\phi$, so $\mathbf A=-\tilde A\,\mathbf e_\phi$ with the
weakly singular azimuthal single layer

$$\tilde A[\nu_s](\mathbf x_0)=\frac1{4\pi}\int\nu_s\,\sigma\,(L_{1,0}-L_{1,1})\,dl,\qquad \nu_s=\frac{d\nu}{ds},$$

($\int_0^{2\pi}\cos\phi\,R^{-1}d\phi=L_{1,0}-L_{1,1}$), and the normal component of the curl is a
tangential derivative:

$$H[\nu]=\frac{1}{r\,s_\theta}\,\partial_\theta\big(r\,\tilde A[\nu_s]\big),$$

whose pole limit $2\partial_\theta\tilde A/s_\theta$ is taken with the double-`where`
(`geometry.meridian.surface_divergence_term`). No hypersingular quadrature is needed; the two
derivatives are spectral. On a sphere of radius $a$ the operators are diagonal in the Legendre
modes: $S[P_l]=\frac{a}{2l+1}P_l$, $K[P_l]=K'[P_l]=-\frac{1}{2(2l+1)}P_l$,
$H[P_l]=-\frac{l(l+1)}{(2l+1)a}P_l$ (verified in the tests).

Every operator is returned as a dense $(N+1)\times(N+1)$ matrix acting on nodal values, built like
`kernels.stokes.double_layer_matrix`: the density at a quadrature point is its value at the target
plus a cancellation-free spectral difference, so the row sum of a matrix is the quadrature of the
kernel alone (the "local term").
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..geometry import spectral
from ..geometry.meridian import Geometry, surface_divergence_term
from ..geometry.spectral import EVEN, ODD
from ..kernels.quadrature import QuadraturePlan
from ..kernels.ring import ring_integrals_w
from ..kernels.stokes import RingGeometry, ring_geometry

_FOUR_PI = 4.0 * np.pi


def _L(g: RingGeometry, n: int, kmax: int) -> Float[Array, "*shape k"]:
    return ring_integrals_w(g.m, g.p, g.a, n, kmax)


def single_layer_kernel(g: RingGeometry, l1=None) -> Float[Array, "*shape"]:
    r"""$k_S=\sigma L_{1,0}/4\pi$: the ring-integrated $G^E$ per unit meridian length.

    (`l1`, `l3`: precomputed $L_{1,k}$, $L_{3,k}$, $k\le1$, shared between the kernels.)"""
    l1 = _L(g, 1, 1) if l1 is None else l1
    return g.sigma * l1[..., 0] / _FOUR_PI


def double_layer_kernel(g: RingGeometry, l3=None) -> Float[Array, "*shape"]:
    r"""$k_K=-\sigma(\nu L_{3,0}+\beta L_{3,1})/4\pi$: ring-integrated $\mathbf n\cdot\nabla_{\mathbf x}G^E$
    (source normal)."""
    l3 = _L(g, 3, 1) if l3 is None else l3
    nu = g.xhat * g.n_x + g.dsigma * g.n_sigma
    be = g.sigma0 * g.n_sigma
    return -g.sigma * (nu * l3[..., 0] + be * l3[..., 1]) / _FOUR_PI


def adjoint_double_layer_kernel(g: RingGeometry, geo: Geometry, l3=None) -> Float[Array, "*shape"]:
    r"""$k_{K'}=\sigma(\nu_0L_{3,0}-\sigma n_{0\sigma}L_{3,1})/4\pi$: ring-integrated
    $\mathbf n_0\cdot\nabla_{\mathbf x_0}G^E$ (target normal)."""
    l3 = _L(g, 3, 1) if l3 is None else l3
    n0_r = geo.n_r[:, None]
    n0_y = geo.n_y[:, None]
    nu0 = g.xhat * n0_y + g.dsigma * n0_r
    return g.sigma * (nu0 * l3[..., 0] - g.sigma * n0_r * l3[..., 1]) / _FOUR_PI


def azimuthal_single_layer_kernel(g: RingGeometry, l1=None) -> Float[Array, "*shape"]:
    r"""$\sigma(L_{1,0}-L_{1,1})/4\pi=\frac{\sigma}{4\pi}\int_0^{2\pi}\cos\phi\,R^{-1}d\phi$: the $\mathbf e_\phi$
    component of the single layer of an azimuthal vector density (vanishes on the axis)."""
    l1 = _L(g, 1, 1) if l1 is None else l1
    return g.sigma * (l1[..., 0] - l1[..., 1]) / _FOUR_PI


def _matrix(plan: QuadraturePlan, kernel_dl: Float[Array, "n1 q"], parity: int) -> Float[Array, "n1 n1"]:
    """Nodal matrix of $\\sum_q k_{iq}f(\\theta_{iq})$ with $f(\\theta_{iq})=f_i+\\Delta f$ (local term on the
    diagonal)."""
    d = plan.d_even if parity == EVEN else plan.d_odd
    return jnp.einsum("iq,iqj->ij", kernel_dl, d) + jnp.diag(jnp.sum(kernel_dl, axis=1))


def single_layer_matrix(plan: QuadraturePlan, g: RingGeometry, l1=None) -> Float[Array, "n1 n1"]:
    r"""$S$ with $S\mu=\int G^E\mu\,dS$ at the nodes (even density)."""
    return _matrix(plan, single_layer_kernel(g, l1) * g.dl, EVEN)


def double_layer_matrix(plan: QuadraturePlan, g: RingGeometry, l3=None) -> Float[Array, "n1 n1"]:
    r"""$K$ with $K\nu=\int\nu\,\partial_nG^E\,dS$ at the nodes (even density); $K\mathbf 1=-\tfrac12$."""
    return _matrix(plan, double_layer_kernel(g, l3) * g.dl, EVEN)


def adjoint_double_layer_matrix(plan: QuadraturePlan, g: RingGeometry, geo: Geometry, l3=None) -> Float[Array, "n1 n1"]:
    r"""$K'$ with $K'\mu=\int\mu\,\partial_{n_0}G^E\,dS$ at the nodes (even density)."""
    return _matrix(plan, adjoint_double_layer_kernel(g, geo, l3) * g.dl, EVEN)


def arc_derivative_matrix(geo: Geometry) -> Float[Array, "n1 n1"]:
    r"""$d/ds=s_\theta^{-1}\partial_\theta$ of an even nodal field (spectral; the result is odd, 0 at the poles)."""
    d_theta = spectral.derivative(jnp.eye(geo.n + 1, dtype=geo.r.dtype), EVEN).T
    return d_theta / geo.s_t[:, None]


def hypersingular_matrix(
    plan: QuadraturePlan, g: RingGeometry, geo: Geometry, d_ds=None, l1=None
) -> Float[Array, "n1 n1"]:
    r"""$H$ with $H\nu=\partial_{n_0}D[\nu]$ at the nodes, from Maue's identity (module docstring)."""
    d_ds = arc_derivative_matrix(geo) if d_ds is None else d_ds
    a_phi = _matrix(plan, azimuthal_single_layer_kernel(g, l1) * g.dl, ODD)
    eye = jnp.eye(geo.n + 1, dtype=geo.r.dtype)
    div = surface_divergence_term(geo, eye).T  # (1/(r s_t)) d/dtheta (r q), pole limits included
    return div @ (a_phi @ d_ds)


def area_weights(geo: Geometry) -> Float[Array, " n1"]:
    r"""$w_j$ with $\int f\,dS=\sum_jw_jf_j$ for an even $f$: $2\pi\,w^{odd}_j r_js_{\theta j}$."""
    w = jnp.asarray(spectral.odd_integral_weights(geo.n))
    return 2.0 * np.pi * w * geo.r * geo.s_t


class LaplaceOperators(eqx.Module):
    r"""The dense Laplace layer operators of one membrane shape, plus what the field solves need.

    Build once per shape with `laplace_operators(plan, geo)`; every electrostatic solve of that
    shape is then dense linear algebra ($O(N^2)$ to apply, $O(N^3)$ to solve)."""

    geo: Geometry
    single_layer: Float[Array, "n1 n1"]
    double_layer: Float[Array, "n1 n1"]
    adjoint_double_layer: Float[Array, "n1 n1"]
    hypersingular: Float[Array, "n1 n1"]
    arc_derivative: Float[Array, "n1 n1"]
    area_weights: Float[Array, " n1"]

    @property
    def n(self) -> int:
        return self.geo.n


def laplace_operators(plan: QuadraturePlan, geo: Geometry) -> LaplaceOperators:
    """All Laplace layer operators of the shape `geo` (see the module docstring)."""
    g = ring_geometry(plan, geo)
    l1 = _L(g, 1, 1)
    l3 = _L(g, 3, 1)
    d_ds = arc_derivative_matrix(geo)
    return LaplaceOperators(
        geo=geo,
        single_layer=single_layer_matrix(plan, g, l1),
        double_layer=double_layer_matrix(plan, g, l3),
        adjoint_double_layer=adjoint_double_layer_matrix(plan, g, geo, l3),
        hypersingular=hypersingular_matrix(plan, g, geo, d_ds, l1),
        arc_derivative=d_ds,
        area_weights=area_weights(geo),
    )
