r"""Cancellation-free ring integrals for the axisymmetric kernels.

Near its target every ring kernel is a sum of large terms that cancel if it is
written with powers of $\cos\phi$. Writing instead $w=1-\cos\phi$ and

$$L_{n,k}=\int_0^{2\pi}\frac{(1-\cos\phi)^k}{R^n}\,d\phi=\frac{4\cdot2^k}{a^n}\Lambda_{n,k}(m),\qquad
\Lambda_{n,k}(m)=\int_0^{\pi/2}\frac{\cos^{2k}t\,dt}{(1-m\sin^2t)^{n/2}},$$

with $R^2=d^2+2\sigma\sigma_0 w$, $d^2=\hat x^2+(\sigma-\sigma_0)^2$, every term of a kernel
is of its true size ($L_{n,k}=O(d^{2k+1-n})$) and no cancellation happens
however close the source is to the target.

For $m\ge 1/2$, with $p=1-m=d^2/a^2$ passed in directly (so it keeps full
relative precision) and $W_\nu=\int_0^{\pi/2}(1-m\sin^2t)^\nu dt$,
$\cos^2t=(w'-p)/m$ gives $\Lambda_{n,k}=m^{-k}\sum_j\binom kj(-p)^{k-j}W_{j-n/2}$, where
$W_{-1/2}=K$, $W_{1/2}=E$, $W_{-3/2}=E/p$, $W_{-5/2}=[2(1+p)E-pK]/(3p^2)$,
$W_{3/2}=[2(1+p)E-pK]/3$ (Gradshteyn & Ryzhik 2.58).
For $m<1/2$ the binomial series
$\Lambda_{n,k}=\sum_q\frac{(n/2)_q}{q!}m^q\,\frac{\Gamma(k+\frac12)\Gamma(q+\frac12)}{2\,\Gamma(k+q+1)}$ is used.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .elliptic import ellipe_split, ellipk_split

_SERIES_TERMS = 64
_SWITCH = 0.5


@functools.cache
def _series_coefficients(n: int, kmax: int) -> np.ndarray:
    q = np.arange(_SERIES_TERMS)
    out = np.zeros((kmax + 1, _SERIES_TERMS))
    for k in range(kmax + 1):
        for qq in q:
            log_poch = math.lgamma(n / 2 + qq) - math.lgamma(n / 2) - math.lgamma(qq + 1)
            log_beta = math.lgamma(k + 0.5) + math.lgamma(qq + 0.5) - math.lgamma(k + qq + 1) - math.log(2.0)
            out[k, qq] = math.exp(log_poch + log_beta)
    return out


def _series(m: Array, n: int, kmax: int) -> Array:
    c = _series_coefficients(n, kmax)
    acc = jnp.zeros(m.shape + (kmax + 1,), dtype=m.dtype) + c[:, -1]
    for qq in range(_SERIES_TERMS - 2, -1, -1):
        acc = acc * m[..., None] + c[:, qq]
    return acc


def _closed(m: Array, p: Array, n: int, kmax: int) -> Array:
    pk, qk = ellipk_split(p)
    pe, qe = ellipe_split(p)
    lp = jnp.log(p)
    K = pk - lp * qk
    E = pe - lp * qe
    w = {
        -0.5: K,
        0.5: E,
        -1.5: E / p,
        -2.5: (2.0 * (1.0 + p) * E - p * K) / (3.0 * p**2),
        1.5: (2.0 * (1.0 + p) * E - p * K) / 3.0,
    }
    out = []
    for k in range(kmax + 1):
        acc = 0.0
        for j in range(k + 1):
            acc = acc + math.comb(k, j) * (-p) ** (k - j) * w[j - n / 2]
        out.append(acc / m**k)
    return jnp.stack(out, -1)


def _lambda_values(m: Array, p: Array, n: int, kmax: int) -> Array:
    small = m < _SWITCH
    m_s = jnp.where(small, m, 0.0)
    m_c = jnp.where(small, 0.75, m)
    p_c = jnp.where(small, 0.25, p)
    return jnp.where(small[..., None], _series(m_s, n, kmax), _closed(m_c, p_c, n, kmax))


@functools.partial(jax.custom_jvp, nondiff_argnums=(2, 3))
def _lambda_with_rule(m: Array, p: Array, n: int, kmax: int) -> Array:
    return _lambda_values(m, p, n, kmax)


@_lambda_with_rule.defjvp
def _lambda_with_rule_jvp(n, kmax, primals, tangents):
    # d Lambda_{n,k}/dm = n/2 (Lambda_{n+2,k} - Lambda_{n+2,k+1}) (differentiate under the integral,
    # sin^2 = 1 - cos^2); dm = -dp where the closed form runs on p (m >= 1/2: p keeps the precision).
    # The coefficients depend on the primal only: each tangent costs one product, where JAX's
    # derivative of the series and the polynomials cost 6-14 evaluations (benchmarks/reports/gradient_cost.md)
    m, p = primals
    dm, dp = tangents
    hi = _lambda_values(m, p, n + 2, kmax + 1)
    dm = jnp.where(m < _SWITCH, dm, -dp)
    return _lambda_values(m, p, n, kmax), 0.5 * n * (hi[..., :-1] - hi[..., 1:]) * dm[..., None]


def lambda_integrals(m: Float[Array, "..."], p: Float[Array, "..."], n: int, kmax: int) -> Float[Array, "... k"]:
    r"""$\Lambda_{n,k}(m)$ for $k=0..k_{max}$; `p` must equal $1-m$ but be computed without cancellation.

    Derivative (n = 1, 3: the single layer's): $d\Lambda_{n,k}/dm=\frac n2(\Lambda_{n+2,k}-\Lambda_{n+2,k+1})$
    by a custom JVP; n = 5 (no closed form of $\Lambda_{7,k}$ here) keeps JAX's derivative."""
    if n not in (1, 3, 5) or not (0 <= kmax <= (n + 3) // 2):
        raise ValueError(f"lambda_integrals: unsupported (n, kmax) = ({n}, {kmax})")
    if n == 5:
        return _lambda_values(m, p, n, kmax)
    return _lambda_with_rule(m, p, n, kmax)


def ring_integrals_w(m, p, a, n: int, kmax: int) -> Float[Array, "... k"]:
    r"""$L_{n,k}=\int_0^{2\pi}(1-\cos\phi)^kR^{-n}d\phi$, $k=0..k_{max}$."""
    scale = 4.0 * (2.0 ** np.arange(kmax + 1))
    return scale * lambda_integrals(m, p, n, kmax) / a[..., None] ** n
