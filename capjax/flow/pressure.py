r"""Pressure inside and outside the membrane, at the membrane nodes.

**Conventions** (those of `kernels.stokes`): outward normal $\mathbf n$, outer viscosity 1,
inner viscosity $\lambda$, $\Delta\mathbf f=\mathbf f^{out}-\mathbf f^{in}$ with
$\mathbf f=\boldsymbol\sigma\cdot\mathbf n$, $\mathbf X=\mathbf x-\mathbf x_0$ (source minus target).

**Single-layer pressure.** The Stokeslet $u_i=G_{ij}g_j$ (with $\mathbf X=\mathbf x-\mathbf x_0$) carries the
pressure $-2\mathbf X\cdot\mathbf g/R^3$, so the flow
$\mathbf u=\mathbf u^\infty-\frac1{8\pi}\int\mathbf G\cdot\mathbf q\,dS$ has the pressure (Pozrikidis 1992,
*Boundary integral and singularity methods*, ch. 2 for the Stokeslet's pressure and ch. 4
for the single-layer potential; sign checked symbolically: $\nabla_0 p=\nabla_0^2\mathbf u$)

$$p(\mathbf x_0)=p^\infty+\frac1{8\pi}\int\mathbf P\cdot\mathbf q\,dS,\qquad \mathbf P=\frac{2\mathbf X}{R^3}.$$

Ring-integrated (source ring radius $\sigma$, target $(\sigma_0,x_0)$, $w=1-\cos\phi$,
$L_{n,k}=\int_0^{2\pi}w^kR^{-n}d\phi$, `kernels.ring`):
$P_\sigma=2\sigma(\Delta\sigma L_{30}+\sigma_0L_{31})$, $P_x=2\sigma\hat xL_{30}$. On the surface the
kernel is $O(1/d)$ along the meridian (a Cauchy principal value); the target-centred
graded panels of the `QuadraturePlan` are mirror-symmetric about the target, so the odd
$1/t$ and $t\ln|t|$ parts cancel pair by pair and the even remainder ($\ln|t|$ + smooth) is
what the graded rule integrates to high order: no singularity subtraction is needed
(the convergence test on the discocyte shows spectral convergence). The limits from
either side are (the single-layer pressure jumps by $\mathbf q\cdot\mathbf n$)

$$p^{out/in}=p^\infty+\frac1{8\pi}\,\mathrm{PV}\!\!\int\mathbf P\cdot\mathbf q\,dS\mp\frac12\mathbf q\cdot\mathbf n .$$

**$\lambda\neq1$ without the hypersingular double-layer pressure.** Regard the interior
flow $(\mathbf u,p^{in})$ of viscosity $\lambda$ as a flow $(\mathbf u,p^{in}/\lambda)$ of viscosity 1. The composite
flow is then a viscosity-1 Stokes flow with continuous velocity and traction jump
$\Delta\mathbf f'=\mathbf f^{out}-\mathbf f^{in}/\lambda=\Delta\mathbf f+\mathbf c$,
$\mathbf c=(1-1/\lambda)\mathbf f^{in}$, so $\mathbf u=\mathbf u^\infty-\frac1{8\pi}S\Delta\mathbf f'$ everywhere
and $p^{out}$ is the single-layer pressure of $\Delta\mathbf f'$. The interior representation on the surface,
$\frac12\mathbf u=\frac1{8\pi\lambda}S\mathbf f^{in}-\frac1{8\pi}D\mathbf u$, gives the interior
Dirichlet-to-Neumann map

$$S\,\mathbf c=(\lambda-1)\,(4\pi\mathbf u+D\mathbf u)$$

(a first-kind equation; $S\mathbf n=0$, so $\mathbf c$ is defined up to $\alpha\mathbf n$, the undetermined
constant of the interior pressure, to which $p^{out}$ is blind: the single layer of $\mathbf n$
has zero exterior pressure, and the PV and jump terms change by $\pm\alpha/2$). The null
space is deflated by solving $(S+\mathbf n\langle\mathbf n,\cdot\rangle)\mathbf c=\mathrm{rhs}$.

**Interior pressure from the normal-stress jump.** $\mathbf u$ is continuous, so its tangential
derivatives and hence $\nabla_s\cdot\mathbf u=(\mathbf I-\mathbf{nn}):\nabla\mathbf u$ are the same on both sides;
$\nabla\cdot\mathbf u=0$ then gives the same $\mathbf n\cdot\partial_n\mathbf u=-\nabla_s\cdot\mathbf u$ on both
sides, and $\Delta\mathbf f\cdot\mathbf n=\sigma^{out}_{nn}-\sigma^{in}_{nn}
=p^{in}-p^{out}+2(1-\lambda)\,\mathbf n\cdot\partial_n\mathbf u$:

$$p^{in}=p^{out}+\Delta\mathbf f\cdot\mathbf n+2(1-\lambda)\,\nabla_s\cdot\mathbf u,\qquad
\nabla_s\cdot\mathbf u=\mathbf t\cdot\frac{d\mathbf u}{ds}+\frac{u_r}{r}.$$

(Written with $\partial u_n/\partial n=-\nabla_s\cdot\mathbf u$ the last term is
$-2(1-\lambda)\partial u_n/\partial n$.) Checked against Laplace's law, the translating sphere, the rigid
sphere in strain and Taylor's spherical drop in extension (`tests/test_pressure.py`).

**Accuracy** (`tests/test_pressure.py`). Spheres: $10^{-11}$–$10^{-10}$ (the default
`QuadratureRule` leaves a $\sim10^{-10}$ floor at the node next to each pole, whose panel
$[0,\theta_1]$ sees the mirror singularity at $-\theta_1$; `near_points=30` removes it).
Discocyte, smooth load: spectral convergence, max error $1.7\cdot10^{-3}$, $6.6\cdot10^{-6}$,
$10^{-10}$ at $N=16,32,64$ ($\lambda=1$). For $\lambda\ne1$ the first-kind solve amplifies the
discretisation error of $S$ and $D$: about three decades below the velocity's accuracy at
$N=32$ on the discocyte ($10^{-5}$ relative), $\sim10^{-9}$ at $N=64$.

**The paper's formulas** (its eq. pressure): the interior double-layer coefficient
$\lambda(1-\lambda)$ should be $(1-\lambda)$ (Pozrikidis 1992 §5.3: the interior flow of $\lambda\mathbf u$
at viscosity 1 has pressure $p^{in}$; the interior pressures of the drop tests agree only
so), and its $-\frac1{8\pi}\int\Delta\mathbf f\cdot\mathbf p$ with $\mathbf p=2\hat{\mathbf x}/|\hat{\mathbf x}|^3$ has
the right sign only for $\hat{\mathbf x}=\mathbf x_0-\mathbf x$ (Pozrikidis' $p_i(\mathbf x_0,\mathbf x)$), the opposite
of the $\hat{\mathbf x}=\mathbf x-\mathbf x_0$ of its velocity kernels.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..geometry import spectral
from ..geometry.meridian import Geometry, pole_mask, safe_divide
from ..geometry.spectral import EVEN, ODD
from ..kernels import stokes
from ..kernels.quadrature import QuadraturePlan
from ..kernels.ring import ring_integrals_w
from .boundary_integral import interface_velocity, resolve_viscosity_ratio
from .farfield import AbstractFarField


class MembranePressure(eqx.Module):
    """Pressure on the two faces of the membrane, at the nodes (units of the outer viscosity
    times the strain rate, as all capjax stresses)."""

    inside: Float[Array, " n1"]
    outside: Float[Array, " n1"]


def farfield_pressure(farfield: AbstractFarField | None, r: Array, y: Array) -> Float[Array, " n1"]:
    r"""$p^\infty$ of an imposed flow: its `pressure(r, y)` method where it has one, else 0
    (every capjax far field, quiescent or linear, is pressure-free)."""
    fn = getattr(farfield, "pressure", None)
    if fn is None:
        return jnp.zeros_like(r)
    return fn(r, y)


def single_layer_pressure_kernel(g: stokes.RingGeometry) -> Float[Array, "... 2"]:
    r"""Ring-integrated $\sigma\int_0^{2\pi}\mathbf P\,d\phi$ (components r, y), $\mathbf P=2\mathbf X/R^3$:
    $P_\sigma=2\sigma(\Delta\sigma L_{30}+\sigma_0L_{31})$, $P_x=2\sigma\hat xL_{30}$."""
    l3 = ring_integrals_w(g.m, g.p, g.a, 3, 1)
    l30, l31 = l3[..., 0], l3[..., 1]
    p_s = 2.0 * g.sigma * (g.dsigma * l30 + g.sigma0 * l31)
    p_x = 2.0 * g.sigma * g.xhat * l30
    return jnp.stack([p_s, p_x], -1)


def double_layer_pressure_kernel(g: stokes.RingGeometry) -> Float[Array, "... 2"]:
    r"""Ring-integrated $\sigma\int_0^{2\pi}\Pi_{jk}n_k\,d\phi$ (density components r, y) with
    $\Pi_{jk}=4(-\delta_{jk}/R^3+3X_jX_k/R^5)$, the pressure of the double layer
    $\int\mathbf u\cdot\mathbf T\cdot\mathbf n\,dS$ (Pozrikidis 1992 ch. 2 and 4, the stresslet's pressure; sign checked
    symbolically: $\nabla_0(\Pi_{jk}q_jn_k)=\nabla_0^2(T_{ijk}q_jn_k)$). With $\nu=\hat xn_x+\Delta\sigma n_\sigma$,
    $\beta=\sigma_0n_\sigma$:

    $\Pi_\sigma=4\sigma[-n_\sigma L_{30}
    +3(\Delta\sigma\nu L_{50}+(\Delta\sigma\beta+\sigma_0\nu)L_{51}+\sigma_0\beta L_{52})]$,
    $\Pi_x=4\sigma[-n_xL_{30}+3\hat x(\nu L_{50}+\beta L_{51})]$.

    Hypersingular on the surface: use it off the membrane only."""
    l3 = ring_integrals_w(g.m, g.p, g.a, 3, 0)[..., 0]
    l5 = ring_integrals_w(g.m, g.p, g.a, 5, 2)
    l50, l51, l52 = l5[..., 0], l5[..., 1], l5[..., 2]
    s, s0, x, ds = g.sigma, g.sigma0, g.xhat, g.dsigma
    nu = x * g.n_x + ds * g.n_sigma
    be = s0 * g.n_sigma
    k_s = -g.n_sigma * l3 + 3.0 * (ds * nu * l50 + (ds * be + s0 * nu) * l51 + s0 * be * l52)
    k_x = -g.n_x * l3 + 3.0 * x * (nu * l50 + be * l51)
    return 4.0 * s[..., None] * jnp.stack([k_s, k_x], -1)


def _density(plan: QuadraturePlan, f: Float[Array, "n1 2"]) -> Float[Array, "n1 q 2"]:
    return jnp.stack([plan.odd(f[:, 0]), plan.even(f[:, 1])], -1)


def single_layer_pressure_pv(
    plan: QuadraturePlan, g: stokes.RingGeometry, q: Float[Array, "n1 2"]
) -> Float[Array, " n1"]:
    r"""$\mathrm{PV}\int\mathbf P\cdot\mathbf q\,dS$ at every node (symmetric graded panels, see the module doc)."""
    P = single_layer_pressure_kernel(g)
    return jnp.sum(g.dl * jnp.sum(P * _density(plan, q), -1), axis=1)


def single_layer_matrix(plan: QuadraturePlan, g: stokes.RingGeometry) -> Float[Array, "n1 2 n1 2"]:
    r"""Matrix $S$ with $\int\mathbf G\cdot\mathbf f\,dS=S\,\mathbf f$ at the nodes."""
    M = stokes.single_layer_kernel(g) * g.dl[..., None, None]
    n1 = M.shape[0]
    dr = jnp.einsum("iqa,iqj->iaj", M[..., :, 0], plan.d_odd)
    dy = jnp.einsum("iqa,iqj->iaj", M[..., :, 1], plan.d_even)
    S = jnp.stack([dr, dy], -1)
    local = jnp.sum(M, axis=1)
    return S + jnp.eye(n1)[:, None, :, None] * local[:, :, None, :]


def surface_divergence(geo: Geometry, u: Float[Array, "n1 2"]) -> Float[Array, " n1"]:
    r"""$\nabla_s\cdot\mathbf u=(\mathbf I-\mathbf{nn}):\nabla\mathbf u
    =\mathbf t\cdot\frac{d\mathbf u}{ds}+\frac{u_r}{r}$ of a velocity on the membrane (normal part included:
    $=\nabla_s\cdot\mathbf u_t+(k_s+k_\phi)u_n$). At a pole $u_r/r\to\partial_\theta u_r/r_\theta$ (double-`where`)."""
    pole = jnp.asarray(pole_mask(geo.n))
    ur_t = spectral.derivative(u[:, 0], ODD)
    uy_t = spectral.derivative(u[:, 1], EVEN)
    along = (geo.r_t * ur_t + geo.y_t * uy_t) / geo.s_t**2
    r_t_safe = jnp.where(pole, geo.r_t, 1.0)
    hoop = safe_divide(u[:, 0], geo.r, pole, ur_t / r_t_safe)
    return along + hoop


def _reduced_index(n1: int) -> np.ndarray:
    """Flat indices (node, component) of the unknowns: no radial component at the poles."""
    idx = [2 * j for j in range(1, n1 - 1)] + [2 * j + 1 for j in range(n1)]
    return np.asarray(sorted(idx))


def composite_correction(
    plan: QuadraturePlan,
    g: stokes.RingGeometry,
    geo: Geometry,
    velocity: Float[Array, "n1 2"],
    viscosity_ratio,
) -> Float[Array, "n1 2"]:
    r"""$\mathbf c=(1-1/\lambda)\mathbf f^{in}$ from
    $(S+\mathbf n\langle\mathbf n,\cdot\rangle)\,\mathbf c=(\lambda-1)(4\pi\mathbf u+D\mathbf u)$,
    $\langle\mathbf n,\mathbf c\rangle=\int\mathbf n\cdot\mathbf c\,dS$ (deflation of $S\mathbf n=0$).

    The radial components at the poles (zero by symmetry) are left out of the system."""
    lam = viscosity_ratio
    n1 = geo.r.shape[0]
    D = stokes.double_layer_matrix(plan, g)
    rhs = (lam - 1.0) * (4.0 * np.pi * velocity + jnp.einsum("iajb,jb->ia", D, velocity))
    S = single_layer_matrix(plan, g).reshape(2 * n1, 2 * n1)
    w = jnp.asarray(spectral.odd_integral_weights(n1 - 1)) * 2.0 * np.pi * geo.r * geo.s_t
    nvec = jnp.stack([geo.n_r, geo.n_y], -1).reshape(-1)
    wn = jnp.stack([w * geo.n_r, w * geo.n_y], -1).reshape(-1)
    A = S + nvec[:, None] * wn[None, :]
    k = _reduced_index(n1)
    c_red = jnp.linalg.solve(A[jnp.ix_(k, k)], rhs.reshape(-1)[k])
    return jnp.zeros(2 * n1, dtype=c_red.dtype).at[k].set(c_red).reshape(n1, 2)


def membrane_pressure(
    plan: QuadraturePlan,
    geo: Geometry,
    traction_jump: Float[Array, "n1 2"],
    velocity: Float[Array, "n1 2"] | None = None,
    viscosity_ratio: float | Float[Array, ""] | None = 1.0,
    p_inf: Float[Array, " n1"] | float = 0.0,
) -> MembranePressure:
    r"""Pressure just inside and just outside the membrane at every node.

    $$p^{out}=p^\infty+\frac1{8\pi}\mathrm{PV}\!\!\int\mathbf P\cdot\Delta\mathbf f'\,dS
    -\frac12\Delta\mathbf f'\cdot\mathbf n,\qquad
    p^{in}=p^{out}+\Delta\mathbf f\cdot\mathbf n+2(1-\lambda)\nabla_s\cdot\mathbf u,$$

    $\Delta\mathbf f'=\Delta\mathbf f$ for $\lambda=1$, else $\Delta\mathbf f+\mathbf c$ (`composite_correction`); see
    the module doc for the derivation (Pozrikidis 1992 §4.1, §5.3).

    `traction_jump` is $\Delta\mathbf f=\mathbf f^{out}-\mathbf f^{in}$ (the membrane load), `velocity` the
    *full* interfacial fluid velocity solving the boundary integral equation (needed for
    $\lambda\neq1$ only; not the normal-projected node velocity of a drop), `p_inf` the
    undisturbed pressure at the nodes. Compiled once per resolution (`equinox.filter_jit`);
    matched viscosities (`viscosity_ratio` 1 or None, see `boundary_integral.resolve_viscosity_ratio`)
    compile the single layer only."""
    lam = resolve_viscosity_ratio(viscosity_ratio)
    unit = lam is None
    if not unit and velocity is None:
        raise ValueError("membrane_pressure: lambda != 1 needs the interfacial velocity")
    lam = jnp.asarray(1.0 if unit else lam, dtype=jnp.float64)
    p_inf = jnp.broadcast_to(jnp.asarray(p_inf, dtype=jnp.float64), geo.r.shape)
    return _membrane_pressure(plan, geo, jnp.asarray(traction_jump), velocity, lam, p_inf, unit)


@eqx.filter_jit
def _membrane_pressure(plan, geo, jump, velocity, lam, p_inf, unit: bool) -> MembranePressure:
    g = stokes.ring_geometry(plan, geo)
    fn = jump[:, 0] * geo.n_r + jump[:, 1] * geo.n_y
    if unit:
        q = jump
        extra = 0.0
    else:
        q = jump + composite_correction(plan, g, geo, velocity, lam)
        extra = 2.0 * (1.0 - lam) * surface_divergence(geo, velocity)
    qn = q[:, 0] * geo.n_r + q[:, 1] * geo.n_y
    p_out = p_inf + single_layer_pressure_pv(plan, g, q) / (8.0 * np.pi) - 0.5 * qn
    p_in = p_out + fn + extra
    return MembranePressure(inside=p_in, outside=p_out)


def capsule_pressure(model, state, tr=None) -> MembranePressure:
    r"""`membrane_pressure` for a `CapsuleModel` state: tractions from the model, the
    boundary-integral velocity for $\lambda\ne1$, $p^\infty$ from the far field.

    Where the model filters its velocity (`filter_velocity`, the default), the traction jump
    is passed through the same spectral filter first. The traction holds second derivatives of
    the node positions, so the top modes of a marginally resolved shape (spectral tail ~1e-3)
    reach it amplified by ~N^2 as a node-to-node sawtooth of order one, which the dynamics
    never see (the filter removes them from the velocity); filtered, the pressure is the one
    of the motion the model computes. The change is of the size of the traction's own
    truncation error and converges spectrally: 2.6e-3, 6.6e-5, 1.7e-6 relative on a deformed
    discocyte at N = 32, 48, 64 (tests/test_pressure.py)."""
    tr = model.tractions(state) if tr is None else tr
    geo = tr.geo
    jump = tr.jump
    if model.filter_velocity:
        jump = jnp.stack([spectral.lowpass(jump[:, 0], ODD), spectral.lowpass(jump[:, 1], EVEN)], -1)
    lam = model.viscosity_ratio
    u = None
    if resolve_viscosity_ratio(lam) is not None:
        u_inf = model.farfield.velocity(state.r, state.y)
        u = interface_velocity(model.plan, geo, jump, u_inf, lam)
    p_inf = farfield_pressure(model.farfield, state.r, state.y)
    return membrane_pressure(model.plan, geo, jump, u, lam, p_inf)
