r"""Per-snapshot quantities: shape, tensions, area, volume, deformation, error estimate."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .capsule import CapsuleModel, State
from .geometry import meridian, spectral
from .geometry.spectral import EVEN, ODD


class Snapshot(eqx.Module):
    r: Float[Array, " n1"]
    y: Float[Array, " n1"]
    arc_length: Float[Array, " n1"]
    tension_s: Float[Array, " n1"]
    tension_phi: Float[Array, " n1"]
    tension_mean: Float[Array, " n1"]
    area: Float[Array, ""]
    volume: Float[Array, ""]
    area_change_percent: Float[Array, ""]
    volume_drift: Float[Array, ""]
    deformation: Float[Array, ""]
    max_tension: Float[Array, ""]
    speed: Float[Array, ""]
    spectral_tail: Float[Array, ""]


def snapshot(model: CapsuleModel, state: State) -> Snapshot:
    """Diagnostics of one state. `spectral_tail` estimates the relative
    discretisation error from the decay of the shape's spectral coefficients."""
    tr = model.tractions(state)
    geo = tr.geo
    rest_geo = meridian.geometry(model.rest.r, model.rest.y)
    a0 = meridian.area(rest_geo)
    v0 = meridian.volume(rest_geo)
    a = meridian.area(geo)
    v = meridian.volume(geo)
    u = model.velocity(state, tr)
    tail = jnp.maximum(spectral.spectral_tail(state.r, ODD), spectral.spectral_tail(state.y, EVEN))
    tm = 0.5 * (tr.tension_s + tr.tension_phi)
    return Snapshot(
        r=state.r,
        y=state.y,
        arc_length=meridian.arc_length(geo),
        tension_s=tr.tension_s,
        tension_phi=tr.tension_phi,
        tension_mean=tm,
        area=a,
        volume=v,
        area_change_percent=100.0 * (a / a0 - 1.0),
        volume_drift=v / v0 - 1.0,
        deformation=meridian.deformation(state.r, state.y),
        max_tension=jnp.max(jnp.maximum(tr.tension_s, tr.tension_phi)),
        speed=jnp.max(jnp.abs(u)),
        spectral_tail=tail,
    )


def snapshots(model: CapsuleModel, states: State) -> Snapshot:
    """`snapshot` mapped over a leading time axis."""
    return jax.vmap(lambda s: snapshot(model, s))(states)
