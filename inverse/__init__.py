"""inverse: fit membrane properties (E_s via the capillary number, and the Skalak C) to observed
capsule shapes by differentiating through the capjax simulation.

    from inverse import observe, fit
    obs = observe.read_observation("examples/observed_contour_sphere_Ca0.02_C1.csv", sigma_edge=0.02)
    scene = fit.ExtensionalFlowScene.create("sphere", n=16)
    result = fit.fit(obs, scene, viscosity=1e-3, strain_rate=100.0)
    print(result.summary()); result.to_json()

Time series (the transient after the onset): `series.fit_series(frames, scene, strain_rate)`.
See docs/inverse.md.
"""

import capjax as _capjax  # noqa: F401  (enables float64)

from . import design, fit, misfit, observe, series, synthetic  # noqa: E402  (the modules; `fit.fit` is the fitting function)

from .fit import (  # noqa: E402
    ExtensionalFlowScene,
    FieldScene,
    FitResult,
    WarmStart,
    residual_correlation_factor,
    shape_residuals,
    small_deformation_start,
    steady_growth_rate,
    steady_state,
)
from .series import Frames, fit_series, series_residuals, transient_states  # noqa: E402
from .misfit import ObservedPoints, closest_points, observation_residuals, rms_distance  # noqa: E402
from .observe import (  # noqa: E402
    Contour,
    Observation,
    contour_from_arrays,
    contour_from_image,
    contour_from_mask,
    observation_from_image,
    read_image,
    meridian_from_contour,
    read_observation,
    read_contour,
    read_contours,
    synthetic_contour,
    validate_closed_contour,
)

__all__ = [
    "Contour", "ExtensionalFlowScene", "FieldScene", "FitResult", "Frames", "ObservedPoints", "WarmStart", "Observation", "closest_points",
    "contour_from_arrays", "contour_from_image", "contour_from_mask", "design", "fit", "fit_series",
    "observation_from_image",
    "read_image", "residual_correlation_factor", "synthetic", "meridian_from_contour", "misfit", "observation_residuals", "observe",
    "read_observation",
    "read_contour", "read_contours", "rms_distance", "series", "series_residuals", "shape_residuals",
    "small_deformation_start", "steady_growth_rate", "steady_state", "synthetic_contour", "transient_states",
    "validate_closed_contour",
]
