r"""Synthetic observations of simulated capsules (side-view contours and microscope images), for
recovery studies, examples and tests.

`synthetic_contour` traces a simulated meridian (r, y in units of a, at the spectral nodes) as
the closed side-view contour (µm) an edge detector would return, with Gaussian noise normal to
the curve. `synthetic_image` turns such a meridian into the grey-level side view a camera would
record, in four steps:

1. **Edge jitter.** The exact side-view outline (`synthetic_contour`, traced densely
   from the spectral interpolant) is displaced along its normal by a random field: independent
   Gaussian values of standard deviation `edge_jitter_px` at knots spaced `jitter_spacing_px`
   along the arc, linearly interpolated between them (a model of membrane flicker and of the
   segmentation's own uncertainty).
2. **Area-fraction rasterisation** (exact anti-aliasing in x, supersampled in y): for each of
   `supersample` sub-rows per pixel row the interior intervals of the polygon are found from
   its edge crossings (even-odd rule), and each pixel receives the exact covered length of
   its width; the mean over the sub-rows is the covered area fraction (error
   O(1/supersample^2) per pixel for a smooth edge, midpoint rule).
3. **Optics.** Convolution with a Gaussian point-spread function of standard deviation
   `blur_um` (`scipy.ndimage.gaussian_filter`); intensities `background + contrast * fraction`.
4. **Camera.** White Gaussian pixel noise of standard deviation `pixel_noise` (in units of the
   contrast).

Pixel (row i, column j) is centred at (x, y) = (j, i) * `pixel_size_um` (the convention of
`inverse.observe.contour_from_image`). `edge_noise_px` reports the nominal total edge noise: the jitter
and the pixel-noise part (first-order propagation through marching squares,
`pixel_noise_edge_px`) added in quadrature.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np
from scipy.ndimage import gaussian_filter

from capjax.geometry import spectral
from capjax.lengths import parse_length

from . import silhouette
from .curve import meridian_coefficients, meridian_curve
from .views import AbstractView, Silhouette, view_from_name

if TYPE_CHECKING:  # inverse.observe re-exports synthetic_contour: import it at run time only where used
    from .observe import Contour


@dataclasses.dataclass(frozen=True)
class SyntheticImage:
    """A synthetic side view: the noisy `image`, the noise-free `clean` image (same optics) and
    the exact outline `truth_um` (x, y in µm), with the parameters that made them."""

    image: np.ndarray
    clean: np.ndarray
    truth_um: tuple[np.ndarray, np.ndarray]
    pixel_size_um: float
    radius_um: float
    axis_angle_deg: float
    centre_um: tuple[float, float]
    blur_um: float
    edge_jitter_px: float
    pixel_noise: float
    pixel_noise_edge_px: float

    @property
    def edge_noise_px(self) -> float:
        """Nominal standard deviation of the extracted edge normal to itself (pixels)."""
        return math.hypot(self.edge_jitter_px, self.pixel_noise_edge_px)

    @property
    def edge_noise_um(self) -> float:
        return self.edge_noise_px * self.pixel_size_um


def synthetic_contour(
    r_nodes,
    y_nodes,
    n_points: int,
    radius_um: float = 4.0,
    angle_deg: float = 0.0,
    centre_um: Sequence[float] = (0.0, 0.0),
    noise_um: float = 0.0,
    seed: int | None = 0,
    phase: float = 0.37,
    view: AbstractView | str = Silhouette(),
) -> tuple[np.ndarray, np.ndarray]:
    """A closed side-view contour (x, y in µm) of the meridian given at spectral nodes.

    The spectral interpolant of `(r_nodes, y_nodes)` (units of a) is traced over both
    halves (theta in [0, 2 pi), r odd, y even) at `n_points` points equally spaced in
    theta, starting at `phase` (so no point need sit on a pole), scaled by `radius_um`,
    rotated so that the symmetry axis points at `angle_deg`, shifted to `centre_um`, and
    given Gaussian noise of `noise_um` normal to the curve.

    `view` (`inverse.views`): `Silhouette()` (default, what a camera records) replaces the angles
    before the highest point theta_t (after the lowest, theta_b) by the caps that hide a dimple,
    r = r(theta_t) theta / theta_t at y = y(theta_t) (`inverse.silhouette`); a convex shape, and
    `Section()`, trace the meridian itself."""
    view = view_from_name(view)
    t = phase + 2.0 * np.pi * np.arange(n_points) / n_points
    rn, yn, tj = jnp.asarray(r_nodes, dtype=jnp.float64), jnp.asarray(y_nodes, dtype=jnp.float64), jnp.asarray(t)
    rr = np.asarray(spectral.evaluate(rn, spectral.ODD, tj))
    yy = np.asarray(spectral.evaluate(yn, spectral.EVEN, tj))
    dr = np.asarray(spectral.evaluate(spectral.derivative(rn, spectral.ODD), spectral.EVEN, tj))
    dy = np.asarray(spectral.evaluate(spectral.derivative(yn, spectral.EVEN), spectral.ODD, tj))
    if isinstance(view, Silhouette):
        rr, yy, dr, dy = _with_caps(rn, yn, t, rr, yy, dr, dy)
    nrm = np.hypot(dr, dy)
    nr, ny = -dy / nrm, dr / nrm
    rng = np.random.default_rng(seed)
    k = rng.standard_normal(n_points) * noise_um / radius_um if noise_um else 0.0
    rr, yy = rr + k * nr, yy + k * ny
    th = math.radians(angle_deg)
    # axial coordinate along (cos, sin), transverse along (-sin, cos)
    x = radius_um * (yy * math.cos(th) - rr * math.sin(th)) + centre_um[0]
    y = radius_um * (yy * math.sin(th) + rr * math.cos(th)) + centre_um[1]
    return x, y


def _with_caps(rn, yn, t, rr, yy, dr, dy):
    """The traced meridian (both halves, angles `t`) with the parts a silhouette hides replaced by its caps."""
    b, a = meridian_coefficients(rn, yn)
    top, bottom = (float(x) for x in silhouette.extremes(a))
    (re, ye), _, _ = meridian_curve(b, a, jnp.asarray([top, bottom]))
    (rt, rb), (yt, yb) = np.asarray(re), np.asarray(ye)
    phi = np.mod(t, 2.0 * np.pi)
    half = np.where(phi <= np.pi, 1.0, -1.0)  # r is odd: the second half is the mirror image
    th = np.where(phi <= np.pi, phi, 2.0 * np.pi - phi)
    rr, yy, dr, dy = (np.array(v, dtype=float) for v in (rr, yy, dr, dy))
    on_top, on_bottom = th < top, th > bottom  # empty for a convex pole (top = 0, bottom = pi)
    if on_top.any():
        rr[on_top] = half[on_top] * rt * th[on_top] / top
        yy[on_top], dr[on_top], dy[on_top] = yt, rt / top, 0.0
    if on_bottom.any():
        rr[on_bottom] = half[on_bottom] * rb * (np.pi - th[on_bottom]) / (np.pi - bottom)
        yy[on_bottom], dr[on_bottom], dy[on_bottom] = yb, -rb / (np.pi - bottom), 0.0
    return rr, yy, dr, dy


def _normals(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit normals (outward for a counter-clockwise curve) and arc-length spacing of a closed polyline."""
    tx, ty = np.roll(x, -1) - np.roll(x, 1), np.roll(y, -1) - np.roll(y, 1)
    t = np.hypot(tx, ty)
    ds = np.hypot(np.roll(x, -1) - x, np.roll(y, -1) - y)
    return ty / t, -tx / t, ds


def jitter_outline(x, y, sigma, spacing, rng) -> tuple[np.ndarray, np.ndarray]:
    """Displace a closed polyline along its normal by a knot-interpolated Gaussian field
    (standard deviation `sigma`, independent knots every `spacing` of arc length; same units as x, y)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if sigma == 0.0:
        return x, y
    nx, ny, ds = _normals(x, y)
    s = np.concatenate([[0.0], np.cumsum(ds)])
    n_knots = max(4, int(round(s[-1] / spacing)))
    knots = np.linspace(0.0, s[-1], n_knots + 1)
    v = rng.standard_normal(n_knots)
    d = np.interp(s[:-1], knots, np.append(v, v[0])) * sigma
    return x + d * nx, y + d * ny


def area_fraction(x_px, y_px, shape: tuple[int, int], supersample: int = 16) -> np.ndarray:
    r"""Fraction of each pixel covered by the polygon (x_px, y_px) (pixel centres at integers).

    Scan-line rasterisation: at `supersample` sub-rows per pixel row (midpoint rule in y) the
    polygon's crossings are sorted into interior intervals (even-odd rule), and each column
    gets the exact length of [j - 1/2, j + 1/2] they cover, through the cumulative covered
    length F(x) = sum_k clip(x - a_k, 0, b_k - a_k)."""
    h, w = shape
    x0, y0 = np.asarray(x_px, float), np.asarray(y_px, float)
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    edges = np.arange(w + 1) - 0.5
    out = np.zeros((h, w))
    sub = (np.arange(supersample) + 0.5) / supersample - 0.5
    for i in range(h):
        for dy in sub:
            yy = i + dy
            hit = (y0 <= yy) != (y1 <= yy)
            if not np.any(hit):
                continue
            xs = np.sort(x0[hit] + (yy - y0[hit]) * (x1[hit] - x0[hit]) / (y1[hit] - y0[hit]))
            a, b = xs[0::2], xs[1::2]
            cover = np.clip(edges[:, None] - a[None, :], 0.0, (b - a)[None, :]).sum(axis=1)
            out[i] += np.diff(cover)
    return out / supersample


def pixel_noise_edge_px(clean: np.ndarray, level: float, pixel_noise_abs: float) -> float:
    r"""Edge noise (px, rms normal to the edge) that white pixel noise of standard deviation
    `pixel_noise_abs` causes in the marching-squares iso-line of `clean` at `level`, to first order.

    A crossing on a grid side between pixels with values I0, I1 sits at t = (level - I0)/(I1 - I0);
    pixel noise n0, n1 moves it by ((1 - t) n0 + t n1)/(I1 - I0) along the side, i.e. by that
    times |n . e| normal to the edge (n the edge normal, e the side's direction): variance
    sigma^2 ((1 - t)^2 + t^2) (n . e)^2 / (I1 - I0)^2, averaged over the crossings."""
    from skimage import measure

    if pixel_noise_abs == 0.0:
        return 0.0
    curves = measure.find_contours(clean, level)
    c = max(curves, key=len)
    row, col = c[:-1, 0], c[:-1, 1]
    nx, ny, _ = _normals(col, row)
    on_row = np.abs(row - np.round(row)) < 1e-9  # crossing on a horizontal side: interpolated along x
    i = np.where(on_row, np.round(row), np.floor(row)).astype(int)
    j = np.where(on_row, np.floor(col), np.round(col)).astype(int)
    i1 = np.where(on_row, i, np.minimum(i + 1, clean.shape[0] - 1))
    j1 = np.where(on_row, np.minimum(j + 1, clean.shape[1] - 1), j)
    t = np.where(on_row, col - j, row - i)
    di = clean[i1, j1] - clean[i, j]
    proj = np.where(on_row, np.abs(nx), np.abs(ny))
    var = ((1 - t) ** 2 + t**2) * proj**2 / np.maximum(di**2, 1e-30)
    return float(pixel_noise_abs * math.sqrt(np.mean(var)))


def synthetic_image(
    r_nodes,
    y_nodes,
    radius_um: float,
    pixel_size_um: float,
    *,
    angle_deg: float = 0.0,
    offset_um: Sequence[float] = (0.0, 0.0),
    blur_um: float = 0.1,
    edge_jitter_px: float = 0.5,
    jitter_spacing_px: float = 1.0,
    pixel_noise: float = 0.02,
    contrast: float = 1.0,
    background: float = 0.0,
    margin_um: float = 2.0,
    supersample: int = 16,
    n_trace: int = 4096,
    seed: int | None = 0,
    view: AbstractView | str = Silhouette(),
) -> SyntheticImage:
    """Grey-level side view of the meridian (r, y) (units of a) of a cell of equivalent radius
    `radius_um`, with its symmetry axis at `angle_deg` and its centre `offset_um` from the image
    centre; see the module docstring for the steps and the noise parameters. `view`: the outline
    imaged (`synthetic_contour`; a camera records the silhouette)."""
    px = parse_length("pixel_size_um", pixel_size_um, "um", per_pixel=True)
    if not (math.isfinite(radius_um) and radius_um > 0):
        raise ValueError(f"radius_um: must be finite and > 0, got {radius_um!r}")
    for name, v in (("blur_um", blur_um), ("edge_jitter_px", edge_jitter_px), ("pixel_noise", pixel_noise)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{name}: must be finite and >= 0, got {v!r}")
    rng = np.random.default_rng(seed)
    xu, yu = synthetic_contour(r_nodes, y_nodes, n_trace, radius_um, angle_deg, (0.0, 0.0), 0.0, view=view)
    half = max(np.max(np.abs(xu)), np.max(np.abs(yu))) + margin_um
    n = int(math.ceil(2.0 * half / px)) + 1
    centre = ((n - 1) / 2.0 * px + offset_um[0], (n - 1) / 2.0 * px + offset_um[1])
    xt, yt = xu + centre[0], yu + centre[1]
    xj, yj = jitter_outline(xt / px, yt / px, edge_jitter_px, jitter_spacing_px, rng)
    frac = area_fraction(xj, yj, (n, n), supersample)
    frac_clean = area_fraction(xt / px, yt / px, (n, n), supersample) if edge_jitter_px else frac
    s = blur_um / px
    if s > 0:
        frac, frac_clean = gaussian_filter(frac, s, mode="nearest"), gaussian_filter(frac_clean, s, mode="nearest")
    clean = background + contrast * frac_clean
    noisy = background + contrast * frac
    sig_abs = pixel_noise * abs(contrast)
    noisy = noisy + sig_abs * rng.standard_normal(noisy.shape)
    edge_px = pixel_noise_edge_px(clean, background + 0.5 * contrast, sig_abs)
    return SyntheticImage(
        image=noisy,
        clean=clean,
        truth_um=(xt, yt),
        pixel_size_um=px,
        radius_um=float(radius_um),
        axis_angle_deg=float(angle_deg),
        centre_um=(float(centre[0]), float(centre[1])),
        blur_um=float(blur_um),
        edge_jitter_px=float(edge_jitter_px),
        pixel_noise=float(pixel_noise),
        pixel_noise_edge_px=edge_px,
    )


def outline_distance_px(contour: Contour, truth_um: tuple[np.ndarray, np.ndarray], pixel_size_um: float) -> np.ndarray:
    """Unsigned distance (px) from each point of an extracted contour to the exact outline
    (a densely traced polyline; nearest vertex, refined on the two adjacent segments)."""
    px = float(pixel_size_um)
    tx, ty = np.asarray(truth_um[0]) / px, np.asarray(truth_um[1]) / px
    cx, cy = contour.x_um / px, contour.y_um / px
    ax, ay = tx, ty
    bx, by = np.roll(tx, -1), np.roll(ty, -1)
    d = np.empty(cx.size)
    for k in range(cx.size):
        vx, vy = bx - ax, by - ay
        t = np.clip(((cx[k] - ax) * vx + (cy[k] - ay) * vy) / (vx * vx + vy * vy), 0.0, 1.0)
        d[k] = np.min(np.hypot(ax + t * vx - cx[k], ay + t * vy - cy[k]))
    return d


def calibrate_jitter(
    r_nodes,
    y_nodes,
    radius_um: float,
    pixel_size_um: float,
    edge_noise_px: float,
    *,
    draws: int = 4,
    seed: int = 10_000,
    **kw,
) -> tuple[float, float]:
    r"""The `edge_jitter_px` for which the extracted outline's rms distance from the exact one is
    `edge_noise_px`, and the noise-free extraction error (px, rms).

    The rasterisation, the blur and the knot interpolation average the jitter (at 0.1 µm/px
    with a 0.1 µm blur only about 40 % of it survives), so the jitter is scaled to the target:
    in the linear regime the realised variance is e0^2 + p^2 + k^2 j^2 (e0 the deterministic
    extraction error, p the pixel-noise part, j the jitter), and k is measured at j = 1 over
    `draws` images (other seeds than the study's). `kw`: the other arguments of `synthetic_image`.

    The outline is marching squares' (`contour_from_image(edge_blur=0)`): a jittered edge is ragged
    on the pixel scale, below the optics' resolution, which the edge model of a smooth blurred edge
    (`observe.edge_locator`) does not describe; extract the study's outlines the same way."""
    from .observe import contour_from_image

    def rms(j, s):
        im = synthetic_image(r_nodes, y_nodes, radius_um, pixel_size_um, edge_jitter_px=j, seed=s, **kw)
        c = contour_from_image(im.image, pixel_size_um, edge_blur=0)
        return float(np.mean(outline_distance_px(c, im.truth_um, pixel_size_um) ** 2))

    kw0 = {**kw, "pixel_noise": 0.0}
    im0 = synthetic_image(r_nodes, y_nodes, radius_um, pixel_size_um, edge_jitter_px=0.0, seed=seed, **kw0)
    c0 = contour_from_image(im0.image, pixel_size_um, edge_blur=0)
    e0 = float(np.sqrt(np.mean(outline_distance_px(c0, im0.truth_um, pixel_size_um) ** 2)))
    base = np.mean([rms(0.0, seed + k) for k in range(draws)])
    one = np.mean([rms(1.0, seed + k) for k in range(draws)])
    k2 = max(one - base, 1e-12)
    need = edge_noise_px**2 - base
    if need <= 0:
        raise ValueError(
            f"edge_noise_px: {edge_noise_px} px is below the noise without jitter ({math.sqrt(base):.3g} px)"
        )
    return float(math.sqrt(need / k2)), e0
