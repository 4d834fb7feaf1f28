r"""Scenes: one physical set-up (rest shape, membrane law, bending, flow, run controls).

A scene is read from TOML (nondimensional groups; physical units arrive with
the product work) and validated before anything compiles: every error names the
field and its valid range. `Scene.build()` returns the `CapsuleModel` with only
the physics the scene uses (no bending terms at $\kappa_b=0$, no double layer at
$\lambda=1$).
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np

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
}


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

    def __post_init__(self):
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
        check_range("membrane.kappa_b", self.kappa_b, 0.0, 1.0)
        check_range("membrane.c0", self.c0, -100.0, 100.0)
        check_range("flow.Ca_f", self.Ca_f, -10.0, 10.0)
        check_range("flow.viscosity_ratio", self.viscosity_ratio, 1e-3, 1e3)
        check_range("flow.kinematic_factor", self.kinematic_factor, 0.0, None, lo_open=True)
        check_range("run.t_end", self.t_end, 0.0, None, lo_open=True)
        check_range("run.save_every", self.save_every, 0.0, None, lo_open=True)
        check_range("run.rtol", self.rtol, 1e-14, 1.0)
        check_range("run.atol", self.atol, 0.0, 1.0, lo_open=True)
        check_range("run.steady_tol", self.steady_tol, 0.0, None, lo_open=True)
        if self.dt is not None:
            check_range("run.dt", self.dt, 0.0, self.t_end, lo_open=True)
        if self.solver == "euler" and self.dt is None:
            raise ValueError("run.dt: the fixed-step Euler solver needs a time step")

    @classmethod
    def from_toml(cls, path: str | Path) -> "Scene":
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"{path}: malformed TOML: {e}") from None
        return cls.from_dict(data, base=path.parent)

    @classmethod
    def from_dict(cls, data: dict, base: Path | None = None) -> "Scene":
        kw = {}
        for table, values in data.items():
            if table not in _KNOWN:
                raise ValueError(f"unknown table [{table}]; expected one of {sorted(_KNOWN)}")
            for key, v in values.items():
                if key not in _KNOWN[table]:
                    raise ValueError(f"unknown key {table}.{key}; expected one of {sorted(_KNOWN[table])}")
                name = {("shape", "kind"): "shape", ("membrane", "law"): "law", ("flow", "kind"): "flow",
                        ("run", "dt"): "dt", ("shape", "file"): "contour_file", ("scene", "name"): "name"}.get((table, key), key)
                if (table, key) == ("shape", "file") and base is not None:
                    v = str((base / v).resolve())
                if (table, key) == ("scene", "description"):
                    continue
                kw[name] = v
        return cls(**kw)

    def as_dict(self) -> dict:
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}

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
