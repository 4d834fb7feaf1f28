r"""The spectral interpolant of a meridian as a curve: its coefficients, its points and derivatives
at any angle, and the closest point of it to given points (the primitive of every misfit).

The meridian $\mathbf X(\theta)=(r(\theta),y(\theta))$, $\theta\in[0,\pi]$, is the interpolant of
its values at the nodes $\theta_j=\pi j/N$: $r=\sum_{k=1}^{N-1}b_k\sin k\theta$ (odd),
$y=\sum_{k=0}^{N}a_k\cos k\theta$ (even), `capjax.geometry.spectral`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from capjax.geometry import spectral

NEWTON_ITERATIONS = 4


def _bases(n: int, theta: Array):
    """Basis values and derivatives at theta for the odd (sin k, k=1..n-1) and even (cos k, k=0..n) series."""
    ko = jnp.arange(1, n, dtype=jnp.float64)
    ke = jnp.arange(0, n + 1, dtype=jnp.float64)
    so, co = jnp.sin(theta[:, None] * ko), jnp.cos(theta[:, None] * ko)
    se, ce = jnp.sin(theta[:, None] * ke), jnp.cos(theta[:, None] * ke)
    odd = (so, ko * co, -(ko**2) * so)
    even = (ce, -ke * se, -(ke**2) * ce)
    return odd, even


def meridian_coefficients(r: Float[Array, " n1"], y: Float[Array, " n1"]):
    """Sine coefficients of r and cosine coefficients of y (the spectral interpolant)."""
    n = r.shape[-1] - 1
    b = r @ jnp.asarray(spectral.odd_coefficients_matrix(n)).T
    a = y @ jnp.asarray(spectral.even_coefficients_matrix(n)).T
    return b, a


def meridian_curve(b, a, theta):
    """The meridian of the coefficients `(b, a)` (`meridian_coefficients`) at the angles `theta`, with its
    first and second derivatives: `((r, y), (r', y'), (r'', y''))`."""
    n = a.shape[-1] - 1
    (so, so1, so2), (ce, ce1, ce2) = _bases(n, theta)
    return (so @ b, ce @ a), (so1 @ b, ce1 @ a), (so2 @ b, ce2 @ a)


def closest_on_arc(b, a, pr, py, lo=0.0, hi=np.pi, refine: int = 8):
    r"""$\theta_i^*=\arg\min_{\theta\in[lo,hi]}|\mathbf p_i-\mathbf X(\theta)|$ on the curve of the
    coefficients `(b, a)`, and the signed normal distance $d_i=(\mathbf p_i-\mathbf X)\cdot\mathbf n$
    (positive outside, $\mathbf n=(-y',r')/|\mathbf X'|$) and the distance $|\mathbf p_i-\mathbf X|$
    there: `(theta, d, e)`.

    $\theta^*$ comes from a grid of `refine * N + 1` angles on $[lo, hi]$ followed by Newton steps on
    $(\mathbf X-\mathbf p)\cdot\mathbf X'=0$ (clipped to one grid cell and to the arc), all under
    `stop_gradient`; $d$ is then differentiable in the coefficients (envelope theorem: $\theta^*$ is
    stationary, or at an end of the arc where the tangent is normal to $\mathbf p-\mathbf X$ to first
    order for the ends used here, the poles and the extremes of y)."""
    n = a.shape[-1] - 1
    bs, as_ = jax.lax.stop_gradient(b), jax.lax.stop_gradient(a)
    lo, hi = jax.lax.stop_gradient(jnp.asarray(lo)), jax.lax.stop_gradient(jnp.asarray(hi))
    grid = lo + (hi - lo) * jnp.linspace(0.0, 1.0, refine * n + 1)
    (gr, gy), _, _ = meridian_curve(bs, as_, grid)
    d2 = (pr[:, None] - gr[None, :]) ** 2 + (py[:, None] - gy[None, :]) ** 2
    th = grid[jnp.argmin(d2, axis=1)]
    cell = np.pi / (refine * n)

    def newton(_, th):
        (xr, xy), (dr, dy), (ddr, ddy) = meridian_curve(bs, as_, th)
        ur, uy = xr - pr, xy - py
        g = ur * dr + uy * dy
        h = dr**2 + dy**2 + ur * ddr + uy * ddy
        h = jnp.where(h > 0, h, dr**2 + dy**2)  # Gauss-Newton fallback where the distance is not convex
        return jnp.clip(th - jnp.clip(g / h, -cell, cell), lo, hi)

    # a loop, not unrolled: one copy of the step in the program (a quarter of its compile time)
    th = jax.lax.stop_gradient(jax.lax.fori_loop(0, NEWTON_ITERATIONS, newton, th))
    (xr, xy), (dr, dy), _ = meridian_curve(b, a, th)
    speed = jnp.sqrt(dr**2 + dy**2)
    nr, ny = -dy / speed, dr / speed
    ur, uy = pr - xr, py - xy
    return th, ur * nr + uy * ny, jnp.sqrt(ur**2 + uy**2)


def closest_points(r_nodes, y_nodes, pr, py, refine: int = 8):
    r"""$\theta_i^*$ and the signed normal distance $d_i$ (positive outside) of the points
    $(p_r, p_y)$ from the spectral interpolant of the meridian `(r_nodes, y_nodes)`
    (`closest_on_arc` over the whole meridian)."""
    b, a = meridian_coefficients(r_nodes, y_nodes)
    th, d, _ = closest_on_arc(b, a, pr, py, refine=refine)
    return th, d


__all__ = ["NEWTON_ITERATIONS", "closest_on_arc", "closest_points", "meridian_coefficients", "meridian_curve"]
