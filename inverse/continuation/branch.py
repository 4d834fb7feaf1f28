"""What a continuation returns: the `Branch` (per point the parameter, D, the stability by
symmetry class, the meridian) and its located folds and bifurcations (`Event`)."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class Event:
    """A fold or a bifurcation: its `kind` ("fold"/"bifurcation"), the symmetry class whose
    eigenvalue crosses zero (None for a fold), the located parameter and D, the branch points
    it lies between, and the located state."""

    kind: str
    parameter: float
    deformation: float
    between: tuple[int, int]
    symmetry: str | None
    r: np.ndarray
    y: np.ndarray
    located: bool

    def describe(self, name: str) -> str:
        what = self.kind if self.symmetry is None else f"{self.kind} ({self.symmetry} modes)"
        return f"{what} at {name} = {self.parameter:.6g}, D = {self.deformation:.6g}" + (
            "" if self.located else " (not located)"
        )


@dataclasses.dataclass
class Branch:
    """A steady branch: per point the parameter, D, the max |dx/dt| and the bordered residual,
    dp/ds, the arclength, the leading eigenvalues by class, the Newton iterations, the meridian;
    the folds and bifurcations located; `status` "ok" (reached `stop`) or why it ended."""

    name: str
    parameter: np.ndarray
    deformation: np.ndarray
    rate: np.ndarray
    residual: np.ndarray
    dp_ds: np.ndarray
    arclength: np.ndarray
    symmetric: np.ndarray  # complex: the leading eigenvalue of the up-down symmetric modes
    antisymmetric: np.ndarray
    coupling: np.ndarray
    dimple: np.ndarray  # max(y) - y(pole): > 0 biconcave, 0 once the poles have opened
    iterations: np.ndarray
    r: np.ndarray
    y: np.ndarray
    folds: list[Event]
    bifurcations: list[Event]
    status: str
    method: str

    @property
    def ok(self) -> bool:
        """The branch reached `stop` (or, with `end_at_fold`, a fold)."""
        return self.status in ("ok", "fold")

    def __len__(self) -> int:
        return int(self.parameter.size)

    def line(self, k: int) -> str:
        """One point as a line: parameter, D to 6 digits, stability by class."""
        return point_line(self.name, self.parameter[k], self.deformation[k], self.symmetric[k], self.antisymmetric[k])


def point_line(name: str, p: float, d: float, sym: complex, anti: complex) -> str:
    def cls(ev):
        return f"{'stable' if ev.real < 0 else 'UNSTABLE'} ({ev.real:+.3e})"

    return f"{name} = {p:.6g}  D = {d:.6g}  symmetric: {cls(sym)}  antisymmetric: {cls(anti)}"


__all__ = ["Branch", "Event", "point_line"]
