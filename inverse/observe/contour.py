r"""Closed side-view contours: the `Contour` type, its checks and the polygon moments.

`validate_closed_contour` refuses, each with a `ValueError` naming the problem: fewer than
`MIN_POINTS` points, NaN/inf, zero extent, repeated points, an open curve, a gap, several
separate outlines and a self-intersecting curve (`capjax.geometry.simple_curve`, O(k log k)).
`polygon_moments` gives the area, centroid and central second moments of the enclosed
region, exact for the polygon (Green's theorem on each edge), so independent of how densely
the edge is sampled. `touching_cells` says why one closed outline is cells touching (a waist:
convexity pockets, `convexity_pockets`, that no single cell's silhouette or section has).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from capjax.geometry.simple_curve import self_intersects

MIN_POINTS = 16


@dataclasses.dataclass(frozen=True)
class Contour:
    """A closed side-view contour in micrometres (points in order, not repeated at the end)."""

    x_um: np.ndarray
    y_um: np.ndarray
    time_s: float | None = None
    frame: int | None = None
    source: str = ""
    edge_blur_um: float = 0.0  # the image's edge blur s (`edge_blur`): the outline lies inward by kappa s^2 / 2

    @property
    def n_points(self) -> int:
        return int(self.x_um.size)


# --------------------------------------------------------------------------------------------
# validation


def _separate_outlines(p: np.ndarray, gaps: np.ndarray, limit: float) -> bool:
    """Whether the long segments `gaps` (index i: from point i to i + 1; the last index closes the
    curve) split the closed curve `p` into two or more runs of points that each close within `limit`."""
    starts = (np.roll(gaps, 1) + 1) % p.shape[0]  # the first point of the run that ends at each gap
    closes = np.hypot(*(p[gaps] - p[starts]).T) <= limit
    return gaps.size >= 2 and bool(np.all(closes)) and bool(np.all((gaps - starts) % p.shape[0] >= 2))


def validate_closed_contour(x, y, source: str = "", open_gap_factor: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """Check a closed contour and return it without a repeated closing point.

    Raises `ValueError`, naming the problem, for: mismatched lengths, fewer than 16
    points, NaN/inf, zero extent, repeated points, gaps (segments longer than `open_gap_factor`
    times the median spacing) that separate several outlines, an open curve (the gap between
    the last and the first point), a self-intersecting curve (`capjax.geometry.simple_curve`,
    O(k log k)) and a gap elsewhere (a missing part)."""
    where = f"{source}: " if source else ""
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise ValueError(f"{where}contour: x and y have different lengths ({x.size} and {y.size})")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        bad = int(np.sum(~(np.isfinite(x) & np.isfinite(y))))
        raise ValueError(f"{where}contour: {bad} point(s) are NaN or infinite")
    if x.size >= 2 and x[0] == x[-1] and y[0] == y[-1]:
        x, y = x[:-1], y[:-1]  # explicitly closed: drop the repeated first point
    if x.size < MIN_POINTS:
        raise ValueError(
            f"{where}contour: too short, {x.size} points; need at least {MIN_POINTS} around the closed side view"
        )
    p = np.stack([x, y], axis=1)
    size = max(np.ptp(x), np.ptp(y))
    if size <= 0.0:
        raise ValueError(f"{where}contour: zero extent (all points coincide)")
    seg = np.hypot(*np.diff(np.vstack([p, p[:1]]), axis=0).T)
    tiny = 1e-9 * size
    if np.any(seg[:-1] <= tiny):
        i = int(np.argmax(seg[:-1] <= tiny))
        raise ValueError(f"{where}contour: duplicate point: points {i} and {i + 1} coincide at ({x[i]:g}, {y[i]:g})")
    median = float(np.median(seg[:-1]))
    limit = open_gap_factor * median
    gaps = np.flatnonzero(seg > limit)
    if _separate_outlines(p, gaps, limit):
        raise ValueError(
            f"{where}contour: found {gaps.size} separate outlines (closed curves); one cell per frame expected: "
            "give each cell its own frame number (a 'frame' column) or its own file"
        )
    order = np.lexsort((y, x))
    same = np.hypot(np.diff(x[order]), np.diff(y[order])) <= tiny
    if np.any(same):
        j = int(np.argmax(same))
        i1, i2 = sorted((int(order[j]), int(order[j + 1])))
        raise ValueError(
            f"{where}contour: duplicate point: points {i1} and {i2} coincide at ({x[i1]:g}, {y[i1]:g}): the curve "
            "runs through it twice (it touches or crosses itself)"
        )
    if seg[-1] > limit:
        raise ValueError(
            f"{where}contour: open curve: the gap between the last and the first point ({seg[-1]:.3g}) is "
            f"{seg[-1] / median:.1f} times the median spacing; give the whole closed side view (both halves)"
        )
    if self_intersects(p, closed=True):
        raise ValueError(
            f"{where}contour: the curve intersects itself (edges cross); check the point order and the edge detection"
        )
    if gaps.size:
        i = int(gaps[np.argmax(seg[gaps])])
        raise ValueError(
            f"{where}contour: {'a gap' if gaps.size == 1 else f'{gaps.size} gaps, the largest'} in the curve "
            f"({seg[i]:.3g}, {seg[i] / median:.1f} times the median spacing) between points {i} and {i + 1}: "
            "part of the outline is missing; give the whole closed side view, evenly sampled"
        )
    return x, y


# --------------------------------------------------------------------------------------------
# polygon moments


def signed_area(x: np.ndarray, y: np.ndarray) -> float:
    """Signed area of the closed polygon (x, y) (shoelace formula): > 0 counter-clockwise."""
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def polygon_moments(x: np.ndarray, y: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Area, centroid and central second-moment matrix [[∫x'^2, ∫x'y'], [∫x'y', ∫y'^2]] of the
    region enclosed by the polygon (exact for the polygon, any orientation)."""
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    c = x * yn - xn * y
    area = 0.5 * np.sum(c)
    cx = np.sum((x + xn) * c) / (6 * area)
    cy = np.sum((y + yn) * c) / (6 * area)
    ixx = np.sum((x * x + x * xn + xn * xn) * c) / 12.0
    iyy = np.sum((y * y + y * yn + yn * yn) * c) / 12.0
    ixy = np.sum((x * yn + 2 * x * y + 2 * xn * yn + xn * y) * c) / 24.0
    s = np.sign(area)
    a = abs(area)
    m = s * np.array([[ixx, ixy], [ixy, iyy]]) - a * np.outer([cx, cy], [cx, cy])
    return a, np.array([cx, cy]), m


# --------------------------------------------------------------------------------------------
# touching cells: one connected outline that is not one cell's side view

# A convexity pocket (the region between the outline and one edge of its convex hull) counts if it is
# deeper than this fraction of the equivalent diameter d = 2 sqrt(A / pi) (and than 3 times the edge
# noise). Two equal discs of radius R whose centres are s apart leave pockets R - sqrt(R^2 - s^2/4)
# deep: 0.10-0.12 d at s = 1.5 R, 0.23-0.31 d touching (s = 2 R), measured on images of 8-25 px radius.
# Single cells' silhouettes (the Evans-Fung discocyte's edge-on, a prolate D = 0.5 capsule's) measured
# 0.003-0.02 d with 0.5 px blur and 5 % pixel noise, 0.033 d at 8 px radius; 0.09 d only at 10 % noise
# without blur beyond 1 px (`tests/test_touching_cells.py`).
POCKET_DEPTH = 0.05
# a section outline with pockets must be mirror-symmetric about the axis through them: the area of
# the outline XOR its mirror image, as a fraction of its area. Measured for one cell: Evans-Fung
# section (see the test); two touching discs of radii 1 and 0.8: about 0.33 (their pockets are also off
# the line of centres, the other candidate axis)
MIRROR_ASYMMETRY = 0.15
# dimples whose bottoms come closer than this fraction of the outline's thickness along the axis are
# two cells meeting at a neck: measured (thickness less the two pockets' depths, on the outline as
# smoothed) 0.34-0.44 for the Evans-Fung rest shape's section at 12-30 px radius (exactly 0.33:
# centre 0.207, rim 0.62 of the radius), 0.11-0.19 for two discs joined by a neck 0.2 of their radius
MIN_NECK = 0.2
# ... and larger than this fraction of the outline's area (noise and pixel staircases make narrow
# pockets: measured below 1.2 % on single cells' silhouettes; two equal discs at s = 1.5 R leave 2.7 % each)
POCKET_AREA = 0.01
# a dimple's centroid lies within this fraction of d of the symmetry axis (measured: below 0.01 d for the
# Evans-Fung section with noise); the pockets of a waist lie off it by about half the neck's width and more
ON_AXIS = 0.05


@dataclasses.dataclass(frozen=True)
class Pocket:
    """A convexity defect of a closed outline: its `depth` from the hull edge, its `area`, and its
    area centroid (`x`, `y`; on the axis for a dimple at a pole, whatever the noise on its bottom)."""

    depth: float
    area: float
    x: float
    y: float


def convexity_pockets(x: np.ndarray, y: np.ndarray) -> list[Pocket]:
    r"""The convexity defects of the closed polygon (x, y), deepest first.

    Between two consecutive vertices $h_k, h_{k+1}$ of the convex hull (`scipy.spatial.ConvexHull`,
    Qhull: Barber, Dobkin & Huhdanpaa 1996) the outline runs inside the hull edge; its depth is the
    largest distance of those outline points from the edge's line and its area that of the polygon
    they close with the edge (shoelace), its position that polygon's centroid. Edges with no outline
    point between them have none."""
    from scipy.spatial import ConvexHull

    x, y = np.asarray(x, float), np.asarray(y, float)
    n = x.size
    hull = np.sort(ConvexHull(np.stack([x, y], axis=1)).vertices)
    out = []
    for a, b in zip(hull, np.roll(hull, -1)):
        idx = np.arange(a, b + 1) if b > a else np.concatenate([np.arange(a, n), np.arange(0, b + 1)])
        if idx.size < 3:
            continue
        ex, ey = x[b] - x[a], y[b] - y[a]
        length = math.hypot(ex, ey)
        if length == 0.0:
            continue
        d = np.abs((x[idx] - x[a]) * ey - (y[idx] - y[a]) * ex) / length
        area = abs(signed_area(x[idx], y[idx]))
        if area <= 0.0:
            continue
        _, (cx, cy), _ = polygon_moments(x[idx], y[idx])
        out.append(Pocket(float(np.max(d)), area, float(cx), float(cy)))
    return sorted(out, key=lambda p: p.depth, reverse=True)


def mirror_asymmetry(x: np.ndarray, y: np.ndarray, point, direction, grid: int = 200) -> float:
    """Area of the polygon (x, y) XOR its mirror image about the line through `point` along `direction`,
    as a fraction of the polygon's area (both rasterised on a `grid` x `grid` lattice over their box)."""
    from matplotlib.path import Path

    p = np.stack([np.asarray(x, float), np.asarray(y, float)], axis=1)
    e = np.asarray(direction, float) / np.hypot(*direction)
    d = p - np.asarray(point, float)
    q = np.asarray(point, float) + 2.0 * np.outer(d @ e, e) - d  # reflected about the line
    lo, hi = np.minimum(p.min(0), q.min(0)), np.maximum(p.max(0), q.max(0))
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], grid), np.linspace(lo[1], hi[1], grid))
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    a, b = Path(p).contains_points(pts), Path(q).contains_points(pts)
    return float(np.sum(a ^ b) / max(np.sum(a), 1))


def _smoothed(x: np.ndarray, y: np.ndarray, width: float, m: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """The closed polyline resampled at `m` points equally spaced in arc length and, for `width` > 0,
    smoothed along it by a Gaussian of that standard deviation (arc length; periodic): the edge noise's
    wiggles go, a waist (a pocket as wide as the cells) stays."""
    from scipy.ndimage import gaussian_filter1d

    seg = np.hypot(np.diff(x, append=x[0]), np.diff(y, append=y[0]))
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], m, endpoint=False)
    xs, ys = np.interp(t, s, np.append(x, x[0])), np.interp(t, s, np.append(y, y[0]))
    if width > 0.0:
        sig = width / (s[-1] / m)
        xs, ys = gaussian_filter1d(xs, sig, mode="wrap"), gaussian_filter1d(ys, sig, mode="wrap")
    return xs, ys


def touching_cells(x, y, edge_noise: float = 0.0, silhouette: bool | None = None) -> str | None:
    r"""Why the closed outline (x, y) is not one cell's side view but cells touching, or None.

    One axisymmetric cell seen side-on is mirror-symmetric about its axis, and
    - as a **silhouette** (`silhouette=True`, a camera's bright-field or phase image) it is convex
      for the shapes of capsules and red cells in flows and fields: at each axial position the
      outline is the body's largest radius there, and the dimples are hidden behind the rim;
    - as a **section** (`silhouette=False`, a confocal mid-plane) it may have pockets, but only at
      its poles (a biconcave cell's dimples): centred on its symmetry axis, the outline
      mirror-symmetric about that axis, and the dimples' bottoms apart.
    Two touching cells make one outline with a waist: pockets (`convexity_pockets` of the outline
    smoothed along its arc length over 4 `edge_noise`, which takes the noise's wiggles out) deeper than
    `POCKET_DEPTH` d (d the equivalent diameter, and than 3 `edge_noise`) and larger than
    `POCKET_AREA` of the area, on either side of the neck. `silhouette=None` (the view not known)
    applies the section's test, which a silhouette passes too. Equal cells exactly side by side are,
    as an outline, the section of a deep biconcave cell: the section test passes them unless the
    neck is below `MIN_NECK` of the thickness.
    Returns the reason (one sentence, with the numbers) or None when the outline may be one cell."""
    x, y = _smoothed(np.asarray(x, float), np.asarray(y, float), 4.0 * float(edge_noise))
    area, c, mom = polygon_moments(x, y)
    d_eq = 2.0 * math.sqrt(area / math.pi)
    limit = max(POCKET_DEPTH * d_eq, 3.0 * float(edge_noise))
    deep = [p for p in convexity_pockets(x, y) if p.depth > limit and p.area > POCKET_AREA * area]
    if not deep:
        return None
    lead = (
        f"the outline has {len(deep)} concave pocket(s) (the deepest {deep[0].depth / d_eq:.0%} of its size "
        f"and {deep[0].area / area:.1%} of its area; limits {POCKET_DEPTH:.0%} and {POCKET_AREA:.1%})"
    )
    if silhouette:
        return f"{lead}: a waist that no single cell's silhouette has; two or more cells touching?"
    # a section: the pockets are dimples at the poles, centred on a symmetry axis (a principal axis)
    _, vecs = np.linalg.eigh(mom)
    off, e = min(
        ((max(abs((p.x - c[0]) * v[1] - (p.y - c[1]) * v[0]) for p in deep), v) for v in vecs.T), key=lambda t: t[0]
    )
    if len(deep) > 2 or off > ON_AXIS * d_eq:
        return (
            f"{lead}, {'more than two' if len(deep) > 2 else 'off the symmetry axis'} (a waist, not dimples at "
            "the poles): two or more cells touching?"
        )
    asym = mirror_asymmetry(x, y, c, e)
    if asym > MIRROR_ASYMMETRY:
        return (
            f"{lead}, and it is not mirror-symmetric about the axis through them ({asym:.0%} of its area "
            f"differs from its mirror image, above {MIRROR_ASYMMETRY:.0%}): two or more cells touching?"
        )
    along = (x - c[0]) * e[0] + (y - c[1]) * e[1]
    thickness = float(np.ptp(along))
    neck = thickness - sum(p.depth for p in deep)
    if len(deep) == 2 and neck < MIN_NECK * thickness:
        return (
            f"{lead}, whose bottoms are {neck / thickness:.0%} of its thickness apart (below {MIN_NECK:.0%}): "
            "two cells meeting at a neck, not one cell's dimples"
        )
    return None
