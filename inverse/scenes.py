r"""The fit problem of a scene file: the forward model of `capjax fit SCENE.toml OBS...` is the scene
a user already wrote for `capjax run` (flow or field, rest shape, bending, viscosity ratio, physical
units), with the fitted quantities named physically.

A scene maps to `ExtensionalFlowScene` (uniaxial extensional flow) or `FieldScene` (an electric field
in a quiescent fluid, the paper's RBC procedure included). Its `[physical]` table gives the stress
scale $\tau$ of the forcing, $\mu e$ in flow or $\varepsilon_e\varepsilon_0E_0^2$ in a field, so that
$E_s=\tau a/Ca$ with $a$ the cell's radius measured from each observation; the fit's `strain_rate`
argument is $\tau/\mu$ (for a field, the rate whose viscous stress is the Maxwell stress). The scene's
own $E_s$ and $C$ are the fit's start. Everything else stays at the scene's physical value: a bending
modulus given physically is held so (`inverse.held`), not as $\hat\kappa_b$ of the scene's $E_s$.

`--free` names: `young_modulus` (or `E_s`) and `shear_modulus` (or `G`) both free the capillary number
(one of $E_s$ and $G$ fixes the other at given $C$: $G=E_s(1+C)/(2(1+2C))$), `C` the dilatation ratio;
`Ca_f`/`Ca_e` are accepted as they are. `bending_modulus` fits $\kappa_b$ too (`inverse.held.with_free_bending`:
the parameter $\beta=\kappa_b/(\tau a^3)$, started from the scene's $\hat\kappa_b/Ca$, i.e. its physical
$\kappa_b$); it needs a scene with bending and the stress scale $\tau$ of a `[physical]` table.
"""

from __future__ import annotations

import dataclasses

import capjax
from capjax.units import EPS0

from .held import BENDING_NAME, with_free_bending
from .problems import AbstractFitProblem, ExtensionalFlowScene, FieldScene

MODULUS_NAMES = ("young_modulus", "E_s", "shear_modulus", "G")


@dataclasses.dataclass(frozen=True)
class SceneFit:
    """What a scene file gives the fit: the `problem`, the viscosity (Pa s) and the rate (1/s) whose
    product is the stress scale tau (`None` without a `[physical]` table), the bending modulus (J)
    to hold (None where it is fitted), and the start (the scene's capillary number at its own
    radius, and C; with the bending modulus fitted, its beta = kappa_b-hat / Ca)."""

    problem: AbstractFitProblem
    viscosity: float | None
    strain_rate: float | None
    bending_modulus: float | None
    start: dict[str, float]
    scene: capjax.Scene

    @property
    def capillary(self) -> str:
        return self.problem.names[0]


def forcing(scene: capjax.Scene) -> tuple[str, float | None, float | None, float | None]:
    """(the capillary number's name, viscosity (Pa s), rate (1/s), bending modulus to hold (J)) of
    `scene`, read from its tables without building anything; a ValueError naming the scene's table and
    field where the fit cannot take it."""
    if scene.membrane.law != "skalak":
        raise ValueError(f"membrane.law: the fit is of the Skalak law (E_s, C), got {scene.membrane.law!r}")
    if scene.charge_state:
        raise ValueError(
            "electric.periodic: the fit takes a field scene with the paper's periodic procedure "
            "(periodic = true) or a DC field without a charge state; this scene has a membrane charge state"
        )
    phys = {} if scene.physical is None else dict(scene.physical.si)
    mu = phys.get("viscosity_out")
    if scene.electric is None:
        if scene.flow.kind != "extensional":
            raise ValueError(
                f"flow.kind: the fit takes uniaxial extensional flow or an electric field, got {scene.flow.kind!r}"
            )
        capillary, rate = "Ca_f", phys.get("strain_rate")
    else:
        if scene.flow.kind != "quiescent":
            raise ValueError(f"flow.kind: a field scene is fitted in a fluid at rest, got {scene.flow.kind!r}")
        capillary, rate = "Ca_e", None
        if mu is not None and {"permittivity_out", "field_strength"} <= phys.keys():
            rate = phys["permittivity_out"] * EPS0 * phys["field_strength"] ** 2 / mu
    if mu is None or rate is None:
        mu = rate = None  # E_s needs both: without them the fit reports the capillary number only
    kappa_J = phys.get("bending_modulus")
    if kappa_J is not None and rate is None:
        raise ValueError(
            "physical.bending_modulus: holding it needs the stress scale of the forcing "
            "(physical.viscosity_out with strain_rate, or permittivity_out with field_strength)"
        )
    return capillary, mu, rate, kappa_J


def scene_fit(scene: capjax.Scene, n: int | None = None, free_bending: bool = False) -> SceneFit:
    """The fit problem of `scene` (at `n` intervals, default the scene's), built (`forcing` first);
    `free_bending`: with the bending modulus fitted (`inverse.held.with_free_bending`)."""
    scene.check_fixed_resolution("a fit")
    capillary, mu, rate, kappa_J = forcing(scene)
    if free_bending:
        check_free_bending(scene, rate)
    shape = scene.shape if n is None else dataclasses.replace(scene.shape, n=n)
    rest = shape.rest_shape()
    bending = scene.membrane.bending()
    if kappa_J is not None and not free_bending:  # held physically: kappa-hat follows each trial (1.0 replaced)
        bending = capjax.Bending(1.0, scene.membrane.c0)
    if scene.electric is None:
        problem = ExtensionalFlowScene.create(
            rest, n=shape.n, viscosity_ratio=scene.flow.viscosity_ratio, bending=bending
        )
        ca = scene.flow.Ca_f
    else:
        problem = FieldScene.create(
            scene.electric.field(),
            rest=rest,
            n=shape.n,
            viscosity_ratio=scene.flow.viscosity_ratio,
            bending=bending,
            kinematic_factor=scene.kinematic_factor_used(),
        )
        ca = scene.electric.Ca_e
    assert ca is not None  # a flow scene has Ca_f, a field scene Ca_e (`capjax.Scene` checks them)
    start = {capillary: float(ca), "C": float(scene.membrane.C)}
    if free_bending:  # beta = kappa_b / (tau a^3) = kappa_b-hat / Ca at the scene's own E_s and radius
        problem = with_free_bending(problem)
        start[BENDING_NAME] = float(scene.membrane.kappa_b) / float(ca)
        kappa_J = None
    return SceneFit(problem, mu, rate, kappa_J, start, scene)


def check_free_bending(scene: capjax.Scene, rate: float | None) -> None:
    """A ValueError naming the scene's field where its bending modulus cannot be fitted: no bending,
    or no stress scale to give it in J (`forcing`'s rate None)."""
    if not scene.membrane.kappa_b:
        raise ValueError(
            "--free bending_modulus: the scene has no bending to fit; give membrane.kappa_b or "
            "physical.bending_modulus (its start)"
        )
    if rate is None:
        raise ValueError(
            "--free bending_modulus: needs the stress scale of the forcing to give kappa_b in J "
            "(physical.viscosity_out with strain_rate, or permittivity_out with field_strength)"
        )


def free_names(free: str, capillary: str) -> tuple[str, ...]:
    """The problem's parameter names (`capillary` first) of a `--free` list of physical names (see the
    module doc)."""
    out = []
    for name in (k.strip() for k in free.split(",") if k.strip()):
        if name in MODULUS_NAMES or name == capillary:
            key = capillary
        elif name == "C":
            key = "C"
        elif name == BENDING_NAME:
            key = BENDING_NAME
        else:
            raise ValueError(
                f"--free: {name!r} is not a quantity of this scene; choose from "
                f"{', '.join((*MODULUS_NAMES, 'C', BENDING_NAME, capillary))}"
            )
        if key not in out:
            out.append(key)
    if capillary not in out:
        raise ValueError(f"--free: must include the modulus (young_modulus or shear_modulus), got {free!r}")
    return tuple(out)


__all__ = ["MODULUS_NAMES", "SceneFit", "check_free_bending", "forcing", "free_names", "scene_fit"]
