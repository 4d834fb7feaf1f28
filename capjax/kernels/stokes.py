r"""Axisymmetric free-space Stokes ring kernels and the boundary-integral operators.

Source ring at $(x,\sigma)$ (axial, radial), target at $(x_0,\sigma_0)$,
$\hat x=x-x_0$, $R^2=\hat x^2+\sigma^2+\sigma_0^2-2\sigma\sigma_0\cos\phi$ and
$a^2=\hat x^2+(\sigma+\sigma_0)^2$, $m=4\sigma\sigma_0/a^2$ and
$I_{nk}=\int_0^{2\pi}\cos^k\phi\,R^{-n}d\phi$.
Integrating the free-space Stokeslet $G_{ij}=\delta_{ij}/R+X_iX_j/R^3$ and stresslet
$T_{ijk}=-6X_iX_jX_k/R^5$ ($\mathbf X=\mathbf x-\mathbf x_0$) around the ring gives the
kernels below (Pozrikidis 1992, *Boundary Integral and Singularity Methods*, §2.4
and §7.2; BEMLIB `sgf_ax_fs`):

$$M_{xx}=\sigma(I_{10}+\hat x^2I_{30}),\quad M_{x\sigma}=\sigma\hat x(\sigma I_{30}-\sigma_0I_{31}),\quad
M_{\sigma x}=\sigma\hat x(\sigma I_{31}-\sigma_0I_{30}),$$
$$M_{\sigma\sigma}=\sigma\,[I_{11}+(\sigma^2+\sigma_0^2)I_{31}-\sigma\sigma_0(I_{32}+I_{30})].$$

The interfacial velocity of a capsule with viscosity ratio $\lambda$ obeys
(Rallison & Acrivos 1978; Pozrikidis 1992 eq. 5.3.8), with outward normal,

$$\mathbf u(\mathbf x_0)=\frac{2}{1+\lambda}\mathbf u^\infty
-\frac{1}{4\pi(1+\lambda)}\int\mathbf G\cdot\Delta\mathbf f\,dS
+\frac{1-\lambda}{4\pi(1+\lambda)}\int\mathbf u\cdot\mathbf T\cdot\mathbf n\,dS,$$

where $\Delta\mathbf f=\mathbf f^{out}-\mathbf f^{in}$ is the jump of the hydrodynamic
traction $\boldsymbol\sigma\cdot\mathbf n$ (viscosity of the outer fluid = 1).
Components are ordered (radial, axial) = (r, y) throughout capjax.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ..geometry.meridian import Geometry
from .quadrature import QuadraturePlan
from .ring import ring_integrals_w

_M_MAX = 1.0 - 2.0**-52
_P_MIN = 1e-300


class RingGeometry(eqx.Module):
    """Source (quadrature point) and target (node) coordinates of every kernel evaluation."""

    # on the surface the shapes are (n1, q) targets x sources (sigma0: (n1, 1)); a field point
    # off the surface (`flow.field`) has the shape of its source points
    sigma: Float[Array, "*shape"]
    sigma0: Float[Array, "*shape0"]
    xhat: Float[Array, "*shape"]
    dsigma: Float[Array, "*shape"]
    a: Float[Array, "*shape"]
    m: Float[Array, "*shape"]
    p: Float[Array, "*shape"]
    n_sigma: Float[Array, "*shape"]
    n_x: Float[Array, "*shape"]
    dl: Float[Array, "*shape"]
    density: Float[Array, "*shape 2"] | None = None


def ring_geometry(plan: QuadraturePlan, geo: Geometry, density: Float[Array, "n1 2"] | None = None) -> RingGeometry:
    r"""Carry the meridian (and, if given, a density such as the traction jump, stored as
    `density` for `single_layer`) to the quadrature points; `dl` includes the weights.

    The offsets $\hat x$ and $\sigma-\sigma_0$ come from difference matrices, so
    $p=1-m=d^2/a^2$ keeps full relative precision next to the target. All fields of one
    parity go through their difference matrix in one contraction."""
    odd = [geo.r, geo.y_t] + ([density[:, 0]] if density is not None else [])
    even = [geo.y, geo.r_t] + ([density[:, 1]] if density is not None else [])
    d_odd, d_even = plan.differences(jnp.stack(odd, -1), jnp.stack(even, -1))
    dsigma = d_odd[..., 0]
    sigma0 = geo.r[:, None]
    sigma = sigma0 + dsigma
    xhat = d_even[..., 0]
    r_t = geo.r_t[:, None] + d_even[..., 1]
    y_t = geo.y_t[:, None] + d_odd[..., 1]
    fq = None
    if density is not None:
        fq = jnp.stack([density[:, 0][:, None] + d_odd[..., 2], density[:, 1][:, None] + d_even[..., 2]], -1)
    s_t = jnp.sqrt(r_t**2 + y_t**2)
    a2 = xhat**2 + (sigma + sigma0) ** 2
    m = jnp.clip(4.0 * sigma * sigma0 / a2, 0.0, _M_MAX)
    p = jnp.clip((xhat**2 + dsigma**2) / a2, _P_MIN, 1.0)
    return RingGeometry(
        sigma=sigma,
        sigma0=sigma0,
        xhat=xhat,
        dsigma=dsigma,
        a=jnp.sqrt(a2),
        m=m,
        p=p,
        n_sigma=-y_t / s_t,
        n_x=r_t / s_t,
        dl=plan.weight * s_t,
        density=fq,
    )


def _L(g: RingGeometry, n: int, kmax: int) -> Float[Array, "*shape k"]:
    return ring_integrals_w(g.m, g.p, g.a, n, kmax)


def single_layer_kernel(g: RingGeometry) -> Float[Array, "*shape 2 2"]:
    r"""$M_{\alpha\beta}$ (ordered r, y) at every (target, quadrature point), written with
    $w=1-\cos\phi$ and $L_{n,k}$ (`ring.ring_integrals_w`) so that no term cancels:

    $M_{xx}=\sigma(L_{10}+\hat x^2L_{30})$, $M_{x\sigma}=\sigma\hat x(\Delta\sigma L_{30}+\sigma_0L_{31})$,
    $M_{\sigma x}=\sigma\hat x(\Delta\sigma L_{30}-\sigma L_{31})$,
    $M_{\sigma\sigma}=\sigma[L_{10}-L_{11}+\Delta\sigma^2(L_{30}-L_{31})-\sigma\sigma_0L_{32}]$."""
    l1 = _L(g, 1, 1)
    l3 = _L(g, 3, 2)
    s, s0, x, ds = g.sigma, g.sigma0, g.xhat, g.dsigma
    l10, l11 = l1[..., 0], l1[..., 1]
    l30, l31, l32 = l3[..., 0], l3[..., 1], l3[..., 2]
    m_xx = s * (l10 + x**2 * l30)
    m_xs = s * x * (ds * l30 + s0 * l31)
    m_sx = s * x * (ds * l30 - s * l31)
    m_ss = s * (l10 - l11 + ds**2 * (l30 - l31) - s * s0 * l32)
    return jnp.stack([jnp.stack([m_ss, m_sx], -1), jnp.stack([m_xs, m_xx], -1)], -2)


def double_layer_kernel(g: RingGeometry) -> Float[Array, "*shape 2 2"]:
    r"""$Q_{\alpha\beta}=\sigma\int_0^{2\pi}T_{\alpha jk}e^{\beta}_j n_k\,d\phi$ (ordered r, y), so that
    $\int\mathbf u\cdot\mathbf T\cdot\mathbf n\,dS=\int Q_{\alpha\beta}u_\beta\,dl$.

    With $\mathbf X\cdot\mathbf n=\nu+\beta w$, $\nu=\hat xn_x+\Delta\sigma n_\sigma=O(d^2)$,
    $\beta=\sigma_0n_\sigma$, $X_\sigma=\Delta\sigma-\sigma w$ and
    $\mathbf X\cdot\mathbf e_\sigma=\Delta\sigma+\sigma_0w$."""
    l5 = _L(g, 5, 3)
    l50, l51, l52, l53 = (l5[..., k] for k in range(4))
    s, s0, x, ds = g.sigma, g.sigma0, g.xhat, g.dsigma
    nu = x * g.n_x + ds * g.n_sigma
    be = s0 * g.n_sigma
    ss = s * s0
    q_xx = x**2 * (nu * l50 + be * l51)
    q_xs = x * (ds * nu * l50 + (ds * be + s0 * nu) * l51 + s0 * be * l52)
    q_sx = x * (ds * nu * l50 + (ds * be - s * nu) * l51 - s * be * l52)
    ds2 = ds**2
    q_ss = ds2 * nu * l50 + ds2 * (be - nu) * l51 - (ds2 * be + ss * nu) * l52 - ss * be * l53
    q = jnp.stack([jnp.stack([q_ss, q_sx], -1), jnp.stack([q_xs, q_xx], -1)], -2)
    return -6.0 * s[..., None, None] * q


def _density(plan: QuadraturePlan, f: Float[Array, "n1 2"]) -> Float[Array, "n1 q 2"]:
    return jnp.stack([plan.odd(f[:, 0]), plan.even(f[:, 1])], -1)


def single_layer(plan: QuadraturePlan, g: RingGeometry, f: Float[Array, "n1 2"] | None = None) -> Float[Array, "n1 2"]:
    r"""$\int M\cdot\mathbf f\,dl=\int\mathbf G\cdot\mathbf f\,dS$ at every node; `f=None` takes the density
    carried by `ring_geometry(plan, geo, density=f)` (one interpolation pass for both)."""
    M = single_layer_kernel(g)
    if f is None:
        if g.density is None:
            raise ValueError("single_layer: no density given and none carried by the ring geometry")
        fq = g.density
    else:
        fq = _density(plan, f)
    # elementwise products and sums: XLA:CPU lowers this small batched einsum 2-3x slower
    return jnp.sum(g.dl[..., None] * jnp.sum(M * fq[..., None, :], -1), axis=1)


def double_layer_matrix(plan: QuadraturePlan, g: RingGeometry) -> Float[Array, "n1 2 n1 2"]:
    r"""Matrix $D$ with $\int\mathbf u\cdot\mathbf T\cdot\mathbf n\,dS=D\,\mathbf u$ at the nodes."""
    Q = double_layer_kernel(g) * g.dl[..., None, None]
    n1 = Q.shape[0]
    # u(theta_iq) = u_i + (difference matrix) u
    dr = jnp.einsum("iqa,iqj->iaj", Q[..., :, 0], plan.d_odd)
    dy = jnp.einsum("iqa,iqj->iaj", Q[..., :, 1], plan.d_even)
    D = jnp.stack([dr, dy], -1)  # (i, a, j, b)
    local = jnp.sum(Q, axis=1)  # (i, a, b)
    D = D + jnp.eye(n1)[:, None, :, None] * local[:, :, None, :]
    return D


def single_layer_velocity(
    r: Float[ArrayLike, " n1"],
    y: Float[ArrayLike, " n1"],
    f: Float[ArrayLike, "n1 2"],
    viscosity: float = 1.0,
    plan: QuadraturePlan | None = None,
) -> Float[Array, "n1 2"]:
    r"""Velocity $\mathbf u(\mathbf x_0)=-\frac{1}{8\pi\mu}\int\mathbf G\cdot\mathbf f\,dS$ on the meridian
    nodes induced by a force density $\mathbf f$ (the traction jump
    $\Delta\mathbf f=\mathbf f^{out}-\mathbf f^{in}$) on the axisymmetric surface $(r,y)$ in
    unbounded fluid of viscosity $\mu$.

    `f[:, 0]` is the radial and `f[:, 1]` the axial component. Normalisation check: a
    uniform $\Delta\mathbf f=-\mathbf F/(4\pi a^2)$ on a sphere of radius $a$ gives the
    Stokes velocity $\mathbf F/(6\pi\mu a)$.

    Compiled once per N (`single_layer_velocity_eager` is the same computation op by op), with
    the quadrature plan of N built once (`quadrature.build_plan` keeps it)."""
    from .quadrature import build_plan

    r = jnp.asarray(r, dtype=jnp.float64)
    y = jnp.asarray(y, dtype=jnp.float64)
    plan = build_plan(r.shape[0] - 1) if plan is None else plan
    return _single_layer_velocity(r, y, jnp.asarray(f, dtype=jnp.float64), jnp.asarray(viscosity, jnp.float64), plan)


def single_layer_velocity_eager(r, y, f, viscosity=1.0, plan: QuadraturePlan | None = None) -> Float[Array, "n1 2"]:
    """`single_layer_velocity` evaluated op by op (not compiled as a whole): the reference its
    compiled form is tested against."""
    from .quadrature import build_plan

    r = jnp.asarray(r, dtype=jnp.float64)
    y = jnp.asarray(y, dtype=jnp.float64)
    plan = build_plan(r.shape[0] - 1) if plan is None else plan
    return _velocity(r, y, jnp.asarray(f, dtype=jnp.float64), viscosity, plan)


def _velocity(r, y, f, viscosity, plan: QuadraturePlan):
    from ..geometry.meridian import geometry

    g = ring_geometry(plan, geometry(r, y), density=f)
    return -single_layer(plan, g) / (8.0 * np.pi * viscosity)


_single_layer_velocity = jax.jit(_velocity)
