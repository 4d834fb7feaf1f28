r"""The continuation methods (how the next point is constrained) and the step control.

**Pseudo-arclength continuation** (Keller 1977; Allgower & Georg 2003, ch. 2): with
$\mathbf u=(\mathbf c,\hat p)$, the unit tangent $\boldsymbol\tau_k$ at the last point
$\mathbf u_k$ (the null vector of $[F_{\mathbf c}\;sF_p]$, oriented by the one before), the next
point solves
$$\mathbf F(\mathbf u)=0,\qquad \boldsymbol\tau_k\cdot(\mathbf u-\mathbf u_k)=\Delta s,$$
from the predictor $\mathbf u_k+\Delta s\,\boldsymbol\tau_k$. Its Jacobian
$\begin{pmatrix}F_{\mathbf c}&sF_p\\\boldsymbol\tau_k^T\end{pmatrix}$ is regular at a simple
fold, where $F_{\mathbf c}$ is not, so the branch is followed through it. Natural-parameter
continuation (`NaturalParameter`) is the same system with $\boldsymbol\tau_k$ replaced by
$\mathbf e_p$ (the parameter fixed, $\Delta s$ a step in $\hat p$): it stops at a fold.
Step control: a step whose Newton fails, takes more than `slow` iterations, or turns the
tangent by more than `max_turn` is retried with half the step; after an easy one (at most
`easy` iterations) the step grows by `grow`, up to `ds_max`.

References: H. B. Keller, "Numerical solution of bifurcation and nonlinear eigenvalue
problems", in Applications of Bifurcation Theory (Academic Press, 1977) 359-384;
E. L. Allgower and K. Georg, Introduction to Numerical Continuation Methods (SIAM, 2003).
"""

from __future__ import annotations

import abc
import dataclasses
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp


class AbstractContinuation(eqx.Module):
    """How the next point is constrained: final subclasses define `constraint` and `direction`."""

    name: ClassVar[str]

    @abc.abstractmethod
    def constraint(self, tangent: jax.Array) -> jax.Array:
        """The row c of the constraint c . (u - u_k) = ds."""

    def direction(self, tangent: jax.Array) -> jax.Array:
        """The predictor's direction (c . direction = 1)."""
        c = self.constraint(tangent)
        return tangent / jnp.dot(c, tangent)


class PseudoArclength(AbstractContinuation):
    """Keller's pseudo-arclength: the step along the last tangent; passes simple folds."""

    name: ClassVar[str] = "pseudo_arclength"

    def constraint(self, tangent):
        return tangent


class NaturalParameter(AbstractContinuation):
    """The parameter stepped, the shape corrected at fixed parameter (tangent predictor); stops at a fold."""

    name: ClassVar[str] = "natural"

    def constraint(self, tangent):
        return jnp.zeros_like(tangent).at[-1].set(1.0)


@dataclasses.dataclass(frozen=True)
class StepControl:
    """Step lengths (in the scaled unknowns) and the retry rules of the continuation (module docstring)."""

    ds: float = 0.05
    ds_min: float = 1e-4
    ds_max: float = 0.25
    grow: float = 1.5
    easy: int = 8  # chord iterations of an easy step (and no fresh Jacobian)
    slow: int = 14  # more Newton iterations than this: the step is retried with half the length
    max_turn: float = 0.5  # radians between successive tangents

    def __post_init__(self):
        if not (0 < self.ds_min <= self.ds <= self.ds_max and self.grow >= 1 and 0 < self.easy <= self.slow):
            raise ValueError(f"StepControl: 0 < ds_min <= ds <= ds_max, grow >= 1, 0 < easy <= slow, got {self}")


__all__ = ["AbstractContinuation", "NaturalParameter", "PseudoArclength", "StepControl"]
