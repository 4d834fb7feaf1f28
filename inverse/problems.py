r"""The fit problems: a capsule whose steady (or transient) shape is a function of the fitted
parameters $\theta$.

`AbstractFitProblem` holds what every problem shares (the rest shape, the capsule model with
its flow or field, the solver controls of the steady state) and declares `model(theta)`;
the two final problems fill in the parameters:

* `ExtensionalFlowScene`: a Skalak capsule in uniaxial extensional flow, $\theta=(Ca_f, C)$;
* `FieldScene`: the same capsule in a uniform electric field, $\theta=(Ca_e, C)$.

With the viscosity $\mu$ and strain rate $e$ of the experiment and the equivalent radius $a$
measured from the observation, $E_s=\mu e a/Ca_f$ (and $G=E_s(1+C)/(2(1+2C))$ for the Skalak law).
Everything is nondimensional: lengths in $a$, tensions in $E_s$, times in $t_H=\mu a/E_s$.

**Physical constants held.** A bending modulus known physically ($\kappa_b\approx2\times10^{-19}$ J
for a red cell) is not a fixed $\hat\kappa_b=\kappa_b/(a^2E_s)$ while $E_s$ is fitted: with the
stress scale $\tau$ of the forcing ($\mu e$ in flow, $\varepsilon_e\varepsilon_0E_0^2$ in a field),
$E_s=\tau a/Ca$, so $\hat\kappa_b=\beta\,Ca$ with $\beta=\kappa_b/(\tau a^3)$ a constant of the
experiment (`with_physical_bending`): every trial $Ca$ then has the same physical $\kappa_b$.
"""

import abc
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from equinox import AbstractClassVar

import capjax
from capjax.capsule import CapsuleModel
from capjax.flow.farfield import Extensional, Quiescent
from capjax.geometry import shapes
from capjax.integrate import SolveOptions
from capjax.membrane.laws import Skalak

from .observe import Observation


class AbstractFitProblem(eqx.Module):
    """Shared solver controls of a steady scene (nondimensional: a, E_s, t_H = mu a / E_s).

    A scene is a pytree (an `equinox.Module`): its arrays, the rest shape and the capsule
    model, are traced inputs of a jitted fit, not constants folded into the program.

    Final subclasses set the class variables `names` (the parameters, capillary number first)
    and `units`, and define `model(theta)`."""

    rest_r: jax.Array
    rest_y: jax.Array
    base_model: CapsuleModel
    t1: float = eqx.field(static=True, default=400.0)
    # the trajectory only has to reach the basin of the steady state: the implicit method
    # polishes it to a root, so these are loose (tighten them for the trajectory methods);
    # steady_tol=None runs to t1 (a fixed horizon)
    options: SolveOptions = eqx.field(
        static=True, default=SolveOptions(rtol=1e-5, atol=1e-7, max_steps=4000, steady_tol=1e-4)
    )
    newton_steps: int = eqx.field(static=True, default=8)  # most Newton iterations polishing the steady state
    root_tol: float = eqx.field(static=True, default=1e-7)  # largest last Newton update of a converged polish (a)
    newton_tol: float = eqx.field(static=True, default=1e-10)  # Newton stops once its update is below this (a)
    freeze: float = eqx.field(static=True, default=1e-3)  # modes damped below this by the filter are frozen
    jacobian_step: float = eqx.field(static=True, default=1e-6)  # central-difference step of the steady Jacobian
    # kappa_b / (tau a^3): the bending rigidity follows the capillary number (`with_physical_bending`)
    bending_per_capillary: jax.Array | None = None

    # class variables, not fields: pyright reads equinox's AbstractClassVar as a dataclass field
    names: AbstractClassVar[tuple[str, ...]]  # pyright: ignore[reportGeneralTypeIssues]
    units: AbstractClassVar[tuple[str, ...]]  # pyright: ignore[reportGeneralTypeIssues]

    @property
    def n(self) -> int:
        return int(self.rest_r.shape[0] - 1)

    @abc.abstractmethod
    def model(self, theta) -> CapsuleModel:
        """The capsule model at the physical parameters `theta` (in the order of `names`)."""

    def with_physical_bending(self, bending_modulus_J: float, stress_Pa: float, radius_um: float):
        r"""This problem with the bending modulus $\kappa_b$ (J) held physically: $\hat\kappa_b=\beta\,Ca$,
        $\beta=\kappa_b/(\tau a^3)$ with the forcing's stress scale $\tau$ (Pa: $\mu e$, or
        $\varepsilon_e\varepsilon_0E_0^2$) and the cell's equivalent radius $a$ (µm). Needs a scene
        created with bending (its spontaneous curvature is kept)."""
        for name, v in (("bending_modulus", bending_modulus_J), ("stress", stress_Pa), ("radius_um", radius_um)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be finite and > 0, got {v!r}")
        if self.base_model.bending is None:
            raise ValueError("bending_modulus: the scene has no bending; create it with bending=capjax.Bending(...)")
        beta = bending_modulus_J / (stress_Pa * (radius_um * 1e-6) ** 3)
        return eqx.tree_at(
            lambda s: s.bending_per_capillary, self, jnp.asarray(beta, jnp.float64), is_leaf=lambda x: x is None
        )

    def at_resolution(self, n: int) -> "AbstractFitProblem":
        """This problem on `n` intervals: the rest shape on its spectral interpolant
        (`geometry.spectral.resample`; exact for the sphere and Evans–Fung's discocyte, trigonometric
        polynomials of low degree, and for any refinement of a shape made at this N), the model
        rebuilt around it with the same law, forcing, bending and controls."""
        from capjax.geometry import spectral

        rest_r = spectral.resample(self.rest_r, spectral.ODD, n)
        rest_y = spectral.resample(self.rest_y, spectral.EVEN, n)
        m = self.base_model
        model = CapsuleModel.create(
            rest_r,
            rest_y,
            m.law,
            m.farfield,
            m.bending,
            viscosity_ratio=1.0 if m.viscosity_ratio is None else m.viscosity_ratio,  # pyright: ignore[reportArgumentType]
            kinematic_factor=m.kinematic_factor,  # pyright: ignore[reportArgumentType]
            filter_velocity=m.filter_velocity,
            electric=m.electric,
            conserve_volume=m.conserve_volume,
        )
        return eqx.tree_at(lambda s: (s.rest_r, s.rest_y, s.base_model), self, (rest_r, rest_y, model))

    def _held(self, model: CapsuleModel, ca) -> CapsuleModel:
        """`model` with the physically held constants at the capillary number `ca`."""
        if self.bending_per_capillary is None:
            return model
        return eqx.tree_at(lambda m: m.bending.rigidity, model, self.bending_per_capillary * ca)

    def rest_deformation(self) -> float:
        return float(capjax.deformation(jnp.asarray(self.rest_r), jnp.asarray(self.rest_y)))


# a rest shape: 'sphere', 'discocyte', ('p2', epsilon), an observed shape or (r, y) arrays
RestShape = str | tuple | Observation


def _rest_shape(rest, n):
    if isinstance(rest, str):
        if rest == "sphere":
            return shapes.sphere(n)
        if rest in ("discocyte", "evans_fung"):
            return shapes.evans_fung(n)
        raise ValueError(f"rest: 'sphere', 'discocyte', ('p2', epsilon) or (r, y) arrays, got {rest!r}")
    if isinstance(rest, Observation):
        return rest.nodes(n)
    if isinstance(rest, tuple) and len(rest) == 2 and isinstance(rest[0], str):
        if rest[0] != "p2":
            raise ValueError(f"rest: unknown shape {rest[0]!r}")
        return shapes.legendre_p2(n, rest[1])
    r, y = rest
    r, y, _ = shapes.from_contour(np.asarray(r), np.asarray(y), n, unit_volume=True)
    return r, y


class ExtensionalFlowScene(AbstractFitProblem):
    r"""Skalak capsule in uniaxial extensional flow, parameters $\theta=(Ca_f, C)$ ($E_s$ = 1)."""

    names: ClassVar[tuple[str, ...]] = ("Ca_f", "C")
    units: ClassVar[tuple[str, ...]] = ("mu e a / E_s", "1")

    @classmethod
    def create(
        cls, rest: "RestShape" = "sphere", n: int = 16, viscosity_ratio: float = 1.0, bending=None, **controls
    ) -> "ExtensionalFlowScene":
        """`rest`: 'sphere', 'discocyte', ('p2', epsilon), an `Observation` or (r, y) arrays;
        `controls`: the solve controls of the scene (`t1`, `options`: a `SolveOptions`, ...)."""
        r, y = _rest_shape(rest, n)
        model = CapsuleModel.create(
            r, y, Skalak.from_young(1.0, 1.0), Extensional(0.01), bending, viscosity_ratio=viscosity_ratio
        )
        return cls(rest_r=jnp.asarray(r), rest_y=jnp.asarray(y), base_model=model, **controls)

    def model(self, theta) -> CapsuleModel:
        ca, c = theta[0], theta[1]
        law = Skalak.from_young(1.0, c)
        return self._held(eqx.tree_at(lambda m: (m.law, m.farfield), self.base_model, (law, Extensional(ca))), ca)


class FieldScene(AbstractFitProblem):
    r"""Skalak capsule in a uniform electric field, parameters $\theta=(Ca_e, C)$: the same
    interface as `ExtensionalFlowScene`, a drop-in for `steady_state` and `fit`.

    `electric` is a `capjax.electrostatics.applied.ElectricField` whose capillary number is
    replaced by the fitted one. With `periodic=True` (the paper's RBC procedure: no charge
    state, cycle-averaged traction) the steady state is a root of the shape's vector field;
    with a charge state the charge is part of the root (and of the Newton unknowns)."""

    names: ClassVar[tuple[str, ...]] = ("Ca_e", "C")
    units: ClassVar[tuple[str, ...]] = ("eps_e eps0 a E0^2 / E_s", "1")

    @classmethod
    def create(
        cls,
        electric,
        rest: "RestShape" = "discocyte",
        n: int = 16,
        viscosity_ratio: float = 1.0,
        bending=None,
        kinematic_factor: float = 1.0,
        **controls,
    ) -> "FieldScene":
        r, y = _rest_shape(rest, n)
        model = CapsuleModel.create(
            r,
            y,
            Skalak.from_young(1.0, 1.0),
            Quiescent(),
            bending,
            viscosity_ratio=viscosity_ratio,
            kinematic_factor=kinematic_factor,
            electric=electric,
        )
        return cls(rest_r=jnp.asarray(r), rest_y=jnp.asarray(y), base_model=model, **controls)

    def model(self, theta) -> CapsuleModel:
        ca, c = theta[0], theta[1]
        law = Skalak.from_young(1.0, c)
        return self._held(eqx.tree_at(lambda m: (m.law, m.electric.capillary), self.base_model, (law, ca)), ca)


__all__ = ["AbstractFitProblem", "ExtensionalFlowScene", "FieldScene"]
