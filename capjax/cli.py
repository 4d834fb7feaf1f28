"""Command line (typer): `capjax run SCENE`, `capjax plot RESULT.nc`, `capjax info SCENE`, and the
commands other installed packages register through the entry-point group `capjax.commands`
(`inverse`: `capjax fit CONTOUR.csv`, `capjax design`; see `inverse.cli`). The core does not
import them: each entry point is a `register(app)` function, called when this module loads.

Exit codes: 0 the run reached a steady state or its end time (fit/design: converged);
2 bad input (scene, options, files); 3 a numerical failure (the partial result is kept
and written; fit/design: not converged, results written); 130 interrupted (the result
so far is written; `--resume`). `main` turns an unexpected exception of any command into one
line and exit 1 (an `OSError`, e.g. a full disk, into exit 2 naming the path); `capjax --debug`
(or CAPJAX_DEBUG=1) lets its traceback through.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any, NoReturn, Optional

import typer

EXIT_OK, EXIT_BAD_INPUT, EXIT_NUMERICAL, EXIT_INTERRUPTED = 0, 2, 3, 130

app = typer.Typer(
    name="capjax",
    help="Axisymmetric boundary-integral simulator of elastic capsules and red blood cells in Stokes flow.",
    epilog="Exit codes: 0 steady state or end time reached; 2 bad input; 3 numerical failure (partial result "
    "kept); 130 interrupted. Example: capjax run examples/discocyte_extensional.toml --out out",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)


_debug = False  # set by `capjax --debug`: `main` lets an unexpected exception's traceback through
_cache_dir: str | None = None  # `capjax --cache-dir DIR` (None: CAPJAX_CACHE_DIR or the default)


@app.callback()
def _options(
    debug: bool = typer.Option(
        False, "--debug", envvar="CAPJAX_DEBUG", help="show the traceback of an unexpected error"
    ),
    cache_dir: Optional[str] = typer.Option(
        None,
        "--cache-dir",
        metavar="DIR",
        help="folder of the persistent compilation cache ('off' disables it; env CAPJAX_CACHE_DIR)",
        show_default="the user's cache folder, see `capjax cache info`",
    ),
):
    global _debug, _cache_dir
    _debug, _cache_dir = debug, cache_dir
    from .cache import enable_compilation_cache

    try:
        enable_compilation_cache(cache_dir)
    except ValueError as e:  # an unusable cache folder costs compile time, never the run
        typer.echo(f"capjax: warning: {e}; compiling without it", err=True)


def fail(message: str, code: int = EXIT_BAD_INPUT) -> NoReturn:
    """Print `capjax: error: MESSAGE` to stderr and exit with `code` (default 2, bad input)."""
    typer.echo(f"capjax: error: {message}", err=True)
    raise typer.Exit(code)


def _load_scene(path: Path, n: int | None = None, solver: str | None = None, accuracy: float | None = None):
    from .scene import Scene

    try:
        scene = Scene.from_toml(path)
        if n is not None and (accuracy is not None or scene.run.accuracy is not None):
            raise ValueError("--n: an accuracy-driven run (--accuracy or run.accuracy) chooses N; give one of them")
        if n is not None:
            scene = scene.replace(shape={"n": n})
        if solver is not None:
            scene = scene.replace(run={"solver": solver})
        if accuracy is not None:
            scene = scene.replace(run={"accuracy": accuracy})
    except ValueError as e:
        fail(str(e))
    return scene


def _stamp(path: Path):
    """What tells whether a file was replaced (an atomic write makes a new inode), or None if absent."""
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_ino, st.st_mtime_ns


@app.command()
def run(
    scene_file: Path = typer.Argument(..., metavar="SCENE", help="scene file (TOML); see docs/guide/scenes.md"),
    out: Path = typer.Option(Path("out"), "--out", "-o", help="output folder: writes OUT/NAME.nc (and OUT/NAME.png)"),
    n: Optional[int] = typer.Option(None, "--n", help="override the scene's number of intervals N (even, 8..256)"),
    solver: Optional[str] = typer.Option(
        None,
        "--solver",
        help="override the scene's run.solver: auto (by the stiffness at the start), tsit5, ros34pw2, "
        "ros34pw2_charge (the charging implicit), kvaerno5, euler",
    ),
    accuracy: Optional[float] = typer.Option(
        None,
        "--accuracy",
        help="shape accuracy (relative to the cell's size, 1e-10..0.1): capjax chooses N and the tolerances "
        "and refines N during the run (overrides run.accuracy)",
    ),
    progress: Optional[bool] = typer.Option(
        None,
        "--progress/--no-progress",
        help="progress bar over simulated time",
        show_default="on when stderr is a terminal",
    ),
    figure: bool = typer.Option(True, "--figure/--no-figure", help="write the shape figure OUT/NAME.png"),
    resume: bool = typer.Option(False, "--resume", help="continue the run stored in OUT/NAME.nc from its last state"),
    overwrite: bool = typer.Option(
        False, "--overwrite", help="replace an existing OUT/NAME.nc (kept until the new run's first segment)"
    ),
):
    """Integrate a scene, writing the NetCDF result as the run goes.

    The result file (xarray.open_dataset) is rewritten atomically after segments of the run,
    so an interrupted or failed run keeps everything computed; `--resume` carries it on.
    An existing result is refused unless `--resume` or `--overwrite` is given.
    It holds every snapshot (shape, tensions, D, area change, error estimate, ...) and, as
    attributes, the resolved scene (JSON), status, diagnosis and solver statistics.
    """
    if resume and overwrite:
        fail("--resume continues OUT/NAME.nc and --overwrite replaces it: give one of them")
    scene = _load_scene(scene_file, n, solver, accuracy)
    from .run import output_path, run_scene

    nc, png = output_path(scene, out), out / f"{scene.name}.png"
    existing = [p for p in (nc, png if figure else None) if p is not None and p.exists()]
    for p in existing:
        if not p.is_file():
            fail(f"{p} is not a file, and the output is written there")
        if not (resume or overwrite):
            fail(f"{p} exists: continue it with --resume or replace it with --overwrite")
    before = _stamp(nc)
    show = sys.stderr.isatty() if progress is None else progress
    try:
        res = run_scene(scene, out, progress=show, resume=resume)
    except ValueError as e:  # raised before anything compiles: scene, output folder, resume checks
        fail(str(e))
    except KeyboardInterrupt:
        if before is not None and _stamp(nc) == before:
            typer.echo(f"interrupted before the first segment; {nc} is as it was", err=True)
        else:
            typer.echo(f"interrupted; the result so far is in {nc} (continue with --resume)", err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None
    ds = res.dataset
    typer.echo(f"status: {res.status} -- {res.diagnosis}")
    if res.segments == 0 and resume:
        typer.echo("nothing to resume: the stored run has already finished")
    rho = ds.attrs.get("stiffness_spectral_radius")
    typer.echo(
        f"solver: {ds.attrs.get('solver')}"
        + ("" if rho is None else f" (auto: spectral radius {rho:.3g} per {scene.time_unit} at the start)")
    )
    typer.echo(
        f"t_final = {res.t_final:.4g} {scene.time_unit}, steps = {ds.attrs['num_steps']}, segments = {res.segments} "
        f"(compiles after the first segment {res.compiles_after_first_segment}), "
        f"wall = {res.wall_time_s:.1f} s: {res.compile_summary()}"
    )
    last = ds.isel(time=-1)
    typer.echo(  # D to 7 significant digits, for a convergence study (the file's variable `deformation`)
        f"D = {float(last.deformation):.7g}, area change = {float(last.area_change_percent):.3f} %, "
        f"volume drift = {float(last.volume_drift):.2e}, "
        f"error estimate = {ds.attrs['error_estimate_spectral_tail']:.1e}"
    )
    if "accuracy_target" in ds.attrs:
        a = ds.attrs
        typer.echo(
            f"accuracy: target {a['accuracy_target']:g}, estimate {a['accuracy_estimate']:.2g} "
            f"({'reached' if a['accuracy_reached'] else 'NOT reached'}); N = {a['resolution_final']} at the end, "
            f"refinements: {_refinements(a['refinements'])}"
        )
    typer.echo(f"wrote {res.path}")
    if figure:
        from .io.figures import shape_figure

        shape_figure(ds, png, title=f"{scene.name}: {res.status}")
        typer.echo(f"wrote {png}")
    raise typer.Exit(EXIT_OK if res.ok else EXIT_NUMERICAL)


def _refinements(text: str) -> str:
    """`N 32 -> 48 at t = 4 (spectral tail 3e-4 > accuracy 1e-4), ...` from the result's JSON record."""
    steps = json.loads(text)
    if not steps:
        return "none"
    return ", ".join(f"N {r['from_n']} -> {r['n']} at t = {r['t']:.4g} ({r['reason']})" for r in steps)


def _times(text: str | None, ds) -> list[float] | None:
    """The `--times` of `plot`: numbers within the stored times, at most `figures.MAX_TIMES` of them."""
    from .io.figures import MAX_TIMES, time_unit

    if not text or not text.strip():
        return None
    try:
        ts = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        fail(f"--times: expected numbers separated by commas, got {text!r}")
    if len(ts) > MAX_TIMES:
        fail(f"--times: at most {MAX_TIMES} times, got {len(ts)}")
    t = ds["time"].values
    lo, hi = float(t.min()), float(t.max())
    tol = 1e-9 * max(abs(lo), abs(hi), 1.0)
    for x in ts:
        if not (math.isfinite(x) and lo - tol <= x <= hi + tol):
            fail(f"--times: {x:g} is outside the stored times [{lo:g}, {hi:g}] {time_unit(ds)}")
    return ts


@app.command()
def plot(
    result: Path = typer.Argument(..., metavar="RESULT.nc", help="a result file written by `capjax run`"),
    out: Optional[Path] = typer.Option(
        None,
        "--out",
        "-o",
        help="figure file (.png, .pdf, .svg, ...)",
        show_default="RESULT_summary.png next to RESULT.nc",
    ),
    times: Optional[str] = typer.Option(
        None, "--times", help="comma-separated times (in the scene's time unit, t_H or t_e) for the shapes and tensions"
    ),
    shapes_only: bool = typer.Option(False, "--shapes-only", help="only the shape figure"),
):
    """Figures from a saved result: shapes mirrored about the axis, D and area change against
    time, tensions T_s, T_phi, T_m (and pressures, if stored) along the arc length."""
    from .io import figures, netcdf

    png = out or result.with_name(result.stem + ("_shapes.png" if shapes_only else "_summary.png"))
    try:
        ds = netcdf.load(result, needs=figures.SHAPES)
        figures.check_path(png, "--out" if out else "figure")
    except ValueError as e:
        fail(str(e))
    ts = _times(times, ds)
    title = f"{result.stem}: {ds.attrs.get('status', '')}"
    (figures.shape_figure if shapes_only else figures.summary_figure)(ds, png, times=ts, title=title)
    typer.echo(f"wrote {png}")


@app.command()
def info(scene_file: Path = typer.Argument(..., metavar="SCENE", help="scene file (TOML)")):
    """Print the resolved scene: nondimensional groups (given or derived from [physical]), time scales
    (electric scenes: t_e, t_H, t_cap, t_MW, 1/omega), physical inputs and scales."""
    scene = _load_scene(scene_file)
    from .info import report

    typer.echo("\n".join(report(scene)))


def _steady_sweep(scene, vary, out: Path, overwrite: bool, progress: bool) -> int:
    """`capjax sweep --steady`: the continuation of the entry-point group `capjax.steady` (the
    `inverse` package's `steady_sweep`), called with each varied parameter's values by full name."""
    from importlib.metadata import entry_points

    import numpy as np

    from .sweep import resolve_name

    found = list(entry_points(group="capjax.steady"))
    if not found:
        fail(
            "--steady: no steady-state continuation is installed (entry-point group capjax.steady, "
            "e.g. the inverse package: pip install -e .)"
        )
    try:
        steady = found[0].load()
    except Exception as e:
        fail(f"--steady: the continuation {found[0].value} could not be loaded: {e}")
    values = {}
    for v in vary:
        table, key = resolve_name(v.name)
        try:
            values[f"{table}.{key}"] = np.asarray([float(x) for x in v.values])
        except ValueError:
            fail(f"--vary {table}.{key}: --steady continues along numbers, got {list(v.values)}")
    return int(steady(scene, values, out, overwrite=overwrite, progress=progress))


@app.command()
def sweep(
    scene_file: Path = typer.Argument(..., metavar="SCENE", help="base scene file (TOML)"),
    vary: list[str] = typer.Option(
        ...,
        "--vary",
        metavar="NAME=start:stop:count|NAME=v1,v2,...",
        help="a varied parameter (TABLE.KEY or an unambiguous KEY, e.g. flow.Ca_f or Ca_f): count values from "
        "start to stop (linear; 'log:start:stop:count' geometric), or a list; several --vary: their outer product",
    ),
    log: bool = typer.Option(False, "--log", help="geometric spacing for every start:stop:count"),
    out: Path = typer.Option(Path("out"), "--out", "-o", help="output folder: writes OUT/NAME_sweep.nc"),
    n: Optional[int] = typer.Option(None, "--n", help="override the scene's number of intervals N (even, 8..256)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing OUT/NAME_sweep.nc"),
    progress: Optional[bool] = typer.Option(
        None, "--progress/--no-progress", help="progress bar", show_default="on when stderr is a terminal"
    ),
    workers: Optional[int] = typer.Option(
        None, "--workers", help="run the chunks on a local Dask cluster of this many worker processes"
    ),
    scheduler: Optional[str] = typer.Option(
        None, "--scheduler", metavar="ADDRESS", help="run the chunks on an existing Dask cluster (tcp://host:8786)"
    ),
    batch_size: Optional[int] = typer.Option(
        None,
        "--batch-size",
        help="cases per chunk (one vmapped solve each)",
        show_default="all cases in one chunk; with workers, cases / workers",
    ),
    steady: bool = typer.Option(
        False, "--steady", help="trace the steady states along the values by continuation (the inverse package)"
    ),
):
    """Integrate a batch of scenes that differ in the varied parameters as one vmapped solve.

    Every case shares one compiled program; the result is one NetCDF file with a `case`
    dimension (the varied parameters as coordinates along it) and the save grid as `time`.
    A case that fails numerically keeps its status and never stops the others (exit 3 if any).
    """
    from .sweep import Vary

    scene = _load_scene(scene_file, n)
    try:
        varied = [Vary.parse(v, log=log) for v in vary]
    except ValueError as e:
        fail(str(e))
    show = sys.stderr.isatty() if progress is None else progress
    if steady:
        if workers is not None or scheduler is not None or batch_size is not None:
            fail("--steady traces one branch in this process: --workers, --scheduler and --batch-size do not apply")
        raise typer.Exit(_steady_sweep(scene, varied, out, overwrite, show))
    from .sweep import sweep as run_sweep

    try:
        res = run_sweep(
            scene,
            varied,
            out,
            overwrite=overwrite,
            progress=show,
            workers=workers,
            scheduler=scheduler,
            batch_size=batch_size,
        )
    except ValueError as e:
        fail(str(e))
    except KeyboardInterrupt:
        typer.echo("interrupted; the sweep's file is written only at the end, so nothing was written", err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None
    ds = res.dataset
    d = res.final("deformation")
    names = list(dict(res.cases[0].values))
    for i, (case, status) in enumerate(zip(res.cases, res.status)):
        values = ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}" for k, v in case.values)
        typer.echo(f"case {i}: {values}: {status}, D = {d[i]:.6g}, t_final = {float(ds.t_final[i]):.4g}")
    failed = sum(not s.ok for s in res.status)
    typer.echo(
        f"{len(res.cases)} cases of {', '.join(names)}: {len(res.cases) - failed} ended normally, {failed} failed; "
        f"{res.chunks} chunk(s), compiles {res.compiles} ({res.compiles_cached} from the cache), "
        f"wall = {res.wall_time_s:.1f} s ({res.wall_time_s / len(res.cases):.2f} s per case)"
    )
    typer.echo(f"wrote {res.path}")
    raise typer.Exit(EXIT_OK if res.ok else EXIT_NUMERICAL)


cache_app = typer.Typer(help="The persistent compilation cache: `capjax cache info`, `capjax cache clear`.")
app.add_typer(cache_app, name="cache")


@cache_app.command("info")
def cache_info():
    """Print the cache folder in use, its number of entries (compiled programs and stored exports) and size."""
    from .cache import ENV, cache_dir, cache_size, export_count

    folder = cache_dir(_cache_dir)
    if folder is None:
        typer.echo(f"compilation cache: off (--cache-dir or {ENV})")
        return
    entries, size = cache_size(_cache_dir)
    exports = export_count(_cache_dir)
    typer.echo(
        f"compilation cache: {folder} ({entries} entries, {exports} of them stored exports, {size / 2**20:.1f} MiB)"
    )


@cache_app.command("clear")
def cache_clear():
    """Delete every compiled program and stored export in the cache folder (made again when needed)."""
    from .cache import cache_size, clear_compilation_cache

    entries, size = cache_size(_cache_dir)
    folder = clear_compilation_cache(_cache_dir)
    typer.echo(f"cleared {folder}: {entries} entries, {size / 2**20:.1f} MiB" if folder else "compilation cache: off")


# --------------------------------------------------------------------------------------------
# commands of other packages: entry points of the group "capjax.commands", each a
# `register(app: typer.Typer)` function (`inverse` adds `capjax fit` and `capjax design`)


def _register_plugins(target: typer.Typer) -> None:
    from importlib.metadata import entry_points

    for ep in entry_points(group="capjax.commands"):
        try:
            register = ep.load()
        except Exception as e:  # a broken plugin must not take `capjax run` with it
            typer.echo(f"capjax: warning: the commands of {ep.name!r} ({ep.value}) could not be loaded: {e}", err=True)
            continue
        register(target)


_register_plugins(app)


def main(argv=None) -> int:
    """Console entry point (`capjax = capjax.cli:main`); returns the exit code. A usage error is one
    line and exit 2; an unexpected exception one line and exit 1 (an `OSError`: exit 2, naming the
    path), unless `--debug` is given."""
    try:
        code = app(args=argv, prog_name="capjax", standalone_mode=False)
    except SystemExit as e:
        return e.code if isinstance(e.code, int) else (0 if e.code is None else EXIT_BAD_INPUT)
    except typer.Abort:  # end of input at a prompt
        typer.echo("Aborted!", err=True)
        return 1
    except Exception as e:
        if hasattr(e, "format_message") and hasattr(e, "exit_code"):
            usage: Any = e  # click's usage errors (typer vendors click: no stable class to name)
            if type(e).__name__ == "NoArgsIsHelpError":  # `capjax` alone: the help
                usage.show()
            else:
                ctx = getattr(e, "ctx", None)
                see = f" (see {ctx.command_path} --help)" if ctx is not None else ""
                typer.echo(f"capjax: error: {' '.join(usage.format_message().split())}{see}", err=True)
            return usage.exit_code
        if _debug:
            raise
        if isinstance(e, OSError):
            where = f"{e.filename}: " if e.filename else ""
            typer.echo(f"capjax: error: {where}{e.strerror or e}", err=True)
            return EXIT_BAD_INPUT
        typer.echo(
            f"capjax: internal error: {type(e).__name__}: {' '.join(str(e).split())} "
            "(rerun with --debug for the traceback; please report it)",
            err=True,
        )
        return 1
    return code if isinstance(code, int) else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
