r"""Tests for the derivative of `capjax.kernels.ring.lambda_integrals`.

$\Lambda_{n,k}(m)=\int_0^{\pi/2}\cos^{2k}t\,(1-m\sin^2t)^{-n/2}dt$ (the module's definition) has

$$\frac{d\Lambda_{n,k}}{dm}=\frac n2\int_0^{\pi/2}\frac{\sin^2t\,\cos^{2k}t\,dt}{(1-m\sin^2t)^{n/2+1}},$$

which n = 1, 3 take from a custom JVP ($\frac n2(\Lambda_{n+2,k}-\Lambda_{n+2,k+1})$) and n = 5 from JAX.
Both are checked against adaptive quadrature of this integral (independent of the series and the
closed forms) and against central differences of `lambda_integrals` itself. The argument pairs
are made as the callers make them: $m=4\sigma\sigma_0/a^2$, $p=d^2/a^2$ with $a^2=d^2+4\sigma\sigma_0$,
so $p=1-m$ keeps its relative precision near $m=1$; the tangent is $(dm,dp)=(1,-1)$.
"""

import functools
import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import IntegrationWarning, quad

from capjax.kernels.ring import lambda_integrals

jax.config.update("jax_enable_x64", True)  # before any array is built

EPS = np.finfo(np.float64).eps
PI = math.pi

# p = 1 - m: m = 0 and near 0, both sides of the switch at m = 1/2, near 1 (down to p = 1e-10).
P_VALUES = [1.0, 1.0 - 1e-8, 0.7, 0.50001, 0.5, 0.49999, 0.3, 0.1, 1e-3, 1e-6, 1e-10]
KMAX = {1: 2, 3: 3, 5: 4}  # the largest kmax lambda_integrals accepts, (n + 3) // 2


def _pairs():
    d2 = np.asarray(P_VALUES)
    s = 1.0 - d2  # 4 sigma sigma_0
    a2 = d2 + s
    return s / a2, d2 / a2


def _quad_dlambda(m, p, n, k):
    """d Lambda_{n,k}/dm by quadrature of the differentiated integrand, in psi = pi/2 - t so that
    1 - m sin^2 t = p + m sin^2 psi has no cancellation (peak at psi = 0, width sqrt(p))."""

    def f(psi):
        s2 = math.sin(psi) ** 2
        return 0.5 * n * math.cos(psi) ** 2 * s2**k * (p + m * s2) ** (-n / 2 - 1)

    r = math.sqrt(p)
    pts = [x for x in (r, 10 * r, 100 * r, 1000 * r) if x < 1.5] or None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IntegrationWarning)  # epsrel 1e-14 is at round-off
        v, _ = quad(f, 0, PI / 2, epsabs=1e-300, epsrel=1e-14, limit=400, points=pts)
    return v


@functools.cache
def _derivatives(n):
    """d Lambda_{n,k}/dm along the callers' tangent (dm, dp) = (1, -1) by forward mode, and
    d/dm sum_k Lambda_{n,k} along the same tangent by reverse mode (n = 1, 3: the rule's transpose;
    n = 5's reverse mode is not tested, its compilation alone takes seconds); one compilation per n."""
    f = lambda m, p: lambda_integrals(m, p, n, KMAX[n])  # noqa: E731

    def both(m, p):
        fwd = jax.jvp(f, (m, p), (jnp.ones_like(m), -jnp.ones_like(p)))[1]
        if n == 5:
            return fwd, fwd
        gm, gp = jax.grad(lambda m, p: jnp.sum(f(m, p)), argnums=(0, 1))(m, p)
        return fwd, gm - gp

    return tuple(map(np.asarray, jax.jit(both)(*map(jnp.asarray, _pairs()))))


def _jvp(n):
    return _derivatives(n)[0]


# Worst relative error measured against the quadrature (whose own error is <= 2 eps: checked against
# an 80-point Gauss-Legendre rule on intervals graded at sqrt(p)), in eps, and where:
# n = 1: 56 (m = 1/2, k = 2); n = 3: 359 (m = 1/2, k = 3): the rule's Lambda_{n+2,k} at the switch,
# where the closed form's binomial sum cancels (m^-k, k <= 4); n = 5 (JAX's derivative of the series
# and the closed form): 5099 (p = 1e-10, k = 4), 1090 at m = 1/2. Run eagerly (not jitted, other
# fusion) n = 1, 3 gave 81 and 425. Tolerances ~2.5-4x the worst.
QUAD_TOL = {1: 200 * EPS, 3: 1000 * EPS, 5: 2e4 * EPS}


@pytest.mark.parametrize("n", [1, 3, 5])
def test_derivative_vs_quadrature(n):
    m, p = _pairs()
    got = np.asarray(_jvp(n))
    want = np.array([[_quad_dlambda(mi, pi, n, k) for k in range(KMAX[n] + 1)] for mi, pi in zip(m, p)])
    # relative per component: the integrand is positive, no component vanishes
    err = np.max(np.abs(got / want - 1.0))
    assert err <= QUAD_TOL[n], err


@pytest.mark.parametrize("n", [1, 3])
def test_derivative_vs_central_differences(n):
    m, p = _pairs()
    kmax = KMAX[n]
    # Lambda varies on the scale p (the singularity at m = 1), so h = 1e-4 p. Bound per component:
    # truncation h^2/6 |Lambda'''| <= (h/p)^2 |Lambda'| (the largest coefficient, 1, is that of
    # Lambda_{3,0} = E/p ~ 1/p), plus round-off eps |Lambda| / h (large where Lambda' = O(1) at small p,
    # k >= 1; it also covers the rounding of m +- h near m = 1 and the stencils straddling m = 1/2).
    # Measured: the error is at most 0.39 (n = 1) and 1.00 (n = 3, truncation of k = 0) of the bound.
    h = 1e-4 * p
    up = np.asarray(lambda_integrals(jnp.asarray(m + h), jnp.asarray(p - h), n, kmax))
    dn = np.asarray(lambda_integrals(jnp.asarray(m - h), jnp.asarray(p + h), n, kmax))
    mid = np.asarray(lambda_integrals(jnp.asarray(m), jnp.asarray(p), n, kmax))
    fd = (up - dn) / (2 * h[:, None])
    bound = (h / p)[:, None] ** 2 * np.abs(fd) + EPS * np.abs(mid) / h[:, None]
    got = np.asarray(_jvp(n))
    ratio = np.max(np.abs(got - fd) / bound)
    assert ratio <= 2.0, ratio


def test_reverse_mode_matches_forward():
    # The rule is linear in (dm, dp): its transpose must give the same numbers (a sum over k of the
    # same products, so a few ulp).
    for n in (1, 3):
        fwd, rev = _derivatives(n)
        np.testing.assert_allclose(rev, fwd.sum(-1), rtol=8 * EPS)
