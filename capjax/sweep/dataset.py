"""The sweep's result as one `xarray.Dataset`, gathered from its chunks' results.

The result (`SweepResult.dataset`, written as `OUT/NAME_sweep.nc`) has dims `case`, `time` (the
save grid, from 0) and `node`; the varied parameters are coordinates along `case`
(`coordinate_names`); see `docs/guide/sweep.md` for the layout.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import xarray as xr

from .. import __version__
from ..io import netcdf
from .chunk import ChunkResult
from .vary import Case, resolve_name


def coordinate_names(todo: Sequence[Case]) -> dict[str, str]:
    """Full name -> the coordinate's name in the dataset: the bare key, or `table_key` where two
    varied parameters share a key."""
    fulls = [f for f, _ in todo[0].values]
    keys = [f.split(".")[1] for f in fulls]
    return {f: k if keys.count(k) == 1 else f.replace(".", "_") for f, k in zip(fulls, keys)}


def dataset(scene, todo, vary, results: list[ChunkResult], grid, wall, size, workers: int) -> xr.Dataset:
    """The sweep's dataset from its chunks' `results` (in the cases' order); `workers`: the client's
    worker count (0: in this process)."""
    cols = {k: np.concatenate([r.columns[k] for r in results]) for k in results[0].columns}
    snap_t = np.concatenate([r.snapshot_time for r in results])
    status = [s for r in results for s in r.status]
    last = np.array([int(np.flatnonzero(np.isfinite(row))[-1]) for row in snap_t])
    names = coordinate_names(todo)
    coords = {
        names[f]: (np.asarray([dict(c.values)[f] for c in todo]), {"long_name": f"varied parameter {f}"}) for f in names
    }
    count = {"units": "1"}
    case_vars = {
        "status": (np.asarray([s.value for s in status], dtype=object), {"long_name": "how the case ended"}),
        "diagnosis": (np.asarray([s.message for s in status], dtype=object), {"long_name": "the status' message"}),
        "t_final": (np.concatenate([r.t_final for r in results]), {"long_name": "time the case reached"}),
        "snapshot_index_final": (last, {"long_name": "index along time of the case's last snapshot", **count}),
        "num_steps": (np.concatenate([r.num_steps for r in results]), {"long_name": "solver steps", **count}),
        "num_vector_field_evaluations": (
            np.concatenate([r.num_evaluations for r in results]),
            {"long_name": "vector-field evaluations (nominal, as capjax run counts them)", **count},
        ),
        "segments": (np.concatenate([r.segments for r in results]), {"long_name": "segments integrated", **count}),
        "chunk": (
            np.concatenate([np.full(len(r.status), i) for i, r in enumerate(results)]),
            {"long_name": "the chunk (task) that integrated the case", **count},
        ),
    }
    cols["snapshot_time"] = snap_t
    attrs = {
        "capjax_version": __version__,
        "scene": scene.to_json(),
        "sweep": {f"{t}.{k}": list(v.values) for v in vary for t, k in [resolve_name(v.name)]},
        "time_unit": scene.time_unit,
        "status": "ok" if all(s.ok for s in status) else "some_failed",
        "cases": len(todo),
        "cases_failed": sum(not s.ok for s in status),
        "chunks": len(results),
        "batch_size": size,
        "workers": workers,
        "compiles": sum(r.compiles for r in results),
        "compiles_from_cache": sum(r.compiles_cached for r in results),
        "compiles_per_chunk": [r.compiles for r in results],
        "compile_time_s": sum(r.compile_time_s for r in results),
        "compiles_note": "XLA compilations summed over the chunks (each worker compiles the batch once per process)",
        "wall_time_s": wall,
        "wall_time_per_case_s": wall / len(todo),
        "rtol": scene.run.rtol,
        "atol": scene.run.atol,
        "layout": "time is the save grid; a case that stopped holds its last snapshot at its stop time "
        "(snapshot_time) and NaN after it; per-case status, diagnosis, t_final and steps along case",
    }
    scales = None if scene.physical is None else dict(scene.physical.scales)
    return netcdf.from_case_columns(
        coords, np.concatenate([[0.0], grid]), cols, case_vars, attrs, scales, scene.time_unit
    )


__all__ = ["coordinate_names", "dataset"]
