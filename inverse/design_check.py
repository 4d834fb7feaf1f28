r"""The checks of a design: the metrics of a steady shape (D and the largest tension) and a plain
forward simulation at the designed parameters (`forward_check`), independent of the Newton-polished
steady state the design itself solves for (`inverse.design`).
"""

from __future__ import annotations

import dataclasses
import time

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from capjax.cache import StoredFunction
from capjax.capsule import CapsuleModel
from capjax.geometry.meridian import deformation, geometry
from capjax.integrate import SolveOptions, Status, StiffnessRule, simulate
from capjax.membrane import traction

from .derivative import STORED_SOURCES
from .problems import AbstractFitProblem
from .steady import max_rate


@dataclasses.dataclass
class ForwardCheck:
    """A plain forward simulation (no Newton polish) at the designed parameters."""

    deformation: float
    max_tension: float  # units of E_s
    max_tension_scaled: float  # units of the forcing's tension scale S (= max_tension / Ca)
    status: str
    t_final: float  # t_H
    num_steps: int
    max_rate: float  # max |dx/dt| at the final state (a / t_H)
    steady_tol: float
    wall_s: float
    target: float | None = None  # D*, or the limit in units of S
    achieved: float | None = None  # the checked quantity: D, or max_tension_scaled
    relative_error: float | None = None  # (achieved - target) / |target|
    max_tension_mN_per_m: float | None = None
    r: np.ndarray | None = dataclasses.field(default=None, repr=False)
    y: np.ndarray | None = dataclasses.field(default=None, repr=False)

    def to_dict(self) -> dict:
        d = {k: v for k, v in dataclasses.asdict(self).items() if k not in ("r", "y")}
        d["units"] = {
            "max_tension": "E_s",
            "max_tension_scaled": "S (tension scale of the forcing)",
            "t_final": "t_H = mu a / E_s",
            "max_rate": "a / t_H",
            "wall_s": "s",
            "max_tension_mN_per_m": "mN/m",
        }
        return d


def max_tension(model: CapsuleModel, r: Float[Array, " n1"], y: Float[Array, " n1"]) -> Float[Array, ""]:
    r"""$\max_j\max(\hat T_s,\hat T_\phi)$ over the nodes, in units of $E_s$ (the membrane law only:
    no flow solve; equal to `capjax.snapshot(...).max_tension`)."""
    ls, lp = traction.stretches(geometry(r, y), model.rest)
    t_s, t_p = model.law.tensions(ls, lp)
    return jnp.max(jnp.maximum(t_s, t_p))


def design_metrics(scene: AbstractFitProblem, theta, r, y):
    """(D, max tension in E_s, max tension in units of the forcing scale S = T / Ca)."""
    t = max_tension(scene.model(theta), r, y)
    return deformation(r, y), t, t / theta[0]


# the forward check's solve: tighter than the design's and the fit's own (rtol 1e-5; a plain trajectory, no
# Newton polish). Not tighter than 1e-6: a stiff check runs on the third-order W-solver, whose steps at
# rtol 1e-8 are 4.6 times shorter
FORWARD_CHECK = SolveOptions(rtol=1e-6, atol=1e-8, steady_tol=1e-5, max_steps=20000)


def _forward_solve(scene: AbstractFitProblem, theta, t1: float, options: SolveOptions):
    model = scene.model(theta)
    traj = simulate(model, t1, None, options=options)
    x = traj.state_final
    d, t, g = design_metrics(scene, theta, x.r, x.y)
    return x.r, x.y, d, t, g, max_rate(model, x), traj.t_final, traj.num_steps, traj.event_mask, traj.result


# kept across processes (`capjax.cache.StoredFunction`)
_forward = StoredFunction(_forward_solve, "inverse.design_check.forward", sources=STORED_SOURCES)


def forward_check(
    scene: AbstractFitProblem,
    theta,
    *,
    conditions=None,
    objective: str | None = None,
    target: float | None = None,
    t1: float = 3000.0,
    options: SolveOptions = FORWARD_CHECK,
) -> ForwardCheck:
    """Plain `simulate` of `scene` at `theta` from the rest shape to its steady-state event (no
    Newton polish), with tighter tolerances than the design's solves (`options`, with the scene's
    solver, or where that is the explicit Tsit5 the one `StiffnessRule` picks); D and the maximum tension
    of the final state, and, given the `objective` and its `target`, the relative error.

    At N = 12 the discretisation leaks volume at ~1e-6 / t_H, so the rate never falls much
    below that: keep `steady_tol` >= 1e-5 there (1e-6 ran to t1 at D ~ 0.2)."""
    theta = jnp.asarray(theta, dtype=jnp.float64)
    solver = scene.options.solver
    # the scene's explicit default cannot finish a stiff check (bending at large N, C >~ 50): the check
    # takes the solver `capjax run` would ("auto"), which is Tsit5 again where the scene is not stiff
    solver = StiffnessRule() if isinstance(solver, (diffrax.Tsit5, StiffnessRule)) else solver
    options = eqx.tree_at(lambda o: o.solver, options, solver)
    if options.steady_tol is None:
        raise ValueError("forward_check: options.steady_tol is None; the check runs to the steady-state event")
    options, _ = options.resolve(scene.model(theta))
    t0 = time.perf_counter()
    r, y, d, t, g, rate, tf, ns, mask, res = jax.block_until_ready(_forward(scene, theta, float(t1), options))
    wall = time.perf_counter() - t0
    fc = ForwardCheck(
        deformation=float(d),
        max_tension=float(t),
        max_tension_scaled=float(g),
        status=Status.decode(mask, res).value,
        t_final=float(tf),
        num_steps=int(ns),
        max_rate=float(rate),
        steady_tol=float(options.steady_tol),  # pyright: ignore[reportArgumentType] (checked above)
        wall_s=wall,
        r=np.asarray(r),
        y=np.asarray(y),
    )
    if conditions is not None:
        fc.max_tension_mN_per_m = float(g) * conditions.tension_scale * 1e3
    if objective is not None and target is not None:
        fc.target = float(target)
        fc.achieved = float(d) if objective == "deformation" else float(g)
        fc.relative_error = (fc.achieved - fc.target) / abs(fc.target)
    return fc


__all__ = ["FORWARD_CHECK", "ForwardCheck", "design_metrics", "forward_check", "max_tension"]
