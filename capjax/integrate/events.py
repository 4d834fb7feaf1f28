r"""Termination conditions: the steady state, and named numerical failures.

Each is a `diffrax.Event` condition; the solve stops at the first that fires
and `Trajectory.status` names it. A failure never returns a silently wrong
shape: the trajectory up to the event is kept.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..geometry import meridian, spectral

STEADY = "steady_state"
POLES_MERGING = "poles_merging"
MESH_TANGLED = "mesh_tangled"
NONFINITE = "nonfinite_state"
RESOLUTION_LOST = "resolution_lost"
VOLUME_LOST = "volume_lost"
REASONS = (STEADY, POLES_MERGING, MESH_TANGLED, NONFINITE, RESOLUTION_LOST, VOLUME_LOST)
# The volume is conserved by the physics; its drift measures the discretisation's failure. 5 %:
# resolved runs drift by 1e-5 to 1e-2 (docs/paper_extensional.md), while under-resolved ones give
# plausible-looking shapes with the volume off by 14-38 % (docs/stiff_matrix.md).
VOLUME_LIMIT = 0.05

DIAGNOSIS = {
    STEADY: "reached a steady state (max |dx/dt| below the tolerance)",
    POLES_MERGING: "the poles approached each other (pole distance below the limit): the capsule is collapsing; "
    "the shape past this point is a numerical artefact",
    MESH_TANGLED: "the mesh tangled: node spacing collapsed or a node crossed the axis",
    NONFINITE: "the state became NaN or infinite",
    RESOLUTION_LOST: "the shape's spectrum stopped decaying (its top quarter above 75 % of the leading coefficient by default, a flat spectrum): "
    "the membrane wrinkles or buckles below the node spacing (compressive tensions with too little bending "
    "rigidity) or N is too small; the shape past this point is not resolved: rerun at a larger N or with bending",
    VOLUME_LOST: "the enclosed volume, conserved by the physics, drifted by more than the limit (5 % by default; `volume_limit`): "
    "the discretisation has failed (an unresolved or unstable shape, e.g. a buckling membrane without bending "
    "rigidity); rerun at a larger N or with bending",
    "max_steps": "the step size collapsed or the run needs more steps (max_steps reached)",
    "solver_failure": "the solver failed (e.g. the implicit solver's Newton iteration diverged)",
    "end_time": "reached the end time without a steady state",
}


def make_conditions(vector_field, steady_tol: float, pole_gap: float, spacing_ratio: float,
                    resolution_limit: float = 0.75, volume0=None, volume_limit: float = VOLUME_LIMIT):
    """The event conditions, in the order of `REASONS` (`volume0`: the rest volume; None turns the
    volume check off)."""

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

    def unresolved(t, y, args, **kw):
        # a-posteriori truncation estimate of the shape (`spectral.spectral_tail`): ~1e-4 or less when resolved
        tail = jnp.maximum(spectral.spectral_tail(y.r, spectral.ODD), spectral.spectral_tail(y.y, spectral.EVEN))
        return tail > resolution_limit

    def volume_lost(t, y, args, **kw):
        if volume0 is None:
            return jnp.array(False)
        return jnp.abs(meridian.volume(meridian.geometry(y.r, y.y)) / volume0 - 1.0) > volume_limit

    return [steady, poles, tangled, nonfinite, unresolved, volume_lost]
