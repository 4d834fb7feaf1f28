r"""Misfit between a simulated meridian and an observed one, independent of both samplings.

**Choice.** For every observed meridian point $\mathbf p_i$ we take the signed normal distance
to the *spectral interpolant* $\mathbf X(\theta)=(r(\theta),y(\theta))$ of the simulated nodes,

$$d_i=(\mathbf p_i-\mathbf X(\theta_i^*))\cdot\mathbf n(\theta_i^*),\qquad
\theta_i^*=\arg\min_\theta|\mathbf p_i-\mathbf X(\theta)|^2,$$

and the residual vector $\rho_i=\sqrt{w_i}\,d_i/\sigma$ with arc-length weights $w_i$ (mean 1) and
the edge noise $\sigma$ (units of $a$), so that $\sum_i\rho_i^2\approx\frac{M}{L\sigma^2}\oint d^2\,ds$.
Why this rather than a radial function $r(\psi)$ about the centroid:

* it needs no star-shaped curve: the concave-ended cylinders of the DC-field case and deep
  discocyte dimples are handled (a ray from the centroid can cut those twice);
* it is the quantity the noise model describes: an edge detector errs normal to the edge;
* it is differentiable with exact gradients at no extra cost: $\theta^*$ is a stationary point
  of the distance, so by the envelope theorem $\partial d_i/\partial\mathbf X$ can be taken at
  fixed $\theta^*$ (`stop_gradient`), and the Newton iterations that find $\theta^*$ are not
  differentiated;
* the simulation enters only through its interpolant, which converges spectrally with the
  node count $N$, and the observation through arc-length-weighted points: neither the
  number of simulation nodes nor the density of observed points changes the misfit beyond
  discretisation error (`tests/test_inverse.py` checks N = 12 against 16 and two samplings).

Before the comparison the simulated meridian is re-centred on its volume centroid (the
observation is centred the same way), so an axial translation, the null direction of the
steady problem, never enters.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from capjax.geometry import spectral
from capjax.geometry.meridian import centroid, geometry

_NEWTON_ITERATIONS = 4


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


def closest_points(r_nodes, y_nodes, pr, py, refine: int = 8):
    r"""$\theta_i^*$ and the signed normal distance $d_i$ (positive outside) of the points
    $(p_r, p_y)$ from the spectral interpolant of the meridian `(r_nodes, y_nodes)`.

    $\theta^*$ comes from a grid of `refine * N + 1` parameters followed by Newton steps
    on $(\mathbf X-\mathbf p)\cdot\mathbf X'=0$ (clipped to one grid cell), all under
    `stop_gradient`; the distance is then differentiable in the nodes (envelope theorem)."""
    n = r_nodes.shape[-1] - 1
    b, a = meridian_coefficients(r_nodes, y_nodes)
    bs, as_ = jax.lax.stop_gradient(b), jax.lax.stop_gradient(a)
    grid = jnp.linspace(0.0, np.pi, refine * n + 1)
    (gr, gy), _, _ = meridian_curve(bs, as_, grid)
    d2 = (pr[:, None] - gr[None, :]) ** 2 + (py[:, None] - gy[None, :]) ** 2
    th = grid[jnp.argmin(d2, axis=1)]
    cell = np.pi / (refine * n)
    for _ in range(_NEWTON_ITERATIONS):
        (xr, xy), (dr, dy), (ddr, ddy) = meridian_curve(bs, as_, th)
        ur, uy = xr - pr, xy - py
        g = ur * dr + uy * dy
        h = dr**2 + dy**2 + ur * ddr + uy * ddy
        h = jnp.where(h > 0, h, dr**2 + dy**2)  # Gauss-Newton fallback where the distance is not convex
        th = th - jnp.clip(g / h, -cell, cell)
    th = jax.lax.stop_gradient(th)
    (xr, xy), (dr, dy), _ = meridian_curve(b, a, th)
    speed = jnp.sqrt(dr**2 + dy**2)
    nr, ny = -dy / speed, dr / speed
    return th, (pr - xr) * nr + (py - xy) * ny


def centred(r: Float[Array, " n1"], y: Float[Array, " n1"]):
    """The meridian shifted so that its volume centroid is at y = 0."""
    return r, y - centroid(geometry(r, y))


def residuals(r_nodes, y_nodes, obs_r, obs_y, weights, sigma) -> Float[Array, " m"]:
    r"""$\rho_i=\sqrt{w_i}\,d_i/\sigma$ for the observed points (units of a); see the module doc."""
    r_nodes, y_nodes = centred(r_nodes, y_nodes)
    _, d = closest_points(r_nodes, y_nodes, jnp.asarray(obs_r), jnp.asarray(obs_y))
    return jnp.sqrt(jnp.asarray(weights)) * d / sigma


def padded_size(m: int, minimum: int = 64) -> int:
    """The bucket (a power of two, at least `minimum`) that `m` observed points are padded to, so
    that cells with different point counts share one compiled fit."""
    return max(minimum, 1 << (int(m) - 1).bit_length())


class ObservedPoints(eqx.Module):
    """The arrays of an `Observation` the misfit needs, as a pytree (traced, not baked into a jit).

    Padding points (from `of(obs, pad=True)`) repeat the last observed point with weight 0: their
    residual and its derivative are exactly 0, so they change neither chi2 nor the Jacobian."""

    r: Float[Array, " m"]
    y: Float[Array, " m"]
    weights: Float[Array, " m"]
    sigma: Float[Array, ""]

    @classmethod
    def of(cls, obs, pad: bool = False, size: int | None = None) -> "ObservedPoints":
        """`pad`: to `padded_size` points, or to `size` (at least the point count) if given."""
        r, y, w = (np.asarray(v, dtype=np.float64) for v in (obs.r, obs.y, obs.weights))
        if pad:
            extra = (padded_size(r.size) if size is None else max(int(size), r.size)) - r.size
            r, y = (np.concatenate([v, np.full(extra, v[-1])]) for v in (r, y))
            w = np.concatenate([w, np.zeros(extra)])
        return cls(jnp.asarray(r), jnp.asarray(y), jnp.asarray(w), jnp.asarray(obs.sigma))

    @property
    def count(self):
        """Number of real (non-padding) points."""
        return jnp.sum(self.weights > 0)


def observation_residuals(r_nodes, y_nodes, obs) -> Float[Array, " m"]:
    """`residuals` against an `inverse.observe.Observation` (or `ObservedPoints`)."""
    return residuals(r_nodes, y_nodes, obs.r, obs.y, obs.weights, obs.sigma)


def misfit(r_nodes, y_nodes, obs) -> Float[Array, ""]:
    r"""Reduced misfit $\frac1M\sum_i\rho_i^2$ (about 1 when the shapes agree within the noise)."""
    rho = observation_residuals(r_nodes, y_nodes, obs)
    return jnp.sum(rho**2) / jnp.sum(jnp.asarray(obs.weights) > 0)


def rms_distance(r_nodes, y_nodes, obs) -> Float[Array, ""]:
    """Arc-length weighted rms normal distance (units of a) between simulation and observation."""
    return jnp.sqrt(misfit(r_nodes, y_nodes, obs)) * obs.sigma
