r"""A closed side-view contour -> the averaged, scaled, centred axisymmetric meridian (`Observation`).

`meridian_from_contour` takes the area centroid and principal axes of the enclosed region
(exact polygon moments, so independent of how densely the edge is sampled), the symmetry
axis chosen as the major or minor principal axis or given as an angle, splits the curve
where the axis crosses it into its two halves, resamples both at the same normalised arc
length and averages them, and scales the result by its own equivalent radius
$a=(3V/4\pi)^{1/3}$ and centres it on its volume centroid: the simulation's length unit and
axial gauge.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
from scipy.interpolate import CubicSpline

from capjax.lengths import parse_length

from ..noise import nominal_edge_noise_um
from ..views import AbstractView, Silhouette, view_from_name
from .contour import MIN_POINTS, Contour, polygon_moments
from .files import read_contour


@dataclasses.dataclass(frozen=True)
class Observation:
    r"""An observed steady (or instantaneous) shape as an axisymmetric meridian.

    `r, y`: the averaged meridian from north pole (`r[0] = 0`, largest y) to south pole,
    in units of the equivalent radius `radius_um`, centred on its volume centroid;
    `weights`: arc-length quadrature weights (mean 1) of the points; `sigma`: the standard
    deviation of each point's position normal to the curve, in units of a (the edge noise
    of the two averaged halves, sigma_edge / sqrt(2), less for a binned contour: see
    `meridian_from_contour`); `asymmetry_um`: rms difference between the two halves (a check
    of the axis and of axisymmetry); `edge_blur_um`: the edge blur of the image it was traced in
    (`edge_blur`; the misfit's model moves the simulated outline by it, `inverse.views`); `halves`:
    half the difference of the two halves normal to the meridian at its points (units of a; None for
    a meridian given directly), a sample of the points' noise that no model enters
    (`noise.halves_covariance`)."""

    r: np.ndarray
    y: np.ndarray
    weights: np.ndarray
    sigma: float
    radius_um: float
    sigma_edge_um: float
    axis_angle_deg: float
    centre_um: tuple[float, float]
    asymmetry_um: float
    n_input: int
    time_s: float | None = None
    view: AbstractView = Silhouette()
    source: str = ""
    sigma_given: bool = True  # False: sigma_edge_um is the nominal noise (inverse.noise.nominal_edge_noise_um)
    edge_blur_um: float = 0.0
    halves: np.ndarray | None = None  # half the two halves' normal difference at the points (units of a)

    @property
    def n_points(self) -> int:
        return int(self.r.size)

    def nodes(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The meridian at the spectral nodes theta_j = pi j / n (unit volume, centred), by
        `capjax.from_contour` (periodic spline with r odd, y even through the poles)."""
        from capjax.geometry.shapes import from_contour

        r, y, _ = from_contour(self.r, self.y, n, unit_volume=True)
        return r, y

    def deformation(self) -> float:
        """Taylor deformation D = (L - B)/(L + B) of the observed meridian (from the points)."""
        length = float(np.max(self.y) - np.min(self.y))
        breadth = 2.0 * float(np.max(self.r))
        return (length - breadth) / (length + breadth)

    def points_um(self) -> tuple[np.ndarray, np.ndarray]:
        """The meridian in µm (r, y), centred on the volume centroid."""
        return self.r * self.radius_um, self.y * self.radius_um


# a contour with more points is binned to this many before the spline (`_binned`): the meridian
# keeps at most MAX_CONTOUR_POINTS // 2 intervals (`fine` below resolves them), so the misfit stays small
MAX_CONTOUR_POINTS = 2048


def _binned(x: np.ndarray, y: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The means of `m` runs of consecutive points (lengths differing by at most one) of a closed curve."""
    starts = (np.arange(m) * x.size) // m
    counts = np.diff(np.append(starts, x.size))
    return np.add.reduceat(x, starts) / counts, np.add.reduceat(y, starts) / counts


def _arc_resample(px: np.ndarray, py: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Resample an open polyline at m + 1 points equally spaced in arc length (ends kept)."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(px), np.diff(py)))])
    t = np.linspace(0.0, s[-1], m + 1)
    return np.interp(t, s, px), np.interp(t, s, py)


def meridian_from_contour(
    contour: Contour,
    sigma_edge=None,
    axis: str | float = "major",
    n_points: int | None = None,
    dense: int = 4096,
    degenerate_tol: float = 0.01,
    view: AbstractView | str = Silhouette(),
) -> Observation:
    r"""Turn a closed side-view contour into the averaged, scaled, centred meridian.

    - `sigma_edge`: standard deviation of the edge position (µm, or a string with units),
      the noise model of the misfit.
    - `axis`: `"major"` or `"minor"` principal axis of the enclosed region, or the axis
      direction in degrees counter-clockwise from the image x axis (e.g. the known flow or
      field direction). A prolate capsule stretched along the flow: "major"; a discocyte
      seen edge-on, or a capsule compressed along its axis: "minor". When the two principal
      moments differ by less than `degenerate_tol` (near-spherical shapes) the principal
      directions are noise: a warning asks for an explicit angle.
    - `n_points`: intervals of the output meridian (default: half the input points, i.e.
      about one output point per independent edge sample of each half, at least 16).
    - `view`: which curve of the cell the contour is (`inverse.views`): `Silhouette()` (default) for
      a bright-field, phase-contrast or other transmitted-light side view, or a mask segmented from
      one; `Section()` for a mid-plane optical section (confocal, light sheet) or a traced meridian.

    The contour is interpolated by a periodic cubic spline in chord length (`dense`
    evaluation points) before it is split, so coarse contours keep their curvature. A contour
    of k > `MAX_CONTOUR_POINTS` points is first binned to that many means of k / MAX_CONTOUR_POINTS
    consecutive points, whose edge noise is sigma_edge / sqrt(k / MAX_CONTOUR_POINTS) (`sigma`;
    the centroid and axes still come from all points): time and memory stay O(k)."""
    view = view_from_name(view)
    sig = None if sigma_edge is None else parse_length("sigma_edge", sigma_edge, "um", example="0.05 um")
    x, y = contour.x_um, contour.y_um
    _, c, mom = polygon_moments(x, y)
    m = min(contour.n_points, MAX_CONTOUR_POINTS)
    if m < contour.n_points:
        x, y = _binned(x, y, m)
    evals, evecs = np.linalg.eigh(mom)  # ascending
    if isinstance(axis, str):
        if axis not in ("major", "minor"):
            raise ValueError(f"axis: must be 'major', 'minor' or an angle in degrees, got {axis!r}")
        e = evecs[:, 1] if axis == "major" else evecs[:, 0]
        if (evals[1] - evals[0]) < degenerate_tol * evals[1]:
            warnings.warn(
                f"principal moments differ by {(evals[1] - evals[0]) / evals[1]:.2%} only: the "
                f"{axis} axis is poorly defined for this nearly round contour; pass axis=<angle in degrees>",
                stacklevel=2,
            )
        angle = math.degrees(math.atan2(e[1], e[0]))
    else:
        try:
            angle = float(axis)
        except (TypeError, ValueError):
            raise ValueError(f"axis: must be 'major', 'minor' or an angle in degrees, got {axis!r}") from None
        if not math.isfinite(angle):
            raise ValueError(f"axis: the angle must be finite, got {axis!r}")
    th = math.radians(angle)
    ex = np.array([math.cos(th), math.sin(th)])
    ey = np.array([-math.sin(th), math.cos(th)])
    d = np.stack([x - c[0], y - c[1]], axis=1)
    xi, eta = d @ ex, d @ ey
    # periodic spline of the closed curve in chord length, evaluated densely
    seg = np.hypot(np.diff(np.append(xi, xi[0])), np.diff(np.append(eta, eta[0])))
    s = np.concatenate([[0.0], np.cumsum(seg)])
    sx = CubicSpline(s, np.append(xi, xi[0]), bc_type="periodic")
    sy = CubicSpline(s, np.append(eta, eta[0]), bc_type="periodic")
    u = np.linspace(0.0, s[-1], dense, endpoint=False)
    fx, fy = sx(u), sy(u)
    # crossings of the axis (eta = 0): sign changes around the closed dense curve
    sg = np.sign(fy)
    sg[sg == 0] = 1.0
    idx = np.nonzero(sg != np.roll(sg, -1))[0]
    if idx.size != 2:
        raise ValueError(
            f"{contour.source or 'contour'}: the symmetry axis at {angle:.1f} deg crosses the contour "
            f"{idx.size} times (expected 2); choose the other axis or give its angle"
        )
    cross = []
    for i in idx:
        j = (i + 1) % dense
        w = fy[i] / (fy[i] - fy[j])
        cross.append((i, fx[i] + w * (fx[j] - fx[i])))
    (i0, x0), (i1, x1) = cross
    # the two arcs between the crossings, each from the north (larger xi) to the south pole
    arc_a = (np.concatenate([[x0], fx[i0 + 1 : i1 + 1], [x1]]), np.concatenate([[0.0], fy[i0 + 1 : i1 + 1], [0.0]]))
    rest = np.concatenate([np.arange(i1 + 1, dense), np.arange(0, i0 + 1)])
    arc_b = (np.concatenate([[x1], fx[rest], [x0]]), np.concatenate([[0.0], fy[rest], [0.0]]))
    if x0 < x1:
        arc_a = (arc_a[0][::-1], arc_a[1][::-1])
    else:
        arc_b = (arc_b[0][::-1], arc_b[1][::-1])
    n_out = max(MIN_POINTS, m // 2) if n_points is None else int(n_points)
    if n_out < 8:
        raise ValueError(f"n_points: need at least 8 meridian intervals, got {n_points!r}")
    fine = 1024
    ya, ra = _arc_resample(arc_a[0], np.abs(arc_a[1]), fine)
    yb, rb = _arc_resample(arc_b[0], np.abs(arc_b[1]), fine)
    asym = float(np.sqrt(np.mean((ra - rb) ** 2 + (ya - yb) ** 2)) / 2.0)
    rm, ym = 0.5 * (ra + rb), 0.5 * (ya + yb)
    # half the two halves' difference normal to their mean: for independent halves, noise of the
    # mean's own covariance, free of any model (`noise.halves_covariance`)
    tr, ty = np.gradient(rm), np.gradient(ym)
    tn = np.maximum(np.hypot(tr, ty), 1e-300)
    half_diff = 0.5 * ((ra - rb) * ty - (ya - yb) * tr) / tn
    # volume and axial centroid of the averaged meridian (trapezoid on the fine meridian)
    vol = -np.pi * np.trapezoid(rm**2, ym)
    if not vol > 0:
        raise ValueError(f"{contour.source or 'contour'}: the averaged meridian encloses no volume")
    yc = -np.pi * np.trapezoid(rm**2 * ym, ym) / vol
    a = (3.0 * vol / (4.0 * np.pi)) ** (1.0 / 3.0)
    yo, ro = _arc_resample(ym, rm, n_out)
    ro[0] = ro[-1] = 0.0
    s_mean = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(ym), np.diff(rm)))])
    halves = np.interp(np.linspace(0.0, s_mean[-1], n_out + 1), s_mean, half_diff)
    ds = np.hypot(np.diff(ro), np.diff(yo))
    w = np.zeros(n_out + 1)
    w[:-1] += 0.5 * ds
    w[1:] += 0.5 * ds
    w *= (n_out + 1) / w.sum()
    centre = c + yc * ex
    edge = nominal_edge_noise_um(asym, float(a), contour.n_points / m) if sig is None else sig
    return Observation(
        r=ro / a,
        y=(yo - yc) / a,
        weights=w,
        sigma=float(edge / math.sqrt(2 * contour.n_points / m) / a),
        radius_um=float(a),
        sigma_edge_um=edge,
        axis_angle_deg=angle,
        centre_um=(float(centre[0]), float(centre[1])),
        asymmetry_um=asym,
        halves=halves / a,
        n_input=contour.n_points,
        time_s=contour.time_s,
        view=view,
        source=contour.source,
        sigma_given=sig is not None,
        edge_blur_um=float(contour.edge_blur_um),
    )


def read_observation(
    path_or_contour,
    sigma_edge=None,
    axis: str | float = "major",
    units: str | None = None,
    pixel_size=None,
    n_points: int | None = None,
    view: AbstractView | str = Silhouette(),
) -> Observation:
    """Read (if a path) a single contour and return its `Observation` (`meridian_from_contour`)."""
    c = path_or_contour if isinstance(path_or_contour, Contour) else read_contour(path_or_contour, units, pixel_size)
    return meridian_from_contour(c, sigma_edge, axis, n_points, view=view)
