r"""Run a scene in segments, writing the result file as the run goes.

The time axis is cut at the save times, $0<t_1<\dots<t_K=t_{end}$. Each segment
$[t_{k-1},t_k]$ is one call of a single compiled function `integrate_segment`
(model, state, $t_0$, $t_1$ and the first step are traced inputs, so it compiles
once for any number of segments), followed by one compiled `snapshot` of the
end state. After a segment the whole result is rewritten atomically
(`io.netcdf.write`: temporary file + rename), so the file on disk is always
complete and readable. A write costs ~0.2 s whatever the size (HDF5 metadata),
so writes are spaced to keep them below `io_fraction` (10 %) of the wall time:
a hard kill loses at most that much work; a numerical failure, an exception or
Ctrl-C loses nothing (the file is written on the way out). The events (steady
state, poles merging, mesh tangling, non-finite state) and the step budget stop
the run with their named diagnosis, as in `simulate`.

A segment's result is a pure function of (state, $t_0$, $t_1$, first step), and
the first step is the previous segment's mean step, computed from what the file
stores (times, steps per segment). `resume` reads the last state from an
existing file and carries on along the same save grid: the resumed run takes
exactly the steps the uninterrupted run takes.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import xarray as xr

from . import __version__
from .cache import EXPORT_LOAD_SPAN, EXPORT_LOADED, EXPORT_STORED, StoredFunction
from .capsule import CapsuleModel, State, resample_state
from .diagnostics import snapshot
from .integrate import floor as floor_test
from .integrate.accuracy import RESOLUTION_STOPS, AccuracyTarget
from .integrate.floor import SteadyFloor
from .integrate.options import SolveOptions
from .integrate.solve import Trajectory, solve_with_events
from .integrate.status import Status, stack_mask
from .io import check_writable, netcdf
from .scene import RESUMABLE_CHANGES, Scene

COMPILES_NOTE = (
    "compiles, compile_time_s and its parts (trace, lower, XLA) count all of this session's run_scene, "
    "the model's build included: with nothing cached, the eager operations of the model build, the "
    "snapshot and the segment function (traced into stored exports), and two scalar operations diffrax "
    "evaluates while tracing (one of them, a bool conversion, is also the status decode's); with the "
    "stored exports and the compilation cache warm, no tracing of the solve, all of them loaded from the "
    "cache, less the scalar op only tracing needed; none after the first segment"
)


class Segment(eqx.Module):
    """One segment's outcome: the end state and time, why it stopped, and its cost."""

    state: State
    t: jax.Array
    event_mask: jax.Array
    result: diffrax.RESULTS
    num_steps: jax.Array


def integrate_segment(model: CapsuleModel, state: State, t0, t1, dt0, options: SolveOptions) -> Segment:
    """Integrate from `state` at `t0` to `t1` (or the first event), first trying the step
    `dt0` (an adaptive solver; a fixed-step one steps by `options.dt0`). Jit it with the options
    static and `t0, t1, dt0` as arrays: one compile serves every segment."""
    sol = solve_with_events(
        model, state, t0, t1, dt0 if options.adaptive else options.dt0, diffrax.SaveAt(t1=True), options
    )
    # SaveAt(t1=True) saves the end state and diffrax.Event gives a mask: neither is None
    assert sol.ts is not None and sol.ys is not None and sol.event_mask is not None
    final = jax.tree.map(lambda a: a[-1], sol.ys)
    return Segment(
        state=final,
        t=sol.ts[-1],
        event_mask=stack_mask(sol.event_mask),
        result=sol.result,
        num_steps=sol.stats["num_steps"],
    )


# the two programs of a run, exported once and stored beside the compilation cache: a later
# process loads them instead of tracing diffrax's solve (`capjax.cache.StoredFunction`)
_integrate_segment = StoredFunction(integrate_segment, "capjax.run.integrate_segment")
_snapshot = StoredFunction(snapshot, "capjax.run.snapshot")


def segment_status(seg: Segment) -> Status | None:
    """The stopping reason of a segment, or None if it reached its end time normally."""
    return Status.decode(seg.event_mask, seg.result, finished=False)


def first_step(rec: "_Record", t0: float, t1: float) -> float:
    """The step a segment tries first: the previous segment's mean step, computed from the
    record (times and `segment_steps`), so that a resumed run finds the same value; the first
    segment starts at 1e-3 of its length and the controller grows it."""
    if len(rec.times) >= 2 and rec.cols["segment_steps"][-1] > 0:
        return min(t1 - t0, (rec.times[-1] - rec.times[-2]) / float(rec.cols["segment_steps"][-1]))
    return 1e-3 * (t1 - t0)


def boundaries(scene: Scene) -> np.ndarray:
    """Segment ends: the save times, then t_end if it is not one of them."""
    ts = scene.run.save_times()
    if ts.size == 0 or not math.isclose(ts[-1], scene.run.t_end, rel_tol=1e-12, abs_tol=1e-12):
        ts = np.append(ts, scene.run.t_end)
    return ts


def _union(spans: list[tuple[float, float]]) -> float:
    """Total length of a union of intervals (nested traces are counted once)."""
    total, end = 0.0, -math.inf
    for a, b in sorted(spans):
        if b > end:
            total += b - max(a, end)
            end = b
    return total


class CompileCounter:
    """Counts XLA compilations while active and times everything a compile costs, via
    jax.monitoring's time spans: tracing Python to a jaxpr or loading a stored export instead
    (`trace_s`, `capjax.cache.StoredFunction`), lowering to StableHLO (`lower_s`), XLA's compile
    or the persistent cache's load (`xla_s`). Nested spans (a jit traced inside another's
    trace) count once; `seconds` is the union of them all. `cached` of the `count`
    compiles were loaded from the persistent compilation cache; `exports_loaded` programs were
    read from stored exports (not traced), `exports_stored` written."""

    TRACE = "/jax/core/compile/jaxpr_trace_duration"
    LOWER = "/jax/core/compile/jaxpr_to_mlir_module_duration"
    EVENT = XLA = "/jax/core/compile/backend_compile_duration"
    CACHE_HIT = "/jax/compilation_cache/cache_hits"
    # loading a stored export stands in for tracing: counted with it
    _PARTS = {TRACE: "trace", LOWER: "lower", XLA: "xla", EXPORT_LOAD_SPAN: "trace"}

    def __init__(self):
        self.count = 0
        self.cached = 0
        self.exports_loaded = 0
        self.exports_stored = 0
        self.spans: dict[str, list[tuple[float, float]]] = {part: [] for part in self._PARTS.values()}

    def _span(self, event: str, start_time: float, end_time: float, **kw: str | int) -> None:
        part = self._PARTS.get(event)
        if part is not None:
            self.spans[part].append((start_time, end_time))
        if event == self.XLA:
            self.count += 1

    def _event(self, event, **kw):
        if event == self.CACHE_HIT:
            self.cached += 1
        elif event == EXPORT_LOADED:
            self.exports_loaded += 1
        elif event == EXPORT_STORED:
            self.exports_stored += 1

    @property
    def trace_s(self) -> float:
        return _union(self.spans["trace"])

    @property
    def lower_s(self) -> float:
        return _union(self.spans["lower"])

    @property
    def xla_s(self) -> float:
        return _union(self.spans["xla"])

    @property
    def seconds(self) -> float:
        """Trace + lower + XLA, overlaps counted once."""
        return _union([s for spans in self.spans.values() for s in spans])

    def summary(self) -> str:
        """`12.3 s (trace 9.1, lower 0.8, XLA 2.4; 2 of 4 from the cache, 2 exports loaded)`."""
        loaded = f", {self.exports_loaded} stored exports loaded" if self.exports_loaded else ""
        return (
            f"{self.seconds:.1f} s (trace {self.trace_s:.1f}, lower {self.lower_s:.1f}, XLA {self.xla_s:.1f}; "
            f"{self.cached} of {self.count} from the cache{loaded})"
        )

    def __enter__(self):
        jax.monitoring.register_event_time_span_listener(self._span)
        jax.monitoring.register_event_listener(self._event)
        return self

    def __exit__(self, *exc):
        jax.monitoring.unregister_event_time_span_listener(self._span)
        jax.monitoring.unregister_event_listener(self._event)
        return False


def scene_time_unit(attrs) -> str:
    """The run's time unit ("t_e" for a membrane charge state, else "t_H")."""
    return attrs.get("time_unit", "t_H")


class _Record:
    """The result so far, as per-time columns; becomes the dataset on every write."""

    def __init__(self, times=None, cols=None):
        self.times = [] if times is None else list(times)
        self.cols = {} if cols is None else {k: list(v) for k, v in cols.items()}

    def append(self, t: float, snap, state, **extra):
        row = netcdf.snapshot_columns(snap)
        row.update(netcdf.state_columns(state, have=row))
        row.update({k: np.asarray(v) for k, v in extra.items()})
        if self.cols and set(row) != set(self.cols):
            raise ValueError(f"the result file's variables {sorted(self.cols)} differ from this run's {sorted(row)}")
        self.times.append(float(t))
        for k, v in row.items():
            self.cols.setdefault(k, []).append(v)

    def column(self, name):
        return np.asarray(self.cols[name])

    def dataset(self, attrs, scales):
        return netcdf.from_columns(
            np.asarray(self.times),
            {k: np.stack(v) for k, v in self.cols.items()},
            attrs,
            scales,
            scene_time_unit(attrs),
        )


@dataclasses.dataclass
class RunResult:
    status: Status
    diagnosis: str
    dataset: xr.Dataset
    path: Path | None
    state_final: State
    t_final: float
    segments: int  # segments integrated in this session
    compiles: int  # XLA compilations during this session's run_scene (the model's build included)
    compiles_after_first_segment: int
    wall_time_s: float  # run_scene's wall time (model build and output included), every session of a resumed run
    compile_time_s: float = 0.0  # trace (or load stored exports) + lower + XLA: `CompileCounter.seconds`
    compiles_cached: int = 0  # of `compiles`, loaded from the persistent compilation cache
    trace_time_s: float = 0.0
    lower_time_s: float = 0.0
    xla_time_s: float = 0.0
    exports_loaded: int = 0  # programs loaded from stored exports instead of traced
    run_time_s: float = 0.0  # this session's wall time less its compile time: integrating, diagnosing, writing
    steady_floor: SteadyFloor | None = None  # the floor of the steady test at the end time (`integrate.floor`)
    steady_tol: float | None = None

    def compile_summary(self) -> str:
        """`compile 12.3 s (trace 9.1, lower 0.8, XLA 2.4; 2 of 4 from the cache), run 1.4 s`."""
        loaded = f", {self.exports_loaded} stored exports loaded" if self.exports_loaded else ""
        return (
            f"compile {self.compile_time_s:.1f} s (trace {self.trace_time_s:.1f}, lower {self.lower_time_s:.1f}, "
            f"XLA {self.xla_time_s:.1f}; {self.compiles_cached} of {self.compiles} from the cache{loaded}), "
            f"run {self.run_time_s:.1f} s"
        )

    @property
    def ok(self) -> bool:
        return self.status.ok

    @property
    def trajectory(self) -> Trajectory:
        """The saved snapshots as a `Trajectory` (ts, states, final state, stopping reason)."""
        ds = self.dataset
        states = State(r=jnp.asarray(ds["r"].values), y=jnp.asarray(ds["y"].values))
        steps = int(ds.attrs["num_steps"])
        return Trajectory(
            ts=jnp.asarray(ds["time"].values),
            states=states,
            t_final=jnp.asarray(self.t_final),
            state_final=self.state_final,
            event_mask=jnp.asarray(self.status.event_mask()),
            # equinox's Enumeration reads as enum.Enum to pyright: members inherited from optimistix's RESULTS
            result=self.status.diffrax_result(),  # pyright: ignore[reportArgumentType]
            num_steps=jnp.asarray(steps),
            num_evaluations=jnp.asarray(int(ds.attrs["num_vector_field_evaluations"])),
            floor=self.steady_floor,
            steady_tol=self.steady_tol,
        )


def output_path(scene: Scene, out) -> Path:
    return Path(out) / f"{scene.name}.nc"


def output_folder(out) -> Path:
    """The folder `out`, made if missing; a `ValueError` naming `--out` if files cannot be written there."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out: {out} is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"--out: cannot make the folder {out} ({e.strerror or e})") from None
    check_writable(out, "--out")
    return out


def check_resumable(scene: Scene, ds) -> tuple[State, float, Status]:
    """Validate that `ds` (a capjax result) can be continued with `scene`; return (state, t, status)."""
    try:
        stored = Scene.from_resolved(netcdf.scene_of(ds))
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"--resume: cannot read the scene of the result file: {e}") from None
    try:
        status = Status(str(ds.attrs.get("status", Status.running)))
    except ValueError:
        raise ValueError(f"--resume: the result file's status {ds.attrs['status']!r} is not a capjax status") from None
    diff = scene.differences(stored, ignore=RESUMABLE_CHANGES)
    if diff:
        raise ValueError(
            f"--resume: the scene differs from the one in the result file in {', '.join(diff)} "
            f"(only {', '.join(RESUMABLE_CHANGES)} may change); run without --resume to start afresh"
        )
    state = netcdf.read_state(ds, State)
    if not (np.all(np.isfinite(state.r)) and np.all(np.isfinite(state.y))):
        raise ValueError("--resume: the last stored state is not finite")
    return state, float(ds["time"].values[-1]), status


def _counters(ds) -> tuple[float, int, int, int]:
    """A stored run's wall time, steps, evaluations and segments, which a resumed run adds to."""
    a = ds.attrs
    try:
        return (
            float(a.get("wall_time_s", 0.0)),
            int(a.get("num_steps", 0)),
            int(a.get("num_vector_field_evaluations", 0)),
            int(a.get("segments", 0)),
        )
    except (TypeError, ValueError) as e:
        raise ValueError(f"--resume: the result file's counters are not numbers ({e})") from None


def run_scene(
    scene: Scene,
    out: str | Path | None = None,
    *,
    progress: bool = False,
    resume: bool = False,
    on_segment: Callable[[int, float], None] | None = None,
    write_every_s: float = 0.0,
    io_fraction: float = 0.1,
) -> RunResult:
    """Integrate `scene` segment by segment, writing `out/NAME.nc` as it goes.

    The file is rewritten after a segment once `write_every_s` seconds and
    `1/io_fraction` times the last write's duration have passed since the last
    write (a write costs ~0.2 s, mostly HDF5 metadata, whatever the size): the
    output stays below ~`io_fraction` of the wall time, and a hard kill loses at
    most that much work. It is always written at the start, at the end, on a
    failure and on an exception; `io_fraction=math.inf` writes after every segment.

    `resume=True` continues from the last state in `out/NAME.nc`. `on_segment(k, t)` is
    called after segment k (1-based) is recorded: a progress hook, and the tests' way to
    interrupt a run. An exception (or Ctrl-C) marks the file `interrupted` and re-raises.

    An existing `out/NAME.nc`, without `resume`, is replaced once the first segment is integrated:
    a run that fails before that leaves it as it was (`capjax run` refuses it without `--overwrite`).

    `wall_time_s` is the whole call's (model build and output included), `compile_time_s` what
    tracing, lowering and compiling took of it (`CompileCounter`), `run_time_s` the rest."""
    with CompileCounter() as cc:
        return _run_scene(
            scene,
            out,
            cc,
            time.perf_counter(),
            progress=progress,
            resume=resume,
            on_segment=on_segment,
            write_every_s=write_every_s,
            io_fraction=io_fraction,
        )


def _run_scene(
    scene: Scene,
    out: str | Path | None,
    cc: CompileCounter,
    wall0: float,
    *,
    progress: bool,
    resume: bool,
    on_segment: Callable[[int, float], None] | None,
    write_every_s: float,
    io_fraction: float,
) -> RunResult:
    path = None if out is None else output_path(scene, out if resume else output_folder(out))
    replacing = path is not None and path.exists() and not resume
    times = boundaries(scene)
    target = scene.run.accuracy_target()
    resolution = _Resolution(scene, target)
    prev_wall, prev_steps, prev_evals, prev_segments = 0.0, 0, 0, 0
    t_start = 0.0
    if resume:
        if path is None:
            raise ValueError("--resume needs the output folder of the run to continue")
        old = netcdf.load(path, needs=("r", "y"))
        check_writable(path.parent, "--out")
        state, t_start, old_status = check_resumable(scene, old)
        prev_wall, prev_steps, prev_evals, prev_segments = _counters(old)
        rec = _Record(*netcdf.columns(old))
        resolution.resumed(old.attrs)
        model = resolution.model(state.r.shape[-1] - 1)
        finished = old_status not in (
            Status.running,
            Status.interrupted,
            Status.end_time,
            Status.steady_at_floor,
            Status.max_steps,
        )
        if (
            finished
            or t_start >= scene.run.t_end * (1 - 1e-12)
            or (old_status == "max_steps" and prev_steps >= scene.run.max_steps)
        ):
            told = str(old.attrs.get("diagnosis", old_status.message))
            return RunResult(old_status, told, old, path, state, t_start, 0, 0, 0, prev_wall)
        todo = times[times > t_start * (1 + 1e-12) + 1e-12]
    else:
        model = resolution.model(resolution.start())
        state = model.initial_state()
        rec = None
        todo = times
    scales = None if scene.physical is None else dict(scene.physical.scales)
    # "auto": the solver from the stiffness at the rest shape (the same choice when a run is resumed)
    options, stiffness = resolution.options.resolve(model)
    stages = options.stages

    status, steps, evals, k = Status.running, prev_steps, prev_evals, 0
    floor, diagnosis = None, None  # the floor of the steady test, measured at the end time
    wall = lambda: prev_wall + time.perf_counter() - wall0  # noqa: E731
    t_now = t_start
    last_write, write_cost = -math.inf, 0.0
    bar = _progress_bar(scene, t_start) if progress else None
    first_seg_compiles = 0

    def attrs():
        assert rec is not None  # called only once the record exists
        tail = rec.column("spectral_tail")[-1] if rec.times else float("nan")
        return {
            "capjax_version": __version__,
            "scene": scene.to_json(),
            "time_unit": scene.time_unit,
            "status": status.value,
            "diagnosis": status.message if diagnosis is None else diagnosis,
            **({} if floor is None else floor.attrs()),
            "t_final": t_now,
            "solver": options.solver_name,
            **({} if stiffness is None else {"stiffness_spectral_radius": stiffness}),
            "num_steps": steps,
            "num_vector_field_evaluations": evals,
            "evaluations_note": f"nominal: ({stages} stages + 1 steady-state check) per step, +2 per segment "
            "(first stage and event check at the segment start)",
            "segments": prev_segments + k,
            "compiles": cc.count,
            "compile_time_s": cc.seconds,
            "compile_trace_s": cc.trace_s,
            "compile_lower_s": cc.lower_s,
            "compile_xla_s": cc.xla_s,
            "compiles_from_cache": cc.cached,
            "exports_loaded": cc.exports_loaded,
            "run_time_s": wall() - prev_wall - cc.seconds,
            "compiles_note": COMPILES_NOTE,
            "wall_time_s": wall(),
            "error_estimate_spectral_tail": float(tail),
            "rtol": options.rtol,
            "atol": options.atol,
            **resolution.attrs(rec, model.n),
            "output_design": "rewritten atomically (temporary file + rename) after segments, keeping output "
            f"below {io_fraction:.0%} of the wall time; resume with `capjax run SCENE --out DIR --resume`",
        }

    def flush(force=False):
        nonlocal last_write, write_cost
        since = time.perf_counter() - last_write
        if (
            path is None
            or (replacing and k == 0)
            or (not force and since < max(write_every_s, write_cost / io_fraction))
        ):
            return
        assert rec is not None  # flushed only once the record exists
        t = time.perf_counter()
        netcdf.write(rec.dataset(attrs(), scales), path)
        last_write = time.perf_counter()
        write_cost = last_write - t

    try:
        if rec is None:
            snap0 = _snapshot(model, state, _scalar(0.0))
            rec = _Record()
            rec.append(0.0, _host(snap0), _host(state), segment_steps=0, wall_time=wall(), **resolution.column(model))
            flush(force=True)
        for t1 in todo:
            while True:
                dt0 = first_step(rec, t_now, t1)
                seg = jax.block_until_ready(
                    _integrate_segment(model, state, _scalar(t_now), _scalar(t1), _scalar(dt0), options)
                )
                k += 1
                n = int(seg.num_steps)
                steps += n
                evals += n * (stages + 1) + 2
                reason = segment_status(seg)
                if reason is None and steps >= scene.run.max_steps and t1 < times[-1]:
                    reason = Status.max_steps
                new = _host(seg.state)
                t_seg = float(seg.t) if np.isfinite(float(seg.t)) else t_now
                moved = np.all(np.isfinite(new.r)) and np.all(np.isfinite(new.y)) and t_seg > t_now
                snap = _host(_snapshot(model, new, _scalar(t_seg))) if moved else None
                finer = resolution.refine(model, rec, reason, snap, t_now, t_seg, n)
                if finer is None:
                    break
                # the segment again from its start, on the finer mesh (its steps stay counted)
                model = resolution.model(finer)
                state = resample_state(state, finer)
                rec = resample_record(rec, model)
                options, stiffness = resolution.options.resolve(model)
                stages = options.stages
            if moved:
                assert snap is not None  # computed for every state that moved
                state, t_now = new, t_seg
                rec.append(t_now, snap, state, segment_steps=n, wall_time=wall(), **resolution.column(model))
            if k == 1:
                first_seg_compiles = cc.count
            if bar is not None:
                bar.update(t_now - bar.n)
                bar.set_postfix_str(f"D={rec.column('deformation')[-1]:.4f} steps={steps}")
            if reason is not None:
                status = reason
                break
            flush()
            if on_segment is not None:
                on_segment(k, t_now)
        else:
            status = Status.end_time
            floor = end_floor(model, rec, options)
            if floor is not None and options.steady_tol is not None and floor.reached(options.steady_tol):
                status, diagnosis = Status.steady_at_floor, floor.message(options.steady_tol)
        diagnosis = resolution.diagnosis(status.message if diagnosis is None else diagnosis)
    except BaseException:
        status = Status.interrupted
        raise
    finally:
        if bar is not None:
            bar.close()
        if rec is not None and rec.times:
            flush(force=True)
    assert rec is not None  # made before the first segment (or loaded on resume)
    ds = rec.dataset(attrs(), scales)
    return RunResult(
        status,
        status.message if diagnosis is None else diagnosis,
        ds,
        path,
        state,
        t_now,
        k,
        cc.count,
        cc.count - first_seg_compiles if k else 0,
        wall(),
        cc.seconds,
        cc.cached,
        cc.trace_s,
        cc.lower_s,
        cc.xla_s,
        cc.exports_loaded,
        wall() - prev_wall - cc.seconds,
        steady_floor=floor,
        steady_tol=options.steady_tol,
    )


class _Resolution:
    """The run's $N$: `shape.n`, or chosen and refined for `run.accuracy` (`integrate.accuracy`), with
    the record of its refinements."""

    def __init__(self, scene: Scene, target: AccuracyTarget | None):
        self.scene, self.target = scene, target
        options = scene.run.solve_options()
        self.options = options if target is None else target.tolerances(options)
        self.refinements: list[dict] = []
        self.steps_discarded = 0
        self.missed: str | None = None  # why the target was not reached at run.max_n

    def model(self, n: int) -> CapsuleModel:
        return (self.scene if n == self.scene.shape.n else self.scene.replace(shape={"n": n})).build()

    def start(self) -> int:
        if self.target is None:
            return self.scene.shape.n
        return self.target.start(lambda n: self.scene.replace(shape={"n": n}).shape.rest_shape())

    def column(self, model: CapsuleModel) -> dict:
        """The per-snapshot `resolution` column of an accuracy-driven run."""
        return {} if self.target is None else {"resolution": model.n}

    def refine(self, model: CapsuleModel, rec: "_Record", reason: Status | None, snap, t0, t1, steps) -> int | None:
        """The finer $N$ to integrate the segment [t0, t1] again at, or None to keep it: a segment
        is redone when it stopped on a resolution failure or its end state misses the target."""
        if self.target is None:
            return None
        tail = math.nan
        if snap is None or reason in RESOLUTION_STOPS:
            why = f"the segment stopped: {reason or Status.nonfinite_state}"
        else:
            tail = float(snap.spectral_tail)
            change = float(snap.volume_drift) - float(rec.column("volume_drift")[-1])
            why = self.target.exceeded(tail, change, t1 - t0, self.scene.run.t_end)
        if why is None:
            return None
        finer = self.target.refined(model.n, tail)
        if finer is None:
            self.missed = self.missed or f"{why} at t = {t1:.4g} with N = {model.n} (run.max_n)"
            return None
        self.refinements.append({"t": float(t0), "from_n": model.n, "n": finer, "reason": why})
        self.steps_discarded += steps
        return finer

    def resumed(self, attrs) -> None:
        """Carry on the refinement record of a resumed run."""
        if self.target is not None and "refinements" in attrs:
            self.refinements = json.loads(attrs["refinements"])
            self.steps_discarded = int(attrs.get("steps_discarded", 0))

    def attrs(self, rec: "_Record", n: int) -> dict:
        if self.target is None:
            return {}
        estimate = self.target.estimate(rec.column("spectral_tail"), float(rec.column("volume_drift")[-1]))
        return {
            **self.target.attrs(),
            "accuracy_estimate": estimate,
            "accuracy_reached": int(estimate <= self.target.accuracy and self.missed is None),
            "accuracy_note": "estimate: the largest spectral tail of the snapshots (each at the N it was "
            "integrated at) or a third of the volume drift (integrate.accuracy)",
            "resolution_final": n,
            "refinements": json.dumps(self.refinements),
            "steps_discarded": self.steps_discarded,
        }

    def diagnosis(self, text: str) -> str:
        if self.missed is None or self.target is None:
            return text
        return f"{text}; the accuracy {self.target.accuracy:g} was not reached: {self.missed}"


def resample_record(rec: "_Record", model: CapsuleModel) -> "_Record":
    """The record with every stored state on `model`'s $N$ (`capsule.resample_state`) and its snapshot
    there; the spectral tail and the columns that are not the snapshot's keep the values they had."""
    cols = {k: np.stack(v) for k, v in rec.cols.items()}
    ds = netcdf.from_columns(np.asarray(rec.times), cols, {})
    out = _Record()
    for i, t in enumerate(rec.times):
        state = _host(resample_state(netcdf.read_state(ds, State, i), model.n))
        snap = _host(_snapshot(model, state, _scalar(t)))
        fresh = set(netcdf.snapshot_columns(snap)) | set(netcdf.state_columns(state))
        kept = {k: v[i] for k, v in cols.items() if k not in fresh or k == "spectral_tail"}
        out.append(t, snap, state, **kept)
    return out


def end_floor(model: CapsuleModel, rec: "_Record", options: SolveOptions) -> SteadyFloor | None:
    """The floor of the steady test at the end of a run, from its snapshots on the host (the first
    two and the last two: `integrate.floor.from_record`, nothing compiled); None without a steady
    test, for a scene the test does not apply to (`integrate.floor.applies`) or with a single
    snapshot. The rate is the snapshot's node speed times $k_f$."""
    if options.steady_tol is None or not floor_test.applies(model) or len(rec.times) < 2:
        return None
    return floor_test.from_record(
        np.asarray(rec.times),
        rec.column("r"),
        rec.column("y"),
        rec.column("volume"),
        rec.column("area"),
        float(model.kinematic_factor) * rec.column("speed"),
        options.rtol,
        options.atol,
    )


def _scalar(t) -> np.ndarray:
    """A 0-d float64 array: traced by filter_jit (a Python float would be static and recompile)."""
    return np.asarray(t, dtype=np.float64)


def _host(tree):
    return jax.tree.map(np.asarray, tree)


def _progress_bar(scene: Scene, t_start: float):
    from tqdm.auto import tqdm

    return tqdm(
        total=scene.run.t_end,
        initial=t_start,
        unit=scene.time_unit,
        desc=scene.name,
        file=sys.stderr,
        bar_format="{desc}: {percentage:3.0f}%|{bar}| t={n:.4g}/{total:.4g} [{elapsed}<{remaining}{postfix}]",
    )
