"""Input validation that runs before anything is traced or compiled.

The physics modules check their own parameters (`check_range` in `__check_init__`), under the
names they know them by; a caller with other names for them (the scene file's `table.key`)
re-words the message with `renamed`, so that every valid range is written once."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Mapping

import jax.core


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
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a real number, got {value!r}") from None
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
