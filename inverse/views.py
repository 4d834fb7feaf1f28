r"""Observation models: which curve of the simulated body of revolution an observed outline is.

- `Silhouette()` (default): the outer outline of the body seen perpendicular to its axis, with
  dimples hidden behind the rim (`inverse.silhouette`). Bright-field, phase-contrast, dark-field
  and other transmitted-light side views, and the masks segmented from them, record this: the
  image integrates along the line of sight, so every point of the body projects into it.
- `Section()`: the meridian itself, i.e. a thin optical section through the axis: confocal or
  light-sheet imaging of a membrane stain in the mid-plane, or a contour traced from a simulation.

For convex shapes (every capsule in flow, a prolate cell in a field) the two are the same curve;
for a discocyte seen edge-on they are not: the Evans–Fung rest shape's silhouette encloses
2.35 a² against 1.71 a² for its section (`tests/test_silhouette.py`).

A view maps the simulated meridian at its nodes to the residuals
$\rho_i=\sqrt{w_i}\,d_i/\sigma$ of the observed points (`inverse.misfit`): the signed normal distance
$d_i$ to the view's curve after both are brought to the observation's normalisation (scale and
axial origin), and `radius_ratio` converts the observation's equivalent radius into the cell's.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from capjax.geometry.meridian import centroid, geometry

from . import silhouette as _silhouette
from .curve import closest_points, meridian_coefficients, meridian_curve


class AbstractView(eqx.Module):
    """An observation model (see the module doc)."""

    name: ClassVar[str]

    @abc.abstractmethod
    def in_frame(self, r_nodes, y_nodes) -> tuple[Array, Array]:
        """The simulated meridian's nodes brought to the observation's normalisation (scale, origin)."""

    @abc.abstractmethod
    def signed_distance(self, r_nodes, y_nodes, pr, py) -> Float[Array, " m"]:
        """Signed normal distance (positive outside) of the points from the view's curve of a meridian
        already `in_frame`."""

    @abc.abstractmethod
    def outline(self, r_nodes, y_nodes, count: int = 400) -> tuple[np.ndarray, np.ndarray]:
        """Points (r, y) of the curve observed, north to south, in the observation's normalisation."""

    def residuals(self, r_nodes, y_nodes, obs_r, obs_y, weights, sigma) -> Float[Array, " m"]:
        r"""$\rho_i=\sqrt{w_i}\,d_i/\sigma$ of the observed points against the simulated meridian."""
        r_nodes, y_nodes = self.in_frame(r_nodes, y_nodes)
        d = self.signed_distance(r_nodes, y_nodes, jnp.asarray(obs_r), jnp.asarray(obs_y))
        return jnp.sqrt(jnp.asarray(weights)) * d / sigma

    def radius_ratio(self, r_nodes, y_nodes) -> float:
        """The cell's equivalent radius over the one its observation gives (1 for a section)."""
        return 1.0

    def describes(self, r_nodes, y_nodes) -> bool:
        """Whether the view's model holds for this shape (checked on a fit's estimate)."""
        return True


class Section(AbstractView):
    """The meridian, centred on its volume centroid (the simulation keeps its volume 4π/3)."""

    name: ClassVar[str] = "section"

    def in_frame(self, r_nodes, y_nodes):
        r_nodes, y_nodes = jnp.asarray(r_nodes), jnp.asarray(y_nodes)
        return r_nodes, y_nodes - centroid(geometry(r_nodes, y_nodes))

    def signed_distance(self, r_nodes, y_nodes, pr, py):
        return closest_points(r_nodes, y_nodes, pr, py)[1]

    def outline(self, r_nodes, y_nodes, count: int = 400):
        b, a = meridian_coefficients(*self.in_frame(jnp.asarray(r_nodes), jnp.asarray(y_nodes)))
        (r, y), _, _ = meridian_curve(b, a, jnp.linspace(0.0, np.pi, count))
        return np.asarray(r), np.asarray(y)


class Silhouette(AbstractView):
    """The outer outline seen perpendicular to the axis, scaled and centred as its observation is."""

    name: ClassVar[str] = "silhouette"

    def in_frame(self, r_nodes, y_nodes):
        r_nodes, y_nodes = jnp.asarray(r_nodes), jnp.asarray(y_nodes)
        lam, yc, _ = _silhouette.frame(*meridian_coefficients(r_nodes, y_nodes))
        return lam * r_nodes, lam * (y_nodes - yc)

    def signed_distance(self, r_nodes, y_nodes, pr, py):
        b, a = meridian_coefficients(r_nodes, y_nodes)
        return _silhouette.signed_distance(b, a, pr, py, *_silhouette.extremes(a))

    def outline(self, r_nodes, y_nodes, count: int = 400):
        b, a = meridian_coefficients(*self.in_frame(jnp.asarray(r_nodes), jnp.asarray(y_nodes)))
        return _silhouette.outline(b, a, count)

    def radius_ratio(self, r_nodes, y_nodes) -> float:
        return float(_silhouette.frame(*meridian_coefficients(jnp.asarray(r_nodes), jnp.asarray(y_nodes)))[0])

    def describes(self, r_nodes, y_nodes) -> bool:
        return _silhouette.is_simple(*meridian_coefficients(jnp.asarray(r_nodes), jnp.asarray(y_nodes)))


VIEWS: dict[str, type[AbstractView]] = {v.name: v for v in (Silhouette, Section)}


def view_from_name(name: "str | AbstractView") -> AbstractView:
    """The view called `name` ("silhouette" or "section"), or `name` if it is a view; a ValueError
    naming them otherwise."""
    if isinstance(name, AbstractView):
        return name
    try:
        return VIEWS[str(name).strip().lower()]()
    except KeyError:
        raise ValueError(f"view: must be one of {', '.join(VIEWS)}, got {name!r}") from None


__all__ = ["AbstractView", "Section", "Silhouette", "VIEWS", "view_from_name"]
