"""The Python API refuses what the scene path refuses, before anything is traced or compiled,
and lets traced parameters (jit, vmap, grad) through.

Nothing here compiles: the checks run on the Python values, and the traced builds go through
`jax.eval_shape`. In the test run the jaxtyping hook answers wrong argument types first (with its
own message naming the parameter); what a user without the hook sees is checked in a subprocess."""

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import capjax
from capjax import Bending, CapsuleModel, Extensional, NeoHookean, Skalak
from capjax.electrostatics import ElectricField, MembraneElectrics
from capjax.flow.field import flow_field_from_densities
from capjax.geometry.meridian import geometry
from capjax.kernels.quadrature import QuadratureRule

R, Y = capjax.sphere(8)
LAW = Skalak(1.0, 1.0)


def _with(a, i, v):
    a = np.array(a)
    a[i] = v
    return a


@pytest.mark.parametrize(
    "r, y, message",
    [
        (np.ones((3, 4)), np.ones((3, 4)), r"rest_r: must be a 1-D array of n \+ 1 values .* got shape \(3, 4\)"),
        (R[:4], Y[:4], r"n even and 8 <= n <= 256, got shape \(4,\)"),  # n = 3
        (R[:-1], Y[:-1], r"got shape \(8,\)"),  # n = 7
        (*capjax.sphere(258), r"got shape \(259,\)"),
        (R, Y[:-2], r"rest_y: must have the shape of rest_r, \(9,\), got \(7,\)"),
        (_with(R, 3, np.nan), Y, "rest_r: must be finite, got nan at index 3"),
        (R, _with(Y, 5, np.inf), "rest_y: must be finite, got inf at index 5"),
        (-R, Y, "rest_r: must be > 0 between the poles"),
        (R + 0.1, Y, r"rest_r: the poles must lie on the axis \(rest_r\[0\] = rest_r\[-1\] = 0\), got 0.1 and 0.1"),
        (_with(R, -1, 0.05), Y, "rest_r: the poles must lie on the axis"),
        (R, -Y, "rest_y: the nodes run from the north pole"),
        (R + 0j, Y, "rest_r: expected an array of real numbers, got complex values"),
        (["a"] * 9, Y, "rest_r: expected an array of real numbers, got text values"),
        ([R, R[:3]], Y, "rest_r: expected an array of real numbers"),
    ],
)
def test_create_refuses_what_is_not_a_rest_shape(r, y, message):
    with pytest.raises(ValueError, match=message):
        CapsuleModel.create(r, y, LAW)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: Extensional(float("nan")), "Ca_f: got NaN"),
        (lambda: CapsuleModel.create(R, Y, LAW, viscosity_ratio=np.nan), "viscosity_ratio lambda: got NaN"),
        (lambda: CapsuleModel.create(R, Y, LAW, kinematic_factor=-1.0), "kinematic_factor k_f: got -1"),
        (lambda: Bending(1.0, np.inf), "c0: got inf"),
        (lambda: NeoHookean(np.nan), "shear_modulus G: got NaN"),
        (lambda: QuadratureRule(grading=0), r"grading: must be an integer in \[1, 16\], got 0"),
        (lambda: QuadratureRule(near_points=0), r"near_points: must be an integer in \[1, 100\], got 0"),
        (lambda: QuadratureRule(near_length=-1.0), r"near_length: got -1; valid range is \(0, 100\]"),
        (lambda: QuadratureRule(far_points=1000), r"far_points: must be an integer in \[1, 100\]"),
        (lambda: QuadratureRule(far_length=0.0), r"far_length: got 0; valid range is \[0.5, 100\]"),
        (lambda: capjax.sphere(7), r"n: must be an even integer >= 8, got 7"),
        (lambda: capjax.sphere(8, radius=-1.0), r"radius: got -1; valid range is \(0, inf\)"),
        (lambda: capjax.legendre_p2(8, 2.5), r"epsilon: got 2.5; valid range is \[-0.95, 1.9\]"),
    ],
)
def test_bad_parameters_are_named(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_flow_field_options_are_checked_before_anything_runs():
    geo = jax.eval_shape(geometry, R, Y)  # no numbers needed: the options fail first
    zeros = np.zeros((9, 2))
    for kwargs, message in [
        ({"order": 0}, r"order: must be an integer in \[1, 64\], got 0"),
        ({"batch_size": 0}, "batch_size: must be an integer >= 1, got 0"),
        ({"min_distance": -0.1}, "min_distance: got -0.1"),
    ]:
        with pytest.raises(ValueError, match=message):
            flow_field_from_densities(geo, zeros, zeros, np.zeros((3, 2)), **kwargs)


# what a user sees without the test run's jaxtyping hook: the Modules' and create's own messages
_UNHOOKED = {
    "CapsuleModel.create(r, y, 1.0)": "TypeError: law: expected a membrane law, Skalak, NeoHookean or ConstantTension",
    "CapsuleModel.create(r, y, law, 0.1)": "TypeError: farfield: expected a far field, Extensional(Ca_f) or",
    "CapsuleModel.create(r, y, law, None, 1.0)": "TypeError: bending: expected Bending(kappa_b, c0) or None, got 1.0",
    "CapsuleModel.create(r, y, law, electric=1.0)": "TypeError: electric: expected an ElectricField or None",
    "CapsuleModel.create(r, y, law, quadrature=3)": "TypeError: quadrature: expected a QuadratureRule or None, got 3",
    "CapsuleModel.create(r, y, law, filter_velocity='no')": "TypeError: filter_velocity: expected True or False",
    "CapsuleModel.create(r, y, law, conserve_volume=2)": "TypeError: conserve_volume: expected True or False, got 2",
    "ElectricField(0.1, 3.0)": "TypeError: electric.membrane: expected MembraneElectrics(sigma_r, Cm, ...), got 3.0",
    "ElectricField(0.1, MembraneElectrics(1.0, 1.0), periodic='yes')": "TypeError: electric.periodic: expected True",
    "ElectricField(0.1, MembraneElectrics(1.0, 1.0), charging='full')": "TypeError: electric.charging: expected a",
    "State(r, y[:-1])": "ValueError: State: r and y must have one shape, got (9,) and (8,)",
    "sphere(8, 'a')": "ValueError: radius: expected a real number, got 'a'",
    "legendre_p2(8, None)": "ValueError: epsilon: expected a real number, got None",
    "flow_field_from_densities(geo, z, z, np.zeros((3, 3)))": "ValueError: points: must hold (r, y) pairs",
}

_SCRIPT = """
import json, sys
import jax, numpy as np
from capjax import *
from capjax.electrostatics import ElectricField, MembraneElectrics
from capjax.flow.field import flow_field_from_densities
r, y = sphere(8)
law, geo, z = Skalak(1.0, 1.0), jax.eval_shape(geometry, r, y), np.zeros((9, 2))
out = {}
for call in json.loads(sys.argv[1]):
    try:
        eval(call)
        out[call] = "accepted"
    except Exception as e:
        out[call] = f"{type(e).__name__}: {e}"
print(json.dumps(out))
"""


def test_wrong_types_are_named_without_the_jaxtyping_hook():
    run = subprocess.run(
        [sys.executable, "-c", _SCRIPT, json.dumps(list(_UNHOOKED))], capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 0, run.stderr
    got = json.loads(run.stdout.splitlines()[-1])
    for call, message in _UNHOOKED.items():
        assert got[call].startswith(message), (call, got[call])


def test_traced_parameters_pass_the_checks():
    """The inverse toolkit builds these Modules from traced parameters: no check reads a traced value."""
    electrics = MembraneElectrics(10.0, 50.0)

    def build(p):
        g, c, ca, kappa, lam, kf, ca_e, sigma, omega = p
        field, flow = ElectricField(ca_e, MembraneElectrics(sigma, 50.0), omega=omega), Extensional(ca)
        model = CapsuleModel.create(R, Y, Skalak(g, c), flow, Bending(kappa), viscosity_ratio=lam, electric=field)
        model = CapsuleModel.create(R, Y, model.law, flow, kinematic_factor=kf)
        ls = jnp.linspace(0.9, 1.1, 9)
        return jnp.sum(model.law.tensions(ls, ls)[0]) * flow.rate + field.capillary * model.kinematic_factor

    p = jnp.asarray([1.0, 1.0, 0.1, 0.01, 2.0, 1.0, 0.3, 10.0, 2.0])
    assert jax.eval_shape(jax.jit(build), p).shape == ()
    assert jax.eval_shape(jax.grad(build), p).shape == p.shape
    assert jax.eval_shape(jax.vmap(build), jnp.stack([p, p])).shape == (2,)
    # values outside the ranges are not looked at while traced (no host sync): NaN goes through
    assert jax.eval_shape(jax.jit(build), p.at[2].set(jnp.nan)).shape == ()
    # a traced rest shape keeps the shape checks only
    rest = jax.vmap(lambda r: CapsuleModel.create(r, Y, LAW, electric=ElectricField(0.1, electrics)).rest.s_t)
    assert jax.eval_shape(rest, jnp.stack([R, R])).shape == (2, 9)
    with pytest.raises(ValueError, match="rest_y: must have the shape of rest_r"):
        jax.eval_shape(jax.vmap(lambda r: CapsuleModel.create(r, Y[:-2], LAW).rest.s_t), jnp.stack([R, R]))
