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

Before the comparison the simulated shape is brought to the observation's normalisation: re-centred
on its volume centroid (the observation is centred the same way), so an axial translation, the null
direction of the steady problem, never enters. *Which* curve of the simulated body the points are
compared with is the observation's view (`inverse.views`): its silhouette (default; dimples hidden,
scaled like the observation) or its meridian section.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .curve import closest_points as closest_points
from .curve import meridian_coefficients as meridian_coefficients
from .curve import meridian_curve as meridian_curve
from .views import AbstractView, Silhouette


def padded_size(m: int, minimum: int = 64) -> int:
    """The bucket (a power of two, at least `minimum`) that `m` observed points are padded to, so
    that cells with different point counts share one compiled fit."""
    return max(minimum, 1 << (int(m) - 1).bit_length())


class ObservedPoints(eqx.Module):
    """The arrays of an `Observation` the misfit needs, as a pytree (traced, not baked into a jit).

    Padding points (from `of(obs, pad=True)`) repeat the last observed point with weight 0: their
    residual and its derivative are exactly 0, so they change neither chi2 nor the Jacobian.
    `blur`: the image's edge blur in units of the observation's radius (`inverse.views`)."""

    r: Float[Array, " m"]
    y: Float[Array, " m"]
    weights: Float[Array, " m"]
    sigma: Float[Array, ""]
    blur: Float[Array, ""]
    view: AbstractView = eqx.field(static=True, default=Silhouette())

    @classmethod
    def of(cls, obs, pad: bool = False, size: int | None = None) -> "ObservedPoints":
        """`pad`: to `padded_size` points, or to `size` (at least the point count) if given."""
        r, y, w = (np.asarray(v, dtype=np.float64) for v in (obs.r, obs.y, obs.weights))
        if pad:
            extra = (padded_size(r.size) if size is None else max(int(size), r.size)) - r.size
            r, y = (np.concatenate([v, np.full(extra, v[-1])]) for v in (r, y))
            w = np.concatenate([w, np.zeros(extra)])
        blur = float(getattr(obs, "edge_blur_um", 0.0)) / float(obs.radius_um)
        return cls(jnp.asarray(r), jnp.asarray(y), jnp.asarray(w), jnp.asarray(obs.sigma), jnp.asarray(blur), obs.view)

    @property
    def count(self):
        """Number of real (non-padding) points."""
        return jnp.sum(self.weights > 0)


@jax.jit
def _points_residuals(r_nodes, y_nodes, points: ObservedPoints) -> Float[Array, " m"]:
    return points.view.residuals(r_nodes, y_nodes, points.r, points.y, points.weights, points.sigma, points.blur)


def observation_residuals(r_nodes, y_nodes, obs) -> Float[Array, " m"]:
    """`residuals` against an `inverse.observe.Observation` (or `ObservedPoints`) in its view: one
    compiled program per view and size, also when called outside a jit (an eager misfit would dispatch
    its few hundred small operations one by one)."""
    points = obs if isinstance(obs, ObservedPoints) else ObservedPoints.of(obs)
    return _points_residuals(jnp.asarray(r_nodes), jnp.asarray(y_nodes), points)


def misfit(r_nodes, y_nodes, obs) -> Float[Array, ""]:
    r"""Reduced misfit $\frac1M\sum_i\rho_i^2$ (about 1 when the shapes agree within the noise)."""
    rho = observation_residuals(r_nodes, y_nodes, obs)
    return jnp.sum(rho**2) / jnp.sum(jnp.asarray(obs.weights) > 0)


def rms_distance(r_nodes, y_nodes, obs) -> Float[Array, ""]:
    """Arc-length weighted rms normal distance (units of a) between simulation and observation."""
    return jnp.sqrt(misfit(r_nodes, y_nodes, obs)) * obs.sigma
