r"""The capsule model: membrane mechanics + Stokes flow as a pure vector field.

The state is a pytree of node positions (material points) and, in an electric
scene that integrates charging, the membrane charge. `CapsuleModel.vector_field`
is what diffrax integrates:

$$\frac{d\mathbf x_j}{dt}=k_f\,\mathbf u(\mathbf x_j),\qquad
\Delta\mathbf f=\Delta\mathbf f^{el}+\Delta\mathbf f^{b}-Ca_e\Delta\mathbf f^E,$$

with the charge's rate from `electrostatics.applied.ElectricField`. Every term is
a structural option (None, or a static field), never a test of a value that may be
traced: a scene without bending, field or viscosity contrast compiles none of it
(`viscosity_ratio=None` for matched viscosities, `flow.boundary_integral.resolve_viscosity_ratio`).

For a drop (constant tension, no reference shape) the nodes move with the
normal velocity only, $(\mathbf u\cdot\mathbf n)\mathbf n$, since the tangential surface
flow of a drop never stops and would sweep the nodes to the stagnation points.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._checks import N_MAX, N_MIN, check_range, check_type, is_concrete, real_array
from .electrostatics.applied import ElectricField
from .electrostatics.charging import ChargeState
from .electrostatics.potential import MembraneFields
from .flow.boundary_integral import interface_velocity, resolve_viscosity_ratio
from .flow.farfield import AbstractFarField, Quiescent
from .geometry import spectral
from .geometry.meridian import Geometry, geometry, volume
from .geometry.spectral import EVEN, ODD
from .kernels.quadrature import QuadraturePlan, QuadratureRule, build_plan
from .membrane import traction
from .membrane.laws import AbstractMembraneLaw
from .membrane.traction import RestShape


class State(eqx.Module):
    """Node positions of the meridian (radial `r`, axial `y`) and, in an electric scene
    that integrates charging, the membrane charge (`ChargeState`, or $V_m$ for the
    simplified law; None otherwise), or a batch of them (a trajectory's snapshots). NumPy inputs
    become JAX arrays."""

    r: Float[Array, "*batch n1"]
    y: Float[Array, "*batch n1"]
    charge: ChargeState | Float[Array, "*batch n1"] | None = None

    def __init__(
        self,
        r: Float[ArrayLike, "*batch n1"],
        y: Float[ArrayLike, "*batch n1"],
        charge: ChargeState | Float[ArrayLike, "*batch n1"] | None = None,
    ):
        self.r = jnp.asarray(r)
        self.y = jnp.asarray(y)
        if self.r.shape != self.y.shape:
            raise ValueError(f"State: r and y must have one shape, got {self.r.shape} and {self.y.shape}")
        self.charge = charge if charge is None or isinstance(charge, ChargeState) else jnp.asarray(charge)


def resample_state(state: State, n: int) -> State:
    r"""`state` on `n` intervals, every field on its spectral interpolant in the material parameter
    $\theta$ (`geometry.spectral.resample`): $r$ odd about the poles, $y$ and the membrane charge
    even. Refining is exact (the same interpolant, its new modes zero)."""
    r = spectral.resample(state.r, ODD, n)
    even = lambda f: spectral.resample(f, EVEN, n)  # noqa: E731
    charge = None if state.charge is None else jax.tree.map(even, state.charge)
    return State(r=r, y=even(state.y), charge=charge)


class Bending(eqx.Module):
    r"""Helfrich bending: rigidity $\hat\kappa_b=\kappa_b/(a^2E_s)$ and spontaneous curvature $c_0$."""

    rigidity: Float[Array, ""] | float
    spontaneous_curvature: Float[Array, ""] | float = 0.0

    def __check_init__(self):
        check_range("kappa_b", self.rigidity, 0.0, None, lo_open=True)
        check_range("c0", self.spontaneous_curvature, -100.0, 100.0)


class Tractions(eqx.Module):
    geo: Geometry
    tension_s: Float[Array, " n1"]
    tension_phi: Float[Array, " n1"]
    jump: Float[Array, "n1 2"]
    fields: MembraneFields | None = None
    charge_rate: ChargeState | Float[Array, " n1"] | None = None


class CapsuleModel(eqx.Module):
    r"""Everything the vector field needs; build it with `CapsuleModel.create`.

    `viscosity_ratio` is None for matched viscosities ($\lambda=1$: the single layer alone, no
    double layer compiled), else $\lambda$ (a number or an array, differentiable)."""

    plan: QuadraturePlan
    rest: RestShape
    law: AbstractMembraneLaw
    farfield: AbstractFarField
    bending: Bending | None
    viscosity_ratio: float | Float[Array, ""] | None
    kinematic_factor: float | Float[Array, ""]
    filter_velocity: bool = eqx.field(static=True)
    electric: ElectricField | None = None
    conserve_volume: bool = eqx.field(static=True, default=False)

    @classmethod
    def create(
        cls,
        rest_r,
        rest_y,
        law: AbstractMembraneLaw,
        farfield: AbstractFarField | None = None,
        bending: Bending | None = None,
        viscosity_ratio=1.0,
        kinematic_factor=1.0,
        filter_velocity: bool = True,
        quadrature: QuadratureRule | None = None,
        electric: ElectricField | None = None,
        conserve_volume: bool = False,
    ) -> "CapsuleModel":
        """The model of a capsule at rest in the shape (`rest_r`, `rest_y`; `check_rest_shape`). A
        plain `viscosity_ratio` of 1 (or None) is stored as None: matched viscosities, decided here
        from the number given, never from a traced value (a JAX array keeps the general form).
        Every argument is checked before anything is built."""
        rest_r, rest_y = check_rest_shape(rest_r, rest_y)
        check_type("law", law, AbstractMembraneLaw, "a membrane law, Skalak, NeoHookean or ConstantTension")
        check_type(
            "farfield", farfield, (AbstractFarField, type(None)), "a far field, Extensional(Ca_f) or Quiescent()"
        )
        check_type("bending", bending, (Bending, type(None)), "Bending(kappa_b, c0) or None")
        check_type("electric", electric, (ElectricField, type(None)), "an ElectricField or None")
        check_type("quadrature", quadrature, (QuadratureRule, type(None)), "a QuadratureRule or None")
        check_type("filter_velocity", filter_velocity, bool, "True or False")
        check_type("conserve_volume", conserve_volume, bool, "True or False")
        viscosity_ratio = resolve_viscosity_ratio(viscosity_ratio)
        check_kinematic_factor(kinematic_factor)
        rest_r = jnp.asarray(rest_r, dtype=jnp.float64)
        rest_y = jnp.asarray(rest_y, dtype=jnp.float64)
        n = rest_r.shape[0] - 1
        return cls(
            plan=build_plan(n, quadrature),
            rest=RestShape.from_geometry(geometry(rest_r, rest_y)),
            law=law,
            farfield=Quiescent() if farfield is None else farfield,
            bending=bending,
            viscosity_ratio=viscosity_ratio,
            kinematic_factor=kinematic_factor,
            filter_velocity=filter_velocity,
            electric=electric,
            conserve_volume=conserve_volume,
        )

    @property
    def n(self) -> int:
        return self.plan.n

    @property
    def rest_volume(self):
        """Volume enclosed by the rest shape (conserved by the dynamics)."""
        return volume(geometry(self.rest.r, self.rest.y))

    def initial_state(self) -> State:
        charge = None if self.electric is None else self.electric.initial_charge(self.n)
        return State(r=self.rest.r, y=self.rest.y, charge=charge)

    def tractions(self, state: State, t: ArrayLike = 0.0) -> Tractions:
        geo = geometry(state.r, state.y)
        ls, lp = traction.stretches(geo, self.rest)
        t_s, t_p = self.law.tensions(ls, lp)
        f_n, f_t = traction.elastic_traction(geo, t_s, t_p)
        if self.bending is not None:
            f_n = f_n + traction.bending_traction(geo, self.bending.rigidity, self.bending.spontaneous_curvature)
        jump = traction.to_components(geo, f_n, f_t)
        fields = rate = None
        if self.electric is not None:
            f_e, rate, fields = self.electric.load(self.plan, geo, state.charge, t)
            jump = jump - f_e
        return Tractions(geo=geo, tension_s=t_s, tension_phi=t_p, jump=jump, fields=fields, charge_rate=rate)

    def velocity(self, state: State, tr: Tractions | None = None, t=0.0) -> Float[Array, "n1 2"]:
        tr = self.tractions(state, t) if tr is None else tr
        u_inf = self.farfield.velocity(state.r, state.y)
        u = interface_velocity(self.plan, tr.geo, tr.jump, u_inf, self.viscosity_ratio)
        if self.filter_velocity:
            u = jnp.stack([spectral.lowpass(u[:, 0], ODD), spectral.lowpass(u[:, 1], EVEN)], -1)
        if not self.law.is_elastic:
            un = u[:, 0] * tr.geo.n_r + u[:, 1] * tr.geo.n_y
            u = jnp.stack([un * tr.geo.n_r, un * tr.geo.n_y], -1)
        if self.conserve_volume:
            u = remove_net_flux(tr.geo, u)
        return u

    def vector_field(self, t, state: State, args=None) -> State:
        tr = self.tractions(state, t)
        u = self.kinematic_factor * self.velocity(state, tr)
        u_y = u[:, 1] - centroid_velocity(tr.geo, u)
        return State(r=u[:, 0].at[0].set(0.0).at[-1].set(0.0), y=u_y, charge=tr.charge_rate)


def check_rest_shape(rest_r, rest_y):
    """The rest meridian as float64 arrays, after checking that it is one: `n + 1` finite nodes
    (n even, `N_MIN` <= n <= `N_MAX`) from the north pole (largest y) to the south pole, on the axis at the poles
    and only there. Traced values get the shape checks only."""
    r, y = real_array("rest_r", rest_r), real_array("rest_y", rest_y)
    n = r.shape[0] - 1 if r.ndim == 1 else -1
    if r.ndim != 1 or n < N_MIN or n > N_MAX or n % 2:
        raise ValueError(
            f"rest_r: must be a 1-D array of n + 1 values with n even and {N_MIN} <= n <= {N_MAX}, got shape {r.shape}"
        )
    if y.shape != r.shape:
        raise ValueError(f"rest_y: must have the shape of rest_r, {r.shape}, got {y.shape}")
    if is_concrete(r) and is_concrete(y):
        tol = 1e-6 * max(np.ptp(y), np.max(np.abs(r)))
        if abs(r[0]) > tol or abs(r[-1]) > tol:
            raise ValueError(
                f"rest_r: the poles must lie on the axis (rest_r[0] = rest_r[-1] = 0), got {r[0]:g} and {r[-1]:g}"
            )
        if np.any(r[1:-1] <= 0):
            j = 1 + int(np.argmax(r[1:-1] <= 0))
            raise ValueError(f"rest_r: must be > 0 between the poles (one side of the axis), got {r[j]:g} at node {j}")
        if not y[0] > y[-1]:
            raise ValueError(
                f"rest_y: the nodes run from the north pole (largest y) to the south pole, got rest_y[0] = {y[0]:g} "
                f"and rest_y[-1] = {y[-1]:g}"
            )
    return r, y


def check_kinematic_factor(kinematic_factor):
    r"""The valid range of the kinematic factor $k_f$ (the nodes move with $k_f\mathbf u$): $(0,\infty)$."""
    return check_range("kinematic_factor k_f", kinematic_factor, 0.0, None, lo_open=True)


def remove_net_flux(geo: Geometry, u: Float[Array, "n1 2"]) -> Float[Array, "n1 2"]:
    r"""$\mathbf u-\bar u_n\mathbf n$ with $\bar u_n=\oint\mathbf u\cdot\mathbf n\,dS/A$: the velocity with no net
    flux through the membrane, so the enclosed volume is conserved exactly.

    The interior is incompressible at any $\lambda$, so the exact flux is zero; the discrete one
    is the quadrature error of the boundary integral plus what the velocity filter removes
    (at N = 16 the filter alone lets an under-resolved drop gain 22 % of its volume by t = 2).
    A uniform normal correction is the standard remedy (e.g. Freund, Annu. Rev. Fluid Mech. 46,
    2014, for volume-conserving capsule and cell simulations); it is of the size of the
    discretisation error (sphere at Ca_f = 0.1, N = 24: steady D equal to 4 digits with and
    without it; at N = 16 it turns a run that drifted to a wrong shape, +5 % volume by t = 300,
    into a steady state 0.13 % from the N = 24 value). Off by default
    (`CapsuleModel.create(..., conserve_volume=True)`): the volume drift it removes is the
    run's best a-posteriori error monitor (the `volume_lost` stop). With it, an under-resolved
    buckling membrane (C = 10 discocyte at N = 32) no longer ends in a named stop but in a
    wrinkled shape whose only sign is its spectral tail (8e-3; benchmarks/reports/discocyte_c10.md)."""
    w = 2.0 * jnp.pi * jnp.asarray(spectral.odd_integral_weights(geo.n)) * geo.r * geo.s_t
    un = u[:, 0] * geo.n_r + u[:, 1] * geo.n_y
    mean = jnp.sum(w * un) / jnp.sum(w)
    return u - mean * jnp.stack([geo.n_r, geo.n_y], -1)


def centroid_velocity(geo: Geometry, u: Float[Array, "n1 2"]) -> Float[Array, ""]:
    r"""Axial centroid velocity $\dot y_c=\frac1V\oint y\,(\mathbf u\cdot\mathbf n)\,dS$.

    Subtracting it removes the rigid axial translation, which the stagnation point
    of an extensional flow amplifies as $e^{2Ca_f t}$ from round-off: the gauge of
    the axial position is fixed at the origin (the paper's set-up). For a
    symmetric scene it is zero up to round-off."""
    w = jnp.asarray(spectral.odd_integral_weights(geo.n))
    un = u[:, 0] * geo.n_r + u[:, 1] * geo.n_y
    flux = 2.0 * jnp.pi * jnp.sum(w * geo.y * un * geo.r * geo.s_t)
    return flux / volume(geo)
