r"""Streamline figures of the flow inside and around a capsule.

The velocity and pressure come from `capjax.flow.field.flow_field` (boundary-integral
representation, smooth quadrature) on a regular grid of the meridional half-plane
$r\ge0$, mirrored about the symmetry axis; grid points closer to the membrane than
`min_distance` (where the quadrature loses accuracy) are masked, and the streamlines
stop there. As in `io.figures`, the symmetry axis $y$ is horizontal and $r$ vertical.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .._checks import check_integer, check_range
from ..flow.field import flow_field
from ..geometry import spectral
from ..geometry.spectral import EVEN, ODD


class GridFlow(NamedTuple):
    """Flow on the plotting grid. Arrays are indexed `[i_r, i_y]` (rows along `r`, from
    $-r_{max}$ to $r_{max}$); masked points hold NaN and `mask` is True there."""

    y: np.ndarray  #: (n_y,) axial grid (horizontal)
    r: np.ndarray  #: (n_r,) radial grid (vertical, mirrored: negative below the axis)
    u_y: np.ndarray  #: (n_r, n_y) axial velocity
    u_r: np.ndarray  #: (n_r, n_y) velocity component along the vertical (mirrored radial)
    pressure: np.ndarray  #: (n_r, n_y)
    inside: np.ndarray  #: (n_r, n_y) bool
    mask: np.ndarray  #: (n_r, n_y) bool, True where not evaluated (too close to the membrane)
    membrane_y: np.ndarray  #: meridian (fine spectral interpolant), axial coordinate
    membrane_r: np.ndarray  #: meridian, radial coordinate


MAX_GRID = 2000  # points along each axis: the boundary integral is evaluated at every one


def _check_grid(extent, shape) -> None:
    """Refuse a grid `flow_on_grid` cannot draw (before anything is evaluated)."""
    if len(shape) != 2:
        raise ValueError(f"shape: expected (n_y, n_r), got {shape!r}")
    for name, n in zip(("shape[0] (n_y)", "shape[1] (n_r)"), shape):
        check_integer(name, n, 2, MAX_GRID)
    if extent is not None:
        if len(extent) != 3:
            raise ValueError(f"extent: expected (y_min, y_max, r_max), got {extent!r}")
        y_min, y_max, r_max = (check_range(f"extent[{i}]", v) for i, v in enumerate(extent))
        if not (y_min < y_max and r_max > 0):
            raise ValueError(f"extent: need y_min < y_max and r_max > 0, got {tuple(extent)!r}")


def flow_on_grid(
    model,
    state,
    *,
    extent: tuple[float, float, float] | None = None,
    shape: tuple[int, int] = (81, 61),
    subtract_farfield: bool = False,
    min_distance: float | None = None,
    order: int = 8,
) -> GridFlow:
    r"""Velocity and pressure on a regular grid `shape = (n_y, n_r)` covering
    `extent = (y_min, y_max, r_max)` (default: 1.6 times the capsule's half-extent around
    its centre, square), mirrored about the axis. `subtract_farfield` gives the
    disturbance velocity $\mathbf u-\mathbf u^\infty$ (outside and inside)."""
    _check_grid(extent, shape)
    r_nodes = np.asarray(state.r)
    y_nodes = np.asarray(state.y)
    if extent is None:
        yc = 0.5 * (y_nodes.max() + y_nodes.min())
        half = 1.6 * max(r_nodes.max(), 0.5 * (y_nodes.max() - y_nodes.min()))
        extent = (yc - half, yc + half, half)
    y_min, y_max, r_max = extent
    n_y, n_r = shape
    n_half = max(2, (n_r + 1) // 2)
    yy = np.linspace(y_min, y_max, n_y)
    rr = np.linspace(0.0, r_max, n_half)
    R, Y = np.meshgrid(rr, yy, indexing="ij")
    pts = np.stack([R.ravel(), Y.ravel()], -1)
    field = flow_field(model, state, jnp.asarray(pts), min_distance=min_distance, order=order)
    u = np.asarray(field.velocity).reshape(n_half, n_y, 2)
    p = np.asarray(field.pressure).reshape(n_half, n_y)
    inside = np.asarray(field.inside).reshape(n_half, n_y)
    if subtract_farfield:
        u_inf = np.asarray(model.farfield.velocity(np.asarray(R.ravel()), np.asarray(Y.ravel()))).reshape(
            n_half, n_y, 2
        )
        u = u - u_inf

    def mirror(a, flip_sign=False):
        below = a[:0:-1]
        return np.concatenate([-below if flip_sign else below, a], axis=0)

    th = np.linspace(0.0, np.pi, 8 * (r_nodes.shape[0] - 1) + 1)
    mem_r = np.asarray(spectral.evaluate(jnp.asarray(state.r), ODD, jnp.asarray(th)))
    mem_y = np.asarray(spectral.evaluate(jnp.asarray(state.y), EVEN, jnp.asarray(th)))
    u_y = mirror(u[..., 1])
    return GridFlow(
        y=yy,
        r=np.concatenate([-rr[:0:-1], rr]),
        u_y=u_y,
        u_r=mirror(u[..., 0], flip_sign=True),
        pressure=mirror(p),
        inside=mirror(inside),
        mask=~np.isfinite(u_y),
        membrane_y=mem_y,
        membrane_r=mem_r,
    )


def plot_flow_field(
    ax,
    model,
    state,
    *,
    extent: tuple[float, float, float] | None = None,
    shape: tuple[int, int] = (81, 61),
    subtract_farfield: bool = False,
    background: str | None = "speed",
    density: float = 1.2,
    min_distance: float | None = None,
    color: str = "k",
    membrane_color: str = "C3",
    cmap: str = "viridis",
) -> GridFlow:
    """Streamlines (matplotlib `streamplot`) of the flow in and around the capsule on `ax`,
    with the membrane drawn on top and an optional `background` ("speed", "pressure" or
    None) colour map. Returns the `GridFlow` it drew (see `flow_on_grid`)."""
    g = flow_on_grid(
        model, state, extent=extent, shape=shape, subtract_farfield=subtract_farfield, min_distance=min_distance
    )
    U = np.ma.masked_array(np.nan_to_num(g.u_y), mask=g.mask)
    V = np.ma.masked_array(np.nan_to_num(g.u_r), mask=g.mask)
    if background is not None:
        if background == "speed":
            data, label = np.hypot(g.u_y, g.u_r), "|u|"
        elif background == "pressure":
            data, label = g.pressure, "p"
        else:
            raise ValueError(f"background: 'speed', 'pressure' or None, got {background!r}")
        mesh = ax.pcolormesh(g.y, g.r, np.ma.masked_invalid(data), shading="auto", cmap=cmap)
        ax.figure.colorbar(mesh, ax=ax, label=label, shrink=0.8)
    ax.streamplot(g.y, g.r, U, V, density=density, color=color, linewidth=0.7, arrowsize=0.8)
    ax.plot(g.membrane_y, g.membrane_r, color=membrane_color, lw=1.5)
    ax.plot(g.membrane_y, -g.membrane_r, color=membrane_color, lw=1.5)
    ax.set_aspect("equal")
    ax.set_xlim(g.y[0], g.y[-1])
    ax.set_ylim(g.r[0], g.r[-1])
    ax.set_xlabel("y (axis)")
    ax.set_ylabel("r")
    return g
