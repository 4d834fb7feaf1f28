"""The `capjax fit` and `capjax design` commands: the command-line workflow of `inverse`.

`register(app)` adds them to the `capjax` command (typer); capjax finds it through the entry
point `inverse = "inverse.cli:register"` of the group `capjax.commands` (pyproject.toml), so
the core never imports `inverse`. The per-cell loop of `capjax fit`, its payloads and files
(`inverse.report`) and the design command live here; exit codes and `fail` are capjax's.
The `inverse` modules are imported inside the commands: `capjax --help` and `capjax run` do
not pay for them.
"""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Optional

import typer


def register(app: typer.Typer) -> None:
    """Add `fit` and `design` to the `capjax` command `app` (the `capjax.commands` entry point)."""
    app.command()(fit)
    app.command()(design)


class Rest(str, Enum):
    sphere = "sphere"
    discocyte = "discocyte"


class Flow(str, Enum):
    extensional = "extensional"


FLOW_PARAMETERS = ("Ca_f", "C")


def _parse_free(free: str) -> tuple[str, ...]:
    names = tuple(k.strip() for k in free.split(",") if k.strip())
    bad = [k for k in names if k not in FLOW_PARAMETERS]
    if not names or bad or len(set(names)) < len(names):
        fail(
            f"--free: expected Ca_f or Ca_f,C (comma-separated names from {', '.join(FLOW_PARAMETERS)}, each "
            f"once), got {free!r}"
        )
    if "Ca_f" not in names:
        fail(f"--free: must include Ca_f (the stiffness E_s = mu e a / Ca_f), got {free!r}")
    return names


def _parse_start(text: str) -> dict[str, float] | None:
    """NAME=VALUE pairs (names from FLOW_PARAMETERS, each once; values positive and finite), or None."""
    d = {}
    for item in filter(str.strip, text.split(",")):
        key, eq, val = (t.strip() for t in item.partition("="))
        try:
            v = float(val)
        except ValueError:
            return None
        if not eq or key not in FLOW_PARAMETERS or key in d or not 0 < v < float("inf"):
            return None
        d[key] = v
    return d or None


def _parse_starts(starts: list[str] | None) -> list[dict[str, float]]:
    out = []
    for text in starts or []:
        d = _parse_start(text)
        if d is None:
            fail(
                f"--start: expected NAME=VALUE pairs with NAME in {', '.join(FLOW_PARAMETERS)} (each once) and "
                f"VALUE > 0 (e.g. Ca_f=0.02,C=1), got {text!r}"
            )
        out.append(d)
    return out


def _positive_or_none(name: str, v):
    if v is not None and not (v > 0 and v < float("inf")):
        fail(f"{name}: must be a positive number, got {v!r}")
    return v


def _flow_scene(rest: Rest, n: int, viscosity_ratio: float, kappa_b: float):
    if n < 8 or n > 128 or n % 2:
        fail(f"--n: the number of intervals N must be even, 8..128, got {n}")
    _positive_or_none("--viscosity-ratio", viscosity_ratio)
    if not 0 <= kappa_b < float("inf"):
        fail(f"--kappa-b: must be finite and >= 0 (0: no bending), got {kappa_b}")
    import capjax

    from .problems import ExtensionalFlowScene

    try:
        return ExtensionalFlowScene.create(
            rest.value, n=n, viscosity_ratio=viscosity_ratio, bending=capjax.Bending(kappa_b) if kappa_b > 0 else None
        )
    except ValueError as e:
        fail(str(e))


def _output_folder(out: Path, files: list[str], overwrite: bool) -> None:
    """Make the folder `out` for the result `files` before anything compiles (`capjax.run.output_folder`);
    exit 2 if it cannot be written, or if one of `files` is there (an earlier result) and not `overwrite`."""
    from capjax.run import output_folder

    existing = [out / f for f in files if (out / f).exists()]
    if existing and not overwrite:
        fail(f"{existing[0]} exists: replace it with --overwrite (or choose another --out)")
    try:
        output_folder(out)
    except ValueError as e:
        fail(str(e))


_REST_HELP = "rest (stress-free) shape: a sphere, or the Evans-Fung discocyte (RBC)"
_N_HELP = "number of intervals N of the meridian (even; 12-16 suffice for D < 0.3)"
_FREE_HELP = "parameters to optimise: Ca_f (the stiffness E_s = mu e a / Ca_f), or Ca_f,C"
_C_HELP = "Skalak dilatation modulus C (the value when it is not free, else the start)"
_START_HELP = "start, e.g. Ca_f=0.02,C=3 (repeat for several starts; the best is kept)"
_OVERWRITE_HELP = "replace the result files of an earlier run in OUT (otherwise they are kept and the run refused)"


def fit(
    contour_file: Path = typer.Argument(
        ...,
        metavar="CONTOUR.csv",
        help="side-view contour(s): columns x,y (or frame,time_s,x_px,y_px, ...); "
        "see docs/guide/inverse.md 'Observations'",
    ),
    sigma_edge: str = typer.Option(
        ..., "--sigma-edge", help="edge noise: standard deviation of the edge position, in um or with a unit ('20 nm')"
    ),
    out: Path = typer.Option(Path("fit_out"), "--out", "-o", help="output folder: OUT/STEM_fit.{json,csv,png}"),
    units: Optional[str] = typer.Option(
        None, "--units", help="length unit of the file's columns, if the file does not state it (um, nm, px)"
    ),
    pixel_size: Optional[str] = typer.Option(
        None, "--pixel-size", help="pixel size for pixel columns: um per pixel, or with a unit ('65 nm')"
    ),
    axis: str = typer.Option(
        "major", "--axis", help="symmetry axis: major, minor, or its angle in degrees (the flow direction is best)"
    ),
    rest: Rest = typer.Option(Rest.sphere, "--rest", help=_REST_HELP),
    flow: Flow = typer.Option(Flow.extensional, "--flow", help="imposed flow (uniaxial extension)"),
    n: int = typer.Option(16, "--n", help=_N_HELP),
    viscosity: Optional[float] = typer.Option(
        None, "--viscosity", help="outer viscosity mu in Pa s (with --strain-rate: E_s and G in uN/m)"
    ),
    strain_rate: Optional[float] = typer.Option(None, "--strain-rate", help="strain rate e in 1/s"),
    viscosity_ratio: float = typer.Option(1.0, "--viscosity-ratio", help="inner/outer viscosity lambda"),
    kappa_b: float = typer.Option(0.0, "--kappa-b", help="bending rigidity kappa_b / (a^2 E_s) (0: none)"),
    free: str = typer.Option("Ca_f", "--free", help=_FREE_HELP + " (C is poorly determined by one shape)"),
    c: float = typer.Option(1.0, "--C", help=_C_HELP),
    start: Optional[list[str]] = typer.Option(
        None, "--start", metavar="NAME=V,...", help=_START_HELP + "; default the small-deformation estimate"
    ),
    figure: bool = typer.Option(True, "--figure/--no-figure", help="write the observed-vs-fitted figure"),
    overwrite: bool = typer.Option(False, "--overwrite", help=_OVERWRITE_HELP),
    transient: bool = typer.Option(
        False,
        "--transient/--steady",
        help="the frames are one cell's transient after the flow starts at t = 0 (a "
        "time column is needed): fit them jointly (needs --strain-rate); default: "
        "each frame is a steady shape, fitted on its own",
    ),
):
    """Fit the stiffness (Ca_f, so E_s = mu e a / Ca_f; optionally C) of one cell, or of every
    frame of a file of many cells, to observed steady side-view contours in extensional flow.

    Levenberg-Marquardt on the normal distances of the observed meridian to the simulated
    steady shape (exact derivatives by the implicit function theorem). Writes OUT/STEM_fit.json
    (every result with standard errors, correlation, warnings and units), OUT/STEM_fit.csv (one
    row per cell, units in the column names) and OUT/STEM_fit.png (observed against fitted
    contour; the fitted shape from a plain forward simulation); existing ones are refused
    unless --overwrite. Exit code 3 if a fit did not converge (results still written).

    With --transient the frames of the file are one cell's transient after the onset of the flow
    (their times since the onset in the time column) and are fitted together
    (`inverse.series.fit_series`: forward-mode derivative through the trajectory); a transient
    also determines C much better than one steady shape.

    Example: capjax fit examples/observed_contour_sphere_Ca0.02_C1.csv --sigma-edge 0.02
    --viscosity 1e-3 --strain-rate 100 --out fit_out
    """
    import time
    import warnings as _warnings

    free_names = _parse_free(free)
    starts = [{"C": c, **s} for s in _parse_starts(start)] or [{"C": c}]
    _positive_or_none("--C", c)
    _positive_or_none("--viscosity", viscosity)
    _positive_or_none("--strain-rate", strain_rate)
    if (viscosity is None) != (strain_rate is None):
        fail("--viscosity and --strain-rate: give both (for E_s and G in uN/m) or neither")
    if transient and strain_rate is None:
        fail("--transient: needs --strain-rate (1/s): it sets the time scale t_H = Ca_f / e of the transient")
    if not contour_file.exists():
        fail(f"{contour_file}: no such file")
    import capjax

    from . import design as dz
    from . import fit as fit_mod
    from . import observe, report

    try:
        contours = observe.read_contours(contour_file, units=units, pixel_size=pixel_size)
        try:
            ax = float(axis)
        except ValueError:
            ax = axis
        with _warnings.catch_warnings(record=True) as caught:
            _warnings.simplefilter("always")
            observations = [observe.meridian_from_contour(k, sigma_edge, axis=ax) for k in contours]
    except ValueError as e:
        fail(str(e))
    for w in caught:
        typer.echo(f"warning: {w.message}", err=True)
    scene = _flow_scene(rest, n, viscosity_ratio, kappa_b)
    stem = contour_file.stem
    _output_folder(out, [f"{stem}_fit.{ext}" for ext in ("json", "csv", "png")[: 3 if figure else 2]], overwrite)
    t0 = time.perf_counter()
    options = {
        "sigma_edge": sigma_edge,
        "axis": axis,
        "rest": rest.value,
        "flow": flow.value,
        "n": n,
        "viscosity_Pa_s": viscosity,
        "strain_rate_per_s": strain_rate,
        "viscosity_ratio": viscosity_ratio,
        "kappa_b": kappa_b,
        "free": list(free_names),
        "C": c,
        "starts": starts,
        "transient": transient,
    }
    if transient:
        _fit_transient(
            contour_file,
            contours,
            observations,
            scene,
            strain_rate,
            viscosity,
            free_names,
            starts,
            options,
            out,
            figure,
            t0,
        )
    records, rows, cells, ok_all = [], [], [], True
    for k, (contour, obs) in enumerate(zip(contours, observations)):
        try:
            with _warnings.catch_warnings():
                _warnings.simplefilter("ignore")
                res = fit_mod.fit(
                    obs, scene, starts=starts, free=free_names, viscosity=viscosity, strain_rate=strain_rate
                )
        except ValueError as e:
            fail(f"frame {contour.frame}: {e}")
        theta = [res.values[name] for name in scene.names]
        check = dz.forward_check(scene, theta) if all(v == v for v in theta) else None
        frame = contour.frame
        ok_all &= bool(res.success)
        records.append(report.cell_record(obs, res, check, frame))
        rows.append(report.csv_row(obs, res, check, frame))
        cells.append((contour, obs, res, check))
        label = f"frame {frame}" if frame is not None else contour_file.name
        typer.echo(f"[{k + 1}/{len(contours)}] {label}: " + res.summary().replace("\n", "\n  "))
    payload = {
        "capjax_version": capjax.__version__,
        "command": "fit",
        "contour_file": str(contour_file),
        "options": options,
        "n_cells": len(records),
        "all_converged": ok_all,
        "wall_s": time.perf_counter() - t0,
        "cells": records,
    }
    title = f"{contour_file.name}\nfit of {', '.join(free_names)} ({rest.value}, N = {n})"
    _write_fit(out, stem, payload, rows, (lambda: cells) if figure else None, title)
    raise typer.Exit(EXIT_OK if ok_all else EXIT_NUMERICAL)


def _write_fit(out: Path, stem: str, payload: dict, rows: list, cells, title: str):
    """Write `STEM_fit.json`, `STEM_fit.csv` and, given `cells()` (the figure's cells), `STEM_fit.png`."""
    from . import report

    paths = [report.write_json(out / f"{stem}_fit.json", payload), report.write_csv(out / f"{stem}_fit.csv", rows)]
    if cells is not None:
        paths.append(report.fit_figure(out / f"{stem}_fit.png", cells(), title=title))
    for p in paths:
        typer.echo(f"wrote {p}")


def _fit_transient(
    contour_file, contours, observations, scene, strain_rate, viscosity, free_names, starts, options, out, figure, t0
):
    """`capjax fit --transient`: one joint fit of all frames; JSON, CSV (a row per frame) and figure."""
    import time
    import types
    import warnings as _warnings

    import equinox as eqx
    import jax.numpy as jnp
    import numpy as np

    import capjax

    from . import report, series

    try:
        times = [o.time_s for o in observations]
        with _warnings.catch_warnings():
            _warnings.simplefilter("ignore")
            res = series.fit_series(
                observations,
                scene,
                strain_rate,
                times_s=times if None not in times else None,
                starts=starts,
                free=free_names,
                viscosity=viscosity,
            )
    except ValueError as e:
        fail(str(e).replace("forcing_rate", "--strain-rate"))
    theta = jnp.asarray([res.values[k] for k in scene.names])
    strain = jnp.asarray(strain_rate * np.asarray(times, float))
    r, y, ok = eqx.filter_jit(series.transient_states)(scene, theta, strain)
    shapes = [
        types.SimpleNamespace(r=np.asarray(r[k]), y=np.asarray(y[k]), deformation=float(capjax.deformation(r[k], y[k])))
        if bool(ok)
        else None
        for k in range(len(times))
    ]
    typer.echo(f"transient of {len(observations)} frames: " + res.summary().replace("\n", "\n  "))
    rows = [report.csv_row(o, res, sh, c.frame) for o, sh, c in zip(observations, shapes, contours)]
    frames = [report.cell_record(o, res, None, c.frame)["observation"] for o, c in zip(observations, contours)]
    payload = {
        "capjax_version": capjax.__version__,
        "command": "fit",
        "contour_file": str(contour_file),
        "options": options,
        "n_frames": len(frames),
        "all_converged": bool(res.success),
        "wall_s": time.perf_counter() - t0,
        "transient": res.to_dict(),
        "frames": frames,
        "fitted_D": [None if sh is None else sh.deformation for sh in shapes],
    }
    stem = contour_file.stem
    title = f"{contour_file.name}\ntransient fit of {', '.join(free_names)} (N = {scene.n})"
    cells = (lambda: list(zip(contours, observations, [res] * len(frames), shapes))) if figure else None
    _write_fit(out, stem, payload, rows, cells, title)
    raise typer.Exit(EXIT_OK if res.success else EXIT_NUMERICAL)


def design(
    target_deformation: Optional[float] = typer.Option(
        None, "--target-deformation", help="design for this steady Taylor deformation D"
    ),
    max_tension_mN_per_m: Optional[float] = typer.Option(
        None,
        "--max-tension-mN-per-m",
        help="design the softest membrane whose maximum tension stays below this "
        "(mN/m; RBC lysis ~10); needs --viscosity, --strain-rate, --radius-um",
    ),
    out: Path = typer.Option(Path("design_out"), "--out", "-o", help="output folder: OUT/design.json"),
    rest: Rest = typer.Option(Rest.sphere, "--rest", help=_REST_HELP),
    flow: Flow = typer.Option(Flow.extensional, "--flow", help="imposed flow (uniaxial extension)"),
    n: int = typer.Option(16, "--n", help=_N_HELP),
    viscosity: Optional[float] = typer.Option(None, "--viscosity", help="outer viscosity mu in Pa s"),
    strain_rate: Optional[float] = typer.Option(None, "--strain-rate", help="strain rate e in 1/s"),
    radius_um: Optional[float] = typer.Option(None, "--radius-um", help="equivalent radius a in um"),
    viscosity_ratio: float = typer.Option(1.0, "--viscosity-ratio", help="inner/outer viscosity lambda"),
    kappa_b: float = typer.Option(0.0, "--kappa-b", help="bending rigidity kappa_b / (a^2 E_s) (0: none)"),
    free: str = typer.Option("Ca_f", "--free", help=_FREE_HELP),
    c: float = typer.Option(1.0, "--C", help=_C_HELP),
    start: Optional[str] = typer.Option(
        None,
        "--start",
        help="start, e.g. Ca_f=0.01 (default: small-deformation estimate, or Ca_f = 0.01 for a tension limit)",
    ),
    check: bool = typer.Option(True, "--check/--no-check", help="forward check: a plain simulation at the design"),
    overwrite: bool = typer.Option(False, "--overwrite", help=_OVERWRITE_HELP),
):
    """Choose the stiffness E_s (via Ca_f = mu e a / E_s; optionally C) by gradient so that a capsule
    in extensional flow reaches a target steady deformation, or keeps its maximum membrane
    tension below a limit (the smallest such E_s).

    Levenberg-Marquardt on log Ca_f with the exact derivative of the steady state; then a
    forward check (a plain simulation at the design, no Newton polish) reports its D and
    tension against the target. Writes OUT/design.json (values nondimensional and, given
    --viscosity, --strain-rate and --radius-um, in uN/m and mN/m); an existing one is refused
    unless --overwrite. Exit code 3 if the design did not converge or the forward check found
    no steady state.

    Example: capjax design --target-deformation 0.1 --viscosity 1e-3 --strain-rate 100
    --radius-um 4 --out design_out
    """
    if (target_deformation is None) == (max_tension_mN_per_m is None):
        fail("give exactly one of --target-deformation D and --max-tension-mN-per-m T")
    free_names = _parse_free(free)
    starts = _parse_starts([start] if start else None)
    _positive_or_none("--C", c)
    phys = {
        "--viscosity": _positive_or_none("--viscosity", viscosity),
        "--strain-rate": _positive_or_none("--strain-rate", strain_rate),
        "--radius-um": _positive_or_none("--radius-um", radius_um),
    }
    given = [k for k, v in phys.items() if v is not None]
    if given and len(given) < 3:
        fail(
            f"{', '.join(k for k in phys if k not in given)}: needed with {', '.join(given)} (physical units need "
            "all three of --viscosity, --strain-rate, --radius-um)"
        )
    if max_tension_mN_per_m is not None and not given:
        fail(
            "--max-tension-mN-per-m: needs --viscosity (Pa s), --strain-rate (1/s) and --radius-um (um): the "
            "tension scale mu e a of the flow"
        )
    import capjax

    from . import design as dz

    scene = _flow_scene(rest, n, viscosity_ratio, kappa_b)
    cond = None
    if given:  # then all three (checked above)
        assert viscosity is not None and strain_rate is not None and radius_um is not None
        cond = dz.FlowConditions(viscosity, strain_rate, radius_um)
    st = {"C": c, **(starts[0] if starts else {})}
    _output_folder(out, ["design.json"], overwrite)
    try:
        if target_deformation is not None:
            res = dz.design_for_deformation(
                scene, target_deformation, free=free_names, start=st, conditions=cond, check=check
            )
        else:
            assert max_tension_mN_per_m is not None  # exactly one of the two (checked above)
            res = dz.design_for_max_tension(
                scene, max_tension_mN_per_m * 1e-3, conditions=cond, free=free_names, start=st, check=check
            )
    except ValueError as e:
        fail(str(e).replace("limit: ", "--max-tension-mN-per-m: ").replace("target_D: ", "--target-deformation: "))
    payload = {
        "capjax_version": capjax.__version__,
        "command": "design",
        "options": {
            "target_deformation": target_deformation,
            "max_tension_mN_per_m": max_tension_mN_per_m,
            "rest": rest.value,
            "flow": flow.value,
            "n": n,
            "viscosity_Pa_s": viscosity,
            "strain_rate_per_s": strain_rate,
            "radius_um": radius_um,
            "viscosity_ratio": viscosity_ratio,
            "kappa_b": kappa_b,
            "free": list(free_names),
            "C": c,
            "start": st,
        },
        **res.to_dict(),
    }
    from .report import write_json

    p = write_json(out / "design.json", payload)
    typer.echo(res.summary())
    typer.echo(f"wrote {p}")
    good = res.success and (res.forward_check is None or res.forward_check.status == "steady_state")
    raise typer.Exit(EXIT_OK if good else EXIT_NUMERICAL)


# last: `capjax.cli` loads this module (its entry point) at its own import, so it must find
# `register` and the commands already defined whichever of the two is imported first
from capjax.cli import EXIT_NUMERICAL, EXIT_OK, fail  # noqa: E402
