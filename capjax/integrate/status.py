r"""How a run ended: one enumeration, each member with its message, and one decoder.

Modelled on diffrax's `RESULTS`: a solve returns its event mask and `diffrax` result, and
`Status.decode` turns them into one member. `Status` is a `str` enum, so a member compares
equal to its name (`status == "steady_state"`) and is written into result files as that name.
The stopping events are `EVENTS`, in the priority order in which `decode` reads the mask (the
first that fired wins); `events.make_conditions` returns its conditions keyed by these members.
"""

from __future__ import annotations

import enum
from typing import Literal, overload

import diffrax
import jax
import jax.numpy as jnp
import numpy as np


class Status(str, enum.Enum):
    """The stopping reason of a run (or of a result file still being written)."""

    message: str

    def __new__(cls, value: str, message: str):
        obj = str.__new__(cls, value)
        obj._value_ = value
        obj.message = message
        return obj

    def __str__(self) -> str:
        return self.value

    steady_state = "steady_state", "reached a steady state (max |dx/dt| below the tolerance)"
    poles_merging = (
        "poles_merging",
        "the poles approached each other (pole distance below the limit): the capsule is collapsing; "
        "the shape past this point is a numerical artefact",
    )
    mesh_tangled = "mesh_tangled", "the mesh tangled: node spacing collapsed or a node crossed the axis"
    nonfinite_state = "nonfinite_state", "the state became NaN or infinite"
    resolution_lost = (
        "resolution_lost",
        "the shape's spectrum stopped decaying (its top quarter above 75 % of the leading coefficient by default, "
        "a flat spectrum): the membrane wrinkles or buckles below the node spacing (compressive tensions with too "
        "little bending rigidity) or N is too small; the shape past this point is not resolved: rerun at a larger "
        "N or with bending",
    )
    volume_lost = (
        "volume_lost",
        "the enclosed volume, conserved by the physics, drifted by more than the limit (5 % by default; "
        "`volume_limit`): the discretisation has failed (an unresolved or unstable shape, e.g. a buckling membrane "
        "without bending rigidity); rerun at a larger N or with bending",
    )
    max_steps = "max_steps", "the step size collapsed or the run needs more steps (max_steps reached)"
    solver_failure = "solver_failure", "the solver failed (e.g. the implicit solver's Newton iteration diverged)"
    end_time = "end_time", "reached the end time without a steady state"
    steady_at_floor = (
        "steady_at_floor",
        "reached the end time steady to the discretisation's floor: the shape stopped moving to within what the "
        "volume leak or the time integration's noise lets it, while max |dx/dt| stays above steady_tol "
        "(`floor.SteadyFloor`; the run's diagnosis gives the floor)",
    )
    running = (
        "running",
        "the run was in progress when this file was written (continue it with `capjax run --resume`)",
    )
    interrupted = (
        "interrupted",
        "the run was interrupted; the file holds every segment completed (continue it with `capjax run --resume`)",
    )

    @property
    def ok(self) -> bool:
        """A run that ended as intended: at a steady state (to the tolerance or to the floor) or at its end time."""
        return self in (Status.steady_state, Status.steady_at_floor, Status.end_time)

    @overload
    @classmethod
    def decode(cls, event_mask, result, *, finished: Literal[True] = True, at_floor: bool = False) -> Status: ...
    @overload
    @classmethod
    def decode(cls, event_mask, result, *, finished: bool, at_floor: bool = False) -> Status | None: ...
    @classmethod
    def decode(cls, event_mask, result, *, finished: bool = True, at_floor: bool = False) -> "Status | None":
        """The one decoder: the first event of `EVENTS` that fired, else the solver's result.

        **Arguments:** `event_mask`, booleans stacked in the order of `EVENTS` (`stack_mask`); `result`,
        a `diffrax.RESULTS` member (or its array); `finished=False` (a segment of a run) returns None
        for a solve that reached its end time normally instead of `end_time`; `at_floor=True` (the end state
        sits on the floor of the steady test, `floor.SteadyFloor.reached`) turns that `end_time` into
        `steady_at_floor`."""
        mask = np.asarray(event_mask)
        result = jax.device_get(result)  # compare on the host: no tiny compiles per decode
        if mask.ndim and mask.any():
            return EVENTS[int(np.argmax(mask))]
        if result == diffrax.RESULTS.max_steps_reached:
            return cls.max_steps
        if result != diffrax.RESULTS.successful and result != diffrax.RESULTS.event_occurred:
            return cls.solver_failure
        if not finished:
            return None
        return cls.steady_at_floor if at_floor else cls.end_time

    def diffrax_result(self):
        """The `diffrax.RESULTS` member a solve that ended this way returns (for rebuilt trajectories)."""
        if self is Status.max_steps:
            return diffrax.RESULTS.max_steps_reached
        if self is Status.solver_failure:
            return diffrax.RESULTS.nonlinear_divergence
        return diffrax.RESULTS.successful

    def event_mask(self) -> np.ndarray:
        """The event mask (in the order of `EVENTS`) of a solve that stopped this way."""
        return np.array([self is e for e in EVENTS])


EVENTS = (
    Status.steady_state,
    Status.poles_merging,
    Status.mesh_tangled,
    Status.nonfinite_state,
    Status.resolution_lost,
    Status.volume_lost,
)


def stack_mask(event_mask: dict):
    """diffrax's event mask (a dict keyed by the members of `EVENTS`) as one array in `EVENTS`' order."""
    return jnp.stack([jnp.asarray(event_mask[e]) for e in EVENTS])


__all__ = ["EVENTS", "Status", "stack_mask"]
