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

**Edge blur.** An outline traced at the 50 % level of an image blurred by a Gaussian of variance $s^2$
lies inward of the true one by $\delta=\kappa s^2/2$ where its curvature $\kappa$ (in the image
plane) varies slowly (`inverse.observe.edge_blur`); in general, to first order in the curve's height
$h(t)$ over its tangent, $\delta=h-G_s*h=(K*\kappa)(t)$ along the arc length $t$, with
$\hat K(\omega)=(1-e^{-s^2\omega^2/2})/\omega^2$, i.e.
$K(u)=\frac{s}{\sqrt{2\pi}}e^{-u^2/2s^2}-\frac{|u|}{2}\operatorname{erfc}\frac{|u|}{\sqrt2 s}$ of mass
$s^2/2$ (`_blur_kernel`). For a body of revolution seen side-on $\kappa$ is the meridian's own
curvature on the arc and 0 on a silhouette's flat caps, a jump where a cap meets the rim that the
local $\kappa s^2/2$ turns into a step of the offset and $K*\kappa$ into the smooth transition the
blurred image has (against the 50 % line of an exactly blurred discocyte silhouette at the
0.1 µm/px camera's s: rms error 0.14 nm against 1.09 nm, largest 0.3 nm against 26 nm at the corners;
`tests/test_edge_blur.py`). The observation is then scaled and centred on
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
    outward normal's axial component $n_y$, $\mathbf X\cdot\mathbf n$, the meridian's angle $\theta$
    (on a cap: the angle of the cap's end) and, on a silhouette's cap, the closest point's radius with
    the cap's side (`cap`: -1 the top, +1 the bottom, 0 the arc): where along the outline it lies."""

    distance: Float[Array, " m"]
    curvature: Float[Array, " m"]
    normal_y: Float[Array, " m"]
    x_dot_n: Float[Array, " m"]
    theta: Float[Array, " m"]
    cap: Float[Array, " m"]
    cap_radius: Float[Array, " m"]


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
    zero = jnp.zeros_like(pr)
    return ClosestPoints(d, *_arc_geometry(b, a, theta), theta, zero, zero), e


# arc intervals of the blur kernel's quadrature (spacing about s / 5 at the 0.1 um/px camera's s = 0.03 a)
_BLUR_GRID = 512
_CAP_GRID = 64


def _blur_kernel(u, s):
    r"""$K(u)=\frac{s}{\sqrt{2\pi}}e^{-u^2/2s^2}-\frac{|u|}{2}\operatorname{erfc}\frac{|u|}{\sqrt2\,s}$, of mass
    $s^2/2$: the first-order offset of the 50 % line of a Gaussian blur, $\delta=K*\kappa$ along the
    outline (module doc). 0 for $s=0$."""
    safe = jnp.where(s > 0, s, 1.0)
    u = jnp.abs(u)
    k = safe / np.sqrt(2.0 * np.pi) * jnp.exp(-0.5 * (u / safe) ** 2) - 0.5 * u * jax.scipy.special.erfc(
        u / (np.sqrt(2.0) * safe)
    )
    return jnp.where(s > 0, k, 0.0)


def blur_offset(b, a, closest: ClosestPoints, blur, lo, hi) -> Float[Array, " m"]:
    r"""$\bar d_i$ of the module doc: where the 50 % outline of an image blurred by `blur` ($s$) puts
    the observed points relative to the curve of `(b, a)` whose curved part is $\theta\in$[`lo`, `hi`]
    (the rest, a silhouette's caps, is flat). $\delta=K*\kappa$ along the outline's arc length $t$
    (the half outline from pole to pole, caps included, and its mirror images across both poles), by
    the trapezoid rule on `_BLUR_GRID` arc intervals; $\oint\delta\,dA$, $\oint y\delta\,dA$ and $V$
    by Gauss–Legendre on the arc and the trapezoid rule on the caps. No blur (a contour file, a mask):
    0, without the kernel's work (`lax.cond`)."""
    s = jnp.asarray(blur, dtype=closest.distance.dtype)
    return jax.lax.cond(s > 0, _blur_offset, lambda *_: jnp.zeros_like(closest.distance), b, a, closest, s, lo, hi)


def _blur_offset(b, a, closest: ClosestPoints, s, lo, hi) -> Float[Array, " m"]:
    th = jnp.linspace(lo, hi, _BLUR_GRID + 1)
    (r, y), (dr, dy), _ = meridian_curve(b, a, th)
    kappa, _, _ = _arc_geometry(b, a, th)
    w = jnp.full(_BLUR_GRID + 1, 1.0).at[0].set(0.5).at[-1].set(0.5) * (hi - lo) / _BLUR_GRID  # trapezoid in theta
    speed = jnp.sqrt(dr**2 + dy**2)
    ds = speed * w  # the kernel's source, kappa ds, at the uniform nodes
    seg = 0.5 * (speed[1:] + speed[:-1]) * (hi - lo) / _BLUR_GRID
    t_arc = r[0] + jnp.concatenate([jnp.zeros((1,), seg.dtype), jnp.cumsum(seg)])  # after the top cap (radius r[0])
    length = t_arc[-1] + r[-1]
    # the caps (flat, at y[0] and y[-1]): radius from the axis to the arc's end, their arc length from the poles
    c = jnp.linspace(0.0, 1.0, _CAP_GRID + 1)
    wc = jnp.full(_CAP_GRID + 1, 1.0 / _CAP_GRID).at[0].set(0.5 / _CAP_GRID).at[-1].set(0.5 / _CAP_GRID)
    r_top, r_bot = c * r[0], c * r[-1]
    # the whole half outline as the kernel's source: the caps (kappa = 0) and the arc
    t_all = jnp.concatenate([r_top, t_arc, length - r_bot])
    k_all = jnp.concatenate([jnp.zeros_like(c), kappa, jnp.zeros_like(c)])
    ds_all = jnp.concatenate([wc * r[0], ds, wc * r[-1]])

    def delta(t, kappa_t):
        # K * kappa = kappa(t) s^2/2 + K * (kappa - kappa(t)), K of mass s^2/2 over the closed outline: the
        # trapezoid rule then does not see the kernel's cusp at u = 0 (error h^2/12 times kappa without)
        u = t[..., None]
        k = _blur_kernel(u - t_all, s) + _blur_kernel(u + t_all, s) + _blur_kernel(u - (2.0 * length - t_all), s)
        return 0.5 * s**2 * kappa_t + jnp.sum(k * (k_all - kappa_t[..., None]) * ds_all, axis=-1)

    flat = jnp.zeros_like(c)
    # the arc's integrals by Gauss-Legendre (its integrands are analytic there)
    tg, wg = _silhouette.arc_quadrature(a.shape[-1] - 1, lo, hi)
    (rg, yg), (drg, dyg), _ = meridian_curve(b, a, tg)
    kg, _, _ = _arc_geometry(b, a, tg)
    shift = 2.0 * np.pi * rg * jnp.sqrt(drg**2 + dyg**2) * wg * delta(jnp.interp(tg, th, t_arc), kg)  # delta dA
    shift_top = 2.0 * np.pi * r_top * wc * r[0] * delta(r_top, flat)
    shift_bot = 2.0 * np.pi * r_bot * wc * r[-1] * delta(length - r_bot, flat)
    volume = -np.pi * jnp.sum(wg * rg**2 * dyg)
    scale = (jnp.sum(shift) + jnp.sum(shift_top) + jnp.sum(shift_bot)) / (3.0 * volume)
    centre = -(jnp.sum(yg * shift) + y[0] * jnp.sum(shift_top) + y[-1] * jnp.sum(shift_bot)) / volume
    # t at the closest angles: cubic Hermite on the nodes (t and dt/dtheta = speed), so that the misfit
    # stays smooth in the shape (linear interpolation leaves kinks that central differences trip on)
    step = (hi - lo) / _BLUR_GRID
    k = jnp.clip(jnp.floor((closest.theta - lo) / step).astype(int), 0, _BLUR_GRID - 1)
    tau = (closest.theta - lo) / step - k
    on_arc = (
        (2 * tau**3 - 3 * tau**2 + 1) * t_arc[k]
        + (tau**3 - 2 * tau**2 + tau) * step * speed[k]
        + (3 * tau**2 - 2 * tau**3) * t_arc[k + 1]
        + (tau**3 - tau**2) * step * speed[k + 1]
    )
    t = jnp.where(closest.cap < 0, closest.cap_radius, jnp.where(closest.cap > 0, length - closest.cap_radius, on_arc))
    return -delta(t, closest.curvature) + scale * closest.x_dot_n - centre * closest.normal_y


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
            pick(zero + top, zero + bottom, on_arc.theta),
            pick(zero - 1.0, zero + 1.0, zero),
            pick(pr, pr, zero),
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
