"""Membrane tractions against the first variation of their energies."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from capjax.geometry import meridian as M
from capjax.geometry import shapes, spectral
from capjax.membrane import laws
from capjax.membrane import traction as T


def _power_vs_energy(n, law=None, kappa=None, c0=0.0):
    r0, y0 = (jnp.asarray(a) for a in shapes.evans_fung(n))
    rest = T.RestShape.from_geometry(M.geometry(r0, y0))
    th = jnp.asarray(spectral.nodes(n))
    r = r0 * (1 + 0.1 * jnp.cos(th) ** 2)
    y = 1.05 * y0 + 0.02 * jnp.cos(th)
    vr = jnp.sin(th) * (1 + 0.3 * jnp.cos(2 * th))
    vy = jnp.cos(th) + 0.2 * jnp.cos(3 * th)
    if law is not None:
        energy = lambda e: T.elastic_energy(M.geometry(r + e * vr, y + e * vy), rest, law)  # noqa: E731
    else:
        energy = lambda e: T.bending_energy(M.geometry(r + e * vr, y + e * vy), kappa, c0)  # noqa: E731
    d_energy = jax.grad(energy)(0.0)
    g = M.geometry(r, y)
    if law is not None:
        ts, tp = law.tensions(*T.stretches(g, rest))
        fn, ft = T.elastic_traction(g, ts, tp)
    else:
        fn = T.bending_traction(g, kappa, c0)
        ft = 0 * fn
    f = T.to_components(g, fn, ft)
    w = jnp.asarray(spectral.odd_integral_weights(n))
    power = 2 * np.pi * jnp.sum(w * (f[:, 0] * vr + f[:, 1] * vy) * g.r * g.s_t)
    return float(d_energy), float(power)


@pytest.mark.parametrize("law", [laws.Skalak.from_young(1.0, 10.0), laws.NeoHookean(1.0), laws.ConstantTension(1.0)])
def test_elastic_traction_is_energy_variation(law):
    # dW/de along v equals the power of the traction jump; spectral convergence on the
    # discocyte: 1e-4 at N=32, 1e-9 at N=64, 1e-13 at N=128 (measured) -> assert at N=96
    de, p = _power_vs_energy(96, law=law)
    assert abs(de - p) < 1e-8 * abs(de)


@pytest.mark.parametrize("c0", [0.0, 0.7])
def test_bending_traction_is_energy_variation(c0):
    # fourth derivatives converge slower: 8e-5 at N=64, 7e-11 at N=128 (measured)
    de, p = _power_vs_energy(128, kappa=1.0, c0=c0)
    assert abs(de - p) < 1e-8 * abs(de)


def test_skalak_young_modulus_and_small_strain():
    law = laws.Skalak.from_young(2.0, 3.0)
    assert abs(float(law.young_modulus) - 2.0) < 1e-14
    # uniaxial tension at small strain with T_2 = 0 gives T_1 = E_s * strain
    eps = 1e-6
    nu = 3.0 / 4.0  # C/(1+C)
    ts, tp = law.tensions(1 + eps, 1 - nu * eps)
    assert abs(float(ts) / eps - 2.0) < 1e-4
    assert abs(float(tp) / eps) < 1e-4


def test_neo_hookean_young_modulus():
    law = laws.NeoHookean(1.0)
    eps = 1e-6
    ts, tp = law.tensions(1 + eps, 1 - 0.5 * eps)
    assert abs(float(ts) / eps - 3.0) < 1e-4


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: laws.Skalak.from_young(-1.0, 1.0), "young_modulus"),
        (lambda: laws.Skalak.from_young(1.0, 0.0), "dilatation C"),
        (lambda: laws.Skalak(shear_modulus=float("nan"), dilatation=1.0), "shear_modulus"),
        (lambda: laws.NeoHookean(0.0), "shear_modulus"),
        (lambda: laws.ConstantTension(-2.0), "tension"),
    ],
)
def test_bad_moduli_are_named(make, field):
    with pytest.raises(ValueError, match=field):
        make()
