"""Input validation that runs before anything is traced or compiled."""

from __future__ import annotations

import math

import jax


def is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def check_range(name: str, value, lo: float | None = None, hi: float | None = None, *, lo_open=False, hi_open=False, unit: str = ""):
    """Raise `ValueError` naming `name`, its unit and the valid range if `value` is outside it.

    Traced values (inside jit/grad/vmap) are not checked here; they were checked
    when the scene was built."""
    if not is_concrete(value):
        return value
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a real number, got {value!r}") from None
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    rng = f"{'(' if lo_open or lo is None else '['}{lo_s}, {hi_s}{')' if hi_open or hi is None else ']'}"
    u = f" {unit}" if unit else ""
    if math.isnan(v):
        raise ValueError(f"{name}: got NaN; valid range is {rng}{u}")
    bad = (lo is not None and (v < lo or (lo_open and v == lo))) or (hi is not None and (v > hi or (hi_open and v == hi)))
    if bad or math.isinf(v):
        raise ValueError(f"{name}: got {v:g}{u}; valid range is {rng}{u}")
    return value
