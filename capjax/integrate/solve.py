r"""Time integration of the capsule with diffrax.

`simulate` integrates a model from its rest shape with the solver and limits of a
`SolveOptions` (Tsit5 by default). The solve stops at a steady state or at a named failure
(`events`, `status.Status`), keeping the trajectory so far.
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
from .floor import SteadyFloor, applies, measure
from .options import SolveOptions
from .status import Status, stack_mask
from .stiffness import StiffnessRule


class Trajectory(eqx.Module):
    """Saved snapshots and how the run ended.

    `ts` holds the requested save times reached, then the stopping time (the end
    time or the event time), then +inf padding; `states` matches it. `floor` (a run with a
    `steady_tol`) measures the floor of the steady test at the end (`floor.SteadyFloor`): a run
    that reaches its end time on it ends as `steady_at_floor`, not `end_time`."""

    ts: Float[Array, " k"]
    states: State
    t_final: Float[Array, ""]
    state_final: State
    event_mask: Array
    result: diffrax.RESULTS
    num_steps: Array
    num_evaluations: Array
    floor: SteadyFloor | None = None
    steady_tol: float | None = eqx.field(static=True, default=None)

    def at_floor(self) -> bool:
        """Whether the end state sits on the floor of the steady test (`SteadyFloor.reached`)."""
        return self.floor is not None and self.steady_tol is not None and self.floor.reached(self.steady_tol)

    def status(self) -> Status:
        """The stopping reason."""
        return Status.decode(self.event_mask, self.result, at_floor=self.at_floor())

    def diagnosis(self) -> str:
        status = self.status()
        if status is Status.steady_at_floor:
            assert self.floor is not None and self.steady_tol is not None  # at_floor() needs both
            return self.floor.message(self.steady_tol)
        return status.message

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(np.asarray(self.ts))


def solve_with_events(
    model: CapsuleModel,
    state0: State,
    t0,
    t1,
    dt0,
    saveat: diffrax.SaveAt,
    options: SolveOptions,
    *,
    adjoint=None,
    progress: bool = False,
):
    """The one `diffrax.diffeqsolve` behind `simulate` and `run.integrate_segment`: the model's vector
    field, the stopping events (`events.make_conditions`, keyed by `Status`), the options' step-size
    controller, `throw=False`."""
    vf = lambda t, y, args: model.vector_field(t, y, args)  # noqa: E731
    conds = events.make_conditions(
        vf,
        options.steady_tol,
        options.pole_gap,
        options.spacing_ratio,
        volume0=model.rest_volume,
        volume_limit=options.volume_limit,
    )
    # an adaptive solve's first step goes through its controller (no traced check: cacheable)
    controller = options.controller(first_step=dt0 if options.adaptive else None)
    dt0 = None if options.adaptive else dt0
    return diffrax.diffeqsolve(
        diffrax.ODETerm(vf),
        options.configured_solver,
        t0,
        t1,
        dt0,
        state0,
        saveat=saveat,
        stepsize_controller=controller,
        event=diffrax.Event(conds),
        max_steps=options.max_steps,
        throw=False,
        adjoint=diffrax.RecursiveCheckpointAdjoint() if adjoint is None else adjoint,
        progress_meter=diffrax.TqdmProgressMeter() if progress else diffrax.NoProgressMeter(),
    )


def simulate(
    model: CapsuleModel,
    t1: float | Float[Array, ""],
    saveat=None,
    *,
    state0: State | None = None,
    options: SolveOptions | None = None,
    adjoint=None,
    progress: bool = False,
) -> Trajectory:
    """Integrate `model` from its rest shape (or `state0`) to `t1`, saving at `saveat` times.

    **Arguments:** `options`, the solver and limits (`SolveOptions()` by default; its
    `steady_tol=None` disables the steady-state stop, useful for gradients at a fixed time);
    `adjoint`, how `jax.grad` differentiates the solve (default `RecursiveCheckpointAdjoint`).

    **Returns:** the `Trajectory`: the snapshots at the save times reached, then the stopping time."""
    options = SolveOptions() if options is None else options
    check_range("t1", t1, 0.0, None, lo_open=True)
    state0 = model.initial_state() if state0 is None else state0
    if isinstance(options.solver, StiffnessRule):
        try:
            options, _ = options.resolve(model, state0)
        except jax.errors.ConcretizationTypeError:
            raise ValueError(
                "solver: 'auto' estimates the stiffness of a concrete model: call options.resolve(model) "
                "outside the jit and pass the options it returns"
            ) from None
    ts = jnp.asarray([] if saveat is None else saveat, dtype=jnp.float64)
    dt0 = 1e-3 * t1 if options.dt0 is None else options.dt0
    save = diffrax.SaveAt(ts=ts if ts.size else None, t1=True)
    sol = solve_with_events(model, state0, 0.0, t1, dt0, save, options, adjoint=adjoint, progress=progress)
    # saved times and states (SaveAt(t1=True)) and an event mask (diffrax.Event) are always there
    assert sol.ts is not None and sol.ys is not None and sol.event_mask is not None
    # diffrax stores the t1 (or event-time) snapshot right after the last saved time
    last = jnp.argmax(jnp.where(jnp.isfinite(sol.ts), sol.ts, -jnp.inf))
    final = jax.tree.map(lambda a: a[last], sol.ys)
    floor = None
    if options.steady_tol is not None and ts.size >= 2 and applies(model):
        # after the solve, not in its loop: one more vector field, no host callback (the test needs two
        # saved states before the end: a first and a last save interval)
        floor = measure(
            model.vector_field, 0.0, state0, sol.ts, sol.ys, sol.ts[last], final, options.rtol, options.atol
        )
    return Trajectory(
        ts=sol.ts,
        states=sol.ys,
        t_final=sol.ts[last],
        state_final=final,
        event_mask=stack_mask(sol.event_mask),
        result=sol.result,
        num_steps=sol.stats["num_steps"],
        # nominal: the explicit stages per step plus the steady-state check
        num_evaluations=sol.stats["num_steps"] * (options.stages + 1),
        floor=floor,
        steady_tol=options.steady_tol,
    )


def timed(fn, *args, **kwargs):
    """Run `fn`, block on the result, return (result, wall seconds)."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args, **kwargs))
    return out, time.perf_counter() - t0
