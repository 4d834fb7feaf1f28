"""Parameter sweeps: a batch of scenes that differ in some parameters, integrated as one vmapped solve.

A sweep is a base `Scene` and one or more `Vary(name, values)`; the cases are the outer product
of the values (the first `Vary` varies slowest), all compiled as one program. Modules (each
docstring has its part of the method):

- `vary`: the varied parameters and the cases (`Vary`, `resolve_name`, `Case`, `cases`);
- `batch`: one model pytree with the varied leaves stacked along a `case` axis, its vmapped
  programs, and the check that one program serves every case (`Batch`, `structure_difference`,
  `varying_leaves`, `batch_segment`, `batch_snapshot`, `check_cases`);
- `chunk`: one chunk of cases integrated segment by segment, a failed case masked from the rest
  (`Chunk`, `ChunkResult`, `solve_chunk`);
- `driver`: the sweep, its chunks in this process or on Dask workers (`sweep`, `SweepResult`,
  `sweep_path`);
- `dataset`: the result file's layout (`coordinate_names`).

The result (`SweepResult.dataset`, written as `OUT/NAME_sweep.nc`) has dims `case`, `time` (the
save grid, from 0) and `node`; see `docs/guide/sweep.md` for the layout.
"""

from .batch import Batch as Batch
from .batch import batch_segment as batch_segment
from .batch import batch_snapshot as batch_snapshot
from .batch import check_cases as check_cases
from .batch import structure_difference as structure_difference
from .batch import varying_leaves as varying_leaves
from .chunk import Chunk as Chunk
from .chunk import ChunkResult as ChunkResult
from .chunk import solve_chunk as solve_chunk
from .dataset import coordinate_names as coordinate_names
from .driver import SweepResult as SweepResult
from .driver import sweep as sweep
from .driver import sweep_path as sweep_path
from .vary import MAX_CASES as MAX_CASES
from .vary import VARIABLE_TABLES as VARIABLE_TABLES
from .vary import Case as Case
from .vary import Vary as Vary
from .vary import cases as cases
from .vary import resolve_name as resolve_name

__all__ = [
    "Batch",
    "Case",
    "Chunk",
    "ChunkResult",
    "SweepResult",
    "Vary",
    "batch_segment",
    "batch_snapshot",
    "cases",
    "check_cases",
    "coordinate_names",
    "resolve_name",
    "solve_chunk",
    "structure_difference",
    "sweep",
    "sweep_path",
    "varying_leaves",
]
