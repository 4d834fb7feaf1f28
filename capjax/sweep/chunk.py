r"""One chunk of cases, the task of a worker, integrated as one vmapped solve (`solve_chunk`).

The batch is integrated segment by segment along the scene's save grid (`run.boundaries`), as
`run.run_scene` does, with one compiled function: `jax.vmap` of `run.integrate_segment` over
(model, state, $t_0$, $t_1$, first step). Each case takes its own adaptive steps: its first step
is its previous segment's mean step (`run.first_step`), and a vmapped `while` loop keeps a finished
case's lanes unchanged, so a case takes the steps that `run_scene` takes for it alone. A case that
stops (steady state, poles merging, non-finite state, step budget: `run.segment_status`) keeps its
status and last good state and is masked from later segments (it is integrated over the empty
interval $[t,t]$, which costs no step). One bad case never stops or corrupts the others.

A short chunk is padded with copies of its last case, so every chunk has the same shape (one
compile); the padding is removed from its `ChunkResult`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence

import jax
import numpy as np

from ..capsule import CapsuleModel, State
from ..integrate.rosenbrock import AbstractRosenbrockW
from ..integrate.status import Status
from ..io import netcdf
from ..run import CompileCounter, boundaries, segment_status
from ..scene import Scene
from .batch import Batch, batch_segment, batch_snapshot, structure_difference
from .vary import Case


@dataclasses.dataclass(frozen=True)
class Chunk:
    """A task: the base scene, its cases (padded to `size` with copies of the last) and the model
    leaves the sweep varies (`varying_leaves`)."""

    scene: Scene
    cases: tuple[Case, ...]
    size: int
    varying: tuple[int, ...]


@dataclasses.dataclass
class ChunkResult:
    """A chunk's outcome as host arrays, along its cases (padding removed)."""

    columns: dict[str, np.ndarray]  # name -> (case, time, ...), NaN after a case stopped
    snapshot_time: np.ndarray  # (case, time)
    status: list[Status]
    t_final: np.ndarray
    num_steps: np.ndarray
    num_evaluations: np.ndarray
    segments: np.ndarray
    compiles: int
    compiles_cached: int
    compile_time_s: float
    wall_time_s: float


def _host(tree):
    return jax.tree.map(np.asarray, tree)


def _first_step(times: list[float], steps: list[int], t0: float, t1: float) -> float:
    """`run.first_step` of one case's record: the previous segment's mean step, else 1e-3 of the segment."""
    if len(times) >= 2 and steps[-1] > 0:
        return min(t1 - t0, (times[-1] - times[-2]) / float(steps[-1]))
    return 1e-3 * (t1 - t0)


def solve_chunk(chunk: Chunk, models: Sequence[CapsuleModel] | None = None, on_segment=None) -> ChunkResult:
    """Integrate one chunk of cases as one vmapped solve (see the module); `models`, if given, are the
    cases' built models (else built here)."""
    wall0 = time.perf_counter()
    todo = list(chunk.cases) + [chunk.cases[-1]] * (chunk.size - len(chunk.cases))
    if models is None:
        models = [c.scene(chunk.scene).build() for c in todo]
    else:
        models = list(models) + [models[-1]] * (chunk.size - len(models))
    for m in models[1:]:
        where = structure_difference(models[0], m)
        if where is not None:
            raise ValueError(f"--vary: the cases' models differ in {where}, so one compiled program cannot serve them")
    batch = Batch.stack(models, chunk.varying)
    b = len(todo)
    scene = chunk.cases[0].scene(chunk.scene)
    grid = boundaries(scene)
    # "auto": one solver for the batch, the stiff one if either end of the chunk is stiff (a sweep over C or N
    # is stiffest at one end)
    base = scene.run.solve_options()
    ends = [base.resolve(m)[0] for m in (models[0], models[-1])]  # the padding repeats the last case
    options = next((o for o in ends if isinstance(o.solver, AbstractRosenbrockW)), ends[0])
    stages = options.stages
    max_steps = scene.run.max_steps
    states: State = jax.tree.map(lambda *a: np.stack([np.asarray(x) for x in a]), *[m.initial_state() for m in models])
    t_now = np.zeros(b)
    active = np.ones(b, bool)
    status: list[Status] = [Status.end_time] * b
    steps, evals, segs = np.zeros(b, np.int64), np.zeros(b, np.int64), np.zeros(b, np.int64)
    rec_t = [[0.0] for _ in range(b)]
    rec_n = [[0] for _ in range(b)]
    cols: dict[str, np.ndarray] = {}
    snap_t = np.full((b, grid.size + 1), np.nan)

    def store(k: int, which: np.ndarray, seg_steps: np.ndarray):
        snap = _host(batch_snapshot(batch.varied, batch.shared, states, t_now))
        row = netcdf.snapshot_columns(snap)
        row.update(netcdf.state_columns(states, have=row))
        row["segment_steps"] = seg_steps.astype(np.float64)
        row["wall_time"] = np.full(b, time.perf_counter() - wall0)
        for name, v in row.items():
            if name not in cols:
                cols[name] = np.full((b, grid.size + 1) + v.shape[1:], np.nan)
            cols[name][which, k] = v[which]
        snap_t[which, k] = t_now[which]

    cc = CompileCounter()
    with cc:
        store(0, np.ones(b, bool), np.zeros(b))
        for k, t1 in enumerate(grid, start=1):
            if not active.any():
                break
            t1s = np.where(active, t1, t_now)
            dt0 = np.array([_first_step(rec_t[i], rec_n[i], t_now[i], t1) if active[i] else 1.0 for i in range(b)])
            seg = _host(
                jax.block_until_ready(batch_segment(batch.varied, batch.shared, states, t_now, t1s, dt0, options))
            )
            appended = np.zeros(b, bool)
            seg_steps = np.zeros(b)
            new_states = jax.tree.map(np.copy, states)
            for i in np.flatnonzero(active):
                one = jax.tree.map(lambda a, i=i: a[i], seg)
                n = int(one.num_steps)
                steps[i] += n
                evals[i] += n * (stages + 1) + 2
                segs[i] += 1
                reason = segment_status(one)
                if reason is None and steps[i] >= max_steps and t1 < grid[-1]:
                    reason = Status.max_steps
                t_seg = float(one.t) if np.isfinite(float(one.t)) else t_now[i]
                finite = all(np.all(np.isfinite(x)) for x in jax.tree.leaves(one.state))
                if finite and t_seg > t_now[i]:
                    for dst, src in zip(jax.tree.leaves(new_states), jax.tree.leaves(one.state)):
                        dst[i] = src
                    t_now[i] = t_seg
                    appended[i] = True
                    seg_steps[i] = n
                    rec_t[i].append(t_seg)
                    rec_n[i].append(n)
                if reason is not None:
                    status[i] = reason
                    active[i] = False
            states = new_states
            if appended.any():
                store(k, appended, seg_steps)
            if on_segment is not None:
                on_segment(k, float(t1))
    n_real = len(chunk.cases)
    return ChunkResult(
        columns={k: v[:n_real] for k, v in cols.items()},
        snapshot_time=snap_t[:n_real],
        status=status[:n_real],
        t_final=t_now[:n_real].copy(),
        num_steps=steps[:n_real],
        num_evaluations=evals[:n_real],
        segments=segs[:n_real],
        compiles=cc.count,
        compiles_cached=cc.cached,
        compile_time_s=cc.seconds,
        wall_time_s=time.perf_counter() - wall0,
    )


def remote_chunk(chunk: Chunk) -> ChunkResult:
    """`solve_chunk` on a Dask worker: the persistent compilation cache on, as in the CLI's process."""
    if not getattr(jax.config, "jax_compilation_cache_dir", None):
        from ..cache import enable_compilation_cache

        try:
            enable_compilation_cache()
        except ValueError:  # an unusable cache folder costs compile time, never the run
            pass
    return solve_chunk(chunk)


__all__ = ["Chunk", "ChunkResult", "remote_chunk", "solve_chunk"]
