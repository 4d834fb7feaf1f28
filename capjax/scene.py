r"""Scenes: one physical set-up (rest shape, membrane law, bending, flow, run controls).

A scene is read from TOML and validated before anything compiles: every error
names the field, its unit and its valid range. Each physical quantity may be
given as a nondimensional group (`[flow] Ca_f = 0.1`) or, in a `[physical]`
table, as a string with units (`strain_rate = "10 1/s"`, see `capjax.units`),
from which the group is derived; giving both is an error. `Scene.resolved()`
is the fully resolved scene (physical inputs, scales, derived groups and every
nondimensional field) that goes into each output. `Scene.build()` returns the
`CapsuleModel` with only the physics the scene uses (no bending terms at
$\kappa_b=0$, no double layer at $\lambda=1$).
"""

from __future__ import annotations

import dataclasses
import json
import re
import tomllib
from pathlib import Path

import numpy as np

from . import units
from ._checks import check_range
from .capsule import Bending, CapsuleModel
from .flow.farfield import Extensional, Quiescent
from .geometry import shapes
from .membrane.laws import ConstantTension, NeoHookean, Skalak

SHAPES = ("sphere", "legendre_p2", "evans_fung", "contour")
LAWS = ("skalak", "neo_hookean", "drop")
FLOWS = ("extensional", "quiescent")
_KNOWN = {
    "scene": {"name", "description"},
    "shape": {"kind", "n", "epsilon", "file"},
    "membrane": {"law", "C", "young_modulus", "shear_modulus", "tension", "kappa_b", "c0"},
    "flow": {"kind", "Ca_f", "viscosity_ratio", "kinematic_factor"},
    "run": {"t_end", "save_every", "solver", "rtol", "atol", "dt", "steady_tol", "max_steps"},
    "physical": set(units.QUANTITIES),
}
# TOML (table, key) -> Scene field, where the names differ
_FIELD = {("shape", "kind"): "shape", ("membrane", "law"): "law", ("flow", "kind"): "flow",
          ("shape", "file"): "contour_file", ("scene", "name"): "name"}
# run controls that may change between a run and its resume
RESUMABLE_CHANGES = ("t_end", "max_steps")


_NAME = re.compile(r"^[A-Za-z0-9_.+-]+$")


def _typed(where: str, field: str, v):
    """Check a TOML value's type against the Scene field's; ints are accepted for floats."""
    kind = _TYPES.get(field, float)
    if kind is str:
        if not isinstance(v, str):
            raise ValueError(f"{where}: expected a string, got {v!r}")
        return v
    if kind is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise ValueError(f"{where}: expected an integer, got {v!r}")
        return v
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        hint = ""
        if isinstance(v, str):
            hint = ("; quantities with units go in the [physical] table, e.g. strain_rate = \"10 1/s\" "
                    f"(keys: {', '.join(sorted(units.QUANTITIES))})")
        raise ValueError(f"{where}: expected a nondimensional number, got {v!r}{hint}")
    return float(v)


@dataclasses.dataclass(frozen=True)
class Scene:
    name: str = "scene"
    shape: str = "evans_fung"
    n: int = 32
    epsilon: float = 0.0
    contour_file: str | None = None
    law: str = "skalak"
    C: float = 1.0
    young_modulus: float = 1.0
    shear_modulus: float | None = None
    tension: float = 1.0
    kappa_b: float = 0.0
    c0: float = 0.0
    flow: str = "extensional"
    Ca_f: float = 0.1
    viscosity_ratio: float = 1.0
    kinematic_factor: float = 1.0
    t_end: float = 100.0
    save_every: float = 5.0
    solver: str = "tsit5"
    rtol: float = 1e-6
    atol: float = 1e-8
    dt: float | None = None
    steady_tol: float = 1e-5
    max_steps: int = 20000
    description: str = ""
    physical: units.Physical | None = dataclasses.field(default=None, compare=True)

    def _name(self, table_key: str) -> str:
        """`table.key` for messages; a group derived from [physical] says so, with its formula."""
        field = table_key.split(".", 1)[1]
        f = None if self.physical is None else self.physical.formula(field)
        return table_key if f is None else f"{table_key} (= {f}, derived from [physical])"

    def __post_init__(self):
        n = self._name
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise ValueError(f"scene.name: must be letters, digits or '._+-' (it names the output files), got {self.name!r}")
        if self.shape not in SHAPES:
            raise ValueError(f"shape.kind: must be one of {SHAPES}, got {self.shape!r}")
        if self.law not in LAWS:
            raise ValueError(f"membrane.law: must be one of {LAWS}, got {self.law!r}")
        if self.flow not in FLOWS:
            raise ValueError(f"flow.kind: must be one of {FLOWS}, got {self.flow!r}")
        if self.solver not in ("tsit5", "kvaerno5", "euler"):
            raise ValueError(f"run.solver: must be one of ('tsit5', 'kvaerno5', 'euler'), got {self.solver!r}")
        if not isinstance(self.n, int) or self.n < 8 or self.n > 256 or self.n % 2:
            raise ValueError(f"shape.n: must be an even integer in [8, 256], got {self.n!r}")
        if self.shape == "legendre_p2":
            check_range("shape.epsilon", self.epsilon, -0.95, 1.9)
        if self.shape == "contour" and not self.contour_file:
            raise ValueError("shape.file: a contour scene needs the path of an (r, y) text file")
        check_range("membrane.C", self.C, 0.0, 1e4, lo_open=True)
        check_range("membrane.young_modulus", self.young_modulus, 0.0, None, lo_open=True)
        if self.shear_modulus is not None:
            check_range("membrane.shear_modulus", self.shear_modulus, 0.0, None, lo_open=True)
        check_range("membrane.tension", self.tension, 0.0, None, lo_open=True)
        check_range(n("membrane.kappa_b"), self.kappa_b, 0.0, 1.0)
        check_range(n("membrane.c0"), self.c0, -100.0, 100.0)
        check_range(n("flow.Ca_f"), self.Ca_f, -10.0, 10.0)
        check_range(n("flow.viscosity_ratio"), self.viscosity_ratio, 1e-3, 1e3)
        check_range("flow.kinematic_factor", self.kinematic_factor, 0.0, None, lo_open=True)
        check_range(n("run.t_end"), self.t_end, 0.0, None, lo_open=True)
        check_range(n("run.save_every"), self.save_every, 0.0, None, lo_open=True)
        check_range("run.rtol", self.rtol, 1e-14, 1.0)
        check_range("run.atol", self.atol, 0.0, 1.0, lo_open=True)
        check_range("run.steady_tol", self.steady_tol, 0.0, None, lo_open=True)
        if self.dt is not None:
            check_range("run.dt", self.dt, 0.0, self.t_end, lo_open=True)
        if self.solver == "euler" and self.dt is None:
            raise ValueError("run.dt: the fixed-step Euler solver needs a time step")

    @classmethod
    def from_toml(cls, path: str | Path) -> "Scene":
        """Read a scene file; `[scene] name` defaults to the file's stem (it names the outputs)."""
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as e:
            raise ValueError(f"{path}: cannot read the scene file ({e.strerror or e})") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"{path}: malformed TOML: {e}") from None
        data.setdefault("scene", {}).setdefault("name", path.stem)
        return cls.from_dict(data, base=path.parent)

    @classmethod
    def from_dict(cls, data: dict, base: Path | None = None) -> "Scene":
        kw = {}
        for table, values in data.items():
            if table not in _KNOWN:
                raise ValueError(f"unknown table [{table}]; expected one of {sorted(_KNOWN)}")
            if not isinstance(values, dict):
                raise ValueError(f"[{table}] must be a table, got {values!r}")
            if table == "physical":
                continue
            for key, v in values.items():
                if key not in _KNOWN[table]:
                    raise ValueError(f"unknown key {table}.{key}; expected one of {sorted(_KNOWN[table])}")
                name = _FIELD.get((table, key), key)
                kw[name] = _typed(f"{table}.{key}", name, v)
                if (table, key) == ("shape", "file") and base is not None:
                    kw[name] = str((base / v).resolve())
        if "physical" in data:
            phys = units.resolve(data["physical"], law=kw.get("law", cls.law), C=kw.get("C", cls.C))
            for field, value in phys.group_values().items():
                if field in kw:
                    table = units.group_table(field)
                    raise ValueError(f"{table}.{field} is given and also derived from [physical] "
                                     f"({field} = {phys.formula(field)}): give one of them")
                kw[field] = value
            kw["physical"] = phys
        return cls(**kw)

    def as_dict(self) -> dict:
        """The nondimensional fields (what `build` uses), without the [physical] record."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None and k != "physical"}

    def resolved(self) -> dict:
        """The fully resolved scene: every nondimensional field, and the physical inputs,
        scales and derived groups where the scene had a [physical] table. JSON-ready."""
        return {"nondimensional": self.as_dict(),
                "physical": None if self.physical is None else self.physical.as_dict()}

    def to_json(self) -> str:
        return json.dumps(self.resolved(), sort_keys=True)

    @classmethod
    def from_resolved(cls, d: dict | str) -> "Scene":
        """Rebuild a scene from `resolved()` (or its JSON, e.g. a result file's `scene` attribute)."""
        d = json.loads(d) if isinstance(d, str) else d
        names = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d["nondimensional"].items() if k in names}
        if d.get("physical"):
            kw["physical"] = units.Physical.from_dict(d["physical"])
        return cls(**kw)

    def differences(self, other: "Scene", ignore=()) -> list[str]:
        """Fields that differ between two scenes (for resuming a run with a changed scene)."""
        a, b = self.as_dict(), other.as_dict()
        return sorted(k for k in set(a) | set(b) if k not in ignore and k != "description" and a.get(k) != b.get(k))

    def time_unit_s(self) -> float | None:
        """t_H = mu a / E_s in seconds, where the scene gave physical units."""
        return None if self.physical is None else self.physical.scale("t_H")

    def groups(self) -> list[tuple[str, float, str]]:
        """The nondimensional groups this scene uses: (name, value, origin), origin being
        "given" or the [physical] formula it was derived with."""
        out = []

        def add(name, value, table):
            f = None if self.physical is None else self.physical.formula(name)
            out.append((f"{table}.{name}", value, "given" if f is None else f"= {f}"))

        if self.flow == "extensional":
            add("Ca_f", self.Ca_f, "flow")
        add("viscosity_ratio", self.viscosity_ratio, "flow")
        if self.kinematic_factor != 1.0:
            add("kinematic_factor", self.kinematic_factor, "flow")
        if self.law == "skalak":
            add("C", self.C, "membrane")
        if self.law == "drop":
            add("tension", self.tension, "membrane")
        elif self.shear_modulus is not None:
            add("shear_modulus", self.shear_modulus, "membrane")
        elif self.young_modulus != 1.0:
            add("young_modulus", self.young_modulus, "membrane")
        if self.kappa_b > 0:
            add("kappa_b", self.kappa_b, "membrane")
            add("c0", self.c0, "membrane")
        if self.shape == "legendre_p2":
            add("epsilon", self.epsilon, "shape")
        return out

    def time_scales(self) -> list[tuple[str, float, float | None]]:
        """(description, value in units of t_H, value in seconds or None)."""
        th = self.time_unit_s()
        sec = (lambda x: None) if th is None else (lambda x: x * th)  # noqa: E731
        unit = "E_s" if self.law != "drop" else "the interfacial tension"
        out = [(f"t_H = mu a / {unit} (time unit)", 1.0, sec(1.0))]
        if self.flow == "extensional" and self.Ca_f != 0:
            out.append(("1 / strain rate = t_H / |Ca_f|", 1.0 / abs(self.Ca_f), sec(1.0 / abs(self.Ca_f))))
        if self.kinematic_factor != 1.0:
            out.append(("t_H / k_f (membrane response)", 1.0 / self.kinematic_factor, sec(1.0 / self.kinematic_factor)))
        out.append(("run.t_end", self.t_end, sec(self.t_end)))
        out.append(("run.save_every", self.save_every, sec(self.save_every)))
        return out

    def rest_shape(self) -> tuple[np.ndarray, np.ndarray]:
        if self.shape == "sphere":
            return shapes.sphere(self.n)
        if self.shape == "legendre_p2":
            return shapes.legendre_p2(self.n, self.epsilon)
        if self.shape == "evans_fung":
            return shapes.evans_fung(self.n)
        data = np.loadtxt(self.contour_file, comments="#", delimiter=None, ndmin=2)
        if data.shape[1] < 2:
            raise ValueError(f"shape.file: {self.contour_file} needs two columns (r, y)")
        r, y, _ = shapes.from_contour(data[:, 0], data[:, 1], self.n)
        return r, y

    def membrane_law(self):
        if self.law == "skalak":
            if self.shear_modulus is not None:
                return Skalak(shear_modulus=self.shear_modulus, dilatation=self.C)
            return Skalak.from_young(self.young_modulus, self.C)
        if self.law == "neo_hookean":
            g = self.shear_modulus if self.shear_modulus is not None else self.young_modulus / 3.0
            return NeoHookean(shear_modulus=g)
        return ConstantTension(tension=self.tension)

    def build(self) -> CapsuleModel:
        r, y = self.rest_shape()
        far = Extensional(rate=self.Ca_f) if self.flow == "extensional" else Quiescent()
        bend = Bending(self.kappa_b, self.c0) if self.kappa_b > 0 else None
        return CapsuleModel.create(
            r, y, self.membrane_law(), far, bend,
            viscosity_ratio=self.viscosity_ratio, kinematic_factor=self.kinematic_factor,
        )

    def save_times(self) -> np.ndarray:
        return np.arange(self.save_every, self.t_end + 1e-12, self.save_every)


_TYPES = {"name": str, "description": str, "shape": str, "contour_file": str, "law": str, "flow": str,
          "solver": str, "n": int, "max_steps": int}
