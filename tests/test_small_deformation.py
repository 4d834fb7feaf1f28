"""Steady deformation at small capillary number against first-order theory.

Drop (Taylor 1934): in shear D = Ca (19 lam + 16)/(16 lam + 16); the first-order
shape is proportional to the rate-of-strain tensor, so in uniaxial extension
u = e (-r, 2y) it is D = 3 Ca (19 lam + 16)/(16 lam + 16), Ca = mu e a / gamma.

Capsule (Barthes-Biesel & Rallison 1981, linear membrane with shear modulus G and
2D Poisson ratio nu): in shear D = (5/4) (2 + nu)/(1 + nu) mu gdot a / G; in extension
D = (15/4) (2 + nu)/(1 + nu) mu e a / G = (15/2)(2 + nu) Ca_f with Ca_f = mu e a / E_s.
Skalak: nu = C/(1 + C); neo-Hookean: nu = 1/2. The steady first-order shape does not
depend on lambda (the membrane is at rest).

The solver's D(Ca) has an O(Ca^2) correction; two capillary numbers and a
Richardson extrapolation remove it, leaving the discretisation error (spectral,
~1e-6 at N = 16) and the steady-state tolerance (|dx/dt| < 1e-4 Ca, ~1e-3 in D at worst): assert 1 %.
"""

import equinox as eqx
import jax.numpy as jnp
import pytest

import capjax
from capjax.integrate import SolveOptions, simulate, solver_from_name

# One compiled solve per law and solver: the capillary number (and lambda != 1) enter as arrays,
# so both capillary numbers of a slope share it.
_simulate = eqx.filter_jit(simulate)


def _steady_d(law, ca, steady_tol, lam=1.0, n=16, t1=2000.0, solver="tsit5"):
    r, y = capjax.sphere(n)
    lam = lam if lam == 1.0 else jnp.asarray(lam)
    model = capjax.CapsuleModel.create(r, y, law, capjax.Extensional(jnp.asarray(ca)), viscosity_ratio=lam)
    options = SolveOptions(
        solver=solver_from_name(solver), steady_tol=steady_tol, rtol=1e-8, atol=1e-10, max_steps=50000
    )
    traj = _simulate(model, t1, None, options=options)
    assert traj.status() == "steady_state", traj.diagnosis()
    return float(capjax.deformation(traj.state_final.r, traj.state_final.y))


def _slope(law, ca, **kw):
    # the steady tolerance of the smaller Ca, 1e-4 Ca, for both
    d1 = _steady_d(law, ca, 1e-4 * ca, **kw)
    d2 = _steady_d(law, 2 * ca, 1e-4 * ca, **kw)
    return 2 * d1 / ca - d2 / (2 * ca)  # D/Ca extrapolated to Ca -> 0


@pytest.mark.parametrize("lam", [0.1, 1.0, 5.0])
def test_drop_taylor(lam):
    expected = 3 * (19 * lam + 16) / (16 * lam + 16)
    got = _slope(capjax.ConstantTension(1.0), 2e-3, lam=lam, t1=500.0)
    assert abs(got / expected - 1) < 1e-2, (got, expected)


# C = 10 is stiff (area modulus 5.5 E_s): explicit Tsit5 then runs at its stability
# limit, where the step-size controller leaves velocity noise of about atol * (stiff rate)
# ~ 1e-7 > the steady tolerance 2e-8, so it never stops. The Rosenbrock-W Ros34PW2 and the implicit
# Kvaerno5 (Newton on a dense Jacobian every step: minutes of compile, hence slow) are steady.
@pytest.mark.parametrize(
    "C, solver",
    [(1.0, "tsit5"), (10.0, "ros34pw2"), pytest.param(10.0, "kvaerno5", marks=pytest.mark.slow)],
)
def test_skalak_capsule(C, solver):
    nu = C / (1 + C)
    expected = 7.5 * (2 + nu)
    got = _slope(capjax.Skalak.from_young(1.0, C), 2e-4, solver=solver)
    assert abs(got / expected - 1) < 1e-2, (got, expected)


def test_neo_hookean_capsule():
    # Ca_f based on E_s = 3G
    expected = 7.5 * 2.5
    got = _slope(capjax.NeoHookean(1.0 / 3.0), 2e-4)
    assert abs(got / expected - 1) < 1e-2, (got, expected)
