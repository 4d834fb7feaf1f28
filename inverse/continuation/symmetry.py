r"""Stability by symmetry class: the reflection of the meridian, its eigenbases, and the leading
eigenvalue of each class.

**Stability by symmetry class.** The reflection $y\to-y$ of the meridian (node $i$ to node
$n-i$) maps the unknowns by an orthogonal involution $R$ (diagonal $(-1)^{k+1}$ on the
sine and cosine coefficients; the charge, if any, reversed and negated); where the problem
is reflection-symmetric, $RJR=J$, and in the eigenbases $S$ ($R=+1$, up-down symmetric
modes) and $A$ ($R=-1$, antisymmetric) the Jacobian is block diagonal. The symmetric block is
taken on the complement of the volume gradient ($\nabla V^TJ=0$ since the flow conserves the
volume: the complement is invariant and carries the fixed-volume dynamics; the left-out
eigenvalue is the trivial 0 of the family of volumes; the border $\hat{\mathbf w}\nabla V^T$ of the
bordered Jacobian vanishes on both classes' spaces, so the bordered Jacobian serves). The leading
eigenvalue (largest real part) of each class is reported; positive: unstable in that class.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import numpy as np

from capjax.capsule import State

from .family import SteadyFamily


def reflection(family: SteadyFamily) -> np.ndarray:
    r"""The reflection $y\to-y$ of the meridian (node $i\to n-i$; a charge reversed and negated) as
    the orthogonal involution $R$ on the unknowns $\mathbf c$ of `family.gauge`."""

    def reflect(c):
        x = family.state(c)
        charge = jax.tree.map(lambda a: -a[::-1], x.charge)
        return family.gauge.unknowns(State(r=x.r[::-1], y=-x.y[::-1], charge=charge))

    c0 = family.gauge.unknowns(family.reference)
    return np.asarray(jax.jacfwd(reflect)(c0))


def symmetry_bases(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal bases (columns) of the +1 (up-down symmetric) and -1 (antisymmetric) eigenspaces of `r`."""
    ev, vec = np.linalg.eigh(0.5 * (r + r.T))
    return vec[:, ev > 0], vec[:, ev < 0]


class Stability(eqx.Module):
    """The leading eigenvalue (largest real part, 1/t_H) of the up-down symmetric modes at fixed
    volume and of the antisymmetric modes, and the relative size of the off-diagonal blocks
    (round-off where the problem is reflection-symmetric)."""

    symmetric: complex
    antisymmetric: complex
    coupling: float

    @property
    def stable(self) -> bool:
        return self.symmetric.real < 0 and self.antisymmetric.real < 0


def class_blocks(jc: np.ndarray, sym: np.ndarray, anti: np.ndarray, grad_volume: np.ndarray):
    """The Jacobian's blocks (ss on the fixed-volume complement, aa, sa, as) in the bases `sym`, `anti`."""
    g = sym.T @ grad_volume
    # orthonormal complement of the volume gradient inside the symmetric space
    q, _ = np.linalg.qr(np.column_stack([g / np.linalg.norm(g), np.eye(g.size)]))
    s = sym @ q[:, 1 : g.size]
    return s.T @ jc @ s, anti.T @ jc @ anti, sym.T @ jc @ anti, anti.T @ jc @ sym


def _leading(block: np.ndarray) -> complex:
    if block.size == 0:
        return complex(-math.inf)
    ev = np.linalg.eigvals(block)
    return complex(ev[np.argmax(ev.real)])


def stability(jc: np.ndarray, sym: np.ndarray, anti: np.ndarray, grad_volume: np.ndarray) -> Stability:
    """`Stability` of the steady Jacobian `jc` (in the unknowns) split by the symmetry bases."""
    ss, aa, sa, as_ = class_blocks(jc, sym, anti, grad_volume)
    coupling = (np.linalg.norm(sa) + np.linalg.norm(as_)) / max(np.linalg.norm(jc), 1e-300)
    return Stability(symmetric=_leading(ss), antisymmetric=_leading(aa), coupling=float(coupling))


__all__ = ["Stability", "class_blocks", "reflection", "stability", "symmetry_bases"]
