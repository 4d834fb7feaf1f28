r"""The tables of a scene file, one frozen dataclass each: `[shape]`, `[membrane]`, `[flow]`,
`[electric]` and `[run]`.

A spec's fields are its table's keys (a field's type is the key's type; `key_types`), and
each spec builds its part of the model. The valid ranges are those of the physics Modules
the spec builds (`Skalak`, `Bending`, `Extensional`, `MembraneElectrics`, `ElectricField`,
`SolveOptions`, ...), checked by building them when the spec is made; the spec re-words the
Module's message to name the scene file's key (`_checks.renamed`). The names the scene
files use for choices (`"skalak"`, `"full"`, `"tsit5"`) become objects here, once.

The result files store a scene as one flat JSON record of its fields (`Scene.resolved`);
where a field's flat name differs from its key it is the field's `metadata["json"]`
(`shape.kind` is stored as `shape`, `shape.file` as `contour_file`, `flow.kind` as `flow`).
"""

from __future__ import annotations

import dataclasses
import io
import typing
import warnings
from pathlib import Path
from typing import ClassVar

import numpy as np

from .._checks import N_MAX, check_intervals, check_range, renamed
from ..capsule import Bending, check_kinematic_factor
from ..electrostatics.applied import ElectricField
from ..electrostatics.charging import FullCharging, MembraneElectrics, SimplifiedCharging
from ..flow.boundary_integral import resolve_viscosity_ratio
from ..flow.farfield import AbstractFarField, Extensional, Quiescent
from ..geometry import shapes
from ..integrate.accuracy import AccuracyTarget
from ..integrate.options import SolveOptions, solver_from_name
from ..membrane.laws import AbstractMembraneLaw, ConstantTension, NeoHookean, Skalak

# the scene files' names of the charging laws
CHARGING = {"full": FullCharging, "simplified": SimplifiedCharging}


def key_types(spec: type) -> dict[str, type]:
    """A spec's TOML keys and the type each expects (`float | None` expects a float)."""
    hints = typing.get_type_hints(spec)
    out = {}
    for f in dataclasses.fields(spec):
        args = [a for a in typing.get_args(hints[f.name]) if a is not type(None)]
        out[f.name] = args[0] if args else hints[f.name]
    return out


def json_name(f: dataclasses.Field) -> str:
    """The field's name in the flat record of the result files."""
    return f.metadata.get("json", f.name)


def read_text(path: str | Path, limit: int, what: str = "") -> str:
    """The text of a regular UTF-8 file of at most `limit` bytes, else a `ValueError` naming `what: path`."""
    path = Path(path)
    where = f"{what}: {path}" if what else str(path)
    try:
        if not path.is_file():
            kind = "a folder" if path.is_dir() else "not a regular file" if path.exists() else "no such file"
            raise ValueError(f"{where}: {kind}")
        with open(path, "rb") as f:
            data = f.read(limit + 1)
    except OSError as e:
        raise ValueError(f"{where}: cannot read it ({e.strerror or e})") from None
    if len(data) > limit:
        raise ValueError(f"{where}: larger than the limit of {limit / 1e6:g} MB")
    try:
        return data.decode("utf-8-sig")  # a byte-order mark is allowed
    except UnicodeDecodeError:
        raise ValueError(f"{where}: not a text file (UTF-8)") from None


def _choice(key: str, value, choices) -> None:
    if value not in choices:
        raise ValueError(f"{key}: must be one of {tuple(choices)}, got {value!r}")


@dataclasses.dataclass(frozen=True)
class ShapeSpec:
    """`[shape]`: the rest shape, `kind` on `n` intervals (`epsilon` of a `legendre_p2`, `file` of a
    `contour`: an (r, y) text file)."""

    kind: str = dataclasses.field(default="evans_fung", metadata={"json": "shape"})
    n: int = 32
    epsilon: float = 0.0
    file: str | None = dataclasses.field(default=None, metadata={"json": "contour_file"})

    KINDS: ClassVar[tuple[str, ...]] = ("sphere", "legendre_p2", "evans_fung", "contour")
    MAX_FILE_BYTES: ClassVar[int] = 10_000_000  # a contour file: some 10^5 points

    def __post_init__(self):
        _choice("shape.kind", self.kind, self.KINDS)
        check_intervals("shape.n", self.n)
        if self.kind == "legendre_p2":
            self.rest_shape()  # `shapes.legendre_p2` checks epsilon
        if self.kind == "contour":
            if not self.file:
                raise ValueError("shape.file: a contour scene needs the path of an (r, y) text file")
            self.rest_shape()  # reads and checks the file (`shapes.from_contour`)

    def rest_shape(self) -> tuple[np.ndarray, np.ndarray]:
        if self.kind == "sphere":
            return shapes.sphere(self.n)
        if self.kind == "legendre_p2":
            with renamed({"epsilon": "shape.epsilon"}):
                return shapes.legendre_p2(self.n, self.epsilon)
        if self.kind == "evans_fung":
            return shapes.evans_fung(self.n)
        assert self.file is not None  # a contour scene has a file (`__post_init__`)
        text = read_text(self.file, self.MAX_FILE_BYTES, "shape.file")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "input contained no data": refused below
                data = np.loadtxt(io.StringIO(text), comments="#", ndmin=2)
        except ValueError as e:
            raise ValueError(f"shape.file: {self.file}: not a table of numbers ({e})") from None
        if data.size == 0:
            raise ValueError(f"shape.file: {self.file}: no data rows (r, y per line)")
        if data.ndim != 2 or data.shape[1] < 2:
            raise ValueError(f"shape.file: {self.file}: needs two columns (r, y), got {data.shape[-1]}")
        with renamed({"contour": f"shape.file: {self.file}"}):
            r, y, _ = shapes.from_contour(data[:, 0], data[:, 1], self.n)
        return r, y


@dataclasses.dataclass(frozen=True)
class MembraneSpec:
    """`[membrane]`: the constitutive `law` with its moduli (in units of $E_s$), and bending
    (`kappa_b` = 0: none)."""

    law: str = "skalak"
    C: float = 1.0
    young_modulus: float = 1.0
    shear_modulus: float | None = None
    tension: float = 1.0
    kappa_b: float = 0.0
    c0: float = 0.0

    LAWS: ClassVar[tuple[str, ...]] = ("skalak", "neo_hookean", "drop")

    def __post_init__(self):
        _choice("membrane.law", self.law, self.LAWS)
        self.membrane_law()
        self.bending()

    def membrane_law(self) -> AbstractMembraneLaw:
        g = "membrane.shear_modulus" if self.shear_modulus is not None else "membrane.young_modulus / 3"
        names = {
            "dilatation C": "membrane.C",
            "young_modulus E_s": "membrane.young_modulus",
            "shear_modulus G": g if self.law == "neo_hookean" else "membrane.shear_modulus",
            "tension gamma": "membrane.tension",
        }
        with renamed(names):
            if self.law == "skalak":
                if self.shear_modulus is not None:
                    return Skalak(shear_modulus=self.shear_modulus, dilatation=self.C)
                return Skalak.from_young(self.young_modulus, self.C)
            if self.law == "neo_hookean":
                g = self.shear_modulus if self.shear_modulus is not None else self.young_modulus / 3.0
                return NeoHookean(shear_modulus=g)
            return ConstantTension(tension=self.tension)

    def bending(self) -> Bending | None:
        """Helfrich bending, or None at `kappa_b` = 0 (then no bending terms are compiled)."""
        if self.kappa_b == 0:
            return None
        with renamed({"kappa_b": "membrane.kappa_b (0: no bending)", "c0": "membrane.c0"}):
            return Bending(self.kappa_b, self.c0)


@dataclasses.dataclass(frozen=True)
class FlowSpec:
    """`[flow]`: the far field `kind` (None: `extensional`, or `quiescent` in an electric scene;
    the `Scene` settles it), its capillary number, the viscosity ratio and the kinematic factor."""

    kind: str | None = dataclasses.field(default=None, metadata={"json": "flow"})
    Ca_f: float = 0.1
    viscosity_ratio: float = 1.0
    kinematic_factor: float = 1.0

    KINDS: ClassVar[tuple[str, ...]] = ("extensional", "quiescent")

    def __post_init__(self):
        if self.kind is not None:
            _choice("flow.kind", self.kind, self.KINDS)
        self.far_field()
        with renamed(
            {"viscosity_ratio lambda": "flow.viscosity_ratio", "kinematic_factor k_f": "flow.kinematic_factor"}
        ):
            resolve_viscosity_ratio(self.viscosity_ratio)
            check_kinematic_factor(self.kinematic_factor)

    def far_field(self) -> AbstractFarField:
        if self.kind == "quiescent":
            return Quiescent()
        with renamed({"Ca_f": "flow.Ca_f"}):
            return Extensional(rate=self.Ca_f)


@dataclasses.dataclass(frozen=True)
class ElectricSpec:
    """`[electric]`: a uniform field along the axis (see the `capjax.scene` docstring for the keys)."""

    Ca_e: float | None = None
    sigma_r: float | None = None
    eps_r: float = 1.0
    Cm: float | None = None
    Gm: float = 0.0
    omega: float = 0.0
    omega_unit: str = "t_e"
    charging: str = "full"
    periodic: bool = False
    t_H: float | None = None

    OMEGA_UNITS: ClassVar[tuple[str, ...]] = ("t_e", "t_cap", "Cm_t_e")
    # the groups without a default, and the [physical] inputs that give them
    REQUIRED: ClassVar[dict[str, str]] = {
        "Ca_e": "physical.field_strength",
        "sigma_r": "physical.conductivity_in and conductivity_out",
        "Cm": "physical.membrane_capacitance",
    }

    def __post_init__(self):
        for f, how in self.REQUIRED.items():
            if getattr(self, f) is None:
                raise ValueError(f"electric.{f}: an electric scene needs it (or {how} in [physical])")
        _choice("electric.charging", self.charging, CHARGING)
        if self.omega_unit not in self.OMEGA_UNITS:
            raise ValueError(
                f"electric.omega_unit: must be one of {self.OMEGA_UNITS} (omega in 1/t_e, 1/t_cap with "
                f"t_cap = Cm (1/2 + 1/sigma_r) t_e, or 1/(Cm t_e)), got {self.omega_unit!r}"
            )
        if not isinstance(self.periodic, bool):
            raise ValueError(f"electric.periodic: expected true or false, got {self.periodic!r}")
        if self.t_H is not None:
            check_range("electric.t_H", self.t_H, 0.0, None, lo_open=True)
        self.field()

    def charging_time(self) -> float:
        r"""The paper's §2.3 $t_{cap}=\hat C_m(\frac12+\sigma_r^{-1})$, in $t_e$."""
        assert self.Cm is not None and self.sigma_r is not None  # required (`__post_init__`)
        return self.Cm * (0.5 + 1.0 / self.sigma_r)

    def omega_te(self) -> float:
        """The angular frequency in 1/t_e, converted from `omega_unit`."""
        per = {"t_e": 1.0, "t_cap": self.charging_time(), "Cm_t_e": self.Cm}[self.omega_unit]
        return self.omega / per

    def field(self) -> ElectricField:
        """The `ElectricField`: DC (`omega=None`) where the scene's omega is 0, read here once."""
        assert self.Ca_e is not None and self.sigma_r is not None and self.Cm is not None  # required
        with renamed({} if self.omega_unit == "t_e" else {"electric.omega": "electric.omega (in 1/t_e)"}):
            m = MembraneElectrics(
                conductivity_ratio=self.sigma_r, capacitance=self.Cm, permittivity_ratio=self.eps_r, conductance=self.Gm
            )
            w = self.omega_te()
            return ElectricField(
                capillary=self.Ca_e,
                membrane=m,
                omega=None if w == 0.0 else w,
                charging=CHARGING[self.charging](),
                periodic=self.periodic,
            )


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """`[run]`: end time and save interval (in the scene's time unit), the solver and its limits."""

    t_end: float = 100.0
    save_every: float = 5.0
    solver: str = "auto"  # chosen per model from its stiffness (`integrate.StiffnessRule`)
    rtol: float = 1e-6
    atol: float = 1e-8
    dt: float | None = None
    steady_tol: float = 1e-5
    max_steps: int = 20000
    volume_limit: float = 0.05  # stop as `volume_lost` beyond this relative volume drift
    conserve_volume: bool = False  # remove the net normal flux (`capsule.remove_net_flux`)
    accuracy: float | None = None  # N (shape.n unused) and the tolerances from this shape accuracy
    max_n: int = N_MAX  # the largest N an accuracy-driven run refines to

    MAX_SNAPSHOTS: ClassVar[int] = 100_000

    def __post_init__(self):
        check_range("run.t_end", self.t_end, 0.0, None, lo_open=True)
        check_range("run.save_every", self.save_every, 0.0, None, lo_open=True)
        if self.t_end / self.save_every > self.MAX_SNAPSHOTS:
            raise ValueError(
                f"run.save_every: got {self.save_every:g}, which with run.t_end = {self.t_end:g} makes "
                f"{self.t_end / self.save_every:.3g} snapshots; at most {self.MAX_SNAPSHOTS} are stored "
                f"(save_every >= {self.t_end / self.MAX_SNAPSHOTS:.3g})"
            )
        self.solve_options()
        self.accuracy_target()
        if self.dt is not None and self.dt > self.t_end:
            raise ValueError(f"run.dt: got {self.dt:g}, more than run.t_end = {self.t_end:g}")

    def save_times(self) -> np.ndarray:
        return np.arange(self.save_every, self.t_end + 1e-12, self.save_every)

    def accuracy_target(self) -> AccuracyTarget | None:
        """The accuracy-driven resolution (`integrate.accuracy`), or None for a run at `shape.n`."""
        if self.accuracy is None:
            check_intervals("run.max_n", self.max_n)
            return None
        return AccuracyTarget(self.accuracy, max_n=self.max_n)

    def solve_options(self) -> SolveOptions:
        """The run's solver and limits (the scene file's solver name turned into the diffrax solver)."""
        names = {
            "solver": "run.solver",
            "rtol": "run.rtol",
            "atol": "run.atol",
            "dt0": "run.dt",
            "max_steps": "run.max_steps",
            "steady_tol": "run.steady_tol",
            "volume_limit": "run.volume_limit",
        }
        with renamed(names):
            return SolveOptions(
                solver=solver_from_name(self.solver),
                rtol=self.rtol,
                atol=self.atol,
                dt0=self.dt,
                max_steps=self.max_steps,
                steady_tol=self.steady_tol,
                volume_limit=self.volume_limit,
            )


__all__ = [
    "CHARGING",
    "ElectricSpec",
    "FlowSpec",
    "MembraneSpec",
    "RunSpec",
    "ShapeSpec",
    "json_name",
    "key_types",
    "read_text",
]
