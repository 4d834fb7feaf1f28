r"""Differential geometry of an axisymmetric membrane.

The meridian $(r(\theta), y(\theta))$ runs from the north pole ($\theta=0$, $r=0$,
largest $y$) to the south pole ($\theta=\pi$); $y$ is the symmetry axis. With
$s_\theta=|\mathbf{x}_\theta|$ the tangent is $\mathbf t=(r_\theta,y_\theta)/s_\theta$ and the
outward normal $\mathbf n=(n_r,n_y)=(-y_\theta,r_\theta)/s_\theta$. Principal curvatures, positive
on a sphere:

$$k_s=\frac{y_\theta r_{\theta\theta}-r_\theta y_{\theta\theta}}{s_\theta^3},\qquad k_\phi=\frac{n_r}{r},$$

mean curvature $H=(k_s+k_\phi)/2$ (so $2H=\nabla\cdot\mathbf n$), Gaussian curvature
$K_G=k_sk_\phi$ and the Laplace–Beltrami operator
$\Delta_s H=\frac{1}{r s_\theta}\partial_\theta\!\left(\frac{r}{s_\theta}\partial_\theta H\right)$
(Hu, Kim & Lai 2014). The $0/0$ limits at the poles ($k_\phi\to k_s$,
$\Delta_sH\to 2\,\partial_\theta(H_\theta/s_\theta)/s_\theta$) are taken with the double-`where`
so that values and gradients stay finite.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from . import spectral
from .spectral import EVEN, ODD


def pole_mask(n: int) -> np.ndarray:
    m = np.zeros(n + 1, dtype=bool)
    m[0] = m[-1] = True
    return m


def safe_divide(num: Array, den: Array, at_pole: Array, pole_value: Array) -> Array:
    """`num/den` off the poles, `pole_value` on them, NaN-free in value and gradient."""
    den_safe = jnp.where(at_pole, 1.0, den)
    return jnp.where(at_pole, pole_value, num / den_safe)


class Geometry(eqx.Module):
    """Geometric fields of a meridian, all at the nodes."""

    r: Float[Array, " n1"]
    y: Float[Array, " n1"]
    r_t: Float[Array, " n1"]
    y_t: Float[Array, " n1"]
    s_t: Float[Array, " n1"]
    n_r: Float[Array, " n1"]
    n_y: Float[Array, " n1"]
    k_s: Float[Array, " n1"]
    k_phi: Float[Array, " n1"]

    @property
    def t_r(self):
        return self.r_t / self.s_t

    @property
    def t_y(self):
        return self.y_t / self.s_t

    @property
    def mean_curvature(self):
        return 0.5 * (self.k_s + self.k_phi)

    @property
    def gaussian_curvature(self):
        return self.k_s * self.k_phi

    @property
    def n(self) -> int:
        return self.r.shape[-1] - 1


def geometry(r: Float[ArrayLike, " n1"], y: Float[ArrayLike, " n1"]) -> Geometry:
    """All first- and second-order geometry of the meridian `(r, y)`."""
    r, y = jnp.asarray(r), jnp.asarray(y)
    n = r.shape[-1] - 1
    pole = jnp.asarray(pole_mask(n))
    r_t = spectral.derivative(r, ODD)
    y_t = spectral.derivative(y, EVEN)
    r_tt = spectral.derivative(r_t, EVEN)
    y_tt = spectral.derivative(y_t, ODD)
    s_t = jnp.sqrt(r_t**2 + y_t**2)
    n_r = -y_t / s_t
    n_y = r_t / s_t
    k_s = (y_t * r_tt - r_t * y_tt) / s_t**3
    # at a pole n_r = 0 = r and k_phi -> k_s
    k_phi = safe_divide(n_r, r, pole, k_s)
    return Geometry(r=r, y=y, r_t=r_t, y_t=y_t, s_t=s_t, n_r=n_r, n_y=n_y, k_s=k_s, k_phi=k_phi)


def surface_divergence_term(geo: Geometry, q: Float[Array, "*batch n1"]) -> Float[Array, "*batch n1"]:
    r"""$\frac{1}{r s_\theta}\partial_\theta(r\,q)$ for an odd field $q$ (a meridional flux per length).

    At a pole the limit is $2 q_\theta/s_\theta$."""
    n = geo.n
    pole = jnp.asarray(pole_mask(n))
    d_rq = spectral.derivative(geo.r * q, EVEN)
    q_t = spectral.derivative(q, ODD)
    return safe_divide(d_rq, geo.r * geo.s_t, pole, 2.0 * q_t / geo.s_t)


def laplace_beltrami(geo: Geometry, f: Float[Array, " n1"]) -> Float[Array, " n1"]:
    r"""$\Delta_s f$ of an even field $f$ on the axisymmetric surface."""
    q = spectral.derivative(f, EVEN) / geo.s_t
    return surface_divergence_term(geo, q)


def area(geo: Geometry) -> Float[Array, ""]:
    r"""$A = 2\pi\int_0^\pi r\,s_\theta\,d\theta$."""
    w = jnp.asarray(spectral.odd_integral_weights(geo.n))
    return 2.0 * jnp.pi * jnp.sum(w * geo.r * geo.s_t)


def volume(geo: Geometry) -> Float[Array, ""]:
    r"""$V=-\pi\int_0^\pi r^2 y_\theta\,d\theta$."""
    w = jnp.asarray(spectral.odd_integral_weights(geo.n))
    return -jnp.pi * jnp.sum(w * geo.r**2 * geo.y_t)


def centroid(geo: Geometry) -> Float[Array, ""]:
    r"""Axial centroid $y_c=-\frac{\pi}{V}\int_0^\pi r^2 y\,y_\theta\,d\theta$."""
    w = jnp.asarray(spectral.odd_integral_weights(geo.n))
    return -jnp.pi * jnp.sum(w * geo.r**2 * geo.y * geo.y_t) / volume(geo)


def arc_length(geo: Geometry) -> Float[Array, " n1"]:
    """Arc length from the north pole at each node."""
    return spectral.cumulative_integral_even(geo.s_t)


def _refined_max(f: Float[Array, " n1"], parity: int, refine: int = 8) -> Float[Array, ""]:
    """Largest value of the spectral interpolant of `f` (fine sampling, one Newton step)."""
    n = f.shape[-1] - 1
    th = jnp.linspace(0.0, np.pi, refine * n + 1)
    i = jnp.argmax(spectral.evaluate(f, parity, th))
    t0 = th[i]
    f_t = spectral.derivative(f, parity)
    f_tt = spectral.derivative(f_t, -parity)
    d1 = spectral.evaluate(f_t, -parity, t0[None])[0]
    d2 = spectral.evaluate(f_tt, parity, t0[None])[0]
    concave = d2 < 0
    step = jnp.where(concave, -d1 / jnp.where(concave, d2, -1.0), 0.0)
    half = np.pi / (refine * n)
    t1 = jnp.clip(t0 + jnp.clip(step, -half, half), 0.0, np.pi)
    return spectral.evaluate(f, parity, t1[None])[0]


def max_radius(r: Float[Array, " n1"]) -> Float[Array, ""]:
    """Largest radius of the membrane."""
    return _refined_max(r, ODD)


def axial_length(y: Float[Array, " n1"]) -> Float[Array, ""]:
    r"""Axial extent $\max y-\min y$ (the pole distance, unless the poles are dimpled)."""
    return _refined_max(y, EVEN) + _refined_max(-y, EVEN)


def deformation(r: Float[Array, " n1"], y: Float[Array, " n1"]) -> Float[Array, ""]:
    r"""Taylor deformation $D=(L-B)/(L+B)$: $L$ the axial extent, $B$ the largest diameter."""
    length = axial_length(y)
    breadth = 2.0 * max_radius(r)
    return (length - breadth) / (length + breadth)


def reduced_volume(geo: Geometry) -> Float[Array, ""]:
    r"""$v = 6\sqrt{\pi}\,V/A^{3/2}$ (1 for a sphere)."""
    return 6.0 * jnp.sqrt(jnp.pi) * volume(geo) / area(geo) ** 1.5
