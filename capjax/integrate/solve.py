r"""Time integration of the capsule with diffrax.

Solvers: `"tsit5"` (explicit adaptive, default), `"kvaerno5"` (implicit, for
stiff membranes: large $C$ or bending), `"euler"` (the paper's fixed-step
explicit Euler, kept as a baseline). The solve stops at a steady state or at a
named failure (`events`), keeping the trajectory so far.
"""

from __future__ import annotations

import time

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._checks import check_range
from ..capsule import CapsuleModel, State
from . import events

SOLVERS = ("tsit5", "kvaerno5", "euler")


class Trajectory(eqx.Module):
    """Saved snapshots and how the run ended.

    `ts` holds the requested save times reached, then the stopping time (the end
    time or the event time), then +inf padding; `states` matches it."""

    ts: Float[Array, " k"]
    states: State
    t_final: Float[Array, ""]
    state_final: State
    event_mask: Array
    result: Array
    num_steps: Array
    num_evaluations: Array

    def status(self) -> str:
        """The stopping reason, one of `events.DIAGNOSIS`'s keys."""
        mask = np.asarray(self.event_mask)
        if mask.ndim and mask.any():
            return events.REASONS[int(np.argmax(mask))]
        if self.result == diffrax.RESULTS.max_steps_reached:
            return "max_steps"
        if self.result != diffrax.RESULTS.successful:
            return "solver_failure"
        return "end_time"

    def diagnosis(self) -> str:
        return events.DIAGNOSIS[self.status()]

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(np.asarray(self.ts))


STAGES = {"tsit5": 6, "kvaerno5": 5, "euler": 1}  # vector-field evaluations per step (explicit stages)


def _solver(name: str):
    if name == "tsit5":
        return diffrax.Tsit5()
    if name == "kvaerno5":
        return diffrax.Kvaerno5()
    if name == "euler":
        return diffrax.Euler()
    raise ValueError(f"solver: must be one of {SOLVERS}, got {name!r}")


def solve_with_events(model: CapsuleModel, state0: State, t0, t1, dt0, saveat: diffrax.SaveAt, *, solver: str,
                      rtol: float, atol: float, max_steps: int, steady_tol: float | None, pole_gap: float,
                      spacing_ratio: float, volume_limit: float, adjoint=None, progress: bool = False):
    """The one `diffrax.diffeqsolve` behind `simulate` and `run.integrate_segment`: the model's vector
    field, the stopping events (`events.make_conditions`; `steady_tol=None` drops the steady-state
    stop), a PID controller (constant steps of `dt0` for Euler), `throw=False`."""
    vf = lambda t, y, args: model.vector_field(t, y, args)  # noqa: E731
    conds = events.make_conditions(vf, np.inf if steady_tol is None else steady_tol, pole_gap, spacing_ratio,
                                   volume0=model.rest_volume, volume_limit=volume_limit)
    if steady_tol is None:
        conds = [lambda t, y, args, **kw: jnp.array(False)] + conds[1:]
    controller = diffrax.ConstantStepSize() if solver == "euler" else diffrax.PIDController(rtol=rtol, atol=atol)
    return diffrax.diffeqsolve(
        diffrax.ODETerm(vf), _solver(solver), t0, t1, dt0, state0, saveat=saveat,
        stepsize_controller=controller, event=diffrax.Event(conds), max_steps=max_steps, throw=False,
        adjoint=diffrax.RecursiveCheckpointAdjoint() if adjoint is None else adjoint,
        progress_meter=diffrax.TqdmProgressMeter() if progress else diffrax.NoProgressMeter(),
    )


def simulate(
    model: CapsuleModel,
    t1: float,
    saveat=None,
    *,
    state0: State | None = None,
    solver: str = "tsit5",
    rtol: float = 1e-6,
    atol: float = 1e-8,
    dt0: float | None = None,
    max_steps: int = 20000,
    steady_tol: float | None = 1e-6,
    pole_gap: float = 0.05,
    spacing_ratio: float = 0.05,
    volume_limit: float = events.VOLUME_LIMIT,
    adjoint=None,
    progress: bool = False,
) -> Trajectory:
    """Integrate `model` from its rest shape (or `state0`) to `t1`, saving at `saveat` times.

    `steady_tol=None` disables the steady-state stop (useful for gradients at a fixed
    time). Differentiable with `jax.grad` through `adjoint` (default
    `RecursiveCheckpointAdjoint`)."""
    check_range("t1", t1, 0.0, None, lo_open=True)
    check_range("rtol", rtol, 1e-14, 1.0)
    check_range("atol", atol, 0.0, 1.0, lo_open=True)
    if not isinstance(max_steps, int) or max_steps < 1:
        raise ValueError(f"max_steps: must be a positive integer, got {max_steps!r}")
    state0 = model.initial_state() if state0 is None else state0
    ts = jnp.asarray([] if saveat is None else saveat, dtype=jnp.float64)
    if solver == "euler" and dt0 is None:
        raise ValueError("dt0: the fixed-step Euler baseline needs an explicit time step")
    dt0 = 1e-3 * t1 if dt0 is None else dt0
    save = diffrax.SaveAt(ts=ts if ts.size else None, t1=True)
    sol = solve_with_events(model, state0, 0.0, t1, dt0, save, solver=solver, rtol=rtol, atol=atol,
                            max_steps=max_steps, steady_tol=steady_tol, pole_gap=pole_gap,
                            spacing_ratio=spacing_ratio, volume_limit=volume_limit, adjoint=adjoint,
                            progress=progress)
    # diffrax stores the t1 (or event-time) snapshot right after the last saved time
    last = jnp.argmax(jnp.where(jnp.isfinite(sol.ts), sol.ts, -jnp.inf))
    final = jax.tree.map(lambda a: a[last], sol.ys)
    mask = jnp.stack([jnp.asarray(m) for m in sol.event_mask])
    return Trajectory(
        ts=sol.ts,
        states=sol.ys,
        t_final=sol.ts[last],
        state_final=final,
        event_mask=mask,
        result=sol.result,
        num_steps=sol.stats["num_steps"],
        num_evaluations=_evaluations(sol, solver),
    )


def _evaluations(sol, solver: str):
    """Nominal vector-field evaluations: explicit stages per step plus the steady-state check
    (an implicit solver's Newton iterations come on top)."""
    return sol.stats["num_steps"] * (STAGES[solver] + 1)


def timed(fn, *args, **kwargs):
    """Run `fn`, block on the result, return (result, wall seconds)."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args, **kwargs))
    return out, time.perf_counter() - t0
