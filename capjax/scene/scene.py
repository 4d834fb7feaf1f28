r"""`Scene`: one physical set-up, the specs of its tables, read from TOML and written to JSON.

A scene file's tables are the `Scene`'s specs (`scene.shape.n`, `scene.run.t_end`, ...;
`capjax.scene.specs`), its `[scene]` table the scene's `name` and `description`, and its
`[physical]` table the resolved `units.Physical` record from which groups are derived.
Reading checks every key and type against the specs' fields, derives the groups from
`[physical]` (a group both given and derived is an error) and names, in every message, the
key and, for a derived group, its formula. `Scene.resolved()` is the flat record the result
files store; `Scene.from_resolved` reads it back (older result files included).
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import typing
from pathlib import Path

import tomllib

from .. import units
from .._checks import renamed
from ..capsule import CapsuleModel
from .specs import ElectricSpec, FlowSpec, MembraneSpec, RunSpec, ShapeSpec, json_name, key_types, read_text

# run controls that may change between a run and its resume
RESUMABLE_CHANGES = ("t_end", "max_steps")

# `name` is the outputs' file stem (OUT/NAME.nc, OUT/NAME.png, the hidden .NAME.nc.tmp while writing)
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]{0,199}")
MAX_DESCRIPTION = 10_000  # characters
MAX_SCENE_BYTES = 1_000_000


def _short(v) -> str:
    """`repr(v)`, cut to 60 characters (a message quotes a multi-megabyte value by its start)."""
    r = repr(v)
    return r if len(r) <= 60 else f"{r[:50]}... ({len(r)} characters)"


def _typed(where: str, kind: type, v):
    """Check a TOML value's type against the spec field's; ints are accepted for floats."""
    if kind is str:
        if not isinstance(v, str):
            raise ValueError(f"{where}: expected a string, got {_short(v)}")
        return v
    if kind is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise ValueError(f"{where}: expected an integer, got {_short(v)}")
        return v
    if kind is bool:
        if not isinstance(v, bool):
            raise ValueError(f"{where}: expected true or false, got {_short(v)}")
        return v
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        hint = ""
        if isinstance(v, str):
            hint = (
                '; quantities with units go in the [physical] table, e.g. strain_rate = "10 1/s" '
                f"(keys: {', '.join(sorted(units.QUANTITIES))})"
            )
        raise ValueError(f"{where}: expected a nondimensional number, got {_short(v)}{hint}")
    if isinstance(v, int) and abs(v) > 2**1023:  # beyond float64
        raise ValueError(f"{where}: expected a finite number, got an integer of {len(str(abs(v)))} digits")
    if not math.isfinite(v):
        raise ValueError(f"{where}: expected a finite number, got {v}")
    return float(v)


@dataclasses.dataclass(frozen=True)
class Scene:
    """A scene: `[scene]` name and description, the specs of `[shape]`, `[membrane]`, `[flow]`,
    `[electric]` (None: no field) and `[run]`, and the resolved `[physical]` table (or None)."""

    name: str = dataclasses.field(default="scene", metadata={"table": "scene"})
    description: str = dataclasses.field(default="", metadata={"table": "scene"})
    shape: ShapeSpec = dataclasses.field(default_factory=ShapeSpec)
    membrane: MembraneSpec = dataclasses.field(default_factory=MembraneSpec)
    flow: FlowSpec = dataclasses.field(default_factory=FlowSpec)
    electric: ElectricSpec | None = None
    run: RunSpec = dataclasses.field(default_factory=RunSpec)
    physical: units.Physical | None = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not _NAME.fullmatch(self.name):
            raise ValueError(
                "scene.name: must be 1 to 200 letters, digits or '_.+-', starting with a letter, digit or '_' "
                f"(it names the output files; default: the scene file's name), got {_short(self.name)}"
            )
        if not isinstance(self.description, str) or len(self.description) > MAX_DESCRIPTION:
            raise ValueError(
                f"scene.description: must be a string of at most {MAX_DESCRIPTION} characters, "
                f"got {_short(self.description)}"
            )
        if self.flow.kind is None:  # a field alone: the fluid is at rest
            object.__setattr__(
                self, "flow", dataclasses.replace(self.flow, kind="quiescent" if self.electric else "extensional")
            )
        k_f, t_h = self.flow.kinematic_factor, None if self.electric is None else self.electric.t_H
        if self.charge_state and t_h is not None and k_f != 1.0 and not math.isclose(k_f, 1.0 / t_h, rel_tol=1e-12):
            raise ValueError(
                f"flow.kinematic_factor = {k_f:g} contradicts electric.t_H = {t_h:g} "
                "(k_f = 1/t_H with a membrane charge state): give one of them"
            )

    # -- what the scene is --------------------------------------------------------------
    @property
    def charge_state(self) -> bool:
        """Whether the membrane charge is a state variable (an electric scene, not periodic): time in t_e."""
        return self.electric is not None and not self.electric.periodic

    @property
    def time_unit(self) -> str:
        """The unit of the scene's time: "t_e" with a membrane charge state, else "t_H"."""
        return "t_e" if self.charge_state else "t_H"

    def time_unit_s(self) -> float | None:
        """The scene's time unit in seconds (t_H = mu a / E_s, or t_e = eps_e eps0 / sigma_e with a
        membrane charge state), where the scene gave physical units."""
        return None if self.physical is None else self.physical.scale(self.time_unit)

    def t_H_in_te(self) -> float | None:
        """t_H / t_e: electric.t_H, else 1 / k_f with a membrane charge state (default 1), else unknown."""
        if self.electric is not None and self.electric.t_H is not None:
            return self.electric.t_H
        return 1.0 / self.flow.kinematic_factor if self.charge_state else None

    def kinematic_factor_used(self) -> float:
        """k_f the model gets: 1/t_H with a membrane charge state (t_H default 1), else flow.kinematic_factor."""
        t_h = None if self.electric is None else self.electric.t_H
        if self.charge_state and t_h is not None:
            return 1.0 / t_h
        return self.flow.kinematic_factor

    def build(self) -> CapsuleModel:
        """The `CapsuleModel` with only the physics the scene uses."""
        r, y = self.shape.rest_shape()
        return CapsuleModel.create(
            r,
            y,
            self.membrane.membrane_law(),
            self.flow.far_field(),
            self.membrane.bending(),
            viscosity_ratio=self.flow.viscosity_ratio,
            kinematic_factor=self.kinematic_factor_used(),
            electric=None if self.electric is None else self.electric.field(),
            conserve_volume=self.run.conserve_volume,
        )

    def check_fixed_resolution(self, what: str) -> None:
        """A `ValueError` for an accuracy-driven scene (`run.accuracy`) given to `what`, which runs at `shape.n`."""
        if self.run.accuracy is not None:
            raise ValueError(
                f"run.accuracy: {what} runs every model at the scene's shape.n = {self.shape.n}; the accuracy-driven "
                "N is `capjax run`'s (remove run.accuracy, or choose N with a `capjax run --accuracy` first)"
            )

    def replace(self, **tables: dict) -> Scene:
        """A copy with keys changed, by table: `scene.replace(shape={"n": 8}, run={"t_end": 40.0})`."""
        changes = {}
        for table, keys in tables.items():
            if table == "scene":
                changes.update(keys)
            elif table in TABLES:
                spec = getattr(self, table)
                changes[table] = TABLES[table](**keys) if spec is None else dataclasses.replace(spec, **keys)
            else:
                raise ValueError(f"unknown table [{table}]; expected one of {sorted(KNOWN)}")
        return dataclasses.replace(self, **changes)

    # -- reading -----------------------------------------------------------------------
    @classmethod
    def from_toml(cls, path: str | Path) -> Scene:
        """Read a scene file; `[scene] name` defaults to the file's stem (it names the outputs)."""
        path = Path(path)
        text = read_text(path, MAX_SCENE_BYTES)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"{path}: malformed TOML: {e}") from None
        if not data:
            raise ValueError(
                f"{path}: no tables; a scene file sets what differs from the defaults in tables "
                f"{', '.join(f'[{t}]' for t in KNOWN)} (docs/guide/scenes.md)"
            )
        if not isinstance(data.setdefault("scene", {}), dict):
            raise ValueError(f"[scene] must be a table, got {_short(data['scene'])}")
        data["scene"].setdefault("name", path.stem)
        return cls.from_dict(data, base=path.parent)

    @classmethod
    def from_dict(cls, data: dict, base: Path | None = None) -> Scene:
        """A scene from the tables of a scene file (relative paths are taken from `base`)."""
        tables: dict[str, dict] = {}
        for table, values in data.items():
            if not isinstance(values, dict):
                where = f"[{table}] must be a table" if table in KNOWN else f"{table}: a key outside any table"
                raise ValueError(f"{where}, got {_short(values)}; the tables are {sorted(KNOWN)}")
            if table not in KNOWN:
                raise ValueError(f"unknown table [{table}]; expected one of {sorted(KNOWN)}")
            if table == "physical":
                continue
            keys = KNOWN[table]
            for key, v in values.items():
                if key not in keys:
                    raise ValueError(f"unknown key {table}.{key}; expected one of {sorted(keys)}")
                v = _typed(f"{table}.{key}", keys[key], v)
                if (table, key) == ("shape", "file") and base is not None:
                    v = str((base / str(v)).resolve())
                tables.setdefault(table, {})[key] = v
        phys_table = data.get("physical", {})
        electric = "electric" in data or (
            isinstance(phys_table, dict) and any(k in phys_table for k in units.ELECTRIC_KEYS)
        )
        physical = None
        if "physical" in data:
            time_unit = "t_e" if electric and not tables.get("electric", {}).get("periodic", False) else "t_H"
            m = tables.get("membrane", {})
            physical = units.resolve(
                data["physical"], law=m.get("law", MembraneSpec.law), C=m.get("C", MembraneSpec.C), time_unit=time_unit
            )
            for field, value in physical.group_values().items():
                table = units.group_table(field) or ""  # every group has its table
                if field in tables.get(table, {}):
                    raise ValueError(
                        f"{table}.{field} is given and also derived from [physical] "
                        f"({field} = {physical.formula(field)}): give one of them"
                    )
                tables.setdefault(table, {})[field] = value
            omega_unit = tables.get("electric", {}).get("omega_unit", "t_e")
            if "omega" in physical.group_values() and omega_unit != "t_e":
                raise ValueError(
                    f"electric.omega_unit = {omega_unit!r}: omega derived from [physical] is in 1/t_e; "
                    "leave omega_unit out"
                )
        if electric:
            tables.setdefault("electric", {})
            flow = tables.setdefault("flow", {})
            if "kind" not in flow:  # a field alone: quiescent fluid; a strain rate given: extensional flow
                flow["kind"] = "extensional" if "Ca_f" in flow else "quiescent"
        return cls._assemble(tables, physical)

    @classmethod
    def _assemble(cls, tables: dict[str, dict], physical: units.Physical | None) -> Scene:
        """The scene of the tables' keys; a message on a group derived from [physical] gives its formula."""
        derived = (
            {}
            if physical is None
            else {
                f"{units.group_table(f)}.{f}": f"{units.group_table(f)}.{f} (= {formula}, derived from [physical])"
                for f, _, formula in physical.groups
            }
        )
        with renamed(derived):
            specs = {t: spec(**tables.get(t, {})) for t, spec in TABLES.items() if t != "electric" or t in tables}
            return cls(**tables.get("scene", {}), **specs, physical=physical)

    # -- the flat record of the result files ----------------------------------------------
    def as_dict(self) -> dict:
        """The nondimensional fields (what `build` uses) as one flat record, without the [physical] one."""
        out = {f.name: getattr(self, f.name) for f in _HEADER}
        for table in TABLES:
            spec = getattr(self, table)
            if spec is not None:
                out.update(
                    {
                        json_name(f): getattr(spec, f.name)
                        for f in dataclasses.fields(spec)
                        if getattr(spec, f.name) is not None
                    }
                )
        return out

    def resolved(self) -> dict:
        """The fully resolved scene: every nondimensional field, and the physical inputs,
        scales and derived groups where the scene had a [physical] table. JSON-ready."""
        return {
            "nondimensional": self.as_dict(),
            "physical": None if self.physical is None else self.physical.as_dict(),
        }

    def to_json(self) -> str:
        return json.dumps(self.resolved(), sort_keys=True)

    @classmethod
    def from_resolved(cls, d: dict | str) -> Scene:
        """Rebuild a scene from `resolved()` (or its JSON, e.g. a result file's `scene` attribute)."""
        record: dict = json.loads(d) if isinstance(d, str) else d
        tables: dict[str, dict] = {}
        for k, v in record["nondimensional"].items():
            if k in _FLAT:
                table, key = _FLAT[k]
                tables.setdefault(table, {})[key] = v
        physical = units.Physical.from_dict(record["physical"]) if record.get("physical") else None
        return cls._assemble(tables, physical)

    def differences(self, other: Scene, ignore=()) -> list[str]:
        """Fields that differ between two scenes (for resuming a run with a changed scene)."""
        a, b = self.as_dict(), other.as_dict()
        return sorted(k for k in set(a) | set(b) if k not in ignore and k != "description" and a.get(k) != b.get(k))


def _spec(hint) -> type | None:
    """The spec class of a `Scene` field's type (`ElectricSpec | None` -> `ElectricSpec`), or None."""
    args = [a for a in typing.get_args(hint) if a is not type(None)] or [hint]
    return (
        args[0]
        if isinstance(args[0], type) and dataclasses.is_dataclass(args[0]) and args[0] is not units.Physical
        else None
    )


_HINTS = typing.get_type_hints(Scene)
# the specs by table, the [scene] table's fields, every table's keys (name -> type), flat name -> (table, key)
TABLES: dict[str, type] = {f.name: s for f in dataclasses.fields(Scene) if (s := _spec(_HINTS[f.name])) is not None}
_HEADER = tuple(f for f in dataclasses.fields(Scene) if f.metadata.get("table") == "scene")
KNOWN: dict[str, dict[str, type]] = {
    "scene": {f.name: _HINTS[f.name] for f in _HEADER},
    **{t: key_types(spec) for t, spec in TABLES.items()},
    "physical": {k: str for k in units.QUANTITIES},
}
_FLAT: dict[str, tuple[str, str]] = {f.name: ("scene", f.name) for f in _HEADER} | {
    json_name(f): (t, f.name) for t, spec in TABLES.items() for f in dataclasses.fields(spec)
}

__all__ = ["KNOWN", "RESUMABLE_CHANGES", "TABLES", "Scene"]
