r"""The blur of an image's edge, measured from the image: what moves a curved 50 % outline inward.

A camera records the cell's indicator blurred by the optics' point-spread function and averaged over
each pixel. The outline `contour_from_image` returns is the iso-line half-way between the cell's and
the background's intensities. For a straight edge it is the edge; on an edge of curvature
$\kappa$ (positive where convex) blurred by a kernel of variance $s^2$ per axis it lies inward by

$$\delta=\tfrac12\,\kappa\,s^2+O(\kappa^3s^4)$$

(expand $I(d)=\mathrm E_{t,n}\,\mathbf 1[n<-d-\kappa t^2/2]$ to first order in $\kappa$ and set
$I=\tfrac12$; Verbeek & van Vliet, *On the location error of curved edges in low-pass filtered 2-D
and 3-D images*, IEEE PAMI 16 (1994) 726–733). At a red cell's rim ($\kappa\approx2\,\mu$m$^{-1}$) a
0.15 µm PSF moves the outline by 23 nm, several standard errors of a fitted modulus
(`inverse.views` puts this shift into the model).

`edge_blur` measures $s$ from the image itself: the intensities of the pixels within a band about
the outline, against their signed distance $d$ to it (positive outside), are fitted by the blurred
step

$$I(d)=I_b+(I_c-I_b)\,\Phi\!\left(-\frac{d-d_0}{s}\right)$$

(least squares in $I_b, I_c, d_0, s$). The pixel values are samples of the blurred image averaged
over each pixel, so $s^2$ is the PSF's variance plus the pixel's $1/12\,\mathrm{px}^2$: the blur of
what the iso-line is traced on. A profile that is not a blurred step (a phase-contrast halo, a
refractive rim) shows as a large rms misfit and is reported.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

# the band of pixels fitted: |d| <= BAND_WIDTHS s + BAND_PAD px about the outline
BAND_WIDTHS = 4.0
BAND_PAD = 1.5
# a profile whose rms misfit exceeds this fraction of the contrast is not a blurred step
PROFILE_MISFIT_LIMIT = 0.1


@dataclasses.dataclass(frozen=True)
class EdgeBlur:
    """The fitted edge profile: `width_px` ($s$), its standard error, the offset $d_0$ of the profile's
    centre from the outline (px), the plateaus $I_c$ (`cell`) and $I_b$ (`background`), the rms misfit
    as a fraction of the contrast, and the pixels used."""

    width_px: float
    width_se_px: float
    offset_px: float
    cell: float
    background: float
    misfit: float
    pixels: int

    @property
    def is_step(self) -> bool:
        """Whether the profile is a blurred step (rms misfit within `PROFILE_MISFIT_LIMIT` of the contrast)."""
        return self.misfit <= PROFILE_MISFIT_LIMIT


def signed_distance_px(x_px: np.ndarray, y_px: np.ndarray, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """Signed distance (px, positive outside) of the points (px, py) from the closed polyline (x_px, y_px)."""
    import shapely

    ring = shapely.LinearRing(np.column_stack([x_px, y_px]))
    poly = shapely.Polygon(ring)
    dist = shapely.distance(ring, shapely.points(px, py))
    return np.where(shapely.contains_xy(poly, px, py), -dist, dist)


def edge_blur(img: np.ndarray, x_px, y_px, cell: float, back: float, iterations: int = 3) -> EdgeBlur:
    r"""The width $s$ (px) of the blurred step that the image `img` shows across the closed outline
    `(x_px, y_px)` (column, row; pixel (i, j) centred at (j, i)), from the cell's and background's
    intensities `cell`, `back` as a start (module doc). The band is re-chosen from the width
    `iterations` times; it is kept inside a third of the cell's inscribed radius."""
    from scipy.optimize import least_squares
    from scipy.special import ndtr

    x_px, y_px = np.asarray(x_px, dtype=float), np.asarray(y_px, dtype=float)
    rows, cols = img.shape
    area = 0.5 * abs(np.dot(x_px, np.roll(y_px, -1)) - np.dot(y_px, np.roll(x_px, -1)))
    reach = max(2.0, math.sqrt(area / math.pi) / 3.0)  # a third of the equivalent radius
    j0, j1 = max(int(np.floor(x_px.min() - 12)), 0), min(int(np.ceil(x_px.max() + 12)), cols - 1)
    i0, i1 = max(int(np.floor(y_px.min() - 12)), 0), min(int(np.ceil(y_px.max() + 12)), rows - 1)
    jj, ii = np.meshgrid(np.arange(j0, j1 + 1), np.arange(i0, i1 + 1))
    d_all = signed_distance_px(x_px, y_px, jj.ravel().astype(float), ii.ravel().astype(float))
    v_all = img[i0 : i1 + 1, j0 : j1 + 1].ravel()
    p = np.array([back, cell, 0.0, 1.0])
    fit = None
    for _ in range(iterations):
        band = min(BAND_WIDTHS * abs(p[3]) + BAND_PAD, reach)
        keep = np.abs(d_all) <= band
        d, v = d_all[keep], v_all[keep]

        def residual(q, d=d, v=v):
            return q[0] + (q[1] - q[0]) * ndtr(-(d - q[2]) / q[3]) - v

        fit = least_squares(residual, p, bounds=([-np.inf, -np.inf, -band, 1e-3], [np.inf, np.inf, band, band]))
        p = fit.x
    assert fit is not None
    contrast = abs(p[1] - p[0])
    rms = float(np.sqrt(np.mean(fit.fun**2)))
    m = fit.fun.size
    try:
        cov = np.linalg.inv(fit.jac.T @ fit.jac) * (rms**2) * m / max(m - 4, 1)
        se = float(np.sqrt(max(cov[3, 3], 0.0)))
    except np.linalg.LinAlgError:
        se = float("inf")
    return EdgeBlur(
        width_px=float(p[3]),
        width_se_px=se,
        offset_px=float(p[2]),
        cell=float(p[1]),
        background=float(p[0]),
        misfit=float(rms / contrast) if contrast > 0 else float("inf"),
        pixels=int(m),
    )


__all__ = ["BAND_PAD", "BAND_WIDTHS", "EdgeBlur", "PROFILE_MISFIT_LIMIT", "edge_blur", "signed_distance_px"]
