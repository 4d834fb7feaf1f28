r"""The outline's sub-pixel position from the camera's model of the edge, not from two pixels.

Marching squares places the outline where the straight line between two neighbouring pixel values
crosses the level. Across a blurred edge the intensity is not linear, so that crossing is off by an
amount that depends on where the edge falls between pixel centres: *pixel locking*. It does not
average out over a cell's outline, because the extremities that set its length and breadth lie along
the pixel rows and columns. Measured on the extensional RBC example rendered at 0.34 µm/px (a 0.2 µm
PSF) at 12 sub-pixel positions of the same noise-free cell: the outline's error along the
deformation's mode (the cos 2φ harmonic of its distance from the true silhouette) scatters by
0.0064 px, as much as the 1 % pixel noise makes it scatter at one position (0.0062 px).

`refine_outline` moves each vertex of the outline along its normal to the least-squares position of
the edge that the pixels about it show. Each vertex $v$ with unit outward normal $n$ and curvature
$\kappa$ (the circle $u=d+b\tau+c(\tau^2+u^2)$ through its neighbours) has the pixels within
`WINDOW_PX` along the outline and within the profile's band across it; the edge there is the circle
of curvature $\kappa$ through $v+h\,n$, and the pixel values are modelled by the blurred step of `edge_blur`,

$$I_p=I_b+(I_c-I_b)\,\Phi\!\left(-\frac{d_p(h)}{s}\right),\qquad
d_p(h)=\frac{\kappa(\tau_p^2+u_p^2)+2u_p}{1+\sqrt{\kappa^2\tau_p^2+(1+\kappa u_p)^2}},\quad u_p=(p-v)\cdot n-h,$$

($d_p$ the signed distance of the pixel centre from that circle, $\tau_p$ its position along the
outline), weighted by $\exp(-\tau_p^2/2w^2)$ so that the estimate moves smoothly with the edge; $h$
by Gauss–Newton, all vertices at once. The model's iso-line at the half level is the curved edge's,
$\kappa s^2/2$ inside the true edge to first order (`edge_blur`'s doc), so the misfit's edge-blur
correction (`inverse.views`) applies unchanged.

Measured as above: at 0.34 µm/px the scatter over positions falls from 0.0064 to 0.0029 px, and that
from the noise from 0.0062 to 0.0056 px; at 0.1 µm/px (a 1.5 px PSF) from 0.0021 to 0.0016 px and from
0.0039 to 0.0027 px (the fit uses all the pixels across the edge, not two). On discs rendered as a
camera records them (tests/test_edge_blur.py) the outline is within 0.003 px rms of a circle where
marching squares is off by 0.016-0.029 px, and on discs of 3-6 px radius its mean radius is the exact
50 % radius of the blur to 0.001 px. Over 30 draws of the RBC at 0.34 µm/px (`benchmarks/rbc_fit_study.py`)
the rms error of ln E_s falls from 0.32 % to 0.21 %.
"""

from __future__ import annotations

import numpy as np

from .edge_blur import EdgeBlur

WINDOW_PX = 1.0  # the Gaussian weight's width along the outline (px)
CURVATURE_SPAN_PX = 2.5  # the neighbours (arc length, px either side) the local circle is fitted to
ITERATIONS = 6
MAX_STEP_PX = 0.5


def _frames(x: np.ndarray, y: np.ndarray, span: float):
    """Unit outward normals and curvatures (1/px, positive where convex) of the closed polyline
    (x, y), either orientation, from the circle fitted to the vertices within `span` of arc either
    side of each."""
    m = x.size
    seg = np.hypot(np.diff(x, append=x[0]), np.diff(y, append=y[0]))
    spacing = float(np.median(seg))
    k = int(max(2, np.ceil(span / max(spacing, 1e-3))))
    k = min(k, (m - 1) // 2)
    shifts = np.arange(-k, k + 1)
    idx = (np.arange(m)[:, None] + shifts[None, :]) % m
    tx, ty = np.roll(x, -1) - np.roll(x, 1), np.roll(y, -1) - np.roll(y, 1)
    norm = np.hypot(tx, ty)
    tx, ty = tx / norm, ty / norm
    # outward: (t_y, -t_x) on a counter-clockwise polyline (positive signed area), (-t_y, t_x) clockwise
    sign = 1.0 if np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)) > 0 else -1.0
    nx, ny = sign * ty, -sign * tx
    dx, dy = x[idx] - x[:, None], y[idx] - y[:, None]
    tau = dx * tx[:, None] + dy * ty[:, None]
    u = dx * nx[:, None] + dy * ny[:, None]
    w = np.exp(-0.5 * (tau / span) ** 2)
    # the circle u = d + b tau + c (tau^2 + u^2) through the neighbours (weighted least squares per
    # vertex): exact on a circle of any curvature, a line where c = 0 (a quadratic in tau alone
    # overestimates the curvature of a 4 px circle by 5-10 % over +-2.5 px, and biases h by ~0.01 px)
    a_mat = np.stack([np.ones_like(tau), tau, tau**2 + u**2], axis=-1) * np.sqrt(w)[..., None]
    ata = np.einsum("mki,mkj->mij", a_mat, a_mat)
    atb = np.einsum("mki,mk->mi", a_mat, u * np.sqrt(w))
    coef = np.linalg.solve(ata, atb[..., None])[..., 0]
    d, b, c = coef[:, 0], coef[:, 1], coef[:, 2]
    kappa = -2.0 * c / np.sqrt(np.maximum(1.0 + b**2 - 4.0 * c * d, 1e-12))
    # the normal of the fitted circle at tau = 0 (its slope b turns it)
    gx, gy = nx - b * tx, ny - b * ty
    g = np.hypot(gx, gy)
    return gx / g, gy / g, kappa


def _uniform(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The closed polyline resampled at equal arc length, about as densely as it was (its median
    spacing, within [0.5, 1] px): marching squares puts vertices as close as 1e-3 px where the level
    passes near a pixel centre, and two vertices that close have no well-defined normal."""
    seg = np.hypot(np.diff(x, append=x[0]), np.diff(y, append=y[0]))
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    spacing = float(np.clip(np.median(seg), 0.5, 1.0))
    count = max(int(round(arc[-1] / spacing)), 16)
    at = np.arange(count) * (arc[-1] / count)
    return np.interp(at, arc, np.append(x, x[0])), np.interp(at, arc, np.append(y, y[0]))


def refine_outline(img: np.ndarray, x_px, y_px, profile: EdgeBlur) -> tuple[np.ndarray, np.ndarray] | None:
    r"""The outline `(x_px, y_px)` (column, row; pixel (i, j) centred at (j, i); a closed polyline of
    the cell's edge in `img`, as `images._object_contour_px` gives it) moved vertex by vertex along its
    normal to the edge position that the blurred-step model `profile` fits best to the pixels about it
    (module doc), after resampling it at equal arc length (`_uniform`). Returns the moved (x, y) in px,
    or None where the moved outline crosses itself: an edge rough on the scale of the window (a
    jittered or ragged edge), which the model of a smooth curved edge does not describe."""
    import shapely
    from scipy.special import ndtr

    x, y = _uniform(np.asarray(x_px, dtype=float), np.asarray(y_px, dtype=float))
    rows, cols = img.shape
    s = max(profile.width_px, 0.3)
    band = 3.0 * s + 1.0
    reach = int(np.ceil(max(band, 3.0 * WINDOW_PX))) + 1
    dj, di = np.meshgrid(np.arange(-reach, reach + 1), np.arange(-reach, reach + 1))
    dj, di = dj.ravel(), di.ravel()
    contrast = profile.cell - profile.background
    for _ in range(2):  # the frames from the moved outline the second time
        nx, ny, kappa = _frames(x, y, CURVATURE_SPAN_PX)
        kappa = np.clip(kappa, -0.5 / band, 1.0 / s)
        j = np.rint(x)[:, None].astype(int) + dj[None, :]
        i = np.rint(y)[:, None].astype(int) + di[None, :]
        inside = (i >= 0) & (i < rows) & (j >= 0) & (j < cols)
        vals = img[np.clip(i, 0, rows - 1), np.clip(j, 0, cols - 1)]
        px, py = j - x[:, None], i - y[:, None]
        tau = -px * ny[:, None] + py * nx[:, None]
        u0 = px * nx[:, None] + py * ny[:, None]
        weight = np.exp(-0.5 * (tau / WINDOW_PX) ** 2) * inside * (np.abs(u0) <= band + 1.0)
        h = np.zeros(x.size)
        k = kappa[:, None]
        for _ in range(ITERATIONS):
            u = u0 - h[:, None]
            root = np.sqrt((k * tau) ** 2 + (1.0 + k * u) ** 2)
            d = (k * (tau**2 + u**2) + 2.0 * u) / (1.0 + root)
            dd_du = (1.0 + k * u) / root
            z = -d / s
            model = profile.background + contrast * ndtr(z)
            # d model / d h = contrast phi(z) (-1/s) dd/du (-1)
            jac = contrast * np.exp(-0.5 * z**2) / np.sqrt(2.0 * np.pi) / s * dd_du
            res = vals - model
            den = np.sum(weight * jac**2, axis=1)
            step = np.sum(weight * jac * res, axis=1) / np.maximum(den, 1e-300)
            h = h + np.clip(step, -MAX_STEP_PX, MAX_STEP_PX)
        h = np.where(np.isfinite(h), np.clip(h, -1.0, 1.0), 0.0)
        x, y = x + h * nx, y + h * ny
        if not shapely.LinearRing(np.column_stack([x, y])).is_simple:
            return None
    return x, y


__all__ = ["refine_outline"]
