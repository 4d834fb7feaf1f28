"""The result of a fit and its JSON: `FitResult` (estimates, standard errors, physical moduli,
the fitted shape, the optimiser's record), the message of an optimistix result code and
`clean_json`, which makes any result JSON-ready (NaN and inf become null, numpy values Python ones)."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import TYPE_CHECKING, Any

import jax.numpy as jnp
import numpy as np
import optimistix as optx

if TYPE_CHECKING:
    from .problems import AbstractFitProblem
    from .steady import Steady


def clean_json(o: Any) -> Any:
    """`o` with non-finite floats as None and numpy scalars and arrays as Python numbers and lists."""
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, (np.floating, np.integer)):
        return clean_json(o.item())
    if isinstance(o, np.ndarray):
        return clean_json(o.tolist())
    if isinstance(o, dict):
        return {k: clean_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [clean_json(v) for v in o]
    return o


@dataclasses.dataclass
class FitResult:
    """Estimates with standard errors; nondimensional groups and, given mu and e, E_s and G."""

    names: tuple[str, ...]
    values: dict[str, float]
    rel_stderr: dict[str, float]  # standard error of log(value) = relative standard error
    correlation: list[list[float]]  # of the free log-parameters, in the order of `free`
    free: tuple[str, ...]
    chi2: float
    n_points: int
    reduced_chi2: float
    rms_distance_um: float
    success: bool
    message: str
    n_steps: int
    wall_s: float
    n_nodes: int
    method: str
    start: dict[str, float]
    physical: dict[str, dict[str, float | str]] = dataclasses.field(default_factory=dict)
    warnings: list[str] = dataclasses.field(default_factory=list)
    starts_tried: list[dict] = dataclasses.field(default_factory=list)
    gauss_newton_step_in_se: float = math.nan  # ~0 at a minimum (see GN_STEP_LIMIT)
    residual_correlation_factor: float = math.nan  # ~1 for independent noise (see residual_correlation_factor)
    growth_rate: float = math.nan  # 1/t_H, of the fitted steady state (< 0: stable; see steady_growth_rate)
    radius_um: float = math.nan  # the cell's equivalent radius: the observation's times its view's radius_ratio
    shape_r_um: list[float] | None = None  # the fitted steady meridian (nodes, north to south pole), in µm,
    shape_y_um: list[float] | None = None  # axial coordinate, in the observation's frame (`inverse.views`)
    # the edge noise: used (given or nominal), estimated from the residuals, how the errors treat it
    noise: dict = dataclasses.field(default_factory=dict)
    identifiability: dict = dataclasses.field(default_factory=dict)  # Fisher condition number, directions
    not_determined: dict[str, str] = dataclasses.field(default_factory=dict)  # free parameter -> reason
    score_test: dict = dataclasses.field(default_factory=dict)  # of the fixed parameters (`noise.ScoreTest`)
    notes: list[str] = dataclasses.field(default_factory=list)  # what the fit did about the noise, what it determines
    # not written out: the estimate's steady state (`inverse.steady.Steady`: the warm start of a refit) and
    # the problem fitted (`inverse.problems.AbstractFitProblem`, at the N the fit ended on, with a held
    # bending modulus's beta: what a forward check of the estimate must simulate)
    steady: "Steady | None" = dataclasses.field(default=None, repr=False, compare=False)
    problem: "AbstractFitProblem | None" = dataclasses.field(default=None, repr=False, compare=False)

    @classmethod
    def from_best(cls, best, unc, *, sigma_um: float, ok: bool, shape: dict, **fields) -> "FitResult":
        """The result of the kept start `best` (a `driver.StartOutcome`) with its `Uncertainty` `unc`:
        the misfit's size and rms distance (`sigma_um`: the edge noise in µm), the start, the
        uncertainty's fields and the fitted shape (`fitted_shape`); `fields` gives the rest."""
        m = int(best.rho.size)
        return cls(
            chi2=best.chi2,
            n_points=m,
            rms_distance_um=float(np.sqrt(best.chi2 / m) * sigma_um) if ok else math.nan,
            n_steps=int(best.n_steps),
            start={k: float(v) for k, v in best.start.items()},
            **fields,
            **unc.result_fields(),
            **shape,
        )

    def to_dict(self) -> dict:
        units = {"Ca_f": "1 (mu e a / E_s)", "Ca_e": "1 (eps_e eps0 a E0^2 / E_s)", "C": "1"}
        params = {
            k: {
                "value": v,
                "rel_stderr": self.rel_stderr.get(k),
                "units": units.get(k, "1"),
                "fitted": k in self.free,
                "determined": k not in self.not_determined,
                **({"not_determined": self.not_determined[k]} if k in self.not_determined else {}),
            }
            for k, v in self.values.items()
        }
        d = dataclasses.asdict(dataclasses.replace(self, steady=None, problem=None))
        d.pop("steady")
        d.pop("problem")
        d["parameters"] = params
        for k in ("values", "rel_stderr"):
            d.pop(k)
        d["units"] = {"rms_distance_um": "um", "wall_s": "s", "physical": "see each entry"}
        return d

    def to_json(self, **kw) -> str:
        return json.dumps(clean_json(self.to_dict()), indent=kw.pop("indent", 2), **kw)

    def summary(self) -> str:
        lines = [
            f"fit of {', '.join(self.free)} ({'converged' if self.success else 'NOT converged'}: {self.message}); "
            f"chi2/(M-k) = {self.reduced_chi2:.3g} with M = {self.n_points}, rms distance "
            f"{self.rms_distance_um:.3g} um, {self.n_steps} LM steps, {self.wall_s:.1f} s"
        ]
        for k, v in self.values.items():
            se = self.rel_stderr.get(k)
            if k in self.not_determined:
                lines.append(f"  {k}: not determined by the data ({v:.3g} kept, not reported)")
                continue
            lines.append(f"  {k} = {v:.5g}" + (f" +/- {100 * se:.2g} %" if se is not None else " (fixed)"))
        for k, q in self.physical.items():
            mark = f" ({q['not_determined']})" if "not_determined" in q else ""
            lines.append(f"  {k} = {q['value']:.4g} {q['units']} +/- {100 * q['rel_stderr']:.2g} %{mark}")
        lines += [f"  {n}" for n in self.notes]
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def fitted_shape(r, y, obs, ok: bool) -> dict:
    """The steady meridian at the estimate in µm, scaled and centred as the observation is (its view's
    frame, `inverse.views`; for a section: on its volume centroid): the `shape_r_um`, `shape_y_um`
    fields of a `FitResult`, empty where the solve failed."""
    if not ok:
        return {}
    rc, yc = obs.view.in_frame(jnp.asarray(r), jnp.asarray(y))
    return {
        "shape_r_um": (np.asarray(rc) * obs.radius_um).tolist(),
        "shape_y_um": (np.asarray(yc) * obs.radius_um).tolist(),
    }


def result_message(result) -> str:
    """The message of an `optimistix.RESULTS` code ("converged", "max steps reached", ...)."""
    if result == optx.RESULTS.successful:
        return "converged"
    for name in ("max_steps_reached", "nonlinear_max_steps_reached", "nonlinear_divergence"):
        if hasattr(optx.RESULTS, name) and result == getattr(optx.RESULTS, name):
            return name.replace("_", " ")
    return "failed"


__all__ = ["FitResult", "clean_json", "fitted_shape", "result_message"]
