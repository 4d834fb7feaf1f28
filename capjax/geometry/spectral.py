r"""Spectral calculus on the meridian parameter $\theta\in[0,\pi]$.

The membrane is sampled at the $N+1$ equispaced material parameters
$\theta_j = \pi j/N$, north pole $j=0$ to south pole $j=N$. Axisymmetry fixes the
parity of every field about both poles: the radius $r$, the axial component of
the normal, radial vector components are *odd* (sine series
$\sum_{k=1}^{N-1} b_k\sin k\theta$), while $y$, curvatures, tensions and axial vector
components are *even* (cosine series $\sum_{k=0}^{N} a_k\cos k\theta$). Extending a
field with its parity to a $2\pi$-periodic function makes it smooth, so FFT
differentiation and interpolation converge spectrally and are exact at the poles
(Trefethen, *Spectral Methods in MATLAB*, 2000, ch. 3 and 8).

`parity` is `+1` (even) or `-1` (odd) throughout.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

EVEN = 1
ODD = -1


def nodes(n: int) -> np.ndarray:
    r"""The material parameters $\theta_j=\pi j/n$, $j=0..n$."""
    return np.pi * np.arange(n + 1) / n


def _extend(f: Float[Array, "... n1"], parity: int) -> Float[Array, "... twon"]:
    interior = f[..., -2:0:-1]
    return jnp.concatenate([f, parity * interior], axis=-1)


def derivative(f: Float[Array, "... n1"], parity: int, order: int = 1) -> Float[Array, "... n1"]:
    r"""$d^k f/d\theta^k$ at the nodes; each derivative flips the parity.

    The Nyquist mode of an odd-order derivative is dropped (it is not
    representable with the flipped parity)."""
    n = f.shape[-1] - 1
    fh = jnp.fft.rfft(_extend(f, parity), axis=-1)
    k = jnp.arange(n + 1, dtype=f.dtype)
    mult = (1j * k) ** order
    if order % 2 == 1:
        mult = mult.at[n].set(0.0)
    out = jnp.fft.irfft(fh * mult, n=2 * n, axis=-1)
    return out[..., : n + 1]


def lowpass(f: Float[Array, "... n1"], parity: int, strength: float = 36.0, order: int = 16) -> Float[Array, "... n1"]:
    r"""Exponential filter $\hat f_k \leftarrow \hat f_k\exp(-\alpha (k/N)^p)$.

    With $\alpha=36$ the last mode is damped to machine epsilon; the resolved
    modes are untouched to $O((k/N)^p)$ (Hou & Li 2007, J. Comput. Phys. 226)."""
    n = f.shape[-1] - 1
    fh = jnp.fft.rfft(_extend(f, parity), axis=-1)
    k = jnp.arange(n + 1, dtype=f.dtype)
    fh = fh * jnp.exp(-strength * (k / n) ** order)
    return jnp.fft.irfft(fh, n=2 * n, axis=-1)[..., : n + 1]


def odd_integral_weights(n: int) -> np.ndarray:
    r"""Weights $w_j$ with $\int_0^\pi f\,d\theta=\sum_j w_j f_j$, exact for odd
    (sine-series) integrands of degree $<n$: $\int_0^\pi\sin k\theta\,d\theta=(1-(-1)^k)/k$.

    Every surface integral over an axisymmetric membrane is of this kind,
    because the area element carries the odd factor $r(\theta)$."""
    th = nodes(n)
    k = np.arange(1, n)
    moments = (1.0 - (-1.0) ** k) / k
    w = (2.0 / n) * np.sin(np.outer(th, k)) @ moments
    w[0] = w[-1] = 0.0
    return w


def even_coefficients_matrix(n: int) -> np.ndarray:
    r"""DCT-I: $a = A f$ with $f(\theta)=\sum_{k=0}^n a_k\cos k\theta$ interpolating the nodes."""
    th = nodes(n)
    k = np.arange(n + 1)
    c = np.ones(n + 1)
    c[0] = c[-1] = 0.5
    a = (2.0 / n) * np.cos(np.outer(k, th)) * c[None, :]
    a[0] *= 0.5
    a[-1] *= 0.5
    return a


def odd_coefficients_matrix(n: int) -> np.ndarray:
    r"""DST-I: $b = B f$ with $f(\theta)=\sum_{k=1}^{n-1} b_k\sin k\theta$ (pole values ignored)."""
    th = nodes(n)
    k = np.arange(1, n)
    b = (2.0 / n) * np.sin(np.outer(k, th))
    b[:, 0] = b[:, -1] = 0.0
    return b


def interpolation_matrix(n: int, theta: np.ndarray, parity: int) -> np.ndarray:
    r"""Matrix $E$ with $f(\theta_q)=\sum_j E_{qj}f_j$ (spectral interpolation)."""
    theta = np.asarray(theta, dtype=np.float64)
    if parity == EVEN:
        k = np.arange(n + 1)
        return np.cos(theta[..., None] * k) @ even_coefficients_matrix(n)
    k = np.arange(1, n)
    return np.sin(theta[..., None] * k) @ odd_coefficients_matrix(n)


def difference_matrix(n: int, theta0: np.ndarray, offset: np.ndarray, parity: int) -> np.ndarray:
    r"""Matrix $\Delta E$ with $f(\theta_0+t)-f(\theta_0)=\sum_j\Delta E_{qj}f_j$,
    accurate to full *relative* precision even for $t\to0$.

    Uses $\cos k(\theta_0+t)-\cos k\theta_0=-2\sin(k(\theta_0+t/2))\sin(kt/2)$ and
    $\sin k(\theta_0+t)-\sin k\theta_0=2\cos(k(\theta_0+t/2))\sin(kt/2)$, so that the
    distance between a quadrature point and its target, which enters the log
    singularity of every ring kernel, never suffers cancellation."""
    theta0 = np.asarray(theta0, dtype=np.float64)[..., None]
    t = np.asarray(offset, dtype=np.float64)[..., None]
    if parity == EVEN:
        k = np.arange(n + 1)
        basis = -2.0 * np.sin(k * (theta0 + 0.5 * t)) * np.sin(0.5 * k * t)
        return basis @ even_coefficients_matrix(n)
    k = np.arange(1, n)
    basis = 2.0 * np.cos(k * (theta0 + 0.5 * t)) * np.sin(0.5 * k * t)
    return basis @ odd_coefficients_matrix(n)


def evaluate(f: Float[Array, "... n1"], parity: int, theta: Float[Array, " q"]) -> Float[Array, "... q"]:
    """Evaluate the spectral interpolant of nodal values `f` at arbitrary `theta`."""
    n = f.shape[-1] - 1
    if parity == EVEN:
        coef = f @ jnp.asarray(even_coefficients_matrix(n)).T
        k = jnp.arange(n + 1)
        return coef @ jnp.cos(k[:, None] * theta[None, :])
    coef = f @ jnp.asarray(odd_coefficients_matrix(n)).T
    k = jnp.arange(1, n)
    return coef @ jnp.sin(k[:, None] * theta[None, :])


def resample(f: Float[ArrayLike, "... n1"], parity: int, n: int) -> Float[Array, "... m1"]:
    r"""The spectral interpolant of nodal values `f` (on $N$ intervals) at the nodes of `n` intervals.

    Refining ($n>N$) is exact: the interpolant is unchanged and its new modes $N<k\le n$ are zero,
    so resampling back to $N$ returns `f` to rounding. An odd field keeps its zeros at the poles."""
    out = evaluate(jnp.asarray(f), parity, jnp.asarray(nodes(n)))
    if parity == ODD:
        out = out.at[..., 0].set(0.0).at[..., -1].set(0.0)
    return out


def cumulative_integral_even(f: Float[Array, "... n1"]) -> Float[Array, "... n1"]:
    r"""$F(\theta_j)=\int_0^{\theta_j} f\,d\theta$ for an even $f$ (e.g. arc length from $s_\theta$)."""
    n = f.shape[-1] - 1
    a = f @ jnp.asarray(even_coefficients_matrix(n)).T
    th = jnp.asarray(nodes(n))
    k = jnp.arange(1, n + 1)
    return a[..., 0:1] * th + (a[..., 1:] / k) @ jnp.sin(k[:, None] * th[None, :])


def spectral_tail(f: Float[Array, "... n1"], parity: int, fraction: float = 0.25) -> Float[Array, "..."]:
    r"""Relative size of the top `fraction` of the spectrum, $\max_{k>(1-\phi)N}|c_k|/\max_k|c_k|$:
    an a-posteriori estimate of the truncation error of a resolved field."""
    n = f.shape[-1] - 1
    if parity == EVEN:
        c = f @ jnp.asarray(even_coefficients_matrix(n)).T
    else:
        c = f @ jnp.asarray(odd_coefficients_matrix(n)).T
    m = c.shape[-1]
    cut = int(np.ceil((1.0 - fraction) * m))
    return jnp.max(jnp.abs(c[..., cut:]), axis=-1) / jnp.max(jnp.abs(c), axis=-1)


def meridian_tail(r: Float[ArrayLike, "... n1"], y: Float[ArrayLike, "... n1"]) -> Float[Array, "..."]:
    r"""The shape's `spectral_tail`: the larger of $r$'s (odd) and $y$'s (even)."""
    return jnp.maximum(spectral_tail(jnp.asarray(r), ODD), spectral_tail(jnp.asarray(y), EVEN))
