r"""Observed shapes: contour files -> validated closed contours -> axisymmetric meridians.

An observation of an axisymmetric capsule is a *side view*: a closed curve in the image
plane that contains the symmetry axis (both halves of the meridian). This module

1. reads it (`read_contours`, `read_contour`, `contour_from_arrays`): columns `x, y` in a
   length unit, or in pixels with a pixel size, optionally with a `frame` and/or `time`
   column; the unit must be stated (argument, `# units:` comment or column names such as
   `x_um`), never guessed;
2. validates it (`validate_closed_contour`): at least 16 points, finite, no repeated
   points, closed, not self-intersecting; each failure is a `ValueError` naming the problem;
3. turns it into a meridian (`meridian_from_contour`): area centroid and principal axes of
   the enclosed region (exact polygon moments, so independent of how densely the edge is
   sampled), the symmetry axis chosen as the major or minor principal axis or given as an
   angle, the curve split where the axis crosses it into its two halves, both halves
   resampled at the same normalised arc length and averaged, and the result scaled by its
   own equivalent radius $a=(3V/4\pi)^{1/3}$ and centred on its volume centroid: the
   simulation's length unit and axial gauge.

The `Observation` it returns holds the averaged meridian from north to south pole (r >= 0)
in units of $a$, arc-length weights and the edge noise in units of $a$; `Observation.nodes(n)`
gives it at the spectral nodes $\theta_j=\pi j/n$ with the right parity (r odd, y even), e.g.
to use an observed rest shape. `synthetic_contour` does the reverse (a simulated meridian ->
a noisy side-view contour in µm) for examples and tests.
"""

from __future__ import annotations

import dataclasses
import io
import math
import os
import re
import warnings
from collections.abc import Sequence

import numpy as np
from scipy.interpolate import CubicSpline

MIN_POINTS = 16
_LENGTH_ALIASES = {"um": "um", "µm": "um", "μm": "um", "micron": "um", "microns": "um", "micrometer": "um",
                   "micrometre": "um", "nm": "nm", "mm": "mm", "m": "m"}
_PIXEL_ALIASES = ("px", "pixel", "pixels", "pix")


# --------------------------------------------------------------------------------------------
# contours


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


def _length_factor_um(unit: str) -> float:
    """Micrometres per `unit` (a pint length unit or an alias)."""
    key = unit.strip()
    if key.lower() in _LENGTH_ALIASES:
        key = _LENGTH_ALIASES[key.lower()]
    try:
        from capjax.units import ureg

        q = ureg()(key)
        return float(q.to("um").magnitude)
    except Exception as err:  # pint raises several types (undefined unit, dimensionality)
        raise ValueError(f"units: {unit!r} is not a length unit (use e.g. 'um', 'nm', or 'px' with a pixel size)") from err


def _pixel_size_um(pixel_size) -> float:
    """Pixel size in µm from a number (µm per pixel) or a string with units ('65 nm')."""
    if pixel_size is None:
        raise ValueError("pixel_size: contour coordinates are in pixels but no pixel size was given "
                         "(pass pixel_size=<µm per pixel> or a string such as '0.1 um')")
    if isinstance(pixel_size, str):
        m = re.fullmatch(r"\s*([-+0-9.eE]+)\s*(.*?)\s*(/\s*(px|pixel))?\s*", pixel_size)
        if m is None or not m.group(2):
            raise ValueError(f"pixel_size: {pixel_size!r} must be a number with a length unit, e.g. '0.1 um'")
        try:
            value = float(m.group(1)) * _length_factor_um(m.group(2))
        except ValueError as err:
            raise ValueError(f"pixel_size: {pixel_size!r} must be a number with a length unit, e.g. '0.1 um'") from err
    else:
        try:
            value = float(pixel_size)
        except (TypeError, ValueError):
            raise ValueError(f"pixel_size: expected a positive length per pixel, got {pixel_size!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"pixel_size: must be a positive, finite length per pixel, got {pixel_size!r}")
    return value


def _scale_um(units: str | None, pixel_size) -> float:
    if units is None:
        raise ValueError("units: the contour's unit is not stated; pass units='um' (or another length unit), "
                         "or units='px' with pixel_size, or name the columns x_um, y_um / x_px, y_px, "
                         "or add a '# units: um' line to the file")
    if units.strip().lower() in _PIXEL_ALIASES:
        return _pixel_size_um(pixel_size)
    if pixel_size is not None:
        raise ValueError(f"pixel_size: given, but the units are {units!r}, not pixels")
    return _length_factor_um(units)


def contour_from_arrays(x, y, units: str | None, pixel_size=None, *, time_s=None, frame=None,
                        source: str = "") -> Contour:
    """A validated `Contour` from coordinate arrays in `units` (a length unit, or 'px' with `pixel_size`)."""
    scale = _scale_um(units, pixel_size)
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    xs, ys = validate_closed_contour(x * scale, y * scale, source)
    return Contour(xs, ys, None if time_s is None else float(time_s), frame, source)


_HEADER_UNITS = re.compile(r"#\s*units?\s*[:=]\s*(\S+)", re.IGNORECASE)
_HEADER_PIXEL = re.compile(r"#\s*pixel[_ ]size\s*[:=]\s*(.+)$", re.IGNORECASE)
_HEADER_TIME = re.compile(r"#\s*time[_ ]units?\s*[:=]\s*(\S+)", re.IGNORECASE)


def _parse_columns(names: list[str]) -> tuple[dict[str, int], str | None, str | None]:
    """Map column names to roles (x, y, frame, time), with the length unit implied by names
    such as `x_um`, `y[px]` and the time unit by `time_ms`, `t[s]`."""
    roles: dict[str, int] = {}
    unit = tunit = None
    for i, raw in enumerate(names):
        name = raw.strip().strip('"').lower()
        m = re.fullmatch(r"([a-z]+)\s*(?:[_\[( ]\s*([^\])]+?)\s*[\])]?)?", name)
        base, u = (m.group(1), m.group(2)) if m else (name, None)
        if base in ("x", "y"):
            role = base
            if u is not None:
                if unit is not None and u != unit:
                    raise ValueError(f"columns: x and y are in different units ({unit!r}, {u!r})")
                unit = u
        elif base in ("frame", "frames", "index", "image") and u is None:
            role = "frame"
        elif base in ("t", "time"):
            role, tunit = "time", u
        else:
            raise ValueError(f"columns: unknown column {raw!r} (expected x, y and optionally frame, time)")
        if role in roles:
            raise ValueError(f"columns: {role!r} appears twice")
        roles[role] = i
    if "x" not in roles or "y" not in roles:
        raise ValueError(f"columns: need an x and a y column, got {names}")
    return roles, unit, tunit


def read_contours(path, units: str | None = None, pixel_size=None, delimiter: str | None = None) -> list[Contour]:
    """Read one or several closed contours from a CSV or whitespace-separated text file.

    Columns: `x, y` (two unnamed columns are taken as x, y); with more, a header row must
    name them (`frame`, `time`, `x`, `y`, or `x_um`, `y_px`, ...). Rows with the same
    `frame` (or, without a frame column, the same `time`) form one contour, in file order.
    Lines starting with `#` are comments; `# units: um`, `# pixel_size: 0.1 um` and
    `# time_unit: ms` are read from them. Explicit arguments override the file.
    Time is returned in seconds (column unit from the name `time_ms`, the comment, or s)."""
    if isinstance(path, (str, os.PathLike)):
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        source = os.fspath(path)
    else:
        text = path.read()
        source = getattr(path, "name", "<stream>")
    file_units = file_pixel = None
    time_unit = "s"
    body = []
    for line in text.splitlines():
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            if m := _HEADER_UNITS.match(s):
                file_units = m.group(1)
            elif m := _HEADER_PIXEL.match(s):
                file_pixel = m.group(1).strip()
            elif m := _HEADER_TIME.match(s):
                time_unit = m.group(1)
            continue
        body.append(s)
    if not body:
        raise ValueError(f"{source}: no data rows")
    sep = delimiter if delimiter is not None else ("," if "," in body[0] else None)
    first = [c for c in (body[0].split(sep) if sep else body[0].split())]
    try:
        [float(c) for c in first]
        header = None
    except ValueError:
        header = first
        body = body[1:]
    if header is not None:
        roles, col_unit, col_tunit = _parse_columns(header)
        time_unit = col_tunit or time_unit
    else:
        ncol = len(first)
        if ncol != 2:
            raise ValueError(f"{source}: {ncol} unnamed columns; name them in a header row "
                             "(e.g. 'frame,time,x_um,y_um'); only two unnamed columns are read as x, y")
        roles, col_unit = {"x": 0, "y": 1}, None
    try:
        data = np.loadtxt(io.StringIO("\n".join(body)), delimiter=sep, ndmin=2, dtype=np.float64)
    except ValueError as err:
        raise ValueError(f"{source}: could not read the numbers ({err})") from None
    if data.shape[1] != len(roles):
        raise ValueError(f"{source}: rows have {data.shape[1]} columns, the header names {len(roles)}")
    unit = units if units is not None else (col_unit if col_unit is not None else file_units)
    is_px = unit is not None and unit.strip().lower() in _PIXEL_ALIASES
    pix = pixel_size if pixel_size is not None else (file_pixel if is_px else None)
    tfac = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "min": 60.0}.get(time_unit.lower())
    if tfac is None:
        raise ValueError(f"time_unit: {time_unit!r} not understood (s, ms, us or min)")
    key = roles.get("frame", roles.get("time"))
    groups: list[tuple[float, np.ndarray]] = []
    if key is None:
        groups.append((0.0, data))
    else:
        col = data[:, key]
        if not np.all(np.isfinite(col)):
            raise ValueError(f"{source}: the frame/time column has NaN entries")
        _, first_idx = np.unique(col, return_index=True)
        for v in col[np.sort(first_idx)]:
            groups.append((v, data[col == v]))
    out = []
    for v, rows in groups:
        t = None
        if "time" in roles:
            ts = rows[:, roles["time"]]
            t = float(ts[0]) * tfac
        frame = int(v) if "frame" in roles else None
        label = source if len(groups) == 1 else f"{source} frame {frame if frame is not None else v:g}"
        out.append(contour_from_arrays(rows[:, roles["x"]], rows[:, roles["y"]], unit, pix, time_s=t, frame=frame,
                                       source=label))
    return out


def read_contour(path, units: str | None = None, pixel_size=None, delimiter: str | None = None) -> Contour:
    """Read a file holding exactly one contour (see `read_contours`)."""
    cs = read_contours(path, units, pixel_size, delimiter)
    if len(cs) != 1:
        raise ValueError(f"{cs[0].source}: holds {len(cs)} contours (frames); use read_contours")
    return cs[0]


# --------------------------------------------------------------------------------------------
# validation


def _orient(a, b, c):
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])


def polygon_self_intersects(p: np.ndarray) -> bool:
    """True if the closed polygon `p` (k x 2, not repeated at the end) has two non-adjacent edges
    that cross or touch. Vectorised in blocks (O(k^2) memory-bounded)."""
    k = p.shape[0]
    a = p
    b = np.roll(p, -1, axis=0)
    idx = np.arange(k)
    block = max(1, 4_000_000 // max(k, 1))
    for s in range(0, k, block):
        i = idx[s:s + block, None]
        a1, b1 = a[s:s + block, None, :], b[s:s + block, None, :]
        a2, b2 = a[None, :, :], b[None, :, :]
        o1, o2 = _orient(a1, b1, a2), _orient(a1, b1, b2)
        o3, o4 = _orient(a2, b2, a1), _orient(a2, b2, b1)
        cross = (o1 * o2 <= 0) & (o3 * o4 <= 0)
        # exclude the edge itself and its two neighbours (they share a vertex)
        d = np.abs(i - idx[None, :])
        near = (d <= 1) | (d == k - 1)
        # collinear but disjoint edges satisfy o == 0 without touching: check the bounding boxes
        box = ((np.minimum(a1[..., 0], b1[..., 0]) <= np.maximum(a2[..., 0], b2[..., 0]))
               & (np.minimum(a2[..., 0], b2[..., 0]) <= np.maximum(a1[..., 0], b1[..., 0]))
               & (np.minimum(a1[..., 1], b1[..., 1]) <= np.maximum(a2[..., 1], b2[..., 1]))
               & (np.minimum(a2[..., 1], b2[..., 1]) <= np.maximum(a1[..., 1], b1[..., 1])))
        if np.any(cross & box & ~near):
            return True
    return False


def validate_closed_contour(x, y, source: str = "", open_gap_factor: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """Check a closed contour and return it without a repeated closing point.

    Raises `ValueError`, naming the problem, for: mismatched lengths, fewer than 16
    points, NaN/inf, zero extent, repeated points, an open curve (the gap between the last
    and the first point is more than `open_gap_factor` times the median spacing) and a
    self-intersecting curve."""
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
        raise ValueError(f"{where}contour: too short, {x.size} points; need at least {MIN_POINTS} "
                         "around the closed side view")
    p = np.stack([x, y], axis=1)
    size = max(np.ptp(x), np.ptp(y))
    if size <= 0.0:
        raise ValueError(f"{where}contour: zero extent (all points coincide)")
    seg = np.hypot(*np.diff(np.vstack([p, p[:1]]), axis=0).T)
    tiny = 1e-9 * size
    if np.any(seg[:-1] <= tiny):
        i = int(np.argmax(seg[:-1] <= tiny))
        raise ValueError(f"{where}contour: duplicate point: points {i} and {i + 1} coincide at ({x[i]:g}, {y[i]:g})")
    order = np.lexsort((y, x))
    same = np.hypot(np.diff(x[order]), np.diff(y[order])) <= tiny
    if np.any(same):
        j = int(np.argmax(same))
        i1, i2 = sorted((int(order[j]), int(order[j + 1])))
        raise ValueError(f"{where}contour: duplicate point: points {i1} and {i2} coincide at ({x[i1]:g}, {y[i1]:g})")
    median = float(np.median(seg[:-1]))
    if seg[-1] > open_gap_factor * median:
        raise ValueError(f"{where}contour: open curve: the gap between the last and the first point "
                         f"({seg[-1]:.3g}) is {seg[-1] / median:.1f} times the median spacing; "
                         "give the whole closed side view (both halves)")
    if polygon_self_intersects(p):
        raise ValueError(f"{where}contour: the curve intersects itself (edges cross); "
                         "check the point order and the edge detection")
    return x, y


# --------------------------------------------------------------------------------------------
# polygon moments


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
# observation


@dataclasses.dataclass(frozen=True)
class Observation:
    r"""An observed steady (or instantaneous) shape as an axisymmetric meridian.

    `r, y`: the averaged meridian from north pole (`r[0] = 0`, largest y) to south pole,
    in units of the equivalent radius `radius_um`, centred on its volume centroid;
    `weights`: arc-length quadrature weights (mean 1) of the points; `sigma`: the standard
    deviation of each point's position normal to the curve, in units of a (the edge noise
    of the two averaged halves, sigma_edge / sqrt(2)); `asymmetry_um`: rms difference between
    the two halves (a check of the axis and of axisymmetry)."""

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
    source: str = ""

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


def _length_um(value, name: str) -> float:
    if isinstance(value, str):
        m = re.fullmatch(r"\s*([-+0-9.eE]+)\s*(.*?)\s*", value)
        if m is None or not m.group(2):
            raise ValueError(f"{name}: {value!r} must be a number with a length unit, e.g. '0.05 um'")
        v = float(m.group(1)) * _length_factor_um(m.group(2))
    else:
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected a length in µm, got {value!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name}: must be a positive length (µm), got {value!r}")
    return v


def _arc_resample(px: np.ndarray, py: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Resample an open polyline at m + 1 points equally spaced in arc length (ends kept)."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(px), np.diff(py)))])
    t = np.linspace(0.0, s[-1], m + 1)
    return np.interp(t, s, px), np.interp(t, s, py)


def meridian_from_contour(contour: Contour, sigma_edge, axis: str | float = "major", n_points: int | None = None,
                          dense: int = 4096, degenerate_tol: float = 0.01) -> Observation:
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

    The contour is interpolated by a periodic cubic spline in chord length (`dense`
    evaluation points) before it is split, so coarse contours keep their curvature."""
    sig = _length_um(sigma_edge, "sigma_edge")
    x, y = contour.x_um, contour.y_um
    area, c, mom = polygon_moments(x, y)
    evals, evecs = np.linalg.eigh(mom)  # ascending
    if isinstance(axis, str):
        if axis not in ("major", "minor"):
            raise ValueError(f"axis: must be 'major', 'minor' or an angle in degrees, got {axis!r}")
        e = evecs[:, 1] if axis == "major" else evecs[:, 0]
        if (evals[1] - evals[0]) < degenerate_tol * evals[1]:
            warnings.warn(f"principal moments differ by {(evals[1] - evals[0]) / evals[1]:.2%} only: the "
                          f"{axis} axis is poorly defined for this nearly round contour; pass axis=<angle in degrees>",
                          stacklevel=2)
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
        raise ValueError(f"{contour.source or 'contour'}: the symmetry axis at {angle:.1f} deg crosses the contour "
                         f"{idx.size} times (expected 2); choose the other axis or give its angle")
    cross = []
    for i in idx:
        j = (i + 1) % dense
        w = fy[i] / (fy[i] - fy[j])
        cross.append((i, fx[i] + w * (fx[j] - fx[i])))
    (i0, x0), (i1, x1) = cross
    # the two arcs between the crossings, each from the north (larger xi) to the south pole
    arc_a = (np.concatenate([[x0], fx[i0 + 1:i1 + 1], [x1]]), np.concatenate([[0.0], fy[i0 + 1:i1 + 1], [0.0]]))
    rest = np.concatenate([np.arange(i1 + 1, dense), np.arange(0, i0 + 1)])
    arc_b = (np.concatenate([[x1], fx[rest], [x0]]), np.concatenate([[0.0], fy[rest], [0.0]]))
    if x0 < x1:
        arc_a = (arc_a[0][::-1], arc_a[1][::-1])
    else:
        arc_b = (arc_b[0][::-1], arc_b[1][::-1])
    n_out = max(MIN_POINTS, contour.n_points // 2) if n_points is None else int(n_points)
    if n_out < 8:
        raise ValueError(f"n_points: need at least 8 meridian intervals, got {n_points!r}")
    fine = 1024
    ya, ra = _arc_resample(arc_a[0], np.abs(arc_a[1]), fine)
    yb, rb = _arc_resample(arc_b[0], np.abs(arc_b[1]), fine)
    asym = float(np.sqrt(np.mean((ra - rb) ** 2 + (ya - yb) ** 2)) / 2.0)
    rm, ym = 0.5 * (ra + rb), 0.5 * (ya + yb)
    # volume and axial centroid of the averaged meridian (trapezoid on the fine meridian)
    vol = -np.pi * np.trapezoid(rm**2, ym)
    if not vol > 0:
        raise ValueError(f"{contour.source or 'contour'}: the averaged meridian encloses no volume")
    yc = -np.pi * np.trapezoid(rm**2 * ym, ym) / vol
    a = (3.0 * vol / (4.0 * np.pi)) ** (1.0 / 3.0)
    yo, ro = _arc_resample(ym, rm, n_out)
    ro[0] = ro[-1] = 0.0
    ds = np.hypot(np.diff(ro), np.diff(yo))
    w = np.zeros(n_out + 1)
    w[:-1] += 0.5 * ds
    w[1:] += 0.5 * ds
    w *= (n_out + 1) / w.sum()
    centre = c + yc * ex
    return Observation(r=ro / a, y=(yo - yc) / a, weights=w, sigma=sig / math.sqrt(2.0) / a, radius_um=float(a),
                       sigma_edge_um=sig, axis_angle_deg=angle, centre_um=(float(centre[0]), float(centre[1])),
                       asymmetry_um=asym, n_input=contour.n_points, time_s=contour.time_s, source=contour.source)


def read_observation(path_or_contour, sigma_edge, axis: str | float = "major", units: str | None = None, pixel_size=None,
            n_points: int | None = None) -> Observation:
    """Read (if a path) a single contour and return its `Observation`."""
    c = path_or_contour if isinstance(path_or_contour, Contour) else read_contour(path_or_contour, units, pixel_size)
    return meridian_from_contour(c, sigma_edge, axis, n_points)


# --------------------------------------------------------------------------------------------
# synthetic observations


def synthetic_contour(r_nodes, y_nodes, n_points: int, radius_um: float = 4.0, angle_deg: float = 0.0,
                      centre_um: Sequence[float] = (0.0, 0.0), noise_um: float = 0.0, seed: int | None = 0,
                      phase: float = 0.37) -> tuple[np.ndarray, np.ndarray]:
    """A closed side-view contour (x, y in µm) of the meridian given at spectral nodes.

    The spectral interpolant of `(r_nodes, y_nodes)` (units of a) is traced over both
    halves (theta in [0, 2 pi), r odd, y even) at `n_points` points equally spaced in
    theta, starting at `phase` (so no point need sit on a pole), scaled by `radius_um`,
    rotated so that the symmetry axis points at `angle_deg`, shifted to `centre_um`, and
    given Gaussian noise of `noise_um` normal to the curve."""
    from capjax.geometry import spectral

    import jax.numpy as jnp

    t = phase + 2.0 * np.pi * np.arange(n_points) / n_points
    rn, yn, tj = jnp.asarray(r_nodes, dtype=jnp.float64), jnp.asarray(y_nodes, dtype=jnp.float64), jnp.asarray(t)
    rr = np.asarray(spectral.evaluate(rn, spectral.ODD, tj))
    yy = np.asarray(spectral.evaluate(yn, spectral.EVEN, tj))
    dr = np.asarray(spectral.evaluate(spectral.derivative(rn, spectral.ODD), spectral.EVEN, tj))
    dy = np.asarray(spectral.evaluate(spectral.derivative(yn, spectral.EVEN), spectral.ODD, tj))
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


# --------------------------------------------------------------------------------------------
# images and masks


def _image_pixel_size_um(pixel_size_um) -> float:
    """A pixel size in µm: a positive finite number, or a string with a length unit ('65 nm')."""
    if isinstance(pixel_size_um, str):
        return _pixel_size_um(pixel_size_um)
    try:
        v = float(pixel_size_um)
    except (TypeError, ValueError):
        raise ValueError(f"pixel_size_um: expected a number of µm per pixel in (0, inf), got {pixel_size_um!r}") from None
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"pixel_size_um: must be finite and > 0 µm per pixel (valid range (0, inf)), "
                         f"got {pixel_size_um!r}")
    return v


def _as_image(image, name: str) -> np.ndarray:
    """A 2-D float64 array of finite values (an RGB(A) image is converted to grey, ITU-R 601 luma)."""
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[-1] in (3, 4):
        a = a[..., :3].astype(np.float64) @ np.array([0.299, 0.587, 0.114])
    if a.ndim != 2:
        raise ValueError(f"{name}: expected a 2-D array (rows, columns), got shape {a.shape}")
    if min(a.shape) < 3:
        raise ValueError(f"{name}: too small ({a.shape[0]} x {a.shape[1]} pixels); need at least 3 x 3")
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: {int(np.sum(~np.isfinite(a)))} pixel(s) are NaN or infinite")
    return a


def _signed_area(x: np.ndarray, y: np.ndarray) -> float:
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _object_contour_px(img: np.ndarray, level: float, name: str) -> tuple[np.ndarray, np.ndarray, int]:
    r"""The sub-pixel iso-contour `img = level` around the largest object (`img > level`), in pixels.

    Marching squares (Lorensen & Cline 1987; the 2-D variant of `skimage.measure.find_contours`):
    on every grid cell the crossing of the level is found by linear interpolation between the
    two pixel centres of each cell side, and the crossings are linked into curves. With
    `positive_orientation="high"` every closed curve that encloses high values runs clockwise in
    (x = column, y = row), i.e. has negative signed area; a positive one bounds a hole. Curves
    that end on the image border are open: an object cut by the border. Returns x (column),
    y (row) of the largest closed object curve and the number of other objects (closed curves
    that are not holes), after checking that no border-cut object is larger than it."""
    from skimage import measure

    if not (float(img.min()) < level < float(img.max())):
        raise ValueError(f"{name}: empty: no pixel on one side of the level {level:.4g} "
                         f"(values in [{img.min():.4g}, {img.max():.4g}]); nothing to outline")
    curves = measure.find_contours(img, level, positive_orientation="high")
    closed, cut = [], []
    for c in curves:
        x, y = c[:, 1], c[:, 0]
        if c.shape[0] >= 4 and np.allclose(c[0], c[-1]):
            a = _signed_area(x[:-1], y[:-1])
            if a < 0:  # an object, not a hole
                closed.append((-a, x[:-1], y[:-1]))
        else:
            # an open curve: a part of an object cut by the border; its area closed by the chord
            cut.append(abs(_signed_area(x, y)))
    if not closed:
        if cut:
            raise ValueError(f"{name}: the object touches the image border ({len(cut)} border-cut component(s), no "
                             "closed outline); the whole cell must lie inside the image: crop or pad it")
        raise ValueError(f"{name}: empty: no closed outline found at level {level:.4g}")
    closed.sort(key=lambda t: t[0], reverse=True)
    area, x, y = closed[0]
    big_cut = [a for a in cut if a > area]
    if big_cut:
        raise ValueError(f"{name}: {len(cut)} component(s) touch the image border and one is larger "
                         f"({max(big_cut):.0f} px^2) than the largest closed outline ({area:.0f} px^2): the cell is "
                         "probably cut by the border; crop or pad the image so the whole cell lies inside")
    # marching squares can emit (near-)repeated points where the level meets a pixel value exactly
    keep = np.hypot(np.diff(x, append=x[0]), np.diff(y, append=y[0])) > 1e-7
    return x[keep], y[keep], len(closed) - 1


def _contour_from_px(x_px, y_px, pixel_size_um: float, n_other: int, name: str, source: str) -> Contour:
    if n_other:
        warnings.warn(f"{name}: {n_other} smaller object(s) ignored; the largest closed outline is used", stacklevel=3)
    return contour_from_arrays(x_px, y_px, "px", pixel_size_um, source=source or name)


def contour_from_mask(mask, pixel_size_um, *, smooth_px: float = 0.0, source: str = "") -> Contour:
    r"""The closed outline of the largest object of a binary mask, in µm.

    `mask`: 2-D array, nonzero (True) inside the cell; pixel (row i, column j) has its centre at
    (x, y) = (j, i) * `pixel_size_um`. The outline is the marching-squares iso-line at 0.5
    (`_object_contour_px`): on a binary mask it runs through the midpoints between inside and
    outside pixel centres, a polygon whose pointwise error is up to half a pixel (the
    staircase) but whose area and moments are those of the pixel set to O(1 px) overall.
    `smooth_px` > 0 first blurs the mask with a Gaussian of that standard deviation (pixels),
    which turns the staircase into a smooth curve (at the cost of a curvature-dependent
    inward shift ~ smooth_px^2 kappa / 2 px). Refused: a non-2-D or non-finite array, an empty
    (or full) mask, an object cut by the image border, a pixel size <= 0 or non-finite.
    Other, smaller objects are ignored with a warning."""
    px = _image_pixel_size_um(pixel_size_um)
    m = np.asarray(mask)
    if m.dtype != bool:
        m = _as_image(m, "mask") != 0.0
    elif m.ndim != 2 or min(m.shape) < 3:
        _as_image(m, "mask")
    if not m.any():
        raise ValueError("mask: empty (no pixel is inside the cell); nothing to outline")
    img = m.astype(np.float64)
    try:
        smooth = float(smooth_px)
    except (TypeError, ValueError):
        raise ValueError(f"smooth_px: expected a number of pixels >= 0, got {smooth_px!r}") from None
    if not (math.isfinite(smooth) and smooth >= 0.0):
        raise ValueError(f"smooth_px: must be finite and >= 0 pixels (valid range [0, inf)), got {smooth_px!r}")
    if smooth > 0.0:
        from scipy.ndimage import gaussian_filter

        img = gaussian_filter(img, smooth, mode="nearest")
    x, y, n_other = _object_contour_px(img, 0.5, "mask")
    return _contour_from_px(x, y, px, n_other, "mask", source)


def _cell_is_bright(img: np.ndarray, level: float) -> bool:
    """The background is the side of `level` that holds most of the image's border pixels."""
    border = np.concatenate([img[0], img[-1], img[1:-1, 0], img[1:-1, -1]])
    return bool(np.mean(border > level) < 0.5)


def image_level(image, foreground: str = "auto") -> tuple[float, float, float, bool]:
    r"""The edge level of a grey-level image of one cell on a uniform background.

    Otsu's threshold (Otsu 1979, `skimage.filters.threshold_otsu`) splits the pixels into two
    classes; the level is half-way between their medians (the 50 % point of a blurred step is
    the edge, for any symmetric point-spread function). `foreground`: "bright" or "dark" (the
    cell is brighter / darker than the background) or "auto" (the class that holds most of
    the image border is the background).
    Returns (level, cell value, background value, cell is bright)."""
    from skimage.filters import threshold_otsu

    img = _as_image(image, "image")
    if foreground not in ("auto", "bright", "dark"):
        raise ValueError(f"foreground: must be 'auto', 'bright' or 'dark', got {foreground!r}")
    if float(np.ptp(img)) == 0.0:
        raise ValueError("image: empty: all pixels have the same value; nothing to outline")
    t = float(threshold_otsu(img))
    hi, lo = img[img > t], img[img <= t]
    bright = _cell_is_bright(img, t) if foreground == "auto" else foreground == "bright"
    cell, back = (np.median(hi), np.median(lo)) if bright else (np.median(lo), np.median(hi))
    return 0.5 * float(cell + back), float(cell), float(back), bool(bright)


def contour_from_image(image, pixel_size_um, level: float | None = None, *, foreground: str = "auto",
                       source: str = "") -> Contour:
    r"""The sub-pixel outline (µm) of the largest cell in a grey-level image.

    The edge is the iso-line `image = level` by marching squares with linear interpolation
    between pixel centres (`_object_contour_px`); `level=None` takes it half-way between the
    cell and background intensities (`image_level`: Otsu classes, medians). For an
    area-fraction (anti-aliased) or blurred image this locates a straight edge to a small
    fraction of a pixel; on a curved edge a Gaussian blur of s px moves the 50 % line inward
    by about s^2 kappa / 2 px. Pixel (row i, column j) is centred at (x, y) = (j, i) * pixel size.
    Refused with a message naming the field: a non-2-D or non-finite image, a uniform image or
    a level outside the pixel range (empty), an object cut by the border, a pixel size <= 0
    or non-finite. Other, smaller objects are ignored with a warning."""
    px = _image_pixel_size_um(pixel_size_um)
    img = _as_image(image, "image")
    if level is None:
        level, _, _, bright = image_level(img, foreground)
    else:
        try:
            level = float(level)
        except (TypeError, ValueError):
            raise ValueError(f"level: expected a finite intensity, got {level!r}") from None
        if not math.isfinite(level):
            raise ValueError(f"level: must be finite (an intensity between the image's min and max), got {level!r}")
        if foreground == "auto":
            bright = _cell_is_bright(img, level)
        elif foreground in ("bright", "dark"):
            bright = foreground == "bright"
        else:
            raise ValueError(f"foreground: must be 'auto', 'bright' or 'dark', got {foreground!r}")
    if not (float(img.min()) < level < float(img.max())):
        raise ValueError(f"level: {level:.4g} is outside the image's intensity range [{img.min():.4g}, {img.max():.4g}]"
                         ": empty, nothing to outline")
    # the cell must be the high side of the level for the orientation test
    x, y, n_other = _object_contour_px(img if bright else -img, level if bright else -level, "image")
    return _contour_from_px(x, y, px, n_other, "image", source)


def read_image(path) -> np.ndarray:
    """An image or mask file as a 2-D float64 array: `.npy` (a 2-D array), `.npz` (its only array,
    or the one named `mask` or `image`), or any format `matplotlib.image.imread` reads (PNG
    natively; RGB(A) is converted to grey). Rows are image rows (row 0 first)."""
    p = os.fspath(path)
    ext = os.path.splitext(p)[1].lower()
    if not os.path.exists(p):
        raise ValueError(f"{p}: no such image file")
    if ext == ".npy":
        a = np.load(p, allow_pickle=False)
    elif ext == ".npz":
        with np.load(p, allow_pickle=False) as z:
            keys = list(z.keys())
            key = next((k for k in ("mask", "image") if k in keys), keys[0] if len(keys) == 1 else None)
            if key is None:
                raise ValueError(f"{p}: holds arrays {keys}; name the one to read 'mask' or 'image'")
            a = z[key]
    else:
        import matplotlib.image as mpimg

        try:
            a = mpimg.imread(p)
        except Exception as err:
            raise ValueError(f"{p}: could not read the image ({err})") from None
    return _as_image(a, p)


def observation_from_image(image, pixel_size_um, sigma_edge, *, mask: bool = False, level: float | None = None,
                           axis: str | float = "major", n_points: int | None = None, **kw) -> Observation:
    """Image or mask (array or file path, see `read_image`) -> outline -> `meridian_from_contour`.
    `mask=True` treats nonzero pixels as the cell (`contour_from_mask`); otherwise the grey-level
    outline of `contour_from_image` is used (`level`, `foreground` in `kw`)."""
    src = ""
    if isinstance(image, (str, os.PathLike)):
        src = os.fspath(image)
        image = read_image(image)
    if mask:
        c = contour_from_mask(image, pixel_size_um, source=src, **kw)
    else:
        c = contour_from_image(image, pixel_size_um, level, source=src, **kw)
    return meridian_from_contour(c, sigma_edge, axis, n_points)
