r"""Velocity and pressure anywhere in the fluid, inside or outside the membrane.

Conventions of `kernels.stokes` (outward normal, outer viscosity 1, inner $\lambda$,
$\Delta\mathbf f=\mathbf f^{out}-\mathbf f^{in}$, $\mathbf X=\mathbf x-\mathbf x_0$). With the boundary-integral
solution $\mathbf u$ on the membrane (Pozrikidis 1992, *Boundary integral and singularity
methods*, §5.3 (the interior form is his eq. 5.3.5 per the project brief), and ch. 4 for
the pressure; both rederived from the reciprocal theorem for this sign convention):

$$\mathbf u(\mathbf x_0)=\frac1{\lambda_0}\Big[\mathbf u^\infty(\mathbf x_0)
-\frac1{8\pi}\int\mathbf G\cdot\Delta\mathbf f\,dS
+\frac{1-\lambda}{8\pi}\int\mathbf u\cdot\mathbf T\cdot\mathbf n\,dS\Big],\qquad
\lambda_0=\begin{cases}1&\text{outside}\\\lambda&\text{inside}\end{cases}$$

$$p(\mathbf x_0)=p^\infty(\mathbf x_0)+\frac1{8\pi}\int\frac{2\mathbf X\cdot\Delta\mathbf f}{R^3}\,dS
+\frac{1-\lambda}{8\pi}\int u_j\,4\Big(-\frac{\delta_{jk}}{R^3}+\frac{3X_jX_k}{R^5}\Big)n_k\,dS$$

on both sides (the bracket is, inside, the viscosity-1 flow $\lambda\mathbf u$, whose pressure is
$p^{in}$). The paper's interior pressure has $\lambda(1-\lambda)$ in front of the double layer: an
erratum, since the interior pressures of the drop tests ($\lambda=0.3,2,4$) match only with $(1-\lambda)$.

**Quadrature.** The integrands are smooth for a target off the membrane, so geometry and
densities are carried by spectral interpolation to `order` Gauss–Legendre points on
each of the $N$ node intervals (default $8N$ points). The error of an $m$-point Gauss panel
of arc length $h$ for a target at distance $d$ behaves like $\rho^{-2m}$ with
$\rho\approx 2d/h+\sqrt{1+(2d/h)^2}$; the double layer ($\lambda\ne1$) is $1/d^2$-singular and
its pressure $1/d^3$, so they degrade first. Measured on a sphere ($N=32$, $h=\pi a/N$, $O(1)$
fields; `tests/test_flow_field.py`):

| $d$ | $\lambda=1$: $\mathbf u$ / $p$ | $\lambda=5$: $\mathbf u$ / $p$ |
|---|---|---|
| $h/2$ | 1e-8 / 3e-7 | 5e-6 / 2e-4 |
| $h$ | 3e-12 / 7e-11 | 1e-9 / 2e-8 |
| $2h$ | 1e-15 / 4e-15 | 1e-13 / 1e-12 |

so accuracy degrades below about one node spacing; `order=16` pushes that limit to $\approx h/4$.
Targets closer than `min_distance` (default half the largest node spacing) are returned as NaN. Targets on the
axis ($r=0$, where the ring modulus $m=0$) are evaluated by the series branch of the ring
integrals and their radial velocity is set to 0 exactly (its derivative, $\partial u_r/\partial r\ne0$,
is kept: gradients at the axis equal their off-axis limits); negative $r$ is taken as the
mirror image (radial velocity flipped), so a full meridional plane can be sampled.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from .._checks import check_integer, check_range
from ..geometry import spectral
from ..geometry.meridian import Geometry
from ..geometry.spectral import EVEN, ODD
from ..kernels import stokes
from ..kernels.ring import ring_integrals_w
from .boundary_integral import interface_velocity, resolve_viscosity_ratio
from .farfield import AbstractFarField
from .pressure import farfield_pressure

_M_MAX = 1.0 - 2.0**-52
_P_MIN = 1e-300


class FlowField(eqx.Module):
    """Velocity `(u_r, u_y)` and pressure at the requested points; `inside` tells the side of
    the membrane, `distance` the (sampled) distance to it. Points closer than the
    `min_distance` used hold NaN."""

    velocity: Float[Array, "P 2"]
    pressure: Float[Array, " P"]
    inside: Bool[Array, " P"]
    distance: Float[Array, " P"]


class MeridianSources(eqx.Module):
    """The membrane at the smooth-quadrature points: position, normal, weighted line
    element `dl` (Gauss weight times $s_\\theta$), traction jump and velocity (r, y)."""

    sigma: Float[Array, " Q"]
    x: Float[Array, " Q"]
    n_sigma: Float[Array, " Q"]
    n_x: Float[Array, " Q"]
    dl: Float[Array, " Q"]
    jump: Float[Array, "Q 2"]
    velocity: Float[Array, "Q 2"]


def gauss_panels(n: int, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre points and weights of `order` points on each node interval of $[0,\\pi]$."""
    x, w = np.polynomial.legendre.leggauss(order)
    h = np.pi / n
    th = (np.arange(n)[:, None] + 0.5 * (x[None, :] + 1.0)) * h
    return th.ravel(), np.tile(0.5 * h * w, n)


def refine(
    geo: Geometry, jump: Float[Array, "n1 2"], velocity: Float[Array, "n1 2"], order: int = 8
) -> MeridianSources:
    """Spectral interpolation of geometry and densities to the `order`-point Gauss panels."""
    n = geo.n
    th, w = gauss_panels(n, order)
    e_odd = jnp.asarray(spectral.interpolation_matrix(n, th, ODD))
    e_even = jnp.asarray(spectral.interpolation_matrix(n, th, EVEN))
    r_t = e_even @ geo.r_t
    y_t = e_odd @ geo.y_t
    s_t = jnp.sqrt(r_t**2 + y_t**2)

    def vec(v):
        return jnp.stack([e_odd @ v[:, 0], e_even @ v[:, 1]], -1)

    return MeridianSources(
        sigma=e_odd @ geo.r,
        x=e_even @ geo.y,
        n_sigma=-y_t / s_t,
        n_x=r_t / s_t,
        dl=jnp.asarray(w) * s_t,
        jump=vec(jnp.asarray(jump)),
        velocity=vec(jnp.asarray(velocity)),
    )


def _ring(src: MeridianSources, sigma0: Float[Array, ""], x0: Float[Array, ""]) -> stokes.RingGeometry:
    xhat = src.x - x0
    dsigma = src.sigma - sigma0
    a2 = xhat**2 + (src.sigma + sigma0) ** 2
    return stokes.RingGeometry(
        sigma=src.sigma,
        sigma0=sigma0,
        xhat=xhat,
        dsigma=dsigma,
        a=jnp.sqrt(a2),
        # one-sided clips only: m >= 0 and p <= 1 hold here, and a clip at its bound would halve the
        # derivative (jnp.clip splits ties), breaking the evenness of the kernels in sigma0 at the axis
        m=jnp.minimum(4.0 * src.sigma * sigma0 / a2, _M_MAX),
        p=jnp.maximum((xhat**2 + dsigma**2) / a2, _P_MIN),
        n_sigma=src.n_sigma,
        n_x=src.n_x,
        dl=src.dl,
    )


def _point(src: MeridianSources, sigma0, x0, with_double_layer: bool):
    r"""Single- and double-layer velocity and pressure integrals at one target
    $(\sigma_0,x_0)$: $\int\mathbf G\cdot\Delta\mathbf f\,dS$, $\int\mathbf u\cdot\mathbf T\cdot\mathbf n\,dS$ and their
    pressures.

    The kernels are those of `kernels.stokes.single_layer_kernel`, `double_layer_kernel`
    and `flow.pressure.*_pressure_kernel`, assembled here from one evaluation of
    $L_{1,0..1}$, $L_{3,0..2}$, $L_{5,0..3}$ and contracted at once (4-5x faster than calling
    them one by one; equality is checked in the tests)."""
    g = _ring(src, sigma0, x0)
    s, s0, x, ds = g.sigma, g.sigma0, g.xhat, g.dsigma
    l1 = ring_integrals_w(g.m, g.p, g.a, 1, 1)
    l3 = ring_integrals_w(g.m, g.p, g.a, 3, 2)
    l10, l11 = l1[..., 0], l1[..., 1]
    l30, l31, l32 = l3[..., 0], l3[..., 1], l3[..., 2]
    fr = src.jump[:, 0] * g.dl * s
    fy = src.jump[:, 1] * g.dl * s
    m_xx = l10 + x**2 * l30
    m_xs = x * (ds * l30 + s0 * l31)
    m_sx = x * (ds * l30 - s * l31)
    m_ss = l10 - l11 + ds**2 * (l30 - l31) - s * s0 * l32
    sl = jnp.stack([jnp.sum(m_ss * fr + m_sx * fy), jnp.sum(m_xs * fr + m_xx * fy)])
    psl = 2.0 * jnp.sum((ds * l30 + s0 * l31) * fr + x * l30 * fy)
    if not with_double_layer:
        return sl, jnp.zeros(2, sl.dtype), psl, jnp.zeros((), sl.dtype)
    l5 = ring_integrals_w(g.m, g.p, g.a, 5, 3)
    l50, l51, l52, l53 = (l5[..., k] for k in range(4))
    ur = src.velocity[:, 0] * g.dl * s
    uy = src.velocity[:, 1] * g.dl * s
    nu = x * g.n_x + ds * g.n_sigma
    be = s0 * g.n_sigma
    ss = s * s0
    ds2 = ds**2
    q_xx = x**2 * (nu * l50 + be * l51)
    q_xs = x * (ds * nu * l50 + (ds * be + s0 * nu) * l51 + s0 * be * l52)
    q_sx = x * (ds * nu * l50 + (ds * be - s * nu) * l51 - s * be * l52)
    q_ss = ds2 * nu * l50 + ds2 * (be - nu) * l51 - (ds2 * be + ss * nu) * l52 - ss * be * l53
    dl = -6.0 * jnp.stack([jnp.sum(q_ss * ur + q_sx * uy), jnp.sum(q_xs * ur + q_xx * uy)])
    k_s = -g.n_sigma * l30 + 3.0 * (ds * nu * l50 + (ds * be + s0 * nu) * l51 + s0 * be * l52)
    k_x = -g.n_x * l30 + 3.0 * x * (nu * l50 + be * l51)
    pdl = 4.0 * jnp.sum(k_s * ur + k_x * uy)
    return sl, dl, psl, pdl


def winding_inside(src: MeridianSources, r: Float[Array, " P"], y: Float[Array, " P"]) -> Bool[Array, " P"]:
    """Inside test: winding number of the meridian closed by its mirror image $r\\to-r$."""
    pr = jnp.concatenate([src.sigma, -src.sigma[::-1]])
    py = jnp.concatenate([src.x, src.x[::-1]])
    dx = pr[None, :] - r[:, None]
    dy = py[None, :] - y[:, None]
    dx2 = jnp.roll(dx, -1, axis=1)
    dy2 = jnp.roll(dy, -1, axis=1)
    ang = jnp.arctan2(dx * dy2 - dy * dx2, dx * dx2 + dy * dy2)
    return jnp.abs(jnp.sum(ang, axis=1)) > np.pi


def flow_field_from_densities(
    geo: Geometry,
    traction_jump: Float[ArrayLike, "n1 2"],
    velocity: Float[ArrayLike, "n1 2"],
    points: Float[ArrayLike, "P 2"],
    viscosity_ratio: float | Float[Array, ""] | None = 1.0,
    farfield: AbstractFarField | None = None,
    *,
    order: int = 8,
    min_distance: float | None = None,
    batch_size: int = 256,
) -> FlowField:
    r"""Velocity and pressure at `points` (columns r, y) from the membrane geometry, the
    traction jump $\Delta\mathbf f$ and the interfacial velocity $\mathbf u$ (see the module doc).

    `min_distance` defaults to half the largest node spacing, $\frac12\max_j s_\theta\pi/N$;
    `order` Gauss points per node interval; `batch_size` targets are evaluated at once
    (memory $\propto$ `batch_size`$\times N\times$`order`). Compiled once per shape
    (`equinox.filter_jit`); matched viscosities (`viscosity_ratio` 1 or None, see
    `boundary_integral.resolve_viscosity_ratio`) leave the double layer out."""
    check_integer("order", order, 1, 64)
    check_integer("batch_size", batch_size, 1)
    if min_distance is not None:
        check_range("min_distance", min_distance, 0.0, None)
    lam = resolve_viscosity_ratio(viscosity_ratio)
    unit = lam is None
    pts = jnp.asarray(points, dtype=jnp.float64)
    if pts.shape[-1:] != (2,):
        raise ValueError(f"points: must hold (r, y) pairs along the last axis, shape (P, 2), got shape {pts.shape}")
    pts = pts.reshape(-1, 2)
    n_pts = pts.shape[0]
    # pad to a multiple of batch_size: one compilation serves any number of points up to it
    n_pad = max(batch_size, -(-n_pts // batch_size) * batch_size)
    far = 1e3 * (1.0 + jnp.max(jnp.abs(geo.y)) + jnp.max(geo.r))
    pts = jnp.concatenate([pts, jnp.stack([jnp.zeros(n_pad - n_pts), jnp.full(n_pad - n_pts, far)], -1)])
    dmin = jnp.nan if min_distance is None else min_distance
    out = _flow_field(
        geo,
        jnp.asarray(traction_jump),
        jnp.asarray(velocity),
        pts,
        jnp.asarray(1.0 if unit else lam, dtype=jnp.float64),
        farfield,
        jnp.asarray(dmin, dtype=jnp.float64),
        unit,
        order,
        batch_size,
    )
    return jax.tree_util.tree_map(lambda a: a[:n_pts], out)


@eqx.filter_jit
def _flow_field(geo, jump, velocity, pts, lam, farfield, dmin, unit: bool, order: int, batch_size: int) -> FlowField:
    src = refine(geo, jump, velocity, order)
    spacing = jnp.max(geo.s_t) * np.pi / geo.n
    dmin = jnp.where(jnp.isnan(dmin), 0.5 * spacing, dmin)
    r_in, y = pts[:, 0], pts[:, 1]
    flip = r_in < 0
    r = jnp.abs(r_in)
    dist = jnp.sqrt(jnp.min((src.sigma[None, :] - r[:, None]) ** 2 + (src.x[None, :] - y[:, None]) ** 2, axis=1))
    inside = winding_inside(src, r, y)
    ok = dist >= dmin
    # double-where: a target on (or next to) the membrane is moved far away before evaluation
    far = 10.0 * (jnp.max(jnp.abs(src.x)) + jnp.max(src.sigma)) + 10.0
    r_safe = jnp.where(ok, r, 0.0)
    y_safe = jnp.where(ok, y, far)

    def one(t):
        return _point(src, t[0], t[1], not unit)

    sl, dl, psl, pdl = jax.lax.map(one, jnp.stack([r_safe, y_safe], -1), batch_size=batch_size)
    kappa = 0.0 if unit else (1.0 - lam)
    u_inf = jnp.zeros((pts.shape[0], 2)) if farfield is None else farfield.velocity(r_safe, y_safe)
    p_inf = farfield_pressure(farfield, r_safe, y_safe)
    u = u_inf - sl / (8.0 * np.pi) + kappa * dl / (8.0 * np.pi)
    p = p_inf + psl / (8.0 * np.pi) + kappa * pdl / (8.0 * np.pi)
    if not unit:
        u = u / jnp.where(inside, lam, 1.0)[:, None]
    # on the axis u_r = 0 exactly, keeping its derivative (u_r is odd in r: du_r/dr != 0 there)
    on_axis = r_safe == 0.0
    u_r = jnp.where(on_axis, u[:, 0] - jax.lax.stop_gradient(u[:, 0]), u[:, 0])
    u_r = jnp.where(flip, -u_r, u_r)
    u = jnp.stack([u_r, u[:, 1]], -1)
    u = jnp.where(ok[:, None], u, jnp.nan)
    p = jnp.where(ok, p, jnp.nan)
    return FlowField(velocity=u, pressure=p, inside=inside, distance=dist)


def flow_field(model, state, points: Float[Array, "P 2"], **kwargs) -> FlowField:
    r"""Velocity and pressure at arbitrary `points` `(r, y)` for a `CapsuleModel` state.

    Solves the boundary integral equation for the (unfiltered, full) interfacial velocity,
    then evaluates the representation of the module doc with a smooth $8N$-point
    quadrature. Keywords go to `flow_field_from_densities` (`order`, `min_distance`,
    `batch_size`). Pure and differentiable in the state and the model parameters."""
    geo, jump, u = membrane_densities(model, state)
    return flow_field_from_densities(geo, jump, u, points, model.viscosity_ratio, model.farfield, **kwargs)


@eqx.filter_jit
def membrane_densities(model, state) -> tuple[Geometry, Float[Array, "n1 2"], Float[Array, "n1 2"]]:
    """Geometry, traction jump and the full (unfiltered) boundary-integral velocity of a state."""
    tr = model.tractions(state)
    u_inf = model.farfield.velocity(state.r, state.y)
    u = interface_velocity(model.plan, tr.geo, tr.jump, u_inf, model.viscosity_ratio)
    return tr.geo, tr.jump, u
