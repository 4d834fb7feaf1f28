r"""Quadrature of the weakly singular ring-kernel integrals over the meridian.

Every axisymmetric kernel (Stokes single and double layer, Laplace single and
double layer) has a logarithmic singularity $\ln|\theta-\theta_i|$ at its target
node $\theta_i$ and a near-singularity at the target's mirror image
$-\theta_i$ across the pole. For each target the interval $[0,\pi]$ is split at
$\theta_i$; the panel next to the target on each side (length $\ell_0$, equal on
both sides so that principal values cancel) uses the graded Gauss–Legendre rule
$\theta=\theta_i\pm\ell_0 s^{q}$, which turns $\ln t$ into the smooth
$s^{q-1}\ln s$ (Kress 1990, "A Nyström method for boundary integral equations
in domains with corners"), and the rest of the side is covered by equal
Gauss–Legendre panels. Densities and geometry are carried to the quadrature
points by spectral interpolation with the parity of each field, using
*difference* matrices (`spectral.difference_matrix`) so that the source–target
offset keeps full relative precision however close the point is.

The plan depends only on $N$ (the nodes are material points), so it is built
once, in numpy, and passed to the compiled vector field as data; `build_plan` keeps the
last few it built (an N = 64 plan takes ~0.5 s of numpy and three small compiles).
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._checks import check_integer, check_range
from ..geometry import spectral
from ..geometry.spectral import EVEN, ODD


class QuadratureRule(eqx.Module):
    """Parameters of the singular quadrature (defaults reach ~1e-12 on smooth shapes): the grading
    exponent $q$, the Gauss points of the graded and of the equal panels, and their lengths (in node
    spacings): each target takes about 2 `near_points` + N `far_points` / `far_length` points."""

    grading: int = eqx.field(static=True, default=6)
    near_points: int = eqx.field(static=True, default=20)
    near_length: float = eqx.field(static=True, default=2.0)
    far_points: int = eqx.field(static=True, default=10)
    far_length: float = eqx.field(static=True, default=3.0)

    def __check_init__(self):
        check_integer("grading", self.grading, 1, 16)
        check_integer("near_points", self.near_points, 1, 100)
        check_range("near_length", self.near_length, 0.0, 100.0, lo_open=True)
        check_integer("far_points", self.far_points, 1, 100)
        check_range("far_length", self.far_length, 0.5, 100.0)


class QuadraturePlan(eqx.Module):
    r"""Per-target quadrature: offsets $t_{iq}$, weights $w_{iq}$ and the odd/even
    difference-interpolation matrices `d_odd[i, q, j]`, `d_even[i, q, j]`."""

    theta: Float[Array, " n1"]
    offset: Float[Array, "n1 q"]
    weight: Float[Array, "n1 q"]
    d_odd: Float[Array, "n1 q n1"]
    d_even: Float[Array, "n1 q n1"]

    @property
    def n(self) -> int:
        return self.theta.shape[0] - 1

    def odd(self, f: Float[Array, "n1 ..."]) -> Float[Array, "n1 q ..."]:
        """An odd nodal field at every quadrature point of every target."""
        return f[:, None] + jnp.einsum("iqj,j...->iq...", self.d_odd, f)

    def even(self, f: Float[Array, "n1 ..."]) -> Float[Array, "n1 q ..."]:
        """An even nodal field at every quadrature point of every target."""
        return f[:, None] + jnp.einsum("iqj,j...->iq...", self.d_even, f)

    def differences(self, odd: Float[Array, "n1 a"], even: Float[Array, "n1 b"]):
        """`odd_difference` and `even_difference` of several stacked fields (columns) at once: each
        difference matrix is read from memory once, which is what the interpolation costs at large N."""
        return (jnp.einsum("iqj,ja->iqa", self.d_odd, odd), jnp.einsum("iqj,jb->iqb", self.d_even, even))

    def odd_difference(self, f):
        """$f(\\theta_{iq}) - f(\\theta_i)$ for an odd field, without cancellation."""
        return jnp.einsum("iqj,j...->iq...", self.d_odd, f)

    def even_difference(self, f):
        """$f(\\theta_{iq}) - f(\\theta_i)$ for an even field, without cancellation."""
        return jnp.einsum("iqj,j...->iq...", self.d_even, f)


def _gauss(n: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


def _side(length: float, near: float, rule: QuadratureRule, h: float):
    """Offsets (>0) and weights covering [0, length] away from a singular end at 0."""
    s, ws = _gauss(rule.near_points)
    q = rule.grading
    t = [near * s**q]
    w = [near * q * s ** (q - 1) * ws]
    rest = length - near
    if rest > 1e-14:
        panels = max(1, math.ceil(rest / (rule.far_length * h) - 1e-9))
        pl = rest / panels
        x, wx = _gauss(rule.far_points)
        for p in range(panels):
            t.append(near + pl * (p + x))
            w.append(pl * wx)
    return np.concatenate(t), np.concatenate(w)


# plans kept by `build_plan`: a few, as a plan holds 2 (N+1)^2 q doubles (q ~ 40 + 3.3 N
# quadrature points per target: 4 MB at N = 64, 0.9 GB at N = 256)
PLANS_KEPT = 4


def build_plan(n: int, rule: QuadratureRule | None = None) -> QuadraturePlan:
    """The quadrature plan for `n` intervals (numpy, once per resolution: the last `PLANS_KEPT`
    plans are kept, keyed by `n` and the rule, and returned again; their arrays are immutable).
    Built eagerly even inside a trace (a model created in a jitted function): a kept plan holds
    constants, never a tracer of one trace."""
    with jax.ensure_compile_time_eval():
        return _cached_plan(int(n), QuadratureRule() if rule is None else rule)


@functools.lru_cache(maxsize=PLANS_KEPT)
def _cached_plan(n: int, rule: QuadratureRule) -> QuadraturePlan:
    h = np.pi / n
    th = spectral.nodes(n)
    offsets, weights = [], []
    for i, t0 in enumerate(th):
        left, right = t0, np.pi - t0
        if i == 0 or i == n:
            length = np.pi
            near = min(rule.near_length * h, length)
            t, w = _side(length, near, rule, h)
            t = t if i == 0 else -t
        else:
            near = min(rule.near_length * h, left, right)
            tl, wl = _side(left, near, rule, h)
            tr, wr = _side(right, near, rule, h)
            t = np.concatenate([-tl[::-1], tr])
            w = np.concatenate([wl[::-1], wr])
        offsets.append(t)
        weights.append(w)
    qmax = max(len(t) for t in offsets)
    off = np.zeros((n + 1, qmax))
    wt = np.zeros((n + 1, qmax))
    for i, (t, w) in enumerate(zip(offsets, weights)):
        k = len(t)
        off[i, :k] = t
        wt[i, :k] = w
        if k < qmax:
            # padding: zero weight at a harmless, non-coincident point
            far = (
                0.5 * np.pi - th[i]
                if abs(0.5 * np.pi - th[i]) > 0.25
                else (np.pi - th[i] if th[i] < 0.5 * np.pi else -th[i])
            )
            off[i, k:] = far
    d_odd = spectral.difference_matrix(n, th[:, None], off, ODD)
    d_even = spectral.difference_matrix(n, th[:, None], off, EVEN)
    return QuadraturePlan(
        theta=jnp.asarray(th),
        offset=jnp.asarray(off),
        weight=jnp.asarray(wt),
        d_odd=jnp.asarray(d_odd),
        d_even=jnp.asarray(d_even),
    )
