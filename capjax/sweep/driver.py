"""The sweep (`sweep`): checks before anything compiles, chunks, one result file.

Chunks (`batch_size`) of cases are tasks of `capjax.distributed.map_ordered`: in this process, or
one per Dask task on `client`'s workers; results are gathered in the cases' order. A short last
chunk is padded with copies of its last case, so every chunk has the same shape (one compile).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from ..integrate.status import Status
from ..io import netcdf
from ..run import boundaries, output_folder
from ..scene import Scene
from .batch import check_cases
from .chunk import Chunk, ChunkResult, remote_chunk, solve_chunk
from .dataset import dataset
from .vary import Case, Vary, cases


def sweep_path(scene: Scene, out) -> Path:
    """The result file of a sweep: `OUT/NAME_sweep.nc`."""
    return Path(out) / f"{scene.name}_sweep.nc"


@dataclasses.dataclass
class SweepResult:
    """A sweep's outcome: the cases, each one's status, the dataset (and where it was written)."""

    cases: list[Case]
    status: list[Status]
    dataset: xr.Dataset
    path: Path | None
    compiles: int
    compiles_cached: int
    wall_time_s: float
    chunks: int

    @property
    def ok(self) -> bool:
        """Every case ended as intended (steady state or end time)."""
        return all(s.ok for s in self.status)

    def final(self, name: str = "deformation") -> np.ndarray:
        """`name` at each case's last snapshot."""
        a = self.dataset[name].values
        last = np.asarray(self.dataset["snapshot_index_final"].values)
        return a[np.arange(a.shape[0]), last]


def _workers(client) -> int:
    try:
        return max(1, len(client.scheduler_info()["workers"]))
    except Exception:  # an unreachable scheduler answers when the tasks are mapped
        return 1


def sweep(
    scene: Scene,
    vary: Sequence[Vary],
    out: str | Path | None = None,
    *,
    overwrite: bool = False,
    progress: bool = False,
    client: Any = None,
    workers: int | None = None,
    scheduler: str | None = None,
    batch_size: int | None = None,
) -> SweepResult:
    """Integrate the outer product of `vary` over `scene` as vmapped batches; write `OUT/NAME_sweep.nc`.

    **Arguments:** `scene`, the base scene; `vary`, the varied parameters (`Vary`); `out`, the output
    folder (None: nothing written), an existing result refused unless `overwrite`; `client`, a
    `distributed.Client` (`capjax.distributed.client_for`) to run the chunks on, None: this process,
    or `workers` (a `LocalCluster` of that many processes) or `scheduler` (an address), started here
    once the input is checked;
    `batch_size`, cases per chunk (default: all in one chunk in this process, ceil(cases / workers)
    with a client).

    **Returns:** the `SweepResult`. Bad input is a `ValueError` naming the parameter, before anything
    compiles; a case that fails numerically has its status and never stops the others."""
    from ..distributed import check_workers, client_for

    if client is not None and (workers is not None or scheduler is not None):
        raise ValueError("sweep: give a client, or workers/scheduler to start one, not both")
    check_workers(workers, scheduler)
    scene.check_fixed_resolution("a sweep")
    todo = cases(scene, vary)
    built, varying = check_cases(scene, todo)
    path = None
    if out is not None:
        path = sweep_path(scene, output_folder(out))
        if path.exists() and not path.is_file():
            raise ValueError(f"{path} is not a file, and the output is written there")
        if path.exists() and not overwrite:
            raise ValueError(f"{path} exists: replace it with --overwrite")
    if batch_size is not None and (isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1):
        raise ValueError(f"--batch-size: must be an integer >= 1, got {batch_size!r}")
    if client is not None:
        return _execute(scene, vary, todo, (built, varying), path, progress, client, batch_size)
    with client_for(workers, scheduler) as c:
        return _execute(scene, vary, todo, (built, varying), path, progress, c, batch_size)


def _execute(scene, vary, todo, checked, path, progress, client, batch_size) -> SweepResult:
    """Run the checked cases in chunks (on `client`, or here), gather them into one dataset, write it."""
    built, varying = checked
    from ..distributed import chunked, map_ordered

    if batch_size is None:
        batch_size = len(todo) if client is None else math.ceil(len(todo) / _workers(client))
    size = min(batch_size, len(todo))
    chunks = [Chunk(scene, tuple(c), size, varying) for c in chunked(todo, size)]
    grid = boundaries(todo[0].scene(scene))
    wall0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm.auto import tqdm

        total = len(chunks) * grid.size if client is None else len(todo)
        bar = tqdm(total=total, desc=f"{scene.name} sweep", unit="segment" if client is None else "case")

    def local(ch: Chunk) -> ChunkResult:
        models = [built[c] for c in ch.cases] if all(c in built for c in ch.cases) else None
        seen = [0]

        def tick(k, t):
            if bar is not None:
                bar.update(k - seen[0])
                seen[0] = k

        res = solve_chunk(ch, models, on_segment=tick)
        if bar is not None:
            bar.update(grid.size - seen[0])
        return res

    def done(i: int, r: ChunkResult) -> None:
        if bar is not None and client is not None:
            bar.update(len(r.status))

    try:
        results = map_ordered(local if client is None else remote_chunk, chunks, client, on_done=done)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - wall0
    ds = dataset(scene, todo, vary, results, grid, wall, size, 0 if client is None else _workers(client))
    if path is not None:
        netcdf.write(ds, path)
    return SweepResult(
        cases=todo,
        status=[s for r in results for s in r.status],
        dataset=ds,
        path=path,
        compiles=sum(r.compiles for r in results),
        compiles_cached=sum(r.compiles_cached for r in results),
        wall_time_s=wall,
        chunks=len(chunks),
    )


__all__ = ["SweepResult", "sweep", "sweep_path"]
