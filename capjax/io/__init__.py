"""Output: NetCDF datasets and figures."""
