"""Meridian geometry: spectral calculus, curvatures, integrals and rest shapes."""
