"""Input validation that runs before anything is traced or compiled.

The physics modules check their own parameters (`check_range` in `__check_init__`), under the
names they know them by; a caller with other names for them (the scene file's `table.key`)
re-words the message with `renamed`, so that every valid range is written once. Integers
(`check_integer`, `check_intervals`), types (`check_type`) and arrays (`real_array`) are checked
the same way; traced values are never read."""

from __future__ import annotations

import contextlib
import math
import reprlib
from collections.abc import Iterator, Mapping

import jax.core
import numpy as np


def is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def check_range(
    name: str, value, lo: float | None = None, hi: float | None = None, *, lo_open=False, hi_open=False, unit: str = ""
):
    """Raise `ValueError` naming `name`, its unit and the valid range if `value` is outside it.

    Traced values (inside jit/grad/vmap) are not checked here; they were checked
    when the scene was built."""
    if not is_concrete(value):
        return value
    try:
        v = float(value)
    except OverflowError:  # an integer beyond float64
        v = math.copysign(math.inf, value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a real number, got {reprlib.repr(value)}") from None
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    rng = f"{'(' if lo_open or lo is None else '['}{lo_s}, {hi_s}{')' if hi_open or hi is None else ']'}"
    u = f" {unit}" if unit else ""
    if math.isnan(v):
        raise ValueError(f"{name}: got NaN; valid range is {rng}{u}")
    bad = (lo is not None and (v < lo or (lo_open and v == lo))) or (
        hi is not None and (v > hi or (hi_open and v == hi))
    )
    if bad or math.isinf(v):
        raise ValueError(f"{name}: got {v:g}{u}; valid range is {rng}{u}")
    return value


def check_integer(name: str, value, lo: int, hi: int | None = None, *, even: bool = False):
    """Raise `ValueError` naming `name` and the valid range unless `value` is an integer (an even
    one if `even`) in `[lo, hi]`."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        if value >= lo and (hi is None or value <= hi) and not (even and value % 2):
            return value
    kind = "an even integer" if even else "an integer"
    rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
    raise ValueError(f"{name}: must be {kind} {rng}, got {value!r}")


# the numbers of meridian intervals a model may have: the spectral calculus needs 8; the quadrature
# plan's memory grows as N^3 (its difference matrices take 0.94 GB at N = 256, 40 s to build at 300)
N_MIN, N_MAX = 8, 256


def check_intervals(name: str, n, hi: int | None = N_MAX):
    """`n` meridian intervals: an even integer in [`N_MIN`, `hi`] (`hi=None`: a rest-shape builder's
    nodes, which may sample a dense contour)."""
    return check_integer(name, n, N_MIN, hi, even=True)


def check_type(name: str, value, kind: type | tuple[type, ...], what: str):
    """Raise `TypeError` naming `name` and `what` it expects unless `value` is a `kind`."""
    if not isinstance(value, kind):
        raise TypeError(f"{name}: expected {what}, got {reprlib.repr(value)}")
    return value


def real_array(name: str, value):
    """`value` as a float64 NumPy array, refusing anything but finite real numbers; a traced value
    is returned as it is (its values are unknown)."""
    if not is_concrete(value):
        return value
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):
        a = np.asarray(None)
    if a.dtype.kind not in "iuf":
        kind = {"b": "boolean", "c": "complex", "U": "text", "S": "text"}.get(a.dtype.kind)
        got = f"{kind} values" if kind else reprlib.repr(value)
        raise ValueError(f"{name}: expected an array of real numbers, got {got}")
    a = a.astype(np.float64)
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        at = tuple(int(i) for i in bad[0])
        raise ValueError(f"{name}: must be finite, got {a[at]:g} at index {at[0] if len(at) == 1 else at}")
    return a


@contextlib.contextmanager
def renamed(names: Mapping[str, str]) -> Iterator[None]:
    """Within the block, a `ValueError` whose message starts with the name `old` (followed by
    `":"` or `" ("`) is raised again starting with `new` instead (`names[old] = new`), e.g. a
    Module's `"kappa_b: got -1; ..."` as the scene file's `"membrane.kappa_b: got -1; ..."`."""
    try:
        yield
    except ValueError as e:
        message = str(e)
        for old, new in names.items():
            if message.startswith((old + ":", old + " (")):
                raise ValueError(new + message[len(old) :]) from None
        raise
