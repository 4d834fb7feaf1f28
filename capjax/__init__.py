"""capjax: differentiable axisymmetric boundary-integral simulation of capsules and red blood cells.

**Importing capjax switches JAX to float64 for the whole process** (`jax_enable_x64`): the
boundary integrals and the spectral derivatives need double precision (the single layer is
accurate to 1e-13, the Newton polish of a steady state to 1e-10). Arrays made before the import
stay as they were; code that needs float32 alongside capjax must ask for it explicitly
(`jnp.asarray(x, jnp.float32)`).

The public names are re-exported here (`capjax.simulate`, `capjax.Scene`, ...); the subpackages
`geometry`, `kernels`, `membrane`, `flow`, `electrostatics`, `integrate`, `scene`, `io` and
`theory` hold the rest.
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"

from .cache import clear_compilation_cache as clear_compilation_cache  # noqa: E402
from .cache import enable_compilation_cache as enable_compilation_cache  # noqa: E402
from .capsule import Bending as Bending  # noqa: E402
from .capsule import CapsuleModel as CapsuleModel  # noqa: E402
from .capsule import State as State  # noqa: E402
from .diagnostics import Snapshot as Snapshot  # noqa: E402
from .diagnostics import snapshot as snapshot  # noqa: E402
from .diagnostics import snapshots as snapshots  # noqa: E402
from .flow.farfield import Extensional as Extensional  # noqa: E402
from .flow.farfield import Quiescent as Quiescent  # noqa: E402
from .geometry.meridian import area as area  # noqa: E402
from .geometry.meridian import deformation as deformation  # noqa: E402
from .geometry.meridian import geometry as geometry  # noqa: E402
from .geometry.meridian import reduced_volume as reduced_volume  # noqa: E402
from .geometry.meridian import volume as volume  # noqa: E402
from .geometry.shapes import evans_fung as evans_fung  # noqa: E402
from .geometry.shapes import from_contour as from_contour  # noqa: E402
from .geometry.shapes import legendre_p2 as legendre_p2  # noqa: E402
from .geometry.shapes import sphere as sphere  # noqa: E402
from .integrate import AccuracyTarget as AccuracyTarget  # noqa: E402
from .integrate import Ros34PW2 as Ros34PW2  # noqa: E402
from .integrate import SolveOptions as SolveOptions  # noqa: E402
from .integrate import Status as Status  # noqa: E402
from .integrate import StiffnessRule as StiffnessRule  # noqa: E402
from .integrate import Trajectory as Trajectory  # noqa: E402
from .integrate import simulate as simulate  # noqa: E402
from .kernels.elliptic import ellipe as ellipe  # noqa: E402
from .kernels.elliptic import ellipk as ellipk  # noqa: E402
from .kernels.stokes import single_layer_velocity as single_layer_velocity  # noqa: E402
from .membrane.laws import ConstantTension as ConstantTension  # noqa: E402
from .membrane.laws import NeoHookean as NeoHookean  # noqa: E402
from .membrane.laws import Skalak as Skalak  # noqa: E402
from .scene import Scene as Scene  # noqa: E402

# the sweep's API (`capjax.run_sweep`, `capjax.Vary`, `capjax.SweepResult`; `capjax.sweep` is the module):
# loaded on first use, as it brings xarray and the run machinery (`import capjax` stays light)
_LAZY = {"run_sweep": ("sweep", "sweep"), "Vary": ("sweep", "Vary"), "SweepResult": ("sweep", "SweepResult")}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(f".{module}", __name__), attr)
    raise AttributeError(f"module 'capjax' has no attribute {name!r}")
