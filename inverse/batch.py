r"""Fit many cells as one batch: `fit_many(observations, scene, ...)`, in this process or on Dask.

Every cell is fitted by `inverse.fit.fit` (Levenberg–Marquardt from the starts, restarts and
the keep-best bookkeeping of `inverse.driver.multistart`), so a cell of a batch gets exactly the
numbers a serial fit of it gives. What makes it a batch:

* **One compile.** The observed points of every cell are padded to one common size, the
  largest `misfit.padded_size` of the batch (padding points carry weight 0: their residual
  and its derivative are exactly 0, `misfit.ObservedPoints`). The compiled solve depends on
  the scene's structure, the free parameters and that size only, so the first cell compiles
  it and every later cell reuses it (`tests/test_batch_fit.py` counts the compiles).
* **Cells one after another, not `jax.vmap`.** A vmapped Levenberg–Marquardt loop runs every
  cell for the slowest cell's iterations, and under `vmap` the `lax.cond` of the steady solve
  (Newton from the warm state, the trajectory only where Newton fails, `inverse.steady`)
  becomes a `select` that runs the trajectory fallback for every cell at every step.
  Measured on 2 cores (`benchmarks/batch_fit.py`, `benchmarks/reports/batch_fit.md`) the loop
  over one compiled solve is the faster one, so it is what `fit_many` does.
* **Isolation.** A cell whose fit raises is recorded with its status and the exception's
  one-line message (`CellStatus`), and the batch goes on: `refused` (a `ValueError`: the input
  or the options of that cell) or `failed` (a numerical or runtime error). Programming errors
  (`TypeError`, ...) are not a cell's fault and propagate.
* **Dask.** With `client` (a `distributed.Client`, `capjax.distributed.client_for`) the cells are
  cut into chunks of `batch_size`, one task each (`capjax.distributed.map_ordered`, with Dask's
  retry of a chunk whose worker died); each worker compiles the solve for its first chunk and
  reuses it for the later ones; the results come back in the cells' order.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
import time
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from . import design_check as _design_check
from . import fit as _fit
from .misfit import padded_size
from .noise import DEFAULT_NOISE
from .observe import Observation
from .problems import AbstractFitProblem
from .result import FitResult

DEFAULT_BATCH_SIZE = 8  # cells per Dask task (and per write of `capjax fit`'s results)
# what a cell's fit may raise without it being a bug: bad input of that cell (ValueError, and
# numpy's LinAlgError, a ValueError) or a numerical/runtime failure (jax's XlaRuntimeError and
# equinox's runtime errors are RuntimeErrors)
_CELL_FAILURES = (RuntimeError, ArithmeticError)


class CellStatus(str, enum.Enum):
    """The outcome of one cell of a batch; its `value` is what the results table writes."""

    converged = "converged"  # the fit converged (`FitResult.success`)
    not_converged = "not_converged"  # the fit ran but did not converge (see the message and warnings)
    refused = "refused"  # the cell's input was refused (a ValueError; the reason is the message)
    failed = "failed"  # the fit raised a numerical or runtime error (its one-line message)


@dataclasses.dataclass
class CellResult:
    """One cell of a batch: where it came from, its status, the fit (None unless it ran), the
    forward check of the fitted shape (if asked for), and every warning of its fit."""

    index: int  # position in the batch
    source: str  # the observation's file ("" for arrays)
    frame: int | None
    time_s: float | None
    status: CellStatus
    message: str  # the fit's message, or the reason it was refused / the error
    result: FitResult | None = None
    check: Any = None  # `design_check.ForwardCheck` of the fitted shape, if asked for
    warnings: list[str] = dataclasses.field(default_factory=list)
    wall_s: float = math.nan

    @property
    def ok(self) -> bool:
        """Whether the cell converged."""
        return self.status is CellStatus.converged

    def summary(self) -> str:
        """One line (the fit's summary after it where the fit ran)."""
        head = f"{self.status.value}"
        if self.result is None:
            return f"{head}: {self.message}"
        return self.result.summary()


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text if isinstance(e, ValueError) else f"{type(e).__name__}: {text}"


def _unique(items) -> list[str]:
    return list(dict.fromkeys(items))


@dataclasses.dataclass(frozen=True)
class _Job:
    """What every cell of a batch shares (sent once with each Dask task)."""

    problem: AbstractFitProblem
    fit_options: dict
    pad_to: int
    check: bool
    cache_dir: str | None = None  # the submitting process's persistent compilation cache folder


def _fit_cell(job: _Job, index: int, obs: Observation, frame: int | None) -> CellResult:
    """Fit one cell; whatever belongs to the cell (refusal, numerical failure) becomes its status."""
    where = {"index": index, "source": obs.source, "frame": frame, "time_s": obs.time_s}
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as during_fit:
        warnings.simplefilter("always")
        try:
            res = _fit.fit(obs, job.problem, pad_to=job.pad_to, **job.fit_options)
        except ValueError as e:
            return CellResult(**where, status=CellStatus.refused, message=_one_line(e), wall_s=time.perf_counter() - t0)
        except _CELL_FAILURES as e:
            return CellResult(**where, status=CellStatus.failed, message=_one_line(e), wall_s=time.perf_counter() - t0)
    # the fit's own warnings are its result's: those of the fits it superseded (a coarser N, held
    # bending's earlier rounds at another radius) describe models it no longer reports
    caught = [w for w in during_fit if not issubclass(w.category, UserWarning)]
    with warnings.catch_warnings(record=True) as during_check:
        warnings.simplefilter("always")
        check = None
        theta = [res.values[k] for k in job.problem.names]
        if job.check and all(math.isfinite(v) for v in theta):
            # the problem the fit ended on: its N (it refines where the data need it: `inverse.resolution`)
            # and a held bending modulus's kappa-hat at the estimate (`job.problem`'s is a placeholder)
            problem = res.problem
            if problem is None:
                problem = job.problem if res.n_nodes == job.problem.n else job.problem.at_resolution(res.n_nodes)
            try:
                check = _design_check.forward_check(problem, theta)
            except (ValueError, *_CELL_FAILURES) as e:
                warnings.warn(f"forward check of the fitted shape failed: {_one_line(e)}", stacklevel=1)
            if check is not None and check.status != "steady_state":
                warnings.warn(
                    f"forward check of the fitted shape: the plain simulation ended as {check.status} at t = "
                    f"{check.t_final:.4g} after {check.num_steps} steps, without a steady state: no forward D",
                    stacklevel=1,
                )
    status = CellStatus.converged if res.success else CellStatus.not_converged
    return CellResult(
        **where,
        status=status,
        message=res.message,
        result=res,
        check=check,
        warnings=_unique([*res.warnings, *(str(w.message) for w in [*caught, *during_check])]),
        wall_s=time.perf_counter() - t0,
    )


def _cache_folder() -> str | None:
    """This process's persistent compilation cache folder (None: off)."""
    import jax

    return jax.config.jax_compilation_cache_dir or None  # pyright: ignore[reportAttributeAccessIssue]


def _use_cache(folder: str | None) -> None:
    """On a worker: use the submitting process's persistent compilation cache folder (`capjax.cache`),
    unless this process has one already; a folder the workers share lets one load what another compiled."""
    if folder and not _cache_folder():
        from capjax.cache import enable_compilation_cache

        try:
            enable_compilation_cache(folder)
        except ValueError as e:  # not writable from this worker: compile without it
            warnings.warn(str(e), stacklevel=2)


def _fit_chunk(job: _Job, chunk: list[tuple[int, Observation, int | None]]) -> list[CellResult]:
    """One Dask task: the cells of a chunk, one after another (one compiled solve per worker)."""
    _use_cache(job.cache_dir)
    return [_fit_cell(job, i, obs, frame) for i, obs, frame in chunk]


def fit_many(
    observations: Sequence[Observation],
    problem: AbstractFitProblem,
    *,
    client: Any = None,
    batch_size: int = DEFAULT_BATCH_SIZE,
    starts: list[dict] | None = None,
    free: tuple[str, ...] | None = None,
    viscosity: float | None = None,
    strain_rate: float | None = None,
    check: bool = False,
    pad_to: int | None = None,
    frames: Sequence[int | None] | None = None,
    on_result: Callable[[CellResult], None] | None = None,
    scale_by_residuals: bool | None = DEFAULT_NOISE.scale_by_residuals,
    correlated_noise: bool | None = DEFAULT_NOISE.correlated_noise,
    **fit_options,
) -> list[CellResult]:
    r"""Fit the steady shape of `problem` to every observation, one `CellResult` per cell, in order.

    Each cell is `inverse.fit.fit(obs, problem, starts=..., free=..., viscosity=...,
    strain_rate=..., pad_to=..., **fit_options)`, so its estimates are those of a serial fit;
    one bad cell never stops the others (see the module).

    **Arguments:**

    - `observations`: the cells (`inverse.observe.Observation`).
    - `problem`: the fit problem shared by all cells (`ExtensionalFlowScene`, `FieldScene`).
    - `client`: a `distributed.Client` (chunks of cells are its tasks), or None: in this process.
    - `batch_size`: cells per task (with `client`); in this process the cells run one by one.
    - `starts`, `free`, `viscosity`, `strain_rate`, `fit_options`: as `inverse.fit.fit`.
    - `scale_by_residuals`, `correlated_noise`: as `inverse.fit.fit`, with its defaults
      (`inverse.noise.DEFAULT_NOISE`: where needed).
    - `check`: also run a plain forward simulation at each estimate
      (`design_check.forward_check`: `fitted_D_forward` and the fitted shape of `capjax fit`).
    - `pad_to`: the common number of observed points (default: the largest
      `misfit.padded_size` of the batch); give it to keep the compile of an earlier batch.
    - `frames`: each cell's frame number in its file, written to its `CellResult` (default None).
    - `on_result(cell)`: called as each cell finishes (with `client`: as its chunk finishes).

    **Returns:** the list of `CellResult`, in the order of `observations`.
    """
    obs = list(observations)
    if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
        raise ValueError(f"batch_size: must be an integer >= 1, got {batch_size!r}")
    if not obs:
        return []
    bad = [i for i, o in enumerate(obs) if not isinstance(o, Observation)]
    if bad:
        raise ValueError(f"observations: item {bad[0]} is a {type(obs[bad[0]]).__name__}, not an Observation")
    size = max(padded_size(o.n_points) for o in obs)
    if pad_to is not None:
        if int(pad_to) < max(o.n_points for o in obs):
            raise ValueError(f"pad_to: {pad_to} is fewer than the {max(o.n_points for o in obs)} points of a cell")
        size = int(pad_to)
    frames = [None] * len(obs) if frames is None else list(frames)
    if len(frames) != len(obs):
        raise ValueError(f"frames: {len(frames)} frame numbers for {len(obs)} observations")
    options = dict(
        starts=starts,
        free=free,
        viscosity=viscosity,
        strain_rate=strain_rate,
        scale_by_residuals=scale_by_residuals,
        correlated_noise=correlated_noise,
        **fit_options,
    )
    job = _Job(problem=problem, fit_options=options, pad_to=size, check=bool(check))
    if client is None:
        out = []
        for i, (o, frame) in enumerate(zip(obs, frames)):
            cell = _fit_cell(job, i, o, frame)
            if on_result is not None:
                on_result(cell)
            out.append(cell)
        return out
    from capjax.distributed import chunked, map_ordered

    job = dataclasses.replace(job, cache_dir=_cache_folder())

    def done(_, cells):
        for cell in cells:
            if on_result is not None:
                on_result(cell)

    chunks = map_ordered(
        functools.partial(_fit_chunk, job),
        chunked([(i, o, f) for i, (o, f) in enumerate(zip(obs, frames))], int(batch_size)),
        client,
        on_done=done,
    )
    return [cell for chunk in chunks for cell in chunk]


def counts(cells: Sequence[CellResult | CellStatus | str]) -> dict[str, int]:
    """How many cells have each status (every `CellStatus` value, 0 included); the items are
    `CellResult`s or their statuses (`CellStatus` or its value, as in a results table)."""
    values = [CellStatus(getattr(c, "status", c)).value for c in cells]
    return {s.value: values.count(s.value) for s in CellStatus}


def summary_line(cells: Sequence[CellResult | CellStatus | str]) -> str:
    """`N cells: a converged, b not converged, c failed (d of them refused)` (items as `counts`)."""
    k = counts(cells)
    bad = k["failed"] + k["refused"]
    line = f"{len(cells)} cells: {k['converged']} converged, {k['not_converged']} not converged, {bad} failed"
    return line + (f" ({k['refused']} of them refused)" if k["refused"] else "")


__all__ = ["DEFAULT_BATCH_SIZE", "CellResult", "CellStatus", "counts", "fit_many", "summary_line"]
