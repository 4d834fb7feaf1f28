r"""Results as an xarray Dataset (dims `time`, `node`), written to NetCDF-4 with h5netcdf.

The writer is generic: every field of a `Snapshot` (or any per-time column)
becomes a variable by its shape, `(time,)` or `(time, node)` (other trailing
shapes get dims of their own), with `long_name` and scale attributes from
`VARIABLES` (a field missing there is still written, with its name as
`long_name`). State fields that the snapshot does not carry (e.g. a membrane
charge) are written as `state_<name>`, so that `read_state` can resume a run.

All values are nondimensional: `units = "1"`, and `scaled_by` names the scale
(lengths in $a$, tensions in $E_s$, time in $t_H=\mu a/E_s$). Where the scene gave
physical units, `si_units` and `si_factor` convert (value × si_factor = SI value).

`write` is atomic: it writes a temporary file next to the target and renames it
over the target, so a reader (or a crash) only ever sees a complete file.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

# name -> (long_name, scale); scale is a key of _SCALES
VARIABLES: dict[str, tuple[str, str]] = {
    "time": ("time", "t_H"),
    "r": ("radial coordinate of the material nodes", "a"),
    "y": ("axial coordinate of the material nodes (the axis of symmetry)", "a"),
    "arc_length": ("arc length from the north pole", "a"),
    "tension_s": ("meridional tension T_s", "E_s"),
    "tension_phi": ("azimuthal tension T_phi", "E_s"),
    "tension_mean": ("mean tension T_m = (T_s + T_phi) / 2", "E_s"),
    "pressure_in": ("pressure inside the capsule at the membrane", "E_s/a"),
    "pressure_out": ("pressure outside the capsule at the membrane", "E_s/a"),
    "area": ("membrane area", "a^2"),
    "volume": ("enclosed volume", "a^3"),
    "area_change_percent": ("area change relative to the rest shape", "percent"),
    "volume_drift": ("relative volume change V/V0 - 1 (a quadrature-error indicator at lambda = 1)", "1"),
    "deformation": ("Taylor deformation D = (L - B) / (L + B)", "1"),
    "max_tension": ("largest principal tension over the membrane", "E_s"),
    "speed": ("largest node speed", "a/t_H"),
    "spectral_tail": ("relative size of the top quarter of the shape spectrum (discretisation error estimate)", "1"),
    "transmembrane_potential": (
        "transmembrane potential V_m = V_i - V_e (amplitude |V_m| in an AC periodic state)",
        "E_0 a",
    ),
    "normal_field_in": ("normal electric field inside the membrane (amplitude in an AC periodic state)", "E_0"),
    "normal_field_out": ("normal electric field outside the membrane (amplitude in an AC periodic state)", "E_0"),
    "segment_steps": ("solver steps taken in the segment that ended at this time", "count"),
    "resolution": ("meridian intervals N the snapshot was integrated at (an accuracy-driven run)", "count"),
    "wall_time": ("wall-clock time since the run started (summed over resumed sessions)", "s"),
}

# scale -> (description, SI unit, factor from the physical scales a [m], E_s [N/m], t_H [s])
_SCALES = {
    "1": ("dimensionless", None, None),
    "percent": ("percent", None, None),
    "count": ("count", None, None),
    "s": ("seconds of wall-clock time", None, None),
    "a": ("a (equivalent-sphere radius)", "m", lambda s: s["a"]),
    "E_0 a": ("E_0 a (applied field times radius)", "V", lambda s: s["E_0"] * s["a"]),
    "E_0": ("E_0 (applied field strength)", "V/m", lambda s: s["E_0"]),
    "a^2": ("a^2", "m^2", lambda s: s["a"] ** 2),
    "a^3": ("a^3", "m^3", lambda s: s["a"] ** 3),
    "E_s": ("E_s (membrane surface Young modulus)", "N/m", lambda s: s["E_s"]),
    "E_s/a": ("E_s / a", "Pa", lambda s: s["E_s"] / s["a"]),
    "t_H": ("t_H = mu a / E_s", "s", lambda s: s["t_H"]),
    "a/t_H": ("a / t_H = E_s / mu", "m/s", lambda s: s["a"] / s["t_H"]),
    "t_e": ("t_e = eps_e eps0 / sigma_e", "s", lambda s: s["t_e"]),
    "a/t_e": ("a / t_e", "m/s", lambda s: s["a"] / s["t_e"]),
}


def var_attrs(name: str, scales: dict | None = None, time_unit: str = "t_H") -> dict:
    long_name, scale = VARIABLES.get(name, (name.replace("_", " "), "1"))
    if time_unit == "t_e":  # a scene with a membrane charge state runs in t_e = eps_e eps0 / sigma_e
        scale = {"t_H": "t_e", "a/t_H": "a/t_e"}.get(scale, scale)
    desc, si_unit, fn = _SCALES[scale]
    attrs: dict[str, str | float]
    if scale == "percent":
        attrs = {"long_name": long_name, "units": "percent"}
    elif scale in ("count", "s"):
        attrs = {"long_name": long_name, "units": "1" if scale == "count" else "s"}
    else:
        attrs = {"long_name": long_name, "units": "1", "scaled_by": desc}
    if fn is not None and scales:
        try:
            attrs.update(si_units=si_unit, si_factor=float(fn(scales)))
        except KeyError:
            pass
    return attrs


def snapshot_columns(snaps) -> dict[str, np.ndarray]:
    """Every field of a (time-stacked) Snapshot, or any dataclass/eqx.Module of arrays, as numpy
    (fields that are None, e.g. the electric ones of a flow scene, are left out)."""
    return {
        f.name: np.asarray(getattr(snaps, f.name))
        for f in dataclasses.fields(snaps)
        if getattr(snaps, f.name) is not None
    }


def state_columns(states, have=()) -> dict[str, np.ndarray]:
    """State fields the snapshot does not already carry, as `state_<name>`; a nested module
    (the membrane's `ChargeState`) as `state_<name>_<field>`."""
    out = {}
    for f in dataclasses.fields(states):
        v = getattr(states, f.name)
        if f.name in have or v is None:
            continue
        if dataclasses.is_dataclass(v):
            out.update({f"state_{f.name}_{g.name}": np.asarray(getattr(v, g.name)) for g in dataclasses.fields(v)})
        else:
            out[f"state_{f.name}"] = np.asarray(v)
    return out


def _json_safe(v):
    if isinstance(v, (dict, list, tuple)):
        return json.dumps(v)
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    return v


def _time_variables(
    columns: Mapping[str, np.ndarray], lead: tuple[str, ...], t: np.ndarray, scales, time_unit: str
) -> tuple[dict, int | None]:
    """The variables of per-time `columns` of shape `lead + (time, ...)`: dims by shape (`node`
    where the trailing length is the nodes'), attributes from `VARIABLES`; and the node count."""
    k = len(lead)
    n1 = np.asarray(columns["r"]).shape[k + 1] if "r" in columns else None
    data = {}
    for name, a in columns.items():
        a = np.asarray(a)
        if a.shape[k : k + 1] != t.shape:
            raise ValueError(f"column {name!r}: dimension {k} {a.shape[k : k + 1]} is not time {t.shape}")
        if a.ndim == k + 1:
            dims = (*lead, "time")
        elif a.ndim == k + 2 and a.shape[k + 1] == n1:
            dims = (*lead, "time", "node")
        else:
            dims = (*lead, "time") + tuple(f"{name}_dim{i}" for i in range(k + 1, a.ndim))
        data[name] = (dims, a, var_attrs(name, scales, time_unit))
    return data, n1


def _node_coordinate(n1: int) -> tuple:
    return (
        "node",
        np.pi * np.arange(n1) / (n1 - 1),
        {"long_name": "material coordinate theta = pi j / N of the nodes", "units": "rad"},
    )


def from_columns(
    times, columns: dict[str, np.ndarray], attrs: dict, scales: dict | None = None, time_unit: str = "t_H"
) -> xr.Dataset:
    """Dataset from per-time columns: dims by shape, attributes from `VARIABLES`."""
    t = np.asarray(times, dtype=np.float64)
    data, n1 = _time_variables(columns, (), t, scales, time_unit)
    coords = {"time": ("time", t, var_attrs("time", scales, time_unit))}
    if n1 is not None:
        coords["theta"] = _node_coordinate(n1)
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update({k: _json_safe(v) for k, v in attrs.items()})
    ds.encoding["unlimited_dims"] = {"time"}
    return ds


def to_dataset(
    times,
    snaps,
    attrs: dict,
    *,
    states=None,
    extra: dict | None = None,
    scales: dict | None = None,
    time_unit: str = "t_H",
) -> xr.Dataset:
    """Dataset from time-stacked snapshots (every field, generically), optional states and extra columns.
    Non-finite times (padding) are dropped."""
    keep = np.isfinite(np.asarray(times))
    cols = snapshot_columns(snaps)
    if states is not None:
        cols.update(state_columns(states, have=cols))
    cols.update(extra or {})
    return from_columns(
        np.asarray(times)[keep], {k: np.asarray(v)[keep] for k, v in cols.items()}, attrs, scales, time_unit
    )


def columns(ds: xr.Dataset) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Inverse of `from_columns`: (times, {name: array}) of every time-dependent variable."""
    return ds["time"].values, {str(k): v.values for k, v in ds.data_vars.items() if v.dims[:1] == ("time",)}


def read_state(ds: xr.Dataset, state_cls, index: int = -1):
    """The state at time `index` (default: the last), from `name`, `state_<name>` or
    `state_<name>_<field>` (a membrane `ChargeState`) variables; an optional field absent
    from the file (default None) stays None. Built from device arrays (what the Modules annotate, checked
    in the tests), returned with host (numpy) leaves like every other host copy of a state."""
    import jax
    import jax.numpy as jnp

    from ..electrostatics.charging import ChargeState

    kw = {}
    for f in dataclasses.fields(state_cls):
        for name in (f.name, f"state_{f.name}"):
            if name in ds:
                kw[f.name] = jnp.asarray(ds[name].values[index], dtype=jnp.float64)
                break
        else:
            nested = {g.name: f"state_{f.name}_{g.name}" for g in dataclasses.fields(ChargeState)}
            if all(v in ds for v in nested.values()):
                kw[f.name] = ChargeState(
                    **{k: jnp.asarray(ds[v].values[index], dtype=jnp.float64) for k, v in nested.items()}
                )
            elif f.default is None:
                kw[f.name] = None
            else:
                raise ValueError(f"the result file has no variable {f.name!r} (or state_{f.name}) to resume from")
    return jax.tree.map(np.asarray, state_cls(**kw))


def write(ds: xr.Dataset, path) -> None:
    """Write atomically: a temporary file in the same folder, fsync, then rename over `path`.
    An `OSError` (disk full, permission) names `path`."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        ds.to_netcdf(tmp, engine="h5netcdf", unlimited_dims=["time"])
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        raise OSError(e.errno, f"cannot write the result file ({e.strerror or e})", str(path)) from e
    finally:
        if tmp.exists():
            tmp.unlink()


def load(path, needs: tuple[str, ...] = ()) -> xr.Dataset:
    """Open a result file, load it into memory and close it (so it can be rewritten). A file that
    cannot be read, or lacks one of the per-time variables `needs`, is a `ValueError` naming it."""
    path = Path(path)
    if not path.is_file():
        kind = "a folder" if path.is_dir() else "not a regular file" if path.exists() else "no such result file"
        raise ValueError(f"{path}: {kind}")
    error, hook = None, sys.unraisablehook
    sys.unraisablehook = lambda _: None  # h5netcdf's half-made File warns as it is collected
    try:
        with xr.open_dataset(path, engine="h5netcdf") as ds:
            ds = ds.load()
    except Exception as e:  # whatever a corrupted file makes h5py, h5netcdf or xarray raise
        error = f"{path}: cannot read it as NetCDF-4 ({type(e).__name__}: {' '.join(str(e).split())[:200]})"
    finally:
        if error:
            gc.collect(1)  # its cycles are young
        sys.unraisablehook = hook
    if error:
        raise ValueError(error)
    missing = [v for v in needs if v not in ds or ds[v].dims[:1] != ("time",)]
    if missing or (needs and ds.sizes.get("time", 0) == 0):
        raise ValueError(f"{path}: not a capjax result (no {', '.join(missing) or 'snapshots'})")
    return ds


def scene_of(ds: xr.Dataset) -> dict:
    """The resolved scene stored in a result file's `scene` attribute."""
    try:
        return json.loads(ds.attrs["scene"])
    except (KeyError, TypeError, ValueError):
        raise ValueError("no readable `scene` attribute (not written by capjax?)") from None


def from_case_columns(
    case_coords: Mapping[str, Any],
    times,
    columns: Mapping[str, np.ndarray],
    case_vars: Mapping[str, Any],
    attrs: dict,
    scales: dict | None = None,
    time_unit: str = "t_H",
) -> xr.Dataset:
    """Dataset of a batch of runs (a sweep): `columns` are per-case, per-time arrays `(case, time, ...)`
    (dims by shape as in `from_columns`, `node` where the trailing length is the nodes'),
    `case_vars` per-case arrays `(case,)` and `case_coords` coordinates along `case` (the varied
    parameters), each array or `(array, attributes)`."""
    t = np.asarray(times, dtype=np.float64)
    data, n1 = _time_variables(columns, ("case",), t, scales, time_unit)
    for name, v in case_vars.items():
        values, a = v if isinstance(v, tuple) else (v, var_attrs(name, scales, time_unit))
        data[name] = (("case",), np.asarray(values), dict(a))
    n_case = len(data[next(iter(case_vars))][1]) if case_vars else len(next(iter(columns.values())))
    coords: dict = {
        "case": ("case", np.arange(n_case), {"long_name": "case of the batch (outer product of the varied values)"}),
        "time": ("time", t, var_attrs("time", scales, time_unit)),
    }
    for name, v in case_coords.items():
        values, a = v if isinstance(v, tuple) else (v, {})
        coords[name] = ("case", np.asarray(values), dict(a))
    if n1 is not None:
        coords["theta"] = _node_coordinate(n1)
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update({k: _json_safe(v) for k, v in attrs.items()})
    return ds
