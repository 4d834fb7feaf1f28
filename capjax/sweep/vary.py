"""The varied parameters and the cases of a sweep.

A sweep is a base `Scene` and one or more `Vary(name, values)`; the cases are the outer product
of the values (the first `Vary` varies slowest). `Vary.parse` reads the CLI's `--vary`;
`resolve_name` finds a parameter's table; `cases` checks the names and values against the
scene's keys and types (a `ValueError` naming the parameter).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..scene import KNOWN, Scene

# tables whose keys a sweep may vary: [run] is shared (one save grid, one compiled solver)
VARIABLE_TABLES = ("shape", "membrane", "flow", "electric")
MAX_CASES = 100_000


@dataclasses.dataclass(frozen=True)
class Vary:
    """One varied parameter: `name` as the scene file spells it with its table (`flow.Ca_f`), or the
    bare key where only one table has it (`Ca_f`), and its values (at least one)."""

    name: str
    values: Sequence[Any] | np.ndarray  # stored as a tuple

    def __post_init__(self):
        object.__setattr__(self, "values", tuple(np.asarray(self.values, dtype=object).ravel().tolist()))
        if not self.values:
            raise ValueError(f"--vary {self.name}: no values")

    @classmethod
    def parse(cls, text: str, log: bool = False) -> Vary:
        """`NAME=start:stop:count` (linear, or geometric with `log:` before `start` or `log=True`),
        or `NAME=v1,v2,...`: the CLI's `--vary`. Values are numbers here; `key_type` converts them."""
        name, eq, spec = text.partition("=")
        name, spec = name.strip(), spec.strip()
        if not eq or not name or not spec:
            raise ValueError(f"--vary: expected NAME=start:stop:count or NAME=v1,v2,..., got {text!r}")
        if spec.startswith("log:"):
            log, spec = True, spec[4:]
        if ":" in spec:
            parts = spec.split(":")
            try:
                if len(parts) != 3:
                    raise ValueError
                lo, hi, count = float(parts[0]), float(parts[1]), int(parts[2])
            except ValueError:
                raise ValueError(
                    f"--vary {name}: expected start:stop:count (two numbers and an integer count), got {spec!r}"
                ) from None
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise ValueError(f"--vary {name}: start and stop must be finite, got {spec!r}")
            if not 1 <= count <= MAX_CASES:
                raise ValueError(f"--vary {name}: count must be an integer in 1..{MAX_CASES}, got {count}")
            if log:
                if lo <= 0 or hi <= 0:
                    raise ValueError(f"--vary {name}: log spacing needs start and stop > 0, got {spec!r}")
                return cls(name, tuple(np.geomspace(lo, hi, count).tolist()))
            return cls(name, tuple(np.linspace(lo, hi, count).tolist()))
        if log:
            raise ValueError(f"--vary {name}: log spacing applies to start:stop:count, not to a list")
        items = [v.strip() for v in spec.split(",")]
        if any(not v for v in items):
            raise ValueError(f"--vary {name}: an empty value in the list {spec!r}")
        return cls(name, tuple(items))


def resolve_name(name: str) -> tuple[str, str]:
    """(table, key) of a varied parameter's name; a `ValueError` naming it and the choices."""
    table, dot, key = name.rpartition(".")
    if dot:
        if table not in KNOWN or key not in KNOWN[table]:
            raise ValueError(f"--vary {name}: unknown parameter; expected TABLE.KEY of the scene file, e.g. flow.Ca_f")
        found = [(table, key)]
    else:
        found = [(t, name) for t in KNOWN if name in KNOWN[t]]
        if not found:
            keys = sorted(f"{t}.{k}" for t in VARIABLE_TABLES for k in KNOWN[t])
            raise ValueError(f"--vary {name}: unknown parameter; expected one of {', '.join(keys)}")
        if len(found) > 1:
            raise ValueError(f"--vary {name}: ambiguous, give the table: {' or '.join(f'{t}.{k}' for t, k in found)}")
    table, key = found[0]
    if table not in VARIABLE_TABLES:
        raise ValueError(
            f"--vary {table}.{key}: [{table}] is shared by every case of a sweep (one save grid and solver, "
            f"one output name); vary a key of {', '.join(f'[{t}]' for t in VARIABLE_TABLES)}"
        )
    return table, key


def _typed(full: str, kind: type, v):
    """A value of `--vary` as the key's type (numbers from text, ints for integer keys)."""
    try:
        if kind is bool:
            if isinstance(v, str) and v.lower() in ("true", "false"):
                return v.lower() == "true"
            if isinstance(v, bool):
                return v
            raise ValueError
        if kind is int:
            f = float(v)
            if f != int(f):
                raise ValueError
            return int(f)
        if kind is float:
            f = float(v)
            if not math.isfinite(f):
                raise ValueError
            return f
        return str(v)
    except (TypeError, ValueError, OverflowError):
        what = {bool: "true or false", int: "an integer", float: "a finite number"}.get(kind, "a string")
        raise ValueError(f"--vary {full}: expected {what}, got {v!r}") from None


@dataclasses.dataclass(frozen=True)
class Case:
    """One case of a sweep: the varied parameters' values, by full name (`flow.Ca_f`)."""

    values: tuple[tuple[str, Any], ...]

    def scene(self, base: Scene) -> Scene:
        tables: dict[str, dict] = {}
        for full, v in self.values:
            table, key = full.split(".")
            tables.setdefault(table, {})[key] = v
        return base.replace(**tables)


def cases(scene: Scene, vary: Sequence[Vary]) -> list[Case]:
    """The outer product of the varied values (the first `Vary` slowest), checked against the scene's
    keys and types; a `ValueError` naming the parameter."""
    if not vary:
        raise ValueError("--vary: a sweep needs at least one varied parameter")
    axes = []
    seen = set()
    for v in vary:
        table, key = resolve_name(v.name)
        full = f"{table}.{key}"
        if full in seen:
            raise ValueError(f"--vary {full}: given twice")
        seen.add(full)
        if table == "electric" and scene.electric is None:
            raise ValueError(f"--vary {full}: the scene has no [electric] table")
        if scene.physical is not None and key in scene.physical.group_values():
            raise ValueError(
                f"--vary {full}: the scene derives it from [physical] ({key} = {scene.physical.formula(key)}); "
                "vary it in a scene that gives it directly"
            )
        kind = KNOWN[table][key]
        axes.append([(full, _typed(full, kind, x)) for x in v.values])
    n = math.prod(len(a) for a in axes)
    if n > MAX_CASES:
        raise ValueError(f"--vary: {n} cases; at most {MAX_CASES}")
    return [Case(tuple(c)) for c in itertools.product(*axes)]


__all__ = ["MAX_CASES", "VARIABLE_TABLES", "Case", "Vary", "cases", "resolve_name"]
