"""Command line (typer): `capjax run SCENE`, `capjax plot RESULT.nc`, `capjax info SCENE`, and the
commands other installed packages register through the entry-point group `capjax.commands`
(`inverse`: `capjax fit CONTOUR.csv`, `capjax design`; see `inverse.cli`). The core does not
import them: each entry point is a `register(app)` function, called when this module loads.

Exit codes: 0 the run reached a steady state or its end time (fit/design: converged);
2 bad input (scene, options, files); 3 a numerical failure (the partial result is kept
and written; fit/design: not converged, results written); 130 interrupted (the result
so far is written; `--resume`).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import NoReturn, Optional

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


def fail(message: str, code: int = EXIT_BAD_INPUT) -> NoReturn:
    """Print `capjax: error: MESSAGE` to stderr and exit with `code` (default 2, bad input)."""
    typer.echo(f"capjax: error: {message}", err=True)
    raise typer.Exit(code)


def _load_scene(path: Path, n: int | None = None):
    from .scene import Scene

    try:
        scene = Scene.from_toml(path)
        if n is not None:
            scene = scene.replace(shape={"n": n})
    except ValueError as e:
        fail(str(e))
    return scene


@app.command()
def run(
    scene_file: Path = typer.Argument(..., metavar="SCENE", help="scene file (TOML); see docs/guide/scenes.md"),
    out: Path = typer.Option(Path("out"), "--out", "-o", help="output folder: writes OUT/NAME.nc (and OUT/NAME.png)"),
    n: Optional[int] = typer.Option(None, "--n", help="override the scene's number of intervals N (even, 8..256)"),
    progress: Optional[bool] = typer.Option(
        None,
        "--progress/--no-progress",
        help="progress bar over simulated time",
        show_default="on when stderr is a terminal",
    ),
    figure: bool = typer.Option(True, "--figure/--no-figure", help="write the shape figure OUT/NAME.png"),
    resume: bool = typer.Option(False, "--resume", help="continue the run stored in OUT/NAME.nc from its last state"),
):
    """Integrate a scene, writing the NetCDF result as the run goes.

    The result file (xarray.open_dataset) is rewritten atomically after segments of the run,
    so an interrupted or failed run keeps everything computed; `--resume` carries it on.
    It holds every snapshot (shape, tensions, D, area change, error estimate, ...) and, as
    attributes, the resolved scene (JSON), status, diagnosis and solver statistics.
    """
    scene = _load_scene(scene_file, n)
    from .run import run_scene

    show = sys.stderr.isatty() if progress is None else progress
    try:
        res = run_scene(scene, out, progress=show, resume=resume)
    except ValueError as e:  # raised before anything compiles: scene, resume checks
        fail(str(e))
    except KeyboardInterrupt:
        typer.echo(
            f"interrupted; the result so far is in {out / (scene.name + '.nc')} (continue with --resume)", err=True
        )
        raise typer.Exit(EXIT_INTERRUPTED) from None
    ds = res.dataset
    typer.echo(f"status: {res.status} -- {res.diagnosis}")
    if res.segments == 0 and resume:
        typer.echo("nothing to resume: the stored run has already finished")
    typer.echo(
        f"t_final = {res.t_final:.4g} {scene.time_unit}, steps = {ds.attrs['num_steps']}, segments = {res.segments} "
        f"(compiles {res.compiles}, after the first segment {res.compiles_after_first_segment}), "
        f"wall = {res.wall_time_s:.1f} s"
    )
    last = ds.isel(time=-1)
    typer.echo(
        f"D = {float(last.deformation):.5f}, area change = {float(last.area_change_percent):.3f} %, "
        f"volume drift = {float(last.volume_drift):.2e}, "
        f"error estimate = {ds.attrs['error_estimate_spectral_tail']:.1e}"
    )
    typer.echo(f"wrote {res.path}")
    if figure:
        from .io.figures import shape_figure

        png = Path(out) / f"{scene.name}.png"
        shape_figure(ds, png, title=f"{scene.name}: {res.status}")
        typer.echo(f"wrote {png}")
    raise typer.Exit(EXIT_OK if res.ok else EXIT_NUMERICAL)


@app.command()
def plot(
    result: Path = typer.Argument(..., metavar="RESULT.nc", help="a result file written by `capjax run`"),
    out: Optional[Path] = typer.Option(
        None, "--out", "-o", help="figure file", show_default="RESULT_summary.png next to RESULT.nc"
    ),
    times: Optional[str] = typer.Option(
        None, "--times", help="comma-separated times (in the scene's time unit, t_H or t_e) for the shapes and tensions"
    ),
    shapes_only: bool = typer.Option(False, "--shapes-only", help="only the shape figure"),
):
    """Figures from a saved result: shapes mirrored about the axis, D and area change against
    time, tensions T_s, T_phi, T_m (and pressures, if stored) along the arc length."""
    from .io import figures, netcdf

    try:
        ds = netcdf.load(result)
        ts = None if not times else [float(x) for x in times.split(",") if x.strip()]
    except ValueError as e:
        fail(
            str(e)
            if "could not convert" not in str(e)
            else f"--times: expected numbers separated by commas, got {times!r}"
        )
    missing = [v for v in ("r", "y", "arc_length", "deformation") if v not in ds]
    if missing:
        fail(f"{result}: not a capjax result (no {', '.join(missing)})")
    png = out or result.with_name(result.stem + ("_shapes.png" if shapes_only else "_summary.png"))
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
    """Console entry point (`capjax = capjax.cli:main`); returns the exit code."""
    try:
        app(args=argv, prog_name="capjax")
    except SystemExit as e:
        return e.code if isinstance(e.code, int) else (0 if e.code is None else EXIT_BAD_INPUT)
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
