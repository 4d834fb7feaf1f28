r"""Contour files and arrays with units -> validated `Contour`s in micrometres.

Columns `x, y` in a length unit, or in pixels with a pixel size, optionally with a `frame`
and/or `time` column; the unit must be stated (argument, `# units:` comment or column names
such as `x_um`), never guessed. Lengths and pixel sizes are read by `capjax.units`
(`length_factor`, `parse_length`: a number, or a string such as "65 nm").

Every outline read from a file goes through the same touching-cells test as an image's
(`contour.touching_cells`, `refuse_touching`) before anything compiles: a waist that no single
cell's silhouette or section has is refused, naming the file and frame.
"""

from __future__ import annotations

import io
import math
import os
import re

import numpy as np

from capjax.lengths import length_factor, parse_length

from ..views import AbstractView, Silhouette
from .contour import Contour, touching_cells, validate_closed_contour

PIXEL_UNITS = ("px", "pixel", "pixels", "pix")

_HEADER_UNITS = re.compile(r"#\s*units?\s*[:=]\s*(\S+)", re.IGNORECASE)
_HEADER_PIXEL = re.compile(r"#\s*pixel[_ ]size\s*[:=]\s*(.+)$", re.IGNORECASE)
_HEADER_TIME = re.compile(r"#\s*time[_ ]units?\s*[:=]\s*(\S+)", re.IGNORECASE)
_COMMENT = re.compile(r"^[ \t]*(#.*?)[ \t\r]*$", re.MULTILINE)  # a comment line
_ROW = re.compile(r"^[ \t]*([^#\s].*?)[ \t\r]*$", re.MULTILINE)  # a line that is not blank or a comment
MAX_FILE_BYTES = 2**30
# the least edge noise (px) the touching-cells test assumes for an outline in pixels (as
# `images.TOUCHING_EDGE_NOISE_PX`: a mask's staircase is 0.5 px); above it, and for an outline in a
# length unit, the noise of the points themselves (`outline_noise`)
TOUCHING_EDGE_NOISE_PX = 0.5


def _is_pixels(units: str | None) -> bool:
    return units is not None and units.strip().lower() in PIXEL_UNITS


def _scale_um(units: str | None, pixel_size) -> float:
    """Micrometres per coordinate unit: `units` a length unit, or pixels with `pixel_size`."""
    if units is None:
        raise ValueError(
            "units: the contour's unit is not stated; pass units='um' (or another length unit), "
            "or units='px' with pixel_size, or name the columns x_um, y_um / x_px, y_px, "
            "or add a '# units: um' line to the file"
        )
    if _is_pixels(units):
        if pixel_size is None:
            raise ValueError(
                "pixel_size: contour coordinates are in pixels but no pixel size was given "
                "(pass pixel_size=<µm per pixel> or a string such as '0.1 um')"
            )
        return parse_length("pixel_size", pixel_size, "um", per_pixel=True)
    if pixel_size is not None:
        raise ValueError(f"pixel_size: given, but the units are {units!r}, not pixels")
    try:
        return length_factor(units, "um")
    except ValueError:
        raise ValueError(
            f"units: {units!r} is not a length unit (use e.g. 'um', 'nm', or 'px' with a pixel size)"
        ) from None


def contour_from_arrays(
    x, y, units: str | None, pixel_size=None, *, time_s=None, frame=None, source: str = ""
) -> Contour:
    """A validated `Contour` from coordinate arrays in `units` (a length unit, or 'px' with `pixel_size`)."""
    scale = _scale_um(units, pixel_size)
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    xs, ys = validate_closed_contour(x * scale, y * scale, source)
    return Contour(xs, ys, None if time_s is None else float(time_s), frame, source)


def _parse_columns(names: list[str], where: str) -> tuple[dict[str, int], str | None, str | None]:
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
                    raise ValueError(f"{where}columns: x and y are in different units ({unit!r}, {u!r})")
                unit = u
        elif base in ("frame", "frames", "index", "image") and u is None:
            role = "frame"
        elif base in ("t", "time"):
            role, tunit = "time", u
        else:
            raise ValueError(f"{where}columns: unknown column {raw!r} (expected x, y and optionally frame, time)")
        if role in roles:
            raise ValueError(f"{where}columns: {role!r} appears twice")
        roles[role] = i
    if "x" not in roles or "y" not in roles:
        raise ValueError(f"{where}columns: need an x and a y column, got {names}")
    return roles, unit, tunit


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _read_text(path) -> tuple[str, str]:
    """The text of a file path or a text stream, and its name; unreadable, non-text or too large
    files are a `ValueError` naming the file."""
    if not isinstance(path, (str, os.PathLike)):
        return path.read(), getattr(path, "name", "<stream>")
    source = os.fspath(path)
    try:
        size = os.path.getsize(path)
        if size > MAX_FILE_BYTES:
            raise ValueError(
                f"{source}: {size / 2**20:.0f} MiB; contour files of up to {MAX_FILE_BYTES // 2**20} MiB are read "
                "(tens of millions of points): subsample the outline"
            )
        with open(path, encoding="utf-8-sig") as fh:  # -sig: a byte-order mark (Excel) is not a column name
            return fh.read(), source
    except UnicodeDecodeError as err:
        raise ValueError(
            f"{source}: not a text file (byte {err.object[err.start]:#04x} at offset {err.start} is not UTF-8); "
            "give the contour as CSV or whitespace-separated text"
        ) from None
    except OSError as err:
        raise ValueError(f"{source}: cannot read the file ({err.strerror or err})") from None


def _bad_row(text: str, sep: str | None, ncol: int, skip: int) -> str:
    """The first data line of `text` after line `skip` that is not `ncol` numbers, described."""
    for number, line in enumerate(text.splitlines()[skip:], start=skip + 1):
        cells = line.split("#", 1)[0].strip()
        if not cells:
            continue
        cells = cells.split(sep) if sep else cells.split()
        if len(cells) != ncol:
            return f"line {number} has {len(cells)} columns, expected {ncol}"
        bad = next((c for c in cells if not _is_number(c)), None)
        if bad is not None:
            return f"line {number}: {bad.strip()!r} is not a number"
    return "could not read the numbers"


def outline_noise(x, y) -> float:
    r"""A robust estimate of the white edge noise $\sigma$ of the points of a closed outline (its units).

    Each point's offset from the midpoint of its neighbours, $d_i=p_i-(p_{i-1}+p_{i+1})/2$, along the
    normal $\perp(p_{i+1}-p_{i-1})$ has the variance $\frac32\sigma^2$ for independent normal noise
    $\sigma$, plus the smooth curve's $h^2\kappa/2$ (spacing $h$, curvature $\kappa$), which the median
    removes where it varies slowly: $\hat\sigma=1.4826\,\mathrm{MAD}(d\cdot n)/\sqrt{3/2}$ (MAD's
    consistency factor for a normal law; Rousseeuw & Croux, *JASA* 88, 1993)."""
    p = np.stack([np.asarray(x, float), np.asarray(y, float)], axis=1)
    prev, nxt = np.roll(p, 1, axis=0), np.roll(p, -1, axis=0)
    t = nxt - prev
    normal = np.stack([-t[:, 1], t[:, 0]], axis=1) / np.maximum(np.hypot(t[:, 0], t[:, 1]), 1e-300)[:, None]
    off = np.sum((p - 0.5 * (prev + nxt)) * normal, axis=1)
    return float(1.4826 * np.median(np.abs(off - np.median(off))) / math.sqrt(1.5))


def refuse_touching(contour: Contour, edge_noise_um: float = 0.0, view: AbstractView | None = None) -> Contour:
    """`contour`, or a ValueError naming its source when it is cells touching (`contour.touching_cells`
    with the larger of `edge_noise_um` and the points' own noise, `outline_noise`, and, for `view` an
    `inverse.views` view, that view's test; None: the test that every single cell's view passes)."""
    silhouette = None if view is None else isinstance(view, Silhouette)
    noise = max(float(edge_noise_um), outline_noise(contour.x_um, contour.y_um))
    why = touching_cells(contour.x_um, contour.y_um, noise, silhouette)
    if why is not None:
        seen = "" if view is None else f" (seen as a {view.name})"
        raise ValueError(
            f"{contour.source}: one closed outline, but {why}{seen}; one cell per outline expected: trace each "
            "cell on its own"
        )
    return contour


def read_contours(
    path, units: str | None = None, pixel_size=None, delimiter: str | None = None, *, view: AbstractView | None = None
) -> list[Contour]:
    """Read one or several closed contours from a CSV or whitespace-separated text file.

    Columns: `x, y` (two unnamed columns are taken as x, y); with more, a header row must
    name them (`frame`, `time`, `x`, `y`, or `x_um`, `y_px`, ...). Rows with the same
    `frame` (an integer; or, without a frame column, the same `time`) form one contour, in
    file order. Text after `#` is a comment; `# units: um`, `# pixel_size: 0.1 um` and
    `# time_unit: ms` lines are read. Explicit arguments override the file. The separator is
    a comma, a semicolon or white space. Time is returned in seconds (column unit from the
    name `time_ms`, the comment, or s). Files of up to `MAX_FILE_BYTES` are read. Every outline
    is refused where it is cells touching (`refuse_touching`, for `view` if given: an
    `inverse.views` view; edge noise `TOUCHING_EDGE_NOISE_PX` for pixel columns)."""
    text, source = _read_text(path)
    where = f"{source}: "
    file_units = file_pixel = None
    time_unit = "s"
    for comment in _COMMENT.finditer(text):
        s = comment.group(1)
        if m := _HEADER_UNITS.match(s):
            file_units = m.group(1)
        elif m := _HEADER_PIXEL.match(s):
            file_pixel = m.group(1).strip()
        elif m := _HEADER_TIME.match(s):
            time_unit = m.group(1)
    row = _ROW.search(text)
    if row is None:
        raise ValueError(f"{where}no data rows")
    first = row.group(1)
    sep = delimiter if delimiter is not None else next((c for c in ",;" if c in first), None)
    cells = first.split(sep) if sep else first.split()
    skip = 0  # lines before the numbers
    if any(_is_number(c) for c in cells):
        roles, col_unit, col_tunit = {"x": 0, "y": 1}, None, None
        if len(cells) != 2:
            raise ValueError(
                f"{where}{len(cells)} unnamed column(s); name them in a header row "
                "(e.g. 'frame,time,x_um,y_um'); only two unnamed columns are read as x, y"
            )
    else:
        roles, col_unit, col_tunit = _parse_columns(cells, where)
        skip = text.count("\n", 0, row.end()) + 1
        if _ROW.search(text, row.end()) is None:
            raise ValueError(f"{where}no data rows (only the header {first!r})")
    time_unit = col_tunit or time_unit
    try:
        data = np.loadtxt(io.StringIO(text), delimiter=sep, skiprows=skip, ndmin=2, dtype=np.float64)
    except ValueError:
        data = None
    if data is None or data.shape[1] != len(roles):
        raise ValueError(f"{where}{_bad_row(text, sep, len(roles), skip)}")
    unit = units if units is not None else (col_unit if col_unit is not None else file_units)
    pix = pixel_size if pixel_size is not None else (file_pixel if _is_pixels(unit) else None)
    try:
        scale = _scale_um(unit, pix)
    except ValueError as err:
        raise ValueError(f"{where}{err}") from None
    noise_um = TOUCHING_EDGE_NOISE_PX * scale if _is_pixels(unit) else 0.0
    tfac = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "min": 60.0}.get(time_unit.lower())
    if tfac is None:
        raise ValueError(f"{where}time_unit: {time_unit!r} not understood (s, ms, us or min)")
    for role in ("frame", "time"):
        if role in roles and not np.all(np.isfinite(data[:, roles[role]])):
            raise ValueError(f"{where}the {role} column has NaN or infinite entries")
    if "frame" in roles and np.any(data[:, roles["frame"]] % 1):
        raise ValueError(f"{where}the frame column must hold whole numbers (one per contour)")
    key = roles.get("frame", roles.get("time"))
    if key is None:
        groups = [(0.0, data)]
    else:  # the rows of each value of the key column, the values in file order: O(k log k)
        values, first_row, which = np.unique(data[:, key], return_index=True, return_inverse=True)
        members = np.split(np.argsort(which, kind="stable"), np.cumsum(np.bincount(which))[:-1])
        groups = [(float(values[g]), data[members[g]]) for g in np.argsort(first_row)]
    out = []
    for v, rows in groups:
        t = None
        if "time" in roles:
            ts = rows[:, roles["time"]]
            if np.ptp(ts) > 0:
                raise ValueError(f"{where}frame {v:g} has rows at different times ({ts.min():g} to {ts.max():g})")
            t = float(ts[0]) * tfac
        frame = int(v) if "frame" in roles else None
        label = source if len(groups) == 1 else f"{source} frame {frame if frame is not None else v:g}"
        x, y = rows[:, roles["x"]] * scale, rows[:, roles["y"]] * scale
        c = contour_from_arrays(x, y, "um", time_s=t, frame=frame, source=label)
        out.append(refuse_touching(c, noise_um, view))
    return out


def read_contour(
    path, units: str | None = None, pixel_size=None, delimiter: str | None = None, *, view: AbstractView | None = None
) -> Contour:
    """Read a file holding exactly one contour (see `read_contours`)."""
    cs = read_contours(path, units, pixel_size, delimiter, view=view)
    if len(cs) != 1:
        raise ValueError(f"{cs[0].source}: holds {len(cs)} contours (frames); use read_contours")
    return cs[0]
