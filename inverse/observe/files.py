r"""Contour files and arrays with units -> validated `Contour`s in micrometres.

Columns `x, y` in a length unit, or in pixels with a pixel size, optionally with a `frame`
and/or `time` column; the unit must be stated (argument, `# units:` comment or column names
such as `x_um`), never guessed. Lengths and pixel sizes are read by `capjax.units`
(`length_factor`, `parse_length`: a number, or a string such as "65 nm").
"""

from __future__ import annotations

import io
import os
import re

import numpy as np

from capjax.lengths import length_factor, parse_length

from .contour import Contour, validate_closed_contour

PIXEL_UNITS = ("px", "pixel", "pixels", "pix")

_HEADER_UNITS = re.compile(r"#\s*units?\s*[:=]\s*(\S+)", re.IGNORECASE)
_HEADER_PIXEL = re.compile(r"#\s*pixel[_ ]size\s*[:=]\s*(.+)$", re.IGNORECASE)
_HEADER_TIME = re.compile(r"#\s*time[_ ]units?\s*[:=]\s*(\S+)", re.IGNORECASE)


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
            raise ValueError(
                f"{source}: {ncol} unnamed columns; name them in a header row "
                "(e.g. 'frame,time,x_um,y_um'); only two unnamed columns are read as x, y"
            )
        roles, col_unit = {"x": 0, "y": 1}, None
    try:
        data = np.loadtxt(io.StringIO("\n".join(body)), delimiter=sep, ndmin=2, dtype=np.float64)
    except ValueError as err:
        raise ValueError(f"{source}: could not read the numbers ({err})") from None
    if data.shape[1] != len(roles):
        raise ValueError(f"{source}: rows have {data.shape[1]} columns, the header names {len(roles)}")
    unit = units if units is not None else (col_unit if col_unit is not None else file_units)
    pix = pixel_size if pixel_size is not None else (file_pixel if _is_pixels(unit) else None)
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
        out.append(
            contour_from_arrays(
                rows[:, roles["x"]], rows[:, roles["y"]], unit, pix, time_s=t, frame=frame, source=label
            )
        )
    return out


def read_contour(path, units: str | None = None, pixel_size=None, delimiter: str | None = None) -> Contour:
    """Read a file holding exactly one contour (see `read_contours`)."""
    cs = read_contours(path, units, pixel_size, delimiter)
    if len(cs) != 1:
        raise ValueError(f"{cs[0].source}: holds {len(cs)} contours (frames); use read_contours")
    return cs[0]
