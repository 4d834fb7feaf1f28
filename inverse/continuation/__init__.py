r"""Steady branches by continuation: damped Newton, natural-parameter and pseudo-arclength
continuation in one scalar parameter of a fit problem, with the stability of each steady state
by symmetry class, and the folds and bifurcations located along the branch.

Modules (each docstring has its part of the method):

- `family`: the steady problem, the bordered vector field in the unknowns and one scaled
  parameter (`AbstractFamily`, `SteadyFamily`);
- `newton`: damped Newton (`damped_newton`, `NewtonOptions`, `NewtonResult`);
- `corrector`: one predictor-corrector step (`Linearization`) and the steady state at a fixed
  parameter from a warm start, without the trajectory (`steady_newton`);
- `symmetry`: stability by symmetry class (`reflection`, `symmetry_bases`, `stability`);
- `methods`: pseudo-arclength and natural-parameter continuation, the step control
  (`PseudoArclength`, `NaturalParameter`, `StepControl`);
- `branch`: the result (`Branch`, `Event`);
- `follow`: following a branch and locating its folds and bifurcations (`continue_branch`,
  `steady_branch`);
- `sweep`: `capjax sweep --steady` (`problem_from_scene`, `steady_sweep`, `branch_dataset`).

`steady_branch(problem, name, start, stop)` returns a `Branch`; `steady_sweep(scene, vary, out)`
is `capjax sweep --steady` (a TOML scene continued along one parameter, written to NetCDF).
See docs/guide/continuation.md.

References: H. B. Keller, "Numerical solution of bifurcation and nonlinear eigenvalue
problems", in Applications of Bifurcation Theory (Academic Press, 1977) 359-384;
E. L. Allgower and K. Georg, Introduction to Numerical Continuation Methods (SIAM, 2003);
Yu. A. Kuznetsov, Elements of Applied Bifurcation Theory (Springer, 3rd ed. 2004), ch. 10.
"""

from .branch import Branch as Branch
from .branch import Event as Event
from .corrector import Linearization as Linearization
from .corrector import steady_newton as steady_newton
from .family import AbstractFamily as AbstractFamily
from .family import Observed as Observed
from .family import SteadyFamily as SteadyFamily
from .follow import continue_branch as continue_branch
from .follow import steady_branch as steady_branch
from .methods import AbstractContinuation as AbstractContinuation
from .methods import NaturalParameter as NaturalParameter
from .methods import PseudoArclength as PseudoArclength
from .methods import StepControl as StepControl
from .newton import NewtonOptions as NewtonOptions
from .newton import NewtonResult as NewtonResult
from .newton import damped_newton as damped_newton
from .sweep import branch_dataset as branch_dataset
from .sweep import problem_from_scene as problem_from_scene
from .sweep import steady_sweep as steady_sweep
from .symmetry import Stability as Stability
from .symmetry import class_blocks as class_blocks
from .symmetry import reflection as reflection
from .symmetry import stability as stability
from .symmetry import symmetry_bases as symmetry_bases

__all__ = [
    "AbstractContinuation",
    "AbstractFamily",
    "Branch",
    "Event",
    "Linearization",
    "NaturalParameter",
    "NewtonOptions",
    "NewtonResult",
    "Observed",
    "PseudoArclength",
    "Stability",
    "StepControl",
    "SteadyFamily",
    "branch_dataset",
    "class_blocks",
    "continue_branch",
    "damped_newton",
    "problem_from_scene",
    "reflection",
    "stability",
    "steady_branch",
    "steady_newton",
    "steady_sweep",
    "symmetry_bases",
]
