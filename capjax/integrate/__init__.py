"""Time integration (diffrax), its options, the termination events and the run status."""

from .accuracy import AccuracyTarget as AccuracyTarget
from .events import VOLUME_LIMIT as VOLUME_LIMIT
from .floor import SteadyFloor as SteadyFloor
from .options import SOLVERS as SOLVERS
from .options import FirstStepPID as FirstStepPID
from .options import SolveOptions as SolveOptions
from .options import solver_from_name as solver_from_name
from .options import solver_name as solver_name
from .rosenbrock import AbstractRosenbrockW as AbstractRosenbrockW
from .rosenbrock import ChargeImplicitRos34PW2 as ChargeImplicitRos34PW2
from .rosenbrock import Ros34PW2 as Ros34PW2
from .solve import Trajectory as Trajectory
from .solve import simulate as simulate
from .solve import timed as timed
from .status import EVENTS as EVENTS
from .status import Status as Status
from .stiffness import StiffnessRule as StiffnessRule
from .stiffness import spectral_radius as spectral_radius
