"""Results as an xarray Dataset (dims `time`, `node`) written to NetCDF with h5netcdf."""

from __future__ import annotations

import json

import numpy as np
import xarray as xr

from ..diagnostics import Snapshot

_NODE = ("r", "y", "arc_length", "tension_s", "tension_phi", "tension_mean")
_SCALAR = ("area", "volume", "area_change_percent", "volume_drift", "deformation", "max_tension", "speed", "spectral_tail")


def to_dataset(times, snaps: Snapshot, attrs: dict) -> xr.Dataset:
    keep = np.isfinite(np.asarray(times))
    t = np.asarray(times)[keep]
    data = {}
    for k in _NODE:
        data[k] = (("time", "node"), np.asarray(getattr(snaps, k))[keep])
    for k in _SCALAR:
        data[k] = (("time",), np.asarray(getattr(snaps, k))[keep])
    n1 = data["r"][1].shape[1]
    ds = xr.Dataset(data, coords={"time": t, "theta": ("node", np.pi * np.arange(n1) / (n1 - 1))})
    ds.attrs.update({k: (json.dumps(v) if isinstance(v, (dict, list)) else v) for k, v in attrs.items()})
    ds["tension_s"].attrs["long_name"] = "meridional tension T_s / E_s"
    ds["tension_phi"].attrs["long_name"] = "azimuthal tension T_phi / E_s"
    ds["deformation"].attrs["long_name"] = "Taylor deformation (L-B)/(L+B)"
    ds["spectral_tail"].attrs["long_name"] = "relative size of the top quarter of the shape spectrum (discretisation error estimate)"
    return ds


def write(ds: xr.Dataset, path) -> None:
    ds.to_netcdf(path, engine="h5netcdf")
