r"""Closed side-view contours: the `Contour` type, its checks and the polygon moments.

`validate_closed_contour` refuses, each with a `ValueError` naming the problem: fewer than
`MIN_POINTS` points, NaN/inf, zero extent, repeated points, an open curve, a gap, several
separate outlines and a self-intersecting curve (`capjax.geometry.simple_curve`, O(k log k)).
`polygon_moments` gives the area, centroid and central second moments of the enclosed
region, exact for the polygon (Green's theorem on each edge), so independent of how densely
the edge is sampled.
"""

from __future__ import annotations

import dataclasses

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
