"""inverse: fit membrane properties (E_s via the capillary number, and the Skalak C) to observed
capsule shapes by differentiating through the capjax simulation.

    import inverse
    obs = inverse.read_observation("examples/observed_contour_sphere_Ca0.02_C1.csv", sigma_edge=0.02)
    scene = inverse.ExtensionalFlowScene.create("sphere", n=16)
    result = inverse.fit.fit(obs, scene, viscosity=1e-3, strain_rate=100.0)
    print(result.summary()); result.to_json()

Time series (the transient after the onset): `series.fit_series(frames, scene, strain_rate)`.
Many cells as one batch (one compile; optionally on Dask): `fit_many(observations, scene, client=...)`.

Modules: `problems` (the fit problems), `steady` (the steady state and its implicit derivative),
`derivative` (the derivative methods as objects), `misfit`, `noise`, `uncertainty`, `result`,
`driver` (the Levenberg–Marquardt driver), `fit` (the steady fit), `batch` (many cells), `series` (the time-series
fit), `conditions`, `design` and `design_check` (stiffness design and its check), `robust_design`
(the design averaged over a range of operating conditions, optax), `observe` and
`synthetic` (observations),
`continuation` (steady branches: damped Newton, pseudo-arclength, stability by symmetry class,
folds and bifurcations; `capjax sweep --steady`), `report` (files of `capjax fit`),
`cli` (the `capjax fit` and `capjax design` commands).
See docs/guide/inverse.md (usage) and docs/method/inverse.md (method).
"""

import capjax as _capjax  # noqa: F401  (enables float64)

# the modules (`fit.fit` is the fitting function), then the public names
from . import batch as batch
from . import conditions as conditions
from . import continuation as continuation
from . import derivative as derivative
from . import design as design
from . import driver as driver
from . import fit as fit
from . import misfit as misfit
from . import noise as noise
from . import observe as observe
from . import problems as problems
from . import result as result
from . import robust_design as robust_design
from . import series as series
from . import steady as steady
from . import synthetic as synthetic
from . import uncertainty as uncertainty
from .batch import CellResult as CellResult
from .batch import CellStatus as CellStatus
from .batch import fit_many as fit_many
from .conditions import FieldConditions as FieldConditions
from .conditions import FlowConditions as FlowConditions
from .continuation import Branch as Branch
from .continuation import NaturalParameter as NaturalParameter
from .continuation import NewtonOptions as NewtonOptions
from .continuation import PseudoArclength as PseudoArclength
from .continuation import StepControl as StepControl
from .continuation import damped_newton as damped_newton
from .continuation import steady_branch as steady_branch
from .continuation import steady_newton as steady_newton
from .continuation import steady_sweep as steady_sweep
from .derivative import AbstractDerivative as AbstractDerivative
from .derivative import ForwardTrajectory as ForwardTrajectory
from .derivative import ImplicitSteady as ImplicitSteady
from .derivative import ReverseTrajectory as ReverseTrajectory
from .derivative import derivative_from_name as derivative_from_name
from .derivative import shape_residuals as shape_residuals
from .derivative import steady_state as steady_state
from .design_check import ForwardCheck as ForwardCheck
from .design_check import forward_check as forward_check
from .fit import small_deformation_start as small_deformation_start
from .misfit import ObservedPoints as ObservedPoints
from .misfit import closest_points as closest_points
from .misfit import observation_residuals as observation_residuals
from .misfit import rms_distance as rms_distance
from .noise import residual_correlation_factor as residual_correlation_factor
from .observe import Contour as Contour
from .observe import Observation as Observation
from .observe import contour_from_arrays as contour_from_arrays
from .observe import contour_from_image as contour_from_image
from .observe import contour_from_mask as contour_from_mask
from .observe import meridian_from_contour as meridian_from_contour
from .observe import observation_from_image as observation_from_image
from .observe import read_contour as read_contour
from .observe import read_contours as read_contours
from .observe import read_image as read_image
from .observe import read_observation as read_observation
from .observe import validate_closed_contour as validate_closed_contour
from .problems import AbstractFitProblem as AbstractFitProblem
from .problems import ExtensionalFlowScene as ExtensionalFlowScene
from .problems import FieldScene as FieldScene
from .result import FitResult as FitResult
from .robust_design import ConditionValues as ConditionValues
from .robust_design import LogNormalRange as LogNormalRange
from .robust_design import RobustDesignResult as RobustDesignResult
from .robust_design import RobustObjective as RobustObjective
from .robust_design import RobustOptions as RobustOptions
from .robust_design import UniformRange as UniformRange
from .robust_design import design_robust as design_robust
from .series import Frames as Frames
from .series import fit_series as fit_series
from .series import series_residuals as series_residuals
from .series import transient_states as transient_states
from .steady import Steady as Steady
from .steady import WarmStart as WarmStart
from .steady import steady_growth_rate as steady_growth_rate
from .synthetic import synthetic_contour as synthetic_contour
from .uncertainty import Uncertainty as Uncertainty
