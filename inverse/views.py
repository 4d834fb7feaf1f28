r"""Observation models: which curve of the simulated body of revolution an observed outline is.

- `Silhouette()` (default): the outer outline of the body seen perpendicular to its axis, with
  dimples hidden behind the rim (`inverse.silhouette`). Bright-field, phase-contrast, dark-field
  and other transmitted-light side views, and the masks segmented from them, record this: the
  image integrates along the line of sight, so every point of the body projects into it.
- `Section()`: the meridian itself, i.e. a thin optical section through the axis: confocal or
  light-sheet imaging of a membrane stain in the mid-plane, or a contour traced from a simulation.

For convex shapes (every capsule in flow, a prolate cell in a field) the two are the same curve;
for a discocyte seen edge-on they are not: the Evans–Fung rest shape's silhouette encloses
2.35 a² against 1.71 a² for its section (`tests/test_silhouette.py`).

A view maps the simulated meridian at its nodes to the residuals
$\rho_i=\sqrt{w_i}\,(d_i-\bar d_i)/\sigma$ of the observed points (`inverse.misfit`): the signed
normal distance $d_i$ to the view's curve after both are brought to the observation's normalisation
(scale and axial origin), less the offset $\bar d_i$ that the image's edge blur gives the observed
outline (below), and `radius_ratio` converts the observation's equivalent radius into the cell's.

**Edge blur.** An outline traced at the 50 % level of an image blurred by a kernel of variance $s^2$
lies inward of the true one by $\delta=\kappa s^2/2$, $\kappa$ the curvature of the outline in the
image plane (`inverse.observe.edge_blur`): for a body of revolution seen side-on, the meridian's own
curvature on the arc, 0 on a silhouette's flat caps. The observation is then scaled and centred on
the blurred outline, so to first order in $s^2$ its points sit at

$$\bar d_i=-\delta_i+(\mu-1)\,\mathbf X_i\cdot\mathbf n_i-c\,n_{y,i},\qquad
\mu-1=\frac{1}{3V}\oint\delta\,dA,\quad c=-\frac1V\oint y\,\delta\,dA,$$

from the view's curve, $dA=2\pi r\,ds$ the area of the solid's surface and $V$ its volume
($s$ in units of the observation's radius; `blur` = 0: no offset).
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from capjax.geometry.meridian import centroid, geometry

from . import silhouette as _silhouette
from .curve import closest_on_arc, meridian_coefficients, meridian_curve


class ClosestPoints(eqx.Module):
    r"""The observed points' closest points on a view's curve: the signed normal distance $d$ (positive
    outside), and there the curve's curvature $\kappa$ in the image plane (positive where convex), the
    outward normal's axial component $n_y$ and $\mathbf X\cdot\mathbf n$."""

    distance: Float[Array, " m"]
    curvature: Float[Array, " m"]
    normal_y: Float[Array, " m"]
    x_dot_n: Float[Array, " m"]


def _arc_geometry(b, a, theta):
    r"""Curvature $\kappa=(y'r''-r'y'')/|\mathbf X'|^3$ (1 on the unit sphere), outward normal
    $\mathbf n=(-y',r')/|\mathbf X'|$ and $\mathbf X\cdot\mathbf n$ of the meridian at `theta`."""
    (r, y), (dr, dy), (ddr, ddy) = meridian_curve(b, a, theta)
    speed = jnp.sqrt(dr**2 + dy**2)
    nr, ny = -dy / speed, dr / speed
    return (dy * ddr - dr * ddy) / speed**3, ny, r * nr + y * ny


def _implicit(theta, g, h, free):
    r"""`theta`, a root of $g(\theta;\mathbf X)=0$ found without gradient, given the implicit derivative
    $-\partial_{\mathbf X}g/h$ where `free` (elsewhere, at a clipped end, none): one Newton step whose
    value is cancelled."""
    step = jnp.where(free, g / jnp.where(h == 0, 1.0, h), 0.0)
    return theta - (step - jax.lax.stop_gradient(step))


def _closest_on_arc(b, a, pr, py, lo, hi) -> tuple[ClosestPoints, Array]:
    theta, d, e = closest_on_arc(b, a, pr, py, lo, hi)
    # the closest angle's derivative (stationary distance: (X - p) . X' = 0), for the curvature there
    (r, y), (dr, dy), (ddr, ddy) = meridian_curve(b, a, theta)
    g = (r - pr) * dr + (y - py) * dy
    h = dr**2 + dy**2 + (r - pr) * ddr + (y - py) * ddy
    theta = _implicit(theta, g, h, (theta > lo) & (theta < hi) & (h > 0))
    return ClosestPoints(d, *_arc_geometry(b, a, theta)), e


def blur_offset(b, a, closest: ClosestPoints, blur, lo, hi) -> Float[Array, " m"]:
    r"""$\bar d_i$ of the module doc: where the 50 % outline of an image blurred by `blur` ($s$) puts
    the observed points relative to the curve of `(b, a)` whose curved part is $\theta\in$[`lo`, `hi`]
    (the rest, a silhouette's caps, is flat). Gauss–Legendre on the arc for $\oint\delta\,dA$,
    $\oint y\delta\,dA$ and $V$."""
    s2 = jnp.asarray(blur) ** 2
    th, w = _silhouette.arc_quadrature(a.shape[-1] - 1, lo, hi)
    (r, y), (dr, dy), _ = meridian_curve(b, a, th)
    kappa, _, _ = _arc_geometry(b, a, th)
    shift = 0.5 * s2 * kappa * 2.0 * np.pi * r * jnp.sqrt(dr**2 + dy**2) * w  # delta dA
    volume = -np.pi * jnp.sum(w * r**2 * dy)
    scale = jnp.sum(shift) / (3.0 * volume)
    centre = -jnp.sum(y * shift) / volume
    return -0.5 * s2 * closest.curvature + scale * closest.x_dot_n - centre * closest.normal_y


class AbstractView(eqx.Module):
    """An observation model (see the module doc)."""

    name: ClassVar[str]

    @abc.abstractmethod
    def in_frame(self, r_nodes, y_nodes) -> tuple[Array, Array]:
        """The simulated meridian's nodes brought to the observation's normalisation (scale, origin)."""

    @abc.abstractmethod
    def closest(self, b, a, pr, py) -> ClosestPoints:
        """The points' closest points on the view's curve of the meridian `(b, a)` (coefficients,
        `curve.meridian_coefficients`) already `in_frame`."""

    @abc.abstractmethod
    def arc(self, a) -> tuple[Array, Array]:
        """The angles `(lo, hi)` of the meridian that the view's curve follows (the rest of it is flat)."""

    @abc.abstractmethod
    def outline(self, r_nodes, y_nodes, count: int = 400) -> tuple[np.ndarray, np.ndarray]:
        """Points (r, y) of the curve observed, north to south, in the observation's normalisation."""

    def signed_distance(self, r_nodes, y_nodes, pr, py) -> Float[Array, " m"]:
        """Signed normal distance (positive outside) of the points from the view's curve of a meridian
        already `in_frame`."""
        return self.closest(*meridian_coefficients(r_nodes, y_nodes), pr, py).distance

    def residuals(
        self, r_nodes, y_nodes, obs_r, obs_y, weights, sigma, blur: float | Array = 0.0
    ) -> Float[Array, " m"]:
        r"""$\rho_i=\sqrt{w_i}\,(d_i-\bar d_i)/\sigma$ of the observed points against the simulated
        meridian; `blur`: the image's edge blur $s$ in units of the observation's radius (module doc)."""
        b, a = meridian_coefficients(*self.in_frame(r_nodes, y_nodes))
        c = self.closest(b, a, jnp.asarray(obs_r), jnp.asarray(obs_y))
        d = c.distance - blur_offset(b, a, c, blur, *self.arc(a))
        return jnp.sqrt(jnp.asarray(weights)) * d / sigma

    def radius_ratio(self, r_nodes, y_nodes) -> float:
        """The cell's equivalent radius over the one its observation gives (1 for a section)."""
        return 1.0

    def describes(self, r_nodes, y_nodes) -> bool:
        """Whether the view's model holds for this shape (checked on a fit's estimate)."""
        return True


class Section(AbstractView):
    """The meridian, centred on its volume centroid (the simulation keeps its volume 4π/3)."""

    name: ClassVar[str] = "section"

    def in_frame(self, r_nodes, y_nodes):
        r_nodes, y_nodes = jnp.asarray(r_nodes), jnp.asarray(y_nodes)
        return r_nodes, y_nodes - centroid(geometry(r_nodes, y_nodes))

    def closest(self, b, a, pr, py):
        return _closest_on_arc(b, a, pr, py, 0.0, np.pi)[0]

    def arc(self, a):
        return jnp.asarray(0.0), jnp.asarray(np.pi)

    def outline(self, r_nodes, y_nodes, count: int = 400):
        b, a = meridian_coefficients(*self.in_frame(jnp.asarray(r_nodes), jnp.asarray(y_nodes)))
        (r, y), _, _ = meridian_curve(b, a, jnp.linspace(0.0, np.pi, count))
        return np.asarray(r), np.asarray(y)


class Silhouette(AbstractView):
    """The outer outline seen perpendicular to the axis, scaled and centred as its observation is."""

    name: ClassVar[str] = "silhouette"

    def in_frame(self, r_nodes, y_nodes):
        r_nodes, y_nodes = jnp.asarray(r_nodes), jnp.asarray(y_nodes)
        lam, yc, _ = _silhouette.frame(*meridian_coefficients(r_nodes, y_nodes))
        return lam * r_nodes, lam * (y_nodes - yc)

    def closest(self, b, a, pr, py):
        top, bottom = _silhouette.extremes(a)
        on_arc, e_arc = _closest_on_arc(b, a, pr, py, top, bottom)
        (re, ye), _, _ = meridian_curve(b, a, jnp.stack([top, bottom]))  # the caps' ends
        d_top, d_bot = py - ye[0], ye[1] - py
        re = jax.lax.stop_gradient(re)
        e_top = jnp.where(pr <= re[0], jnp.abs(d_top), jnp.inf)
        e_bot = jnp.where(pr <= re[1], jnp.abs(d_bot), jnp.inf)
        cap_top = (e_top < e_arc) & (e_top <= e_bot)
        cap_bot = ~cap_top & (e_bot < e_arc)
        zero = jnp.zeros_like(pr)

        def pick(top_value, bottom_value, arc_value):
            return jnp.where(cap_top, top_value, jnp.where(cap_bot, bottom_value, arc_value))

        return ClosestPoints(  # a cap is flat: no curvature, normal +-y, X.n = +-y there
            pick(d_top, d_bot, on_arc.distance),
            pick(zero, zero, on_arc.curvature),
            pick(zero + 1.0, zero - 1.0, on_arc.normal_y),
            pick(zero + ye[0], zero - ye[1], on_arc.x_dot_n),
        )

    def arc(self, a):
        # the rim's extremes of y (y' = 0) move with the shape: the blur integrals' ends
        ends = jnp.stack(_silhouette.extremes(a))
        _, (_, dy), (_, ddy) = meridian_curve(jnp.zeros(a.shape[-1] - 2, a.dtype), a, ends)
        top, bottom = _implicit(ends, dy, ddy, (ends > 0.0) & (ends < np.pi))
        return top, bottom

    def outline(self, r_nodes, y_nodes, count: int = 400):
        b, a = meridian_coefficients(*self.in_frame(jnp.asarray(r_nodes), jnp.asarray(y_nodes)))
        return _silhouette.outline(b, a, count)

    def radius_ratio(self, r_nodes, y_nodes) -> float:
        return float(_silhouette.frame(*meridian_coefficients(jnp.asarray(r_nodes), jnp.asarray(y_nodes)))[0])

    def describes(self, r_nodes, y_nodes) -> bool:
        return _silhouette.is_simple(*meridian_coefficients(jnp.asarray(r_nodes), jnp.asarray(y_nodes)))


VIEWS: dict[str, type[AbstractView]] = {v.name: v for v in (Silhouette, Section)}


def view_from_name(name: "str | AbstractView") -> AbstractView:
    """The view called `name` ("silhouette" or "section"), or `name` if it is a view; a ValueError
    naming them otherwise."""
    if isinstance(name, AbstractView):
        return name
    try:
        return VIEWS[str(name).strip().lower()]()
    except KeyError:
        raise ValueError(f"view: must be one of {', '.join(VIEWS)}, got {name!r}") from None


__all__ = ["AbstractView", "ClosestPoints", "Section", "Silhouette", "VIEWS", "blur_offset", "view_from_name"]
