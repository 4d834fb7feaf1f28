r"""Per-snapshot quantities: shape, tensions, area, volume, deformation, error estimate."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .capsule import CapsuleModel, State
from .flow.pressure import capsule_pressure
from .geometry import meridian, spectral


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
    pressure_in: Float[Array, " n1"]
    pressure_out: Float[Array, " n1"]
    transmembrane_potential: Float[Array, " n1"] | None = None
    normal_field_in: Float[Array, " n1"] | None = None
    normal_field_out: Float[Array, " n1"] | None = None


def snapshot(model: CapsuleModel, state: State, t: ArrayLike = 0.0) -> Snapshot:
    """Diagnostics of one state. `spectral_tail` estimates the relative
    discretisation error from the decay of the shape's spectral coefficients.
    `pressure_in`/`pressure_out` are the fluid pressures just inside and just outside
    the membrane at each node (`flow.pressure.capsule_pressure`). Electric scenes add
    $V_m$ and the normal fields at time `t` (their amplitudes in an AC periodic state)."""
    tr = model.tractions(state, t)
    geo = tr.geo
    rest_geo = meridian.geometry(model.rest.r, model.rest.y)
    a0 = meridian.area(rest_geo)
    v0 = meridian.volume(rest_geo)
    a = meridian.area(geo)
    v = meridian.volume(geo)
    u = model.velocity(state, tr)
    tail = spectral.meridian_tail(state.r, state.y)
    tm = 0.5 * (tr.tension_s + tr.tension_phi)
    pressure = capsule_pressure(model, state, tr)
    electric = {}
    if tr.fields is not None:
        f = tr.fields
        electric = {
            k: jnp.abs(v) if jnp.iscomplexobj(v) else v
            for k, v in (
                ("transmembrane_potential", f.transmembrane_potential),
                ("normal_field_in", f.normal_field_in),
                ("normal_field_out", f.normal_field_out),
            )
        }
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
        pressure_in=pressure.inside,
        pressure_out=pressure.outside,
        **electric,
    )


def snapshots(model: CapsuleModel, states: State, times=None) -> Snapshot:
    """`snapshot` mapped over a leading time axis (`times` matter only in an AC field)."""
    if times is None:
        return jax.vmap(lambda s: snapshot(model, s))(states)
    return jax.vmap(lambda s, t: snapshot(model, s, t))(states, jnp.asarray(times))
