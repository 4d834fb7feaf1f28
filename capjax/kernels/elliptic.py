r"""Complete elliptic integrals and axisymmetric ring integrals (float64, JAX).

This module provides

* `ellipk`, `ellipe`: the complete elliptic integrals of the first and second
  kind in the **parameter** convention (as `scipy.special.ellipk/ellipe`),

  $$K(m) = \int_0^{\pi/2} \frac{dt}{\sqrt{1 - m\sin^2 t}}, \qquad
    E(m) = \int_0^{\pi/2} \sqrt{1 - m\sin^2 t}\, dt ,$$

  evaluated with the Cephes minimax forms (`ellpk.c`, `ellpe.c`, S. L. Moshier)
  in the complementary parameter $p = 1 - m$,

  $$K = P_K(p) - \ln(p)\, Q_K(p), \qquad E = P_E(p) - \ln(p)\, p\, \tilde Q_E(p),$$

  with exact derivatives supplied through `jax.custom_jvp` (A&S 17.3; DLMF 19.4.1)

  $$\frac{dK}{dm} = \frac{E - (1-m)K}{2m(1-m)}, \qquad
    \frac{dE}{dm} = \frac{E - K}{2m}.$$

* `ellipk_split`, `ellipe_split`: the two polynomial parts $(P, Q)$ of the
  Cephes forms, so that callers can treat the logarithmic part $-\ln(p)\,Q(p)$
  of a singular ring kernel separately (e.g. for singularity subtraction).

* `ring_integrals`: the integrals $J_{n,k}(m)$ from which all axisymmetric ring
  (azimuthally integrated) Stokes/Laplace kernels are built (Pozrikidis 1992, §2).

All functions are elementwise, `jit`/`vmap`/`grad` compatible, and NaN-safe in
their gradients on their documented domains (branch selection uses the
"double `where`" pattern: each branch is evaluated at an argument clamped into
its own domain).

References
----------
* M. Abramowitz & I. A. Stegun, *Handbook of Mathematical Functions*, §17.3
  (series 17.3.11–17.3.12, derivatives), 1964.
* S. L. Moshier, *Cephes Math Library*, `ellpk.c`, `ellpe.c` (as shipped in
  SciPy's `scipy/special/cephes`).
* NIST DLMF §19.4 (derivatives), §19.7.3 (imaginary-modulus transformation).
* C. Pozrikidis, *Boundary Integral and Singularity Methods for Linearized
  Viscous Flow*, Cambridge University Press, 1992, §2 (axisymmetric ring kernels).
"""

from __future__ import annotations

import functools
import operator
from fractions import Fraction
from math import comb

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

__all__ = [
    "ellipk",
    "ellipe",
    "ellipk_split",
    "ellipe_split",
    "ring_integrals",
]

# ---------------------------------------------------------------------------
# Cephes coefficient tables (highest power first, as for Cephes `polevl`).
# Cephes ellpk.c: K(m) = ellpk(1-m) = polevl(p, PK, 10) - log(p) polevl(p, QK, 10)
# Cephes ellpe.c: E(m) = ellpe(1-m) = polevl(p, PE, 10) - log(p) p polevl(p, QE, 9)
# Stated accuracy (IEEE, [0,1]): peak relative error 2.5e-16 (K), 2.1e-16 (E).
# ---------------------------------------------------------------------------
_PK = (
    1.37982864606273237150e-4,
    2.28025724005875567385e-3,
    7.97404013220415179367e-3,
    9.85821379021226008714e-3,
    6.87489687449949877925e-3,
    6.18901033637687613229e-3,
    8.79078273952743772254e-3,
    1.49380448916805252718e-2,
    3.08851465246711995998e-2,
    9.65735902811690126535e-2,
    1.38629436111989062502e0,
)
_QK = (
    2.94078955048598507511e-5,
    9.14184723865917226571e-4,
    5.94058303753167793257e-3,
    1.54850516649762399335e-2,
    2.39089602715924892727e-2,
    3.01204715227604046988e-2,
    3.73774314173823228969e-2,
    4.88280347570998239232e-2,
    7.03124996963957469739e-2,
    1.24999999999870820058e-1,
    4.99999999999999999821e-1,
)
_PE = (
    1.53552577301013293365e-4,
    2.50888492163602060990e-3,
    8.68786816565889628429e-3,
    1.07350949056076193403e-2,
    7.77395492516787092951e-3,
    7.58395289413514708519e-3,
    1.15688436810574127319e-2,
    2.18317996015557253103e-2,
    5.68051945617860553470e-2,
    4.43147180560990850618e-1,
    1.00000000000000000299e0,
)
_QE = (
    3.27954898576485872656e-5,
    1.00962792679356715133e-3,
    6.50609489976927491433e-3,
    1.68862163993311317300e-2,
    2.61769742454493659583e-2,
    3.34833904888224918614e-2,
    4.27180926518931511717e-2,
    5.85936634471101055642e-2,
    9.37499997197644278445e-2,
    2.49999999999888314361e-1,
)

_HALF_PI = float(np.pi / 2)


def _polevl(x: Array, coefs) -> Array:
    """Horner evaluation, coefficients highest power first (Cephes `polevl`)."""
    r = jnp.full_like(x, coefs[0])
    for c in coefs[1:]:
        r = r * x + c
    return r


def _as_f64(x: ArrayLike) -> Array:
    return jnp.asarray(x, dtype=jnp.float64)


def ellipk_split(p: Float[ArrayLike, "..."]) -> tuple[Float[Array, "..."], Float[Array, "..."]]:
    r"""Polynomial parts of the Cephes form of $K$.

    Returns $(P(p), Q(p))$ such that, for $p = 1 - m \in (0, 1]$,

    $$K(m) = P(p) - \ln(p)\, Q(p).$$

    $P(0) = \ln 4$, $Q(0) = 1/2$; this reproduces the logarithmic singularity
    $K \sim \ln 4 - \tfrac12 \ln(1-m)$ as $m \to 1$ (A&S 17.3.26).
    Valid (to ~2.5e-16 relative) for $p \in [0, 1]$.
    """
    p = _as_f64(p)
    return _polevl(p, _PK), _polevl(p, _QK)


def ellipe_split(p: Float[ArrayLike, "..."]) -> tuple[Float[Array, "..."], Float[Array, "..."]]:
    r"""Polynomial parts of the Cephes form of $E$.

    Returns $(P_E(p), Q_E(p))$ such that, for $p = 1 - m \in (0, 1]$,

    $$E(m) = P_E(p) - \ln(p)\, Q_E(p),$$

    where the factor $p$ of Cephes' `ellpe` is **included** in $Q_E$
    ($Q_E(p) = p\,\tilde Q_E(p)$, so $Q_E(0) = 0$ and $E(1) = P_E(0) = 1$).
    Valid (to ~2.1e-16 relative) for $p \in [0, 1]$.
    """
    p = _as_f64(p)
    return _polevl(p, _PE), p * _polevl(p, _QE)


def _k_cephes(p: Array) -> Array:
    """K as a function of p = 1 - m, p in [0, 1]; K = inf at p = 0."""
    pos = p > 0
    ps = jnp.where(pos, p, 1.0)
    P, Q = ellipk_split(ps)
    return jnp.where(pos, P - jnp.log(ps) * Q, jnp.where(p == 0, jnp.inf, jnp.nan))


def _e_cephes(p: Array) -> Array:
    """E as a function of p = 1 - m, p in [0, 1]; E = 1 at p = 0."""
    pos = p > 0
    ps = jnp.where(pos, p, 1.0)
    P, Q = ellipe_split(ps)
    return jnp.where(pos, P - jnp.log(ps) * Q, jnp.where(p == 0, 1.0, jnp.nan))


def _ellipk_impl(m: Array) -> Array:
    # m in [0, 1]: direct Cephes form in p = 1 - m (exact for m >= 1/2).
    # m < 0: imaginary-modulus transformation (DLMF 19.7.3)
    #        K(m) = K(m') / sqrt(1 - m),  m' = m/(m-1) in (0, 1),  p' = 1 - m' = 1/(1-m).
    neg = m < 0
    mn = jnp.where(neg, m, -1.0)
    mp = jnp.where(neg, 0.0, m)
    k_pos = _k_cephes(1.0 - mp)
    k_neg = _k_cephes(1.0 / (1.0 - mn)) / jnp.sqrt(1.0 - mn)
    return jnp.where(neg, k_neg, k_pos)


def _ellipe_impl(m: Array) -> Array:
    # m < 0: E(m) = sqrt(1 - m) E(m/(m-1))  (DLMF 19.7.3).
    neg = m < 0
    mn = jnp.where(neg, m, -1.0)
    mp = jnp.where(neg, 0.0, m)
    e_pos = _e_cephes(1.0 - mp)
    e_neg = _e_cephes(1.0 / (1.0 - mn)) * jnp.sqrt(1.0 - mn)
    return jnp.where(neg, e_neg, e_pos)


# Taylor series of the derivatives about m = 0 (A&S 17.3.11-12):
#   K = pi/2 sum_j c_j m^j,            c_j = [(1/2)_j / j!]^2
#   E = pi/2 sum_j c_j m^j / (1 - 2j)
# used for |m| < _DSMALL where the closed forms lose ~ eps/|m| to cancellation.
# At |m| = 0.25 the closed-form cancellation costs a factor ~7 (E - pK ~ 0.21 vs E ~ 1.47);
# 30 terms give a truncation error ~ 0.25^30 ~ 1e-18.
_DSMALL = 0.25
_NDSER = 30


@functools.cache
def _dseries_coefs():
    c = [Fraction(1)]
    for j in range(1, _NDSER + 2):
        c.append(c[-1] * Fraction(2 * j - 1, 2 * j) ** 2)
    dk = [float(_HALF_PI * float(j * c[j])) for j in range(1, _NDSER + 1)]
    de = [float(_HALF_PI * float(Fraction(j, 1 - 2 * j) * c[j])) for j in range(1, _NDSER + 1)]
    # highest power first for _polevl: coefficient of m^(j-1)
    return tuple(dk[::-1]), tuple(de[::-1])


def _dk_de(m: Array, K: Array, E: Array) -> tuple[Array, Array]:
    """(dK/dm, dE/dm) given K(m), E(m); NaN-safe at m = 0 and m = 1."""
    dk_coefs, de_coefs = _dseries_coefs()
    small = jnp.abs(m) < _DSMALL
    # series branch, argument clamped to its domain
    ms = jnp.where(small, m, 0.0)
    dk_s = _polevl(ms, dk_coefs)
    de_s = _polevl(ms, de_coefs)
    # closed-form branch, argument (and K, E) clamped away from m = 0 and m = 1
    at1 = m == 1.0
    safe = small | at1
    mb = jnp.where(safe, 0.5, m)
    Kb = jnp.where(safe, 1.8540746773013719, K)  # K(1/2)
    Eb = jnp.where(safe, 1.3506438810476755, E)  # E(1/2)
    pb = 1.0 - mb
    dk_b = (Eb - pb * Kb) / (2.0 * mb * pb)
    de_b = (Eb - Kb) / (2.0 * mb)
    dk = jnp.where(small, dk_s, jnp.where(at1, jnp.inf, dk_b))
    de = jnp.where(small, de_s, jnp.where(at1, -jnp.inf, de_b))
    return dk, de


@jax.custom_jvp
def _ellipk(m):
    return _ellipk_impl(m)


@jax.custom_jvp
def _ellipe(m):
    return _ellipe_impl(m)


@_ellipk.defjvp
def _ellipk_jvp(primals, tangents):
    (m,), (dm,) = primals, tangents
    K = _ellipk(m)
    E = _ellipe(m)
    dk, _ = _dk_de(m, K, E)
    return K, dk * dm


@_ellipe.defjvp
def _ellipe_jvp(primals, tangents):
    (m,), (dm,) = primals, tangents
    K = _ellipk(m)
    E = _ellipe(m)
    _, de = _dk_de(m, K, E)
    return E, de * dm


# jitted entry points: eager callers (and eager grad/hessian) then run compiled code
# instead of dispatching dozens of tiny ops one by one; inside an outer jit they inline.
_ellipk_jit = jax.jit(_ellipk)
_ellipe_jit = jax.jit(_ellipe)


def ellipk(m: Float[ArrayLike, "..."]) -> Float[Array, "..."]:
    r"""Complete elliptic integral of the first kind, parameter convention.

    $$K(m) = \int_0^{\pi/2} \frac{dt}{\sqrt{1 - m \sin^2 t}}$$

    (same convention as `scipy.special.ellipk`). Evaluated with the Cephes
    `ellpk` form $K = P(p) - \ln(p)\,Q(p)$, $p = 1 - m$ (see `ellipk_split`);
    for $m < 0$ via $K(m) = K\!\left(\tfrac{m}{m-1}\right)/\sqrt{1-m}$.

    * Domain: $m \le 1$; $K(1) = +\infty$, NaN for $m > 1$.
    * Accuracy: ~1e-16 relative vs SciPy on $[0, 1)$ (same algorithm).
    * Derivative (custom JVP, A&S 17.3 / DLMF 19.4.1):
      $K'(m) = \dfrac{E - (1-m)K}{2m(1-m)}$, with a Taylor series for
      $|m| < 1/4$ so that $K'(0) = \pi/8$ exactly and higher derivatives
      (e.g. `jax.hessian`) are finite.
    """
    return _ellipk_jit(_as_f64(m))


def ellipe(m: Float[ArrayLike, "..."]) -> Float[Array, "..."]:
    r"""Complete elliptic integral of the second kind, parameter convention.

    $$E(m) = \int_0^{\pi/2} \sqrt{1 - m \sin^2 t}\, dt$$

    (same convention as `scipy.special.ellipe`). Evaluated with the Cephes
    `ellpe` form $E = P_E(p) - \ln(p)\,Q_E(p)$, $p = 1 - m$ (see
    `ellipe_split`); for $m < 0$ via $E(m) = \sqrt{1-m}\,E\!\left(\tfrac{m}{m-1}\right)$.

    * Domain: $m \le 1$; $E(1) = 1$, NaN for $m > 1$.
    * Accuracy: ~1e-16 relative vs SciPy on $[0, 1]$.
    * Derivative (custom JVP): $E'(m) = \dfrac{E - K}{2m}$, Taylor series for
      $|m| < 1/4$ ($E'(0) = -\pi/8$); $E'(1) = -\infty$.
    """
    return _ellipe_jit(_as_f64(m))


# ---------------------------------------------------------------------------
# Ring integrals
# ---------------------------------------------------------------------------

# Branch switch. The closed forms in K, E cancel like ~ (2/m)^k: measured against a
# 40-digit reference their error (relative to J_{n,0}) for k = 3 is ~2.4e-14 at m = 0.5,
# ~6e-15 at m = 0.65 and <= 5.5e-15 for m >= 0.7. The power series has non-negative
# coefficients (Horner is then accurate to a few ulp) and converges like ~ p^{(n-1)/2} m^p,
# so we use it up to m = 0.7 (~100-150 terms) instead of the textbook m = 0.5.
_M_SWITCH = 0.7
_SERIES_TAIL_TOL = 1e-18  # truncation bound of the series at m = _M_SWITCH, relative to J_{n,0}
_NRSER_MAX = 400


@functools.cache
def _ring_series_coefs(n: int, kmax: int) -> np.ndarray:
    r"""Exact power-series coefficients a_{p,k} of J_{n,k}(m) = sum_p a_{p,k} m^p.

    $(1 - m c^2)^{-n/2} = \sum_p \frac{(n/2)_p}{p!} m^p c^{2p}$,
    $(2c^2 - 1)^k = \sum_i \binom{k}{i} 2^i (-1)^{k-i} c^{2i}$,
    $\int_0^{\pi/2} \cos^{2q}\psi\, d\psi = \frac{\pi}{2} \frac{(1/2)_q}{q!}$, so

    $a_{p,k} = \frac{\pi}{2}\frac{(n/2)_p}{p!}\sum_{i=0}^k \binom{k}{i} 2^i (-1)^{k-i} \frac{(1/2)_{p+i}}{(p+i)!}$.

    Computed in exact rational arithmetic and rounded once to float64 (then times
    pi/2, <= 1 ulp). Terms are added until the geometric tail bound at
    m = _M_SWITCH drops below _SERIES_TAIL_TOL * a_{0,0}. Returned highest power
    first, shape (N, kmax + 1).
    """
    ms = Fraction(_M_SWITCH)
    g = [Fraction(1)]  # (1/2)_q / q!
    h = Fraction(1)  # (n/2)_p / p!
    rows = []
    for p in range(_NRSER_MAX):
        if p > 0:
            h *= Fraction(n + 2 * (p - 1), 2 * p)
        while len(g) < p + kmax + 1:
            q = len(g)
            g.append(g[-1] * Fraction(2 * q - 1, 2 * q))
        row = [h * sum(comb(k, i) * 2**i * (-1) ** (k - i) * g[p + i] for i in range(k + 1)) for k in range(kmax + 1)]
        rows.append([float(a) * _HALF_PI for a in row])
        # tail bound: terms decrease at least geometrically with ratio ~ ms * (1 + O(1/p))
        if p > 10 and max(abs(a) for a in row) * ms**p / (1 - ms) * 2 < _SERIES_TAIL_TOL:
            break
    else:  # pragma: no cover
        raise RuntimeError("ring series did not converge")
    return np.asarray(rows[::-1])


@functools.partial(jax.custom_jvp, nondiff_argnums=(1,))
def _horner_rows(x: Array, rows: tuple) -> Array:
    """sum_i rows[i] x^(N-1-i) for vector-valued rows (highest power first).

    Returns shape x.shape + (len(rows[0]),). Its JVP is the derivative polynomial
    (again via `_horner_rows`, so all orders work); this keeps reverse mode from
    transposing the long Horner chain, which otherwise makes XLA compile slowly.
    """
    x1 = x[..., None]
    r = jnp.broadcast_to(jnp.asarray(rows[0], dtype=jnp.float64), x.shape + (len(rows[0]),))
    for row in rows[1:]:
        r = r * x1 + jnp.asarray(row, dtype=jnp.float64)
    return r


@_horner_rows.defjvp
def _horner_rows_jvp(rows, primals, tangents):
    (x,), (dx,) = primals, tangents
    y = _horner_rows(x, rows)
    nrow = len(rows)
    if nrow == 1:
        return y, jnp.zeros_like(y)
    drows = tuple(tuple((nrow - 1 - i) * c for c in rows[i]) for i in range(nrow - 1))
    return y, _horner_rows(x, drows) * dx[..., None]


@functools.cache
def _ring_series_rows(n: int, kmax: int) -> tuple:
    return tuple(tuple(float(c) for c in row) for row in _ring_series_coefs(n, kmax))


def _ring_series(m: Array, n: int, kmax: int) -> Array:
    return _horner_rows(m, _ring_series_rows(n, kmax))


def _ring_closed(m: Array, n: int, kmax: int) -> Array:
    r"""Closed forms in K, E (valid for 0 < m < 1; used for m >= _M_SWITCH = 0.7).

    With $w = 1 - m\cos^2\psi$ and $I_s = \int_0^{\pi/2} w^s\, d\psi$:
    $I_{1/2} = E$, $I_{-1/2} = K$, $I_{-3/2} = E/(1-m)$,
    $I_{3/2} = [2(2-m)E - (1-m)K]/3$, $I_{-5/2} = I_{3/2}/(1-m)^2$,
    $I_{5/2} = [4(2-m) I_{3/2} - 3(1-m)E]/5$, from the recurrence
    $2(s+1) I_{s+1} = (2-m)(2s+1) I_s - 2s(1-m) I_{s-1}$. Then
    $2\cos^2\psi - 1 = (2 - m - 2w)/m$ gives
    $J_{n,k} = m^{-k} \sum_j \binom{k}{j} (2-m)^{k-j} (-2)^j I_{j-n/2}$.
    """
    K = ellipk(m)
    E = ellipe(m)
    p = 1.0 - m
    q = 2.0 - m
    i32 = (2.0 * q * E - p * K) / 3.0
    I = {  # noqa: E741  (I_s of the docstring), keyed by 2s
        -1: K,
        1: E,
        -3: E / p,
        3: i32,
        -5: i32 / (p * p),
        5: (4.0 * q * i32 - 3.0 * p * E) / 5.0,
    }
    cols = []
    for k in range(kmax + 1):
        acc = jnp.zeros_like(m)
        for j in range(k + 1):
            acc = acc + comb(k, j) * (-2.0) ** j * q ** (k - j) * I[2 * j - n]
        cols.append(acc / m**k)
    return jnp.stack(cols, axis=-1)


def ring_integrals(m: Float[ArrayLike, "..."], n: int, kmax: int) -> Float[Array, "... k"]:
    r"""Axisymmetric ring integrals $J_{n,k}(m)$, $k = 0, \dots, k_{max}$.

    $$J_{n,k}(m) = \int_0^{\pi/2} \frac{(2\cos^2\psi - 1)^k}{(1 - m\cos^2\psi)^{n/2}}\, d\psi,
      \qquad 0 \le m < 1 .$$

    **Ring-kernel identity** (Pozrikidis 1992, §2). For a ring of radius
    $\sigma_0$ and a field point at axial offset $\hat x$ and radius $\sigma$, with
    $R^2 = \hat x^2 + \sigma^2 + \sigma_0^2 - 2\sigma\sigma_0\cos\varphi$,
    $a^2 = \hat x^2 + (\sigma + \sigma_0)^2$ and $m = 4\sigma\sigma_0/a^2$,

    $$\int_0^{2\pi} \frac{\cos^k\varphi}{R^n}\, d\varphi = \frac{4\, J_{n,k}(m)}{a^n}$$

    (substitute $\varphi = 2\psi$, so $R^2 = a^2(1 - m\cos^2\psi)$ and
    $\cos\varphi = 2\cos^2\psi - 1$). Special cases: $J_{1,0} = K$,
    $J_{3,0} = E/(1-m)$, $J_{5,0} = [2(2-m)E - (1-m)K] / [3(1-m)^2]$
    (A&S 17.3; $K, E$ in the parameter convention).

    Evaluation: exact power series in $m$ (rational coefficients, Horner) for
    $m < 0.7$ — the closed forms suffer $O((2/m)^{k})$ cancellation there (at
    $m = 1/2$ they are still ~2e-14 off for $k = 3$) — and the closed forms in
    $K(m), E(m)$ (see `_ring_closed`) for $m \ge 0.7$. Branches are combined with
    the double-`where` pattern, so values and gradients are finite on $[0, 1)$,
    including $m = 0$ and the switch point. $J_{n,k}(1) = +\infty$.

    Accuracy: <~6e-15 relative to $J_{n,0}$ uniformly on $[0, 1 - 10^{-12}]$
    (~1e-16 on the series branch).
    As $m \to 1$ (every $k$): $J_{1,k} \sim -\tfrac12\ln(1-m)$, $J_{3,k} \sim 1/(1-m)$,
    $J_{5,k} \sim \tfrac{2}{3}(1-m)^{-2}$.

    Args:
        m: parameter array, values in $[0, 1)$.
        n: odd order of the kernel, one of 1, 3, 5 (static).
        kmax: highest power of $\cos\varphi$, 0..3 (static).

    Returns:
        Array of shape `m.shape + (kmax + 1,)`; entry `[..., k]` is $J_{n,k}(m)$.
    """
    kmax = operator.index(kmax)
    if not 0 <= kmax <= 3:
        raise ValueError(f"kmax must be an int in 0..3, got {kmax!r}")
    n = operator.index(n)
    if n not in (1, 3, 5):
        raise ValueError(f"n must be 1, 3 or 5, got {n!r}")
    return _ring_integrals_jit(_as_f64(m), n, kmax)


@functools.partial(jax.jit, static_argnums=(1, 2))
def _ring_integrals_jit(m: Array, n: int, kmax: int) -> Array:
    # jitted so that eager (un-jitted) callers do not dispatch the ~130-step Horner
    # op by op; inside an outer jit this is simply inlined.
    lo = m < _M_SWITCH
    at1 = m >= 1.0
    m_lo = jnp.where(lo, m, 0.5 * _M_SWITCH)
    m_hi = jnp.where(lo | at1, 0.5 * (1.0 + _M_SWITCH), m)
    j_lo = _ring_series(m_lo, n, kmax)
    j_hi = _ring_closed(m_hi, n, kmax)
    j_hi = jnp.where(at1[..., None], jnp.where(m == 1.0, jnp.inf, jnp.nan)[..., None], j_hi)
    return jnp.where(lo[..., None], j_lo, j_hi)
