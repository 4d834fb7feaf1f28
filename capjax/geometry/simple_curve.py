"""Is a polyline or a polygon a simple curve? One O(k log k) test for the contours read from files:
the open meridians of `from_contour` and the closed side views of `inverse.observe`.

GEOS's simplicity test (through shapely) nodes the segments with a sweep line over monotone
chains and robust (double-double) orientation predicates, so it handles millions of points where a pairwise
test of all segments would take days.
"""

from __future__ import annotations

import numpy as np


def self_intersects(points: np.ndarray, *, closed: bool) -> bool:
    """True if the polyline `points` (k x 2, finite) crosses or touches itself.

    Adjacent segments meeting at their shared vertex are fine, and so are repeated consecutive
    points (the callers refuse those by name first). `closed`: a polygon, its last point joined
    to the first (not repeated at the end); otherwise an open polyline (an end touching another
    segment counts)."""
    import shapely  # here, not at `import capjax`

    p = np.asarray(points, dtype=np.float64)
    curve = shapely.linearrings(p) if closed else shapely.linestrings(p)
    return not bool(shapely.is_simple(curve))


__all__ = ["self_intersects"]
