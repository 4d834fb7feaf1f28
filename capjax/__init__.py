"""capjax: differentiable axisymmetric boundary-integral simulation of capsules and red blood cells."""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"

from .capsule import Bending, CapsuleModel, State  # noqa: E402
from .diagnostics import Snapshot, snapshot, snapshots  # noqa: E402
from .flow.farfield import Extensional, Quiescent  # noqa: E402
from .geometry.meridian import area, deformation, geometry, reduced_volume, volume  # noqa: E402
from .geometry.shapes import evans_fung, from_contour, legendre_p2, sphere  # noqa: E402
from .integrate.solve import Trajectory, simulate  # noqa: E402
from .kernels.elliptic import ellipe, ellipk  # noqa: E402
from .kernels.stokes import single_layer_velocity  # noqa: E402
from .membrane.laws import ConstantTension, NeoHookean, Skalak  # noqa: E402
from .scene import Scene  # noqa: E402

__all__ = [
    "Bending", "CapsuleModel", "ConstantTension", "Extensional", "NeoHookean", "Quiescent", "Scene",
    "Skalak", "Snapshot", "State", "Trajectory", "area", "deformation", "ellipe", "ellipk", "evans_fung",
    "from_contour", "geometry", "legendre_p2", "reduced_volume", "simulate", "single_layer_velocity",
    "snapshot", "snapshots", "sphere", "volume",
]
