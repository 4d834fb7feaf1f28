"""Small numpy helpers shared by the closed forms of `capjax.theory` (not re-exported)."""

from __future__ import annotations

import numpy as np

__all__ = ["checked_poisson", "float_or_array"]


def float_or_array(x):
    """``x`` as a Python float when it is 0-d, else as a float array."""
    x = np.asarray(x, dtype=float)
    return float(x) if x.ndim == 0 else x


def checked_poisson(nu_s):
    """The 2D Poisson ratio as an array; raises unless ``-1 < nu_s <= 1``."""
    nu = np.asarray(nu_s, dtype=float)
    if np.any(nu <= -1.0) or np.any(nu > 1.0):
        raise ValueError("2D Poisson ratio must satisfy -1 < nu_s <= 1")
    return nu
