"""Tests for capjax.kernels.elliptic (complete elliptic integrals and ring integrals).

Tolerances are stated in units of the float64 epsilon (eps = 2.2e-16) where
possible; each is a small multiple of the error measured when the test was
written (quoted in the comments).
"""

import jax

jax.config.update("jax_enable_x64", True)

import functools
import math
import warnings

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.special as sps
from scipy.integrate import IntegrationWarning, quad

from capjax.kernels import elliptic as el
from capjax.kernels.elliptic import (
    ellipe,
    ellipe_split,
    ellipk,
    ellipk_split,
    ring_integrals,
)

EPS = np.finfo(np.float64).eps
PI = math.pi

# Dense m grid: uniform on [0, 1), logarithmic clustering at both ends.
M_DENSE = np.unique(
    np.concatenate(
        [
            np.linspace(0.0, 1.0, 4001)[:-1],
            1.0 - np.logspace(-16, -1, 200),
            np.logspace(-300, -1, 200),
            [1.0 - 1e-15, 1.0 - 1e-10, 1e-20, 5e-324],
        ]
    )
)
M_DENSE = M_DENSE[(M_DENSE >= 0) & (M_DENSE < 1)]

M_RING = [0.0, 1e-8, 0.3, 0.49999, 0.5, 0.50001, 0.69999, 0.7, 0.9, 0.999999]


# ---------------------------------------------------------------------------
# K and E values
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("ours,ref", [(ellipk, sps.ellipk), (ellipe, sps.ellipe)])
def test_values_vs_scipy(ours, ref):
    got = np.asarray(ours(M_DENSE))
    want = ref(M_DENSE)
    rel = np.max(np.abs(got / want - 1.0))
    # Same Cephes algorithm as SciPy: measured max rel. error 0.0 (bitwise equal) on
    # this grid, including m = 1 - 1e-15 and m = 1e-300. Allow 4 eps for a different
    # Horner order / FMA contraction on other backends; Cephes itself is 2.5e-16 accurate.
    assert rel <= 4 * EPS, rel


@pytest.mark.parametrize("ours,ref", [(ellipk, sps.ellipk), (ellipe, sps.ellipe)])
def test_negative_m_vs_scipy(ours, ref):
    m = -np.logspace(-20, 3, 300)
    rel = np.max(np.abs(np.asarray(ours(m)) / ref(m) - 1.0))
    # Imaginary-modulus transform adds one sqrt and one division: measured 2.2e-16.
    assert rel <= 8 * EPS, rel


def test_special_values():
    assert np.isinf(ellipk(1.0)) and ellipk(1.0) > 0
    assert ellipe(1.0) == 1.0
    # K(0) = E(0) = pi/2; the Cephes polynomials reproduce it to ~1 ulp.
    assert abs(float(ellipk(0.0)) - PI / 2) <= 2 * EPS
    assert abs(float(ellipe(0.0)) - PI / 2) <= 2 * EPS
    assert np.isnan(ellipk(1.5)) and np.isnan(ellipe(1.5))


def test_split_parts():
    m = np.concatenate([1 - np.logspace(-15, -0.5, 50), np.linspace(0, 0.7, 20)])
    p = 1 - m  # exact for m >= 1/2 (Sterbenz), so K(m) and P, Q see the same argument
    P, Q = ellipk_split(p)
    PE, QE = ellipe_split(p)
    # Exactly the formula used inside ellipk/ellipe: agreement to rounding (1 eps * K).
    np.testing.assert_allclose(P - np.log(p) * Q, sps.ellipk(m), rtol=4 * EPS)
    np.testing.assert_allclose(PE - np.log(p) * QE, sps.ellipe(m), rtol=4 * EPS)
    P0, Q0 = ellipk_split(0.0)
    PE0, QE0 = ellipe_split(0.0)
    # Leading asymptotics K ~ ln4 - ln(p)/2, E -> 1 (A&S 17.3.26, 17.3.36): Cephes constants.
    assert abs(float(P0) - math.log(4.0)) <= 2 * EPS
    assert abs(float(Q0) - 0.5) <= EPS
    assert float(PE0) == 1.0 and float(QE0) == 0.0


# ---------------------------------------------------------------------------
# Derivatives
# ---------------------------------------------------------------------------

# 8th-order central difference weights for f'(x): sum_j w_j (f(x+jh) - f(x-jh)) / h.
_FD8 = {1: 4 / 5, 2: -1 / 5, 3: 4 / 105, 4: -1 / 280}


def _fd8(f, x, h):
    return sum(w * (f(x + j * h) - f(x - j * h)) for j, w in _FD8.items()) / h


def _dk_ref(m):
    K, E = sps.ellipk(m), sps.ellipe(m)
    return (E - (1 - m) * K) / (2 * m * (1 - m))


def _de_ref(m):
    K, E = sps.ellipk(m), sps.ellipe(m)
    return (E - K) / (2 * m)


@pytest.mark.parametrize("m", [0.0, 1e-10, 0.1, 0.2499999, 0.25, 0.5, 0.9, 0.999, 1 - 1e-8, -0.3])
@pytest.mark.parametrize("f", [ellipk, ellipe])
def test_grad_vs_finite_differences(f, m):
    # Step: smaller than the distance to the log singularity at m = 1, so that the
    # O((h/(1-m))^8) truncation error is <= 1e-16. h is a power of two and m is rounded
    # to a multiple of h, so the stencil points m +- j h are exact floats (otherwise
    # their rounding, ~eps/h relative, dominates near m = 1).
    h = 2.0 ** math.floor(math.log2(1e-3 * min(1.0, 1.0 - m)))
    m = round(m / h) * h
    g = float(jax.grad(f)(m))
    assert np.isfinite(g)
    ref = sps.ellipk if f is ellipk else sps.ellipe
    fd = _fd8(ref, m, h)
    # Round-off of the difference quotient ~ 2 eps |f| / h (sum |w_j| ~ 2.1) dominates:
    # measured <= 2e-12 relative for K', and 6e-7 for E' at m = 1 - 1e-8 where h ~ 7e-12
    # (E' there is checked to 2e-14 against the analytic formula instead).
    tol = 10 * EPS * abs(ref(m)) / h + 1e-14 * abs(fd)
    assert abs(g - fd) <= tol, (g, fd, tol)


def test_grad_at_zero_exact():
    # dK/dm(0) = pi/8, dE/dm(0) = -pi/8 (A&S 17.3.11-12); the Taylor branch gives them to 1 ulp.
    assert abs(float(jax.grad(ellipk)(0.0)) - PI / 8) <= EPS
    assert abs(float(jax.grad(ellipe)(0.0)) + PI / 8) <= EPS


def test_grad_vs_analytic_formula():
    # Away from m = 0 the closed form in scipy K, E is a valid reference. Measured max
    # rel. difference 7e-15 (K') / 8e-15 (E'), at m ~ 0.05 where the *reference* cancels
    # (E - (1-m)K ~ 0.04 vs K ~ 1.6, i.e. ~40 eps) while we use the Taylor branch.
    m = np.concatenate([np.linspace(0.05, 0.99, 95), 1 - np.logspace(-12, -2, 11)])
    gk = np.asarray(jax.vmap(jax.grad(ellipk))(m))
    ge = np.asarray(jax.vmap(jax.grad(ellipe))(m))
    np.testing.assert_allclose(gk, _dk_ref(m), rtol=2e-14)
    np.testing.assert_allclose(ge, _de_ref(m), rtol=2e-14)


def test_grad_taylor_branch_continuity():
    # The derivative switches from Taylor series to closed form at |m| = 1/4; both sides
    # must agree to the closed form's cancellation error there (~7 eps, measured 2e-16).
    for mb in (0.25, -0.25):
        lo = np.nextafter(mb, 0.0)
        for f in (ellipk, ellipe):
            a, b = float(jax.grad(f)(lo)), float(jax.grad(f)(mb))
            assert abs(a - b) <= 1e-14 * abs(b)


def test_second_derivatives():
    # jax.hessian differentiates the custom_jvp rule, which is itself written in terms of
    # ellipk/ellipe; compare with 8th-order FD of the (already validated) analytic first
    # derivative: FD round-off ~ 10 eps |f'| / h ~ 1e-12 relative with h = 1e-3 (1-m);
    # measured <= 8e-12.
    m = np.array([0.0, 0.1, 0.3, 0.6, 0.9, 0.99])
    hk = np.asarray(jax.jit(jax.vmap(jax.hessian(ellipk)))(m))
    he = np.asarray(jax.jit(jax.vmap(jax.hessian(ellipe)))(m))
    for i in range(1, len(m)):
        h = 1e-3 * (1 - m[i])
        np.testing.assert_allclose(hk[i], _fd8(_dk_ref, m[i], h), rtol=1e-10)
        np.testing.assert_allclose(he[i], _fd8(_de_ref, m[i], h), rtol=1e-10)
    # At m = 0: K''(0) = pi/2 * 2 * (3/8)^2 = 9 pi/64, E''(0) = -3 pi/64 (series 17.3.11-12).
    assert abs(hk[0] - 9 * PI / 64) <= 2 * EPS
    assert abs(he[0] + 3 * PI / 64) <= 2 * EPS


def test_jit_vmap():
    m = jnp.asarray(np.linspace(0.0, 0.999, 37))
    for f in (ellipk, ellipe):
        # jit may fuse/contract (FMA) differently from eager op-by-op: allow 2 ulp.
        np.testing.assert_allclose(jax.jit(f)(m), f(m), rtol=2 * EPS)
        np.testing.assert_allclose(jax.vmap(f)(m), f(m), rtol=2 * EPS)
        g1 = jax.jit(jax.vmap(jax.grad(f)))(m)
        g2 = jax.grad(lambda x: f(x).sum())(m)  # noqa: B023  (called at once)
        assert np.all(np.isfinite(g1))
        # Different evaluation order (vmap-of-grad vs grad-of-sum): measured 1.4e-15.
        np.testing.assert_allclose(g1, g2, rtol=1e-14)
    # ring_integrals is jitted internally; check it under an outer jit+vmap. Same
    # tolerance reasoning: a few ulp of J_{n,0} (the Horner chain may contract differently).
    r = ring_integrals(m, 5, 3)
    assert r.shape == (37, 4)
    rv = jax.jit(jax.vmap(lambda x: ring_integrals(x, 5, 3)))(m)
    np.testing.assert_allclose(rv, r, rtol=0, atol=8 * EPS * float(jnp.max(r[:, 0])))
    # ND input keeps its shape and gains a trailing k axis.
    # (eval_shape: no compilation needed)
    assert jax.eval_shape(lambda x: ring_integrals(x, 3, 1), jnp.zeros((2, 3))).shape == (2, 3, 2)
    assert jax.eval_shape(lambda x: ring_integrals(x, 1, 0), 0.2).shape == (1,)


# ---------------------------------------------------------------------------
# Ring integrals
# ---------------------------------------------------------------------------


def _quad_J(m, n, k):
    """J_{n,k}(m) by adaptive quadrature, written to avoid cancellation in w near m = 1."""

    def f(t):
        return np.cos(2 * t) ** k * ((1 - m) + m * np.sin(t) ** 2) ** (-n / 2)

    pts = None
    if m > 0.9:  # integrand peaked at psi = 0 with width sqrt(1 - m): help quad find it
        s = math.sqrt(1 - m)
        pts = [x for x in (s, 10 * s, 100 * s) if x < 1.5]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IntegrationWarning)  # 1e-14 is at round-off
        v, _ = quad(f, 0, PI / 2, epsabs=1e-14, epsrel=1e-14, limit=400, points=pts)
    return v


@pytest.mark.parametrize("n", [1, 3, 5])
def test_ring_vs_quad(n):
    worst = 0.0
    for m in M_RING:
        got = np.asarray(ring_integrals(m, n, 3))
        want = np.array([_quad_J(m, n, k) for k in range(4)])
        err = np.max(np.abs(got - want)) / abs(want[0])
        worst = max(worst, err)
    # Error measured relative to J_{n,0} (J_{n,k} with odd k vanishes at m = 0): worst
    # measured 1.7e-15 (n=3, k=3, m=0.7, closed-form side of the switch); quad's own
    # error estimate is ~1e-14 * J_{n,0}, hence 2e-14.
    assert worst <= 2e-14, worst


def test_ring_special_cases_closed_forms():
    # J_{1,0} = K, J_{3,0} = E/(1-m), J_{5,0} = (2(2-m)E - (1-m)K)/(3(1-m)^2), each checked
    # against quad too (test_ring_vs_quad covers k = 0); here against scipy K, E on a grid
    # of the closed-form branch, where they are the implementation (measured <= 4e-16).
    # The series branch (m < 0.7) has no cancellation for k = 0 either: measured <= 2e-16.
    # Tolerances: 4 eps (K, E/(1-m): 2 roundings), 8 eps for the 5-operation J_{5,0}.
    m = np.concatenate([np.linspace(0.0, 0.69, 70), np.linspace(0.7, 1 - 1e-9, 200)])
    K, E = sps.ellipk(m), sps.ellipe(m)
    np.testing.assert_allclose(ring_integrals(m, 1, 0)[:, 0], K, rtol=4 * EPS)
    np.testing.assert_allclose(ring_integrals(m, 3, 0)[:, 0], E / (1 - m), rtol=4 * EPS)
    j5 = (2 * (2 - m) * E - (1 - m) * K) / (3 * (1 - m) ** 2)
    np.testing.assert_allclose(ring_integrals(m, 5, 0)[:, 0], j5, rtol=8 * EPS)


@pytest.mark.parametrize("n", [1, 3, 5])
def test_branch_agreement(n):
    for m0, tol in ((0.5, 5e-14), (el._M_SWITCH, 1e-14)):
        x = jnp.asarray([m0])
        s = np.asarray(el._ring_series(x, n, 3))[0]
        c = np.asarray(el._ring_closed(x, n, 3))[0]
        # At the textbook switch m = 1/2 the closed forms lose ~(2/m)^k to cancellation:
        # measured 2.4e-14 * J_{n,0} for k = 3 (hence the actual switch at 0.7, where
        # measured 1.7e-15). Both relative to J_{n,0}.
        assert np.max(np.abs(s - c)) / abs(s[0]) <= tol, (m0, s, c)
    # The public function is continuous across the switch to the same accuracy.
    lo = np.nextafter(el._M_SWITCH, 0.0)
    a = np.asarray(ring_integrals(lo, n, 3))
    b = np.asarray(ring_integrals(el._M_SWITCH, n, 3))
    assert np.max(np.abs(a - b)) / abs(b[0]) <= 1e-14


def test_ring_phi_identity_random_geometry():
    # int_0^{2pi} cos^k(phi) / R^n dphi = 4 J_{n,k}(m) / a^n with
    # R^2 = xh^2 + s^2 + s0^2 - 2 s s0 cos(phi), a^2 = xh^2 + (s + s0)^2, m = 4 s s0 / a^2.
    rng = np.random.default_rng(1234)
    for _ in range(8):
        xh = rng.uniform(-1.0, 1.0)
        s, s0 = rng.uniform(0.05, 2.0, size=2)
        a2 = xh**2 + (s + s0) ** 2
        m = 4 * s * s0 / a2
        for n in (1, 3, 5):
            J = np.asarray(ring_integrals(m, n, 3))
            ours = 4 * J / a2 ** (n / 2)
            for k in range(4):

                def f(phi):  # integrated by quad within this iteration
                    R2 = xh**2 + s**2 + s0**2 - 2 * s * s0 * np.cos(phi)  # noqa: B023
                    return np.cos(phi) ** k * R2 ** (-n / 2)  # noqa: B023

                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", IntegrationWarning)
                    v, _ = quad(f, 0, 2 * PI, epsabs=1e-14, epsrel=1e-14, limit=400, points=[PI])
                # R^2 itself carries a rounding error ~eps * a^2 / R^2 (cancellation in
                # s^2 + s0^2 - 2 s s0 cos phi), amplified by n/2; the draws keep
                # 1 - m >~ 1e-3, so 1e-12 relative to the k = 0 integral is conservative
                # (measured 4.3e-15; min 1 - m over the draws is 0.02).
                assert abs(ours[k] - v) <= 1e-12 * ours[0], (xh, s, s0, n, k, ours[k], v)


@functools.cache
def _ring_jet(n, second):
    """jit(x -> (J, dJ/dm[, d2J/dm2])) elementwise, via forward mode (one compile)."""
    f = lambda x: ring_integrals(x, n, 3)  # noqa: E731
    d1 = lambda x: jax.jvp(f, (x,), (jnp.ones_like(x),))  # noqa: E731
    if not second:
        return jax.jit(d1)

    def d2(x):
        (J, dJ), (_, d2J) = jax.jvp(d1, (x,), (jnp.ones_like(x),))
        return J, dJ, d2J

    return jax.jit(d2)


# One batched evaluation per n: special points, then 8th-order FD stencils about 0.3 and
# 0.8 (one on each branch). h = 2^-13 makes the stencil points exact floats.
_SPECIAL = [0.0, 1e-12, 0.5, np.nextafter(el._M_SWITCH, 0.0), el._M_SWITCH, 0.9, 1 - 1e-9]
_H = 2.0**-13
_CENTERS = [0.3, 0.8]
_PTS = jnp.asarray(_SPECIAL + [c + j * _H for c in _CENTERS for j in range(-4, 5)])


@pytest.mark.parametrize("n", [1, 3, 5])
def test_ring_grads_finite(n):
    special, h, centers = _SPECIAL, _H, _CENTERS
    second = n == 5  # second derivatives only for n = 5 (compile time)
    out = _ring_jet(n, second)(_PTS)
    out = [np.asarray(o) for o in out]
    J, dJ = out[0], out[1]
    ns = len(special)
    assert np.all(np.isfinite(dJ[:ns])) and np.all(np.isfinite(J[:ns]))
    # dJ_{n,k}/dm at m = 0 is the exact series coefficient
    # a_{1,k} = pi/2 * (n/2) * sum_i C(k,i) 2^i (-1)^{k-i} (1/2)_{1+i}/(1+i)!  (to 2 ulp).
    g = [1.0, 0.5, 3 / 8, 5 / 16, 35 / 128]
    a1 = [
        PI / 2 * n / 2 * sum(math.comb(k, i) * 2**i * (-1) ** (k - i) * g[1 + i] for i in range(k + 1))
        for k in range(4)
    ]
    np.testing.assert_allclose(dJ[0], a1, rtol=2 * EPS, atol=2 * EPS)

    def fd(vals, c):
        blk = vals[ns + 9 * c : ns + 9 * (c + 1)]  # rows for offsets -4..4
        return sum(w * (blk[4 + j] - blk[4 - j]) for j, w in _FD8.items()) / h

    for c in range(len(centers)):
        row = ns + 9 * c + 4
        # FD round-off ~ 10 eps |J| / h ~ 2e-11 relative to J_{n,0}; truncation ~h^8, negligible.
        np.testing.assert_allclose(dJ[row], fd(J, c), rtol=1e-10, atol=1e-10 * abs(J[row, 0]))
        if second:
            # d2J via forward-over-forward through the custom JVPs vs FD of dJ.
            np.testing.assert_allclose(out[2][row], fd(dJ, c), rtol=1e-9, atol=1e-9 * abs(dJ[row, 0]))


def test_ring_reverse_mode():
    # Reverse mode (jax.grad) is finite at m = 0, at/around the switch and near 1, and
    # matches forward mode (same arithmetic up to summation order: 1e-14).
    # (same points as test_ring_grads_finite, so the cached forward jet is reused)
    f = lambda x: ring_integrals(x, 5, 3)  # noqa: E731
    grad = np.asarray(jax.jit(jax.grad(lambda x: f(x).sum()))(_PTS))
    assert np.all(np.isfinite(grad))
    dJ = _ring_jet(5, True)(_PTS)[1]
    np.testing.assert_allclose(grad, np.asarray(dJ).sum(-1), rtol=1e-14)


def test_ring_endpoint_and_errors():
    assert np.all(np.isinf(np.asarray(ring_integrals(1.0, 5, 3))))
    # m = 0: J_{n,k}(0) = int (cos 2psi)^k = pi/2 * (1, 0, 1/2, 0), any n.
    for n in (1, 3, 5):
        np.testing.assert_allclose(ring_integrals(0.0, n, 3), [PI / 2, 0, PI / 4, 0], atol=EPS)
    with pytest.raises(ValueError):
        ring_integrals(0.1, 2, 1)
    with pytest.raises(ValueError):
        ring_integrals(0.1, 1, 4)
