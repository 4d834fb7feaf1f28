r"""Rest (stress-free) shapes, sampled at the material nodes $\theta_j=\pi j/N$.

Lengths are in units of the equivalent radius $a$ (the radius of the sphere of
equal volume) unless stated otherwise.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from scipy.interpolate import CubicSpline

from .._checks import check_intervals, check_range
from .meridian import centroid, geometry, volume
from .simple_curve import self_intersects
from .spectral import nodes

EVANS_FUNG_ALPHA = 1.385818
EVANS_FUNG_COEFFS = (0.207161, 2.002558, -1.122762)


def _check_n(n: int) -> None:
    check_intervals("n", n, hi=None)


def sphere(n: int, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A sphere: $r=R\\sin\\theta$, $y=R\\cos\\theta$."""
    _check_n(n)
    check_range("radius", radius, 0.0, None, lo_open=True)
    th = nodes(n)
    return radius * np.sin(th), radius * np.cos(th)


def legendre_p2(n: int, epsilon: float) -> tuple[np.ndarray, np.ndarray]:
    r"""Sphere perturbed by the second Legendre mode, $R(\theta)=c\,[1+\epsilon P_2(\cos\theta)]$
    in polar form (Pozrikidis 1990), with $c$ chosen for unit equivalent volume.

    Oblate for $\epsilon<0$. Valid for $-1<\epsilon<2$ (then $R>0$ and the meridian is
    a simple polar graph); the poles are at $\theta=0,\pi$."""
    _check_n(n)
    check_range("epsilon", epsilon, -0.95, 1.9)  # R > 0 everywhere
    th = nodes(n)
    shape = 1.0 + epsilon * 0.5 * (3.0 * np.cos(th) ** 2 - 1.0)
    # V = (2 pi / 3) int_0^pi R^3 sin(theta) dtheta = (4 pi / 3) c^3 <(1 + eps P2)^3>
    x, w = np.polynomial.legendre.leggauss(32)
    mean_cube = 0.5 * np.sum(w * (1.0 + epsilon * 0.5 * (3 * x**2 - 1)) ** 3)
    c = mean_cube ** (-1.0 / 3.0)
    rad = c * shape
    return rad * np.sin(th), rad * np.cos(th)


def evans_fung(n: int) -> tuple[np.ndarray, np.ndarray]:
    r"""The Evans–Fung (1972) discocyte, in units of the equivalent radius:

    $$y=\pm\frac{\alpha}{2}\sqrt{1-(r/\alpha)^2}\,\big(0.207161+2.002558(r/\alpha)^2-1.122762(r/\alpha)^4\big),\quad\alpha=1.385818.$$

    (The paper's eq. (2) lost the square root; see the SPEC's erratum.) With
    $r=\alpha\sin\theta$ the square root becomes $\cos\theta$ and both halves are one
    analytic curve, so the nodes are material points of a smooth parametrisation."""
    _check_n(n)
    th = nodes(n)
    a = EVANS_FUNG_ALPHA
    s2 = np.sin(th) ** 2
    c0, c1, c2 = EVANS_FUNG_COEFFS
    r = a * np.sin(th)
    y = 0.5 * a * np.cos(th) * (c0 + c1 * s2 + c2 * s2**2)
    return r, y


def from_contour(r, y, n: int, unit_volume: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """Resample a user meridian `(r, y)`, ordered from north pole to south pole, onto the nodes.

    The contour is parametrised by normalised arc length, $\\theta=\\pi s/L$, and
    interpolated with a periodic cubic spline of its odd (`r`) and even (`y`)
    extension, so the result is smooth through the poles. Returns `(r, y, scale)`
    where `scale` is the equivalent radius of the input (1 if `unit_volume` is False);
    the output is centred on its volume centroid.

    Raises `ValueError` naming the problem if the contour has fewer than 8 points,
    non-finite or negative radii, does not start and end on the axis, runs south to
    north, repeats points or intersects itself."""
    _check_n(n)
    r = np.asarray(r, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    if r.shape != y.shape:
        raise ValueError(f"contour: r and y must have the same length, got {r.shape} and {y.shape}")
    if r.size < 8:
        raise ValueError(f"contour: need at least 8 points from pole to pole, got {r.size}")
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(y))):
        raise ValueError("contour: r and y must be finite (found NaN or inf)")
    size = max(np.ptp(y), r.max())
    if size <= 0:
        raise ValueError("contour: degenerate contour (zero extent)")
    if np.any(r < -1e-9 * size):
        raise ValueError("contour: r must be >= 0 (a meridian lies on one side of the axis)")
    if abs(r[0]) > 1e-6 * size or abs(r[-1]) > 1e-6 * size:
        raise ValueError("contour: the meridian must start and end on the axis (r[0] = r[-1] = 0)")
    if not y[0] > y[-1]:
        raise ValueError("contour: order the points from the north pole (larger y) to the south pole")
    seg = np.hypot(np.diff(r), np.diff(y))
    if np.any(seg <= 1e-12 * size):
        raise ValueError("contour: repeated consecutive points")
    if np.any(r[1:-1] <= 0):
        raise ValueError("contour: interior points must have r > 0 (the contour touches the axis)")
    pts = np.stack([r, y], axis=1)
    if self_intersects(pts, closed=False):
        raise ValueError("contour: the meridian intersects itself (not a simple curve)")
    s = np.concatenate([[0.0], np.cumsum(seg)])
    length = s[-1]
    t = np.pi * s / length
    # periodic extension over [-pi, pi): r odd, y even
    te = np.concatenate([-t[:0:-1], t[:-1]])
    re = np.concatenate([-r[:0:-1], r[:-1]])
    ye = np.concatenate([y[:0:-1], y[:-1]])
    tper = np.append(te, te[0] + 2 * np.pi)
    rs = CubicSpline(tper, np.append(re, re[0]), bc_type="periodic")
    ys = CubicSpline(tper, np.append(ye, ye[0]), bc_type="periodic")
    th = nodes(n)
    th_w = np.where(th >= np.pi, th - 2 * np.pi, th)
    rn = rs(th_w)
    yn = ys(th_w)
    rn[0] = rn[-1] = 0.0
    # centre and scale with the spectral volume
    geo = geometry(jnp.asarray(rn), jnp.asarray(yn))
    vol = float(volume(geo))
    yn = yn - float(centroid(geo))
    scale = (3.0 * vol / (4.0 * np.pi)) ** (1.0 / 3.0) if unit_volume else 1.0
    return rn / scale, yn / scale, scale
