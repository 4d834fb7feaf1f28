"""A fit warns where its model's discretisation error could bias the estimate by more than a
standard error (`inverse.resolution`): the bound delta sqrt(M) / sigma (Cauchy-Schwarz) on both sides."""

from __future__ import annotations

import math

import numpy as np

from capjax.geometry import shapes, spectral
from capjax.integrate.accuracy import ERROR_PER_TAIL, shape_tail
from inverse.resolution import discretisation_bias_bound, under_resolution_warning


def _bulged(n):
    th = spectral.nodes(n)
    return np.sin(th) * np.exp(0.8 * np.cos(2 * th)), np.cos(th)


def test_bound_is_error_times_sqrt_m_over_sigma():
    r, y = _bulged(12)
    error, bound = discretisation_bias_bound(r, y, 1e-3, 400)
    assert error == ERROR_PER_TAIL * shape_tail(r, y)
    assert math.isclose(bound, error * 20 / 1e-3)


def test_resolved_shape_passes_and_coarse_one_is_named():
    # a sphere is two modes: resolved at any N, whatever the noise
    assert under_resolution_warning(*shapes.sphere(12), 12, 1e-6, 1000) is None
    r, y = _bulged(12)  # tail 1e-4 at N = 12: 4e-4 a against noise 1e-3 a, sqrt(400) = 20 -> 8 se
    msg = under_resolution_warning(r, y, 12, 1e-3, 400)
    assert msg is not None and "N = 12" in msg and "--n 16" in msg
    assert under_resolution_warning(r, y, 12, 1.0, 400) is None  # 0.008 se with coarse data
