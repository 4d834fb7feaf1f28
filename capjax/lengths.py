r"""Lengths given as a number or as a string "value unit": the pixel sizes and edge noise of observed
contours and images (`inverse.observe`). Units are read by pint (`capjax.units.ureg`), with the common
microscopy spellings (`um`, `µm`, `micron`, ...) beside pint's own names.
"""

from __future__ import annotations

import math
import re

from .units import ureg

# case-insensitive spellings of the common microscopy units, beside pint's own names
LENGTH_ALIASES = {
    "um": "um",
    "µm": "um",
    "μm": "um",
    "micron": "um",
    "microns": "um",
    "micrometer": "um",
    "micrometre": "um",
    "nm": "nm",
    "mm": "mm",
    "m": "m",
}
_LENGTH = re.compile(r"\s*([-+0-9.eE]+)\s*(.*?)\s*")
_LENGTH_PER_PIXEL = re.compile(r"\s*([-+0-9.eE]+)\s*(.*?)\s*(/\s*(px|pixel))?\s*")


def length_factor(unit: str, to: str = "um") -> float:
    """How many `to` one `unit` is; `unit` is a pint length unit or a `LENGTH_ALIASES` spelling.
    Raises `ValueError` if it is not a length."""
    key = unit.strip()
    key = LENGTH_ALIASES.get(key.lower(), key)
    try:
        return float(ureg()(key).to(to).magnitude)
    except Exception as err:  # pint raises several types (undefined unit, dimensionality)
        raise ValueError(f"{unit!r} is not a length unit") from err


def parse_length(name: str, value, unit: str = "um", *, per_pixel: bool = False, example: str = "0.1 um") -> float:
    """A positive, finite length in `unit`, from a number or a string "value [unit]" (no unit: `unit`).

    The string's unit is read by `length_factor`; with `per_pixel` a trailing "/px" or "/pixel" is
    allowed ("65 nm/px"). Raises `ValueError` naming `name`, the unit and the valid range (0, inf)."""
    what = f"length in {unit}" + (" per pixel" if per_pixel else "")
    if isinstance(value, str):
        m = (_LENGTH_PER_PIXEL if per_pixel else _LENGTH).fullmatch(value)
        try:
            if m is None:  # 'nan', 'inf': numbers the pattern does not match, refused below with the range
                v = float(value)
            else:  # no unit: `unit`
                v = float(m.group(1)) * (length_factor(m.group(2), unit) if m.group(2) else 1.0)
        except ValueError:
            raise ValueError(
                f"{name}: {value!r} must be a number (in {unit}) or a number with a length unit, e.g. {example!r}"
            ) from None
    else:
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(
                f"{name}: expected a positive {what} (a number in (0, inf), or a string such as "
                f"{example!r}), got {value!r}"
            ) from None
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name}: must be a positive {what} (finite; valid range (0, inf)), got {value!r}")
    return v


__all__ = ["LENGTH_ALIASES", "length_factor", "parse_length"]
