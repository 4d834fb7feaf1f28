r"""Termination conditions: the steady state, and named numerical failures.

Each is a `diffrax.Event` condition; the solve stops at the first that fires
and `Trajectory.status` names it. A failure never returns a silently wrong
shape: the trajectory up to the event is kept.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

STEADY = "steady_state"
POLES_MERGING = "poles_merging"
MESH_TANGLED = "mesh_tangled"
NONFINITE = "nonfinite_state"
REASONS = (STEADY, POLES_MERGING, MESH_TANGLED, NONFINITE)

DIAGNOSIS = {
    STEADY: "reached a steady state (max |dx/dt| below the tolerance)",
    POLES_MERGING: "the poles approached each other (pole distance below the limit): the capsule is collapsing; "
    "the shape past this point is a numerical artefact",
    MESH_TANGLED: "the mesh tangled: node spacing collapsed or a node crossed the axis",
    NONFINITE: "the state became NaN or infinite",
    "max_steps": "the step size collapsed or the run needs more steps (max_steps reached)",
    "solver_failure": "the solver failed (e.g. the implicit solver's Newton iteration diverged)",
    "end_time": "reached the end time without a steady state",
}


def make_conditions(vector_field, steady_tol: float, pole_gap: float, spacing_ratio: float):
    """The four event conditions, in the order of `REASONS`."""

    def steady(t, y, args, **kw):
        # every rate, the membrane charge's included, below the tolerance
        v = vector_field(t, y, args)
        return jnp.max(jnp.stack([jnp.max(jnp.abs(a)) for a in jax.tree.leaves(v)])) < steady_tol

    def poles(t, y, args, **kw):
        return (y.y[0] - y.y[-1]) < pole_gap

    def tangled(t, y, args, **kw):
        d = jnp.hypot(jnp.diff(y.r), jnp.diff(y.y))
        return (jnp.min(d) < spacing_ratio * jnp.mean(d)) | jnp.any(y.r[1:-1] <= 0.0)

    def nonfinite(t, y, args, **kw):
        return ~jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in jax.tree.leaves(y)]))

    return [steady, poles, tangled, nonfinite]
