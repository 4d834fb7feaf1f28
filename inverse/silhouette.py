r"""The silhouette of a body of revolution seen perpendicular to its axis: what a bright-field
(or any transmitted-light, phase-contrast or dark-field) side view records.

Looking along a direction normal to the axis, the image of the body at height $y$ spans
$|x|\le R(y)$ with $R(y)=\max\{r:(r,y)\text{ on the meridian}\}$, the *outer* radius. For a
meridian $\mathbf X(\theta)=(r,y)$, $\theta\in[0,\pi]$, whose height is monotone between its highest
point $\theta_t=\arg\max y$ and its lowest $\theta_b=\arg\min y$ (discocytes, stomatocytes,
concave-ended cylinders, every convex shape), the half outline from north to south is

1. the top cap, the segment $y=y_t=y(\theta_t)$, $0\le r\le r(\theta_t)$: a dimple at the pole is
   hidden behind the rim,
2. the arc $\mathbf X(\theta)$, $\theta_t\le\theta\le\theta_b$,
3. the bottom cap $y=y_b$, $0\le r\le r(\theta_b)$.

At $\theta_t$ the tangent is horizontal ($y'=0$), so the outline is $C^1$ where the arc meets a
cap, and a convex pole ($\theta_t=0$, $r=0$) gives an empty cap: the outline is the meridian
itself and the silhouette and the mid-plane section agree.

**Derivatives.** $\theta_t,\theta_b$ are stationary points of $y$ (an end point $\theta=0,\pi$
is one too: $y$ is even), so by the envelope theorem $\partial y_t/\partial\mathbf X$ is taken at
fixed $\theta_t$ (`stop_gradient`); as a dimple forms, $\theta_t$ leaves the pole continuously and
the derivative of the misfit stays continuous through the switch from pole to rim
(`tests/test_silhouette.py` checks it against central differences on both sides). The same
argument makes the volume $V=-\pi\int_{\theta_t}^{\theta_b}r^2y'\,d\theta$ of the silhouette's
solid differentiable at fixed end points (its integrand vanishes there).

**Normalisation.** An observed side view is scaled by its own equivalent radius
$(3V/4\pi)^{1/3}$ and centred on its volume centroid (`inverse.observe.meridian_from_contour`); for a
silhouette that is the solid of the outline, with the dimples filled. The simulated shape (true
volume $4\pi/3$) is therefore compared after the same scaling, by
$\lambda=(4\pi/3V_s)^{1/3}\le1$, and the cell's true equivalent radius is $\lambda$ times the
observed one (`radius_ratio`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .curve import NEWTON_ITERATIONS, meridian_curve

_GRID = 16  # grid points per mode for the extremes of y, refined by Newton
_GAUSS = 64  # Gauss-Legendre points per unit of N for the silhouette's volume


@jax.jit
def extremes(a: Float[Array, " n1"]) -> tuple[Array, Array]:
    r"""$(\theta_t,\theta_b)$: the angles of the largest and smallest height $y(\theta)$ (the cosine
    coefficients `a`), from a grid then Newton on $y'=0$, without gradient."""
    a = jax.lax.stop_gradient(a)
    n = a.shape[-1] - 1
    grid = jnp.linspace(0.0, np.pi, _GRID * n + 1)
    zero = jnp.zeros((n - 1,), a.dtype)
    (_, y), _, _ = meridian_curve(zero, a, grid)
    cell = np.pi / (_GRID * n)

    sign = jnp.asarray([1.0, -1.0])  # Newton toward the maximum of sign * y: the top, then the bottom

    def newton(_, th):
        _, (_, dy), (_, ddy) = meridian_curve(zero, a, th)
        step = jnp.where(sign * ddy < 0, dy / jnp.where(ddy == 0, 1.0, ddy), 0.0)
        return jnp.clip(th - jnp.clip(step, -cell, cell), 0.0, np.pi)

    th = jax.lax.fori_loop(0, NEWTON_ITERATIONS, newton, jnp.stack([grid[jnp.argmax(y)], grid[jnp.argmin(y)]]))
    return th[0], th[1]


def arc_quadrature(n: int, lo, hi):
    """Gauss–Legendre angles and weights on [`lo`, `hi`] for integrands on the meridian of `n` intervals."""
    x, w = np.polynomial.legendre.leggauss(_GAUSS + 4 * n)
    half = 0.5 * (hi - lo)
    return lo + half * (jnp.asarray(x) + 1.0), half * jnp.asarray(w)


def volume_and_centroid(b, a, top, bottom) -> tuple[Array, Array]:
    r"""Volume $V_s=-\pi\int_{\theta_t}^{\theta_b}r^2y'\,d\theta$ and axial centroid
    $-\frac{\pi}{V_s}\int r^2yy'\,d\theta$ of the silhouette's solid (Gauss–Legendre on the arc: its
    integrand is analytic there)."""
    n = a.shape[-1] - 1
    th, w = arc_quadrature(n, top, bottom)
    (r, y), (_, dy), _ = meridian_curve(b, a, th)
    vol = -np.pi * jnp.sum(w * r**2 * dy)
    return vol, -np.pi * jnp.sum(w * r**2 * y * dy) / vol


@jax.jit
def frame(b, a) -> tuple[Array, Array, tuple[Array, Array]]:
    r"""The observation's normalisation of the shape: $\lambda=(4\pi/3V_s)^{1/3}$ and the silhouette
    solid's centroid $y_c$ (the shape $\lambda(r, y-y_c)$ has a silhouette of volume $4\pi/3$ centred
    at y = 0), with the extremes: `(lam, yc, (top, bottom))`."""
    top, bottom = extremes(a)
    vol, yc = volume_and_centroid(b, a, top, bottom)
    return jnp.cbrt(4.0 * np.pi / 3.0 / vol), yc, (top, bottom)


def outline(b, a, count: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """About `count` points (r, y) of the half outline from the north pole's axis point to the south's,
    caps included (for synthetic views and figures; not differentiated)."""
    top, bottom = (float(t) for t in extremes(jnp.asarray(a)))
    (rt, yt), _, _ = meridian_curve(b, a, jnp.asarray([top, bottom]))
    rt, yt = np.asarray(rt), np.asarray(yt)
    th = jnp.linspace(top, bottom, count)
    (r, y), _, _ = meridian_curve(b, a, th)
    r, y = np.asarray(r), np.asarray(y)
    k_top = max(int(np.ceil(count * rt[0] / 4.0)), 1) if rt[0] > 0 else 0
    k_bot = max(int(np.ceil(count * rt[1] / 4.0)), 1) if rt[1] > 0 else 0
    cap_top = np.linspace(0.0, rt[0], k_top, endpoint=False)
    cap_bot = np.linspace(rt[1], 0.0, k_bot + 1)[1:]
    return (
        np.concatenate([cap_top, r, cap_bot]),
        np.concatenate([np.full(k_top, yt[0]), y, np.full(k_bot, yt[1])]),
    )


def is_simple(b, a, tol: float = 1e-6) -> bool:
    """Whether the height is monotone between the extremes (the condition of this module's outline)."""
    top, bottom = (float(t) for t in extremes(jnp.asarray(a)))
    th = jnp.linspace(top, bottom, 64 * (np.asarray(a).shape[-1]) + 1)
    _, (_, dy), _ = meridian_curve(b, a, th)
    return bool(np.all(np.asarray(dy) <= tol * max(1.0, float(np.max(np.abs(dy))))))


__all__ = ["arc_quadrature", "extremes", "frame", "is_simple", "outline", "volume_and_centroid"]
