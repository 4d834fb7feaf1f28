r"""Termination conditions: the steady state, and named numerical failures.

Each is a `diffrax.Event` condition; the solve stops at the first that fires
and `status.Status.decode` names it. A failure never returns a silently wrong
shape: the trajectory up to the event is kept.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..geometry import meridian, spectral
from .status import Status

# The volume is conserved by the physics; its drift measures the discretisation's failure. 5 %:
# resolved runs drift by 1e-5 to 1e-2 (benchmarks/reports/paper_extensional.md), while under-resolved ones give
# plausible-looking shapes with the volume off by 14-38 % (benchmarks/reports/stiff_matrix.md).
VOLUME_LIMIT = 0.05


def make_conditions(
    vector_field,
    steady_tol: float | None,
    pole_gap: float,
    spacing_ratio: float,
    resolution_limit: float = 0.75,
    volume0=None,
    volume_limit: float = VOLUME_LIMIT,
):
    """The event conditions keyed by their `Status` (`volume0`: the rest volume; None turns the
    volume check off; `steady_tol=None` makes the steady-state condition never fire)."""

    def steady(t, y, args, **kw):
        if steady_tol is None:
            return jnp.array(False)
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

    return {
        Status.steady_state: steady,
        Status.poles_merging: poles,
        Status.mesh_tangled: tangled,
        Status.nonfinite_state: nonfinite,
        Status.resolution_lost: unresolved,
        Status.volume_lost: volume_lost,
    }
