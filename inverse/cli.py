"""The `capjax fit` and `capjax design` commands: the command-line workflow of `inverse`.

`register(app)` adds them to the `capjax` command (typer); capjax finds it through the entry
point `inverse = "inverse.cli:register"` of the group `capjax.commands` (pyproject.toml), so
the core never imports `inverse`. The per-cell loop of `capjax fit`, its payloads and files
(`inverse.report`) and the design command live here; exit codes and `fail` are capjax's.
The `inverse` modules are imported inside the commands: `capjax --help` and `capjax run` do
not pay for them.
"""

from __future__ import annotations

from collections.abc import Callable
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from .noise import CORRELATION_FACTOR_LIMIT, DEFAULT_NOISE


def register(app: typer.Typer) -> None:
    """Add `fit` and `design` to the `capjax` command `app` (the `capjax.commands` entry point)."""
    app.command()(fit)
    app.command()(design)


class Rest(str, Enum):
    sphere = "sphere"
    discocyte = "discocyte"


class View(str, Enum):
    silhouette = "silhouette"
    section = "section"


_VIEW_HELP = (
    "which curve of the cell the outline is: silhouette (bright-field, phase-contrast or other "
    "transmitted-light side views and their masks: dimples hidden) or section (a mid-plane optical "
    "section: confocal, light sheet)"
)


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


CONTOUR_SUFFIXES = (".csv", ".txt", ".tsv", ".dat")
IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".npy", ".npz")
BATCH_STEM = "batch"  # OUT/batch_fit.* when more than one input (or a folder) is fitted
_RESUMABLE = ("converged", "not_converged", "refused", "failed")


def _inputs(paths: list[Path]) -> list[Path]:
    """The files of the command line: files as given, folders replaced by their contour files and
    images (sorted by name, not recursive); exit 2 for a path that does not exist or an empty folder.
    A folder named like a contour file (`x.csv/`) is passed on as a file (and refused when read)."""
    files = []
    for p in paths:
        if not p.exists():
            fail(f"{p}: no such file")
        if p.is_dir() and p.suffix.lower() not in CONTOUR_SUFFIXES:
            inside = sorted(
                q for q in p.iterdir() if q.is_file() and q.suffix.lower() in CONTOUR_SUFFIXES + IMAGE_SUFFIXES
            )
            if not inside:
                fail(
                    f"{p}: a folder without contour files ({', '.join(CONTOUR_SUFFIXES)}) or images "
                    f"({', '.join(IMAGE_SUFFIXES)})"
                )
            files += inside
        else:
            files.append(p)
    return files


class _Cell:
    """One cell of the command line: its file and frame, and its contour and observation, or the
    reason it was refused while reading; `warnings` of reading it."""

    def __init__(self, file: Path, frame=None, contour=None, obs=None, reason: str = "", warnings=()):
        self.file, self.frame, self.contour, self.obs, self.reason = file, frame, contour, obs, reason
        self.warnings = list(warnings)

    @property
    def key(self) -> tuple[str, str]:
        return str(self.file), "" if self.frame is None else str(self.frame)


def _read_contour_file(f: Path, units, pixel_size, images: bool, view=None):
    """The contours of a file (each refused where it is cells touching, for `view`:
    `observe.read_contours`); among images (which need `--pixel-size`) a file whose columns state
    a length unit is read without the pixel size (it is the images' one)."""
    from . import observe

    try:
        return observe.read_contours(f, units=units, pixel_size=pixel_size, view=view)
    except ValueError as e:
        # `files._scale_um`'s refusal of a pixel size for a file in a length unit
        if not images or pixel_size is None or "pixel_size: given, but the units are" not in str(e):
            raise
    return observe.read_contours(f, units=units, pixel_size=None, view=view)


def _bending_modulus(text: str) -> float:
    """`--bending-modulus` in J: a number (J) or an energy with a unit ('2e-19 J', '50 kT' is not one)."""
    from capjax.units import ureg

    try:
        q = ureg().Quantity(text.strip())
        v = float(q.to("J").magnitude) if isinstance(q, ureg().Quantity) and not q.dimensionless else float(q)
    except Exception:  # pint raises many kinds
        fail(f"--bending-modulus: cannot read {text!r} as an energy (J, or with a unit such as '2e-19 J')")
    if not (0 < v < 1e-15):
        fail(f"--bending-modulus: must be > 0 J and below 1e-15 J (a red cell's is about 2e-19 J), got {text!r}")
    return v


def _fit_scene(path: Path):
    """The scene file of `capjax fit SCENE.toml OBS...`, read and checked (exit 2 naming the problem)."""
    import capjax

    if not path.is_file():
        fail(f"{path}: no such scene file")
    try:
        return capjax.Scene.from_toml(path)
    except ValueError as e:
        fail(f"{path}: {e}")


def _seconds(option: str, text: str) -> float:
    """A time of the command line in seconds: a number (s) or a quantity with a unit ('10 ms')."""
    from capjax.units import ureg

    try:
        q = ureg().Quantity(text.strip())
        v = float(q.to("s").magnitude) if isinstance(q, ureg().Quantity) and not q.dimensionless else float(q)
    except Exception:  # pint raises many kinds
        fail(f"{option}: cannot read {text!r} as a time (seconds, or with a unit such as '10 ms')")
    if not (v == v and abs(v) < float("inf")):
        fail(f"{option}: must be a finite time, got {text!r}")
    return v


def _frame_times(interval: str | None, first: str | None, times: str | None) -> Callable[[int], list | None]:
    """The time stamps of an image stack's frames from `--frame-interval`/`--first-frame-time` or
    `--frame-times` (strictly increasing, >= 0): a function of the number of frames (None: not given)."""
    if times is not None and (interval is not None or first is not None):
        fail("--frame-times lists every frame's time: give it or --frame-interval (with --first-frame-time), not both")
    if times is not None:
        ts = [_seconds("--frame-times", t) for t in times.split(",")]
        if any(t < 0 for t in ts) or any(b <= a for a, b in zip(ts, ts[1:])):
            fail(f"--frame-times: must be >= 0 (since the onset) and strictly increasing, got {times!r}")

        def listed(count: int):
            if count != len(ts):
                fail(f"--frame-times: {len(ts)} times for a stack of {count} frames")
            return ts

        return listed
    if interval is None:
        if first is not None:
            fail("--first-frame-time: needs --frame-interval")
        return lambda count: None
    dt = _seconds("--frame-interval", interval)
    t0 = 0.0 if first is None else _seconds("--first-frame-time", first)
    if dt <= 0 or t0 < 0:
        fail(f"--frame-interval must be > 0 and --first-frame-time >= 0, got {interval!r} and {first!r}")
    return lambda count: [t0 + k * dt for k in range(count)]


def _edge_blur(text: str) -> float | str:
    """`--edge-blur`: 'auto', 0 (no correction) or a length (um, or with a unit)."""
    from capjax.lengths import parse_length

    t = text.strip().lower()
    if t == "auto":
        return "auto"
    try:
        if float(t) == 0.0:
            return 0.0
    except ValueError:
        pass
    try:
        return parse_length("--edge-blur", text, "um", example="0.15 um")
    except ValueError as e:
        fail(f"{e}; or 'auto' (measured from each image) or 0 (no correction)")


def _read_cells(
    files,
    sigma_edge,
    axis,
    units,
    pixel_size,
    mask: bool,
    view: str = "silhouette",
    frame_times=lambda count: None,
    edge_blur: float | str = "auto",
) -> list[_Cell]:
    """Every cell of `files` (contour files: a cell per frame; images: a cell per page of a TIFF
    stack, with `frame_times(pages)` as time stamps), each with its observation or the reason it
    was refused (a file that cannot be read is one refused cell)."""
    import dataclasses
    import warnings as _warnings

    from . import observe
    from .views import view_from_name

    try:
        ax = float(axis)
    except ValueError:
        ax = axis
    cells = []
    images = any(f.suffix.lower() in IMAGE_SUFFIXES for f in files)
    for f in files:
        image = f.suffix.lower() in IMAGE_SUFFIXES
        try:
            if image:
                pages = observe.read_image_frames(f)
                stamps = frame_times(len(pages)) if len(pages) > 1 else None
                contours = []
                with _warnings.catch_warnings(record=True) as caught:
                    _warnings.simplefilter("always")
                    for k, img in enumerate(pages):
                        where = str(f) if len(pages) == 1 else f"{f} (page {k})"
                        try:
                            if mask:  # a mask is not blurred
                                c = observe.contour_from_mask(img, pixel_size, source=where, view=view_from_name(view))
                            else:
                                c = observe.contour_from_image(
                                    img, pixel_size, source=where, view=view_from_name(view), edge_blur=edge_blur
                                )
                        except ValueError as e:
                            if len(pages) == 1:
                                raise ValueError(f"{where}: {e}") from None
                            contours.append(_Cell(f, k, reason=f"{where}: {e}"))  # the stack's other pages go on
                            continue
                        if len(pages) > 1:
                            c = dataclasses.replace(c, frame=k, time_s=None if stamps is None else stamps[k])
                        contours.append(c)
                read_warnings = [str(w.message) for w in caught]
            else:
                contours = _read_contour_file(f, units, pixel_size, images, view_from_name(view))
                read_warnings = []
        except ValueError as e:
            cells.append(_Cell(f, reason=str(e)))
            continue
        for k in contours:
            if isinstance(k, _Cell):
                cells.append(k)
                continue
            with _warnings.catch_warnings(record=True) as caught:
                _warnings.simplefilter("always")
                try:
                    obs = observe.meridian_from_contour(k, sigma_edge, axis=ax, view=view)
                except ValueError as e:
                    cells.append(_Cell(f, k.frame, k, reason=str(e)))
                    continue
            ws = read_warnings + [str(w.message) for w in caught]
            for w in ws:
                typer.echo(f"warning: {w}", err=True)
            cells.append(_Cell(f, k.frame, k, obs, warnings=ws))
    return cells


def _earlier(out: Path, stem: str, options: dict, resume: bool) -> dict[tuple[str, str], dict]:
    """With --resume, the cells of the results file OUT/STEM_fit.json of an interrupted batch by
    (file, frame); exit 2 if it was made with other options. Without --resume: none."""
    import json

    from .result import clean_json

    path = out / f"{stem}_fit.json"
    if not resume or not path.exists():
        return {}
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
        cells = d["cells"]
        stored = d["options"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        fail(f"--resume: {path} is not a results file of capjax fit ({type(e).__name__}: {e})")
    now: dict = clean_json(options)
    if stored != now:
        diff = sorted(k for k in set(stored) | set(now) if stored.get(k) != now.get(k))
        fail(f"--resume: {path} was made with other options ({', '.join(diff)}); resume with the same ones")
    return {
        (str(c.get("file")), "" if c.get("frame") is None else str(c.get("frame"))): c
        for c in cells
        if c.get("status") in _RESUMABLE and "table_row" in c
    }


def fit(
    inputs: list[Path] = typer.Argument(
        ...,
        metavar="[SCENE.toml] OBS...",
        help="optionally a scene file first (the forward model: flow or field, rest shape, bending, physical "
        "units; see 'capjax run'), then "
        "side-view contour file(s) (columns x,y, or frame,time_s,x_px,y_px, ...: a cell per frame), "
        "images or masks (.png, .tif, .npy, .npz: one cell each, need --pixel-size), or folders of them; "
        "see docs/guide/inverse.md 'Observations' and 'Many cells'",
    ),
    sigma_edge: Optional[str] = typer.Option(
        None,
        "--sigma-edge",
        help="edge noise: standard deviation of the edge position, in um or with a unit ('20 nm'); default: "
        "estimated from the fit's residuals (the fit starts from the asymmetry of the contour's two halves)",
    ),
    scale_by_residuals: Optional[bool] = typer.Option(
        DEFAULT_NOISE.scale_by_residuals,
        "--scale-by-residuals/--no-scale-by-residuals",
        help="scale the standard errors by chi2/(M-k), i.e. take sigma from the residuals (default: exactly "
        "when --sigma-edge is not given)",
    ),
    correlated_noise: Optional[bool] = typer.Option(
        DEFAULT_NOISE.correlated_noise,
        "--correlated-noise/--no-correlated-noise",
        help="multiply the standard errors by the residual correlation factor f (edge noise correlated along "
        f"the contour; default: where f > {CORRELATION_FACTOR_LIMIT})",
    ),
    max_steps: Optional[int] = typer.Option(
        None, "--max-steps", help="most Levenberg-Marquardt steps per run (default: inverse.fit.fit's, 40)"
    ),
    out: Path = typer.Option(
        Path("fit_out"),
        "--out",
        "-o",
        help="output folder: OUT/STEM_fit.{json,csv,png} for one file, OUT/batch_fit.{json,csv,png} for several "
        "inputs or a folder",
    ),
    units: Optional[str] = typer.Option(
        None, "--units", help="length unit of the file's columns, if the file does not state it (um, nm, px)"
    ),
    pixel_size: Optional[str] = typer.Option(
        None, "--pixel-size", help="pixel size for pixel columns and images: um per pixel, or with a unit ('65 nm')"
    ),
    mask: bool = typer.Option(False, "--mask", help="the images are binary masks (nonzero inside the cell)"),
    edge_blur: str = typer.Option(
        "auto",
        "--edge-blur",
        help="the images' edge blur s, which moves a curved outline inward by curvature x s^2 / 2: 'auto' (measured "
        "from each image's edge profile, and each outline vertex placed where that profile fits the pixels: no pixel "
        "locking), a length ('0.15 um': the PSF, with the pixel's 1/12 px^2; marching squares' outline), or 0 (none)",
    ),
    max_n: Optional[int] = typer.Option(
        None,
        "--max-n",
        help="largest N a fit refines to where the data need it (its discretisation would bias the estimate by "
        "more than 0.3 standard errors); default 96; the scene's N: measure the bias, never refine",
    ),
    view: View = typer.Option(View.silhouette, "--view", help=_VIEW_HELP),
    axis: str = typer.Option(
        "major", "--axis", help="symmetry axis: major, minor, or its angle in degrees (the flow direction is best)"
    ),
    rest: Rest = typer.Option(Rest.sphere, "--rest", help=_REST_HELP),
    flow: Flow = typer.Option(Flow.extensional, "--flow", help="imposed flow (uniaxial extension)"),
    n: Optional[int] = typer.Option(None, "--n", help=_N_HELP + "; default 16, or the scene's [shape] n"),
    viscosity: Optional[float] = typer.Option(
        None, "--viscosity", help="outer viscosity mu in Pa s (with --strain-rate: E_s and G in uN/m)"
    ),
    strain_rate: Optional[float] = typer.Option(None, "--strain-rate", help="strain rate e in 1/s"),
    viscosity_ratio: float = typer.Option(1.0, "--viscosity-ratio", help="inner/outer viscosity lambda"),
    kappa_b: float = typer.Option(0.0, "--kappa-b", help="bending rigidity kappa_b / (a^2 E_s) (0: none)"),
    bending_modulus: Optional[str] = typer.Option(
        None,
        "--bending-modulus",
        help="bending modulus kappa_b held physically (J, or with a unit: '2e-19 J'), instead of --kappa-b",
    ),
    free: Optional[str] = typer.Option(
        None,
        "--free",
        help=_FREE_HELP + " (C is poorly determined by one shape; default Ca_f); with a scene file: "
        "young_modulus or shear_modulus, optionally with C and bending_modulus (default young_modulus)",
    ),
    c: float = typer.Option(1.0, "--C", help=_C_HELP),
    start: Optional[list[str]] = typer.Option(
        None, "--start", metavar="NAME=V,...", help=_START_HELP + "; default the small-deformation estimate"
    ),
    figure: bool = typer.Option(True, "--figure/--no-figure", help="write the observed-vs-fitted figure"),
    check: bool = typer.Option(
        True, "--check/--no-check", help="forward check: a plain simulation at each estimate (fitted_D_forward)"
    ),
    overwrite: bool = typer.Option(False, "--overwrite", help=_OVERWRITE_HELP),
    resume: bool = typer.Option(
        False, "--resume", help="continue an interrupted batch: keep the cells already in OUT's results, fit the rest"
    ),
    workers: Optional[int] = typer.Option(
        None, "--workers", help="fit on a local Dask cluster of K worker processes (default: in this process)"
    ),
    scheduler: Optional[str] = typer.Option(
        None, "--scheduler", help="fit on the Dask cluster of this scheduler address (tcp://host:8786)"
    ),
    batch_size: int = typer.Option(
        8, "--batch-size", help="cells per Dask task, and per write of the results (an interruption loses at most one)"
    ),
    progress: Optional[bool] = typer.Option(
        None, "--progress/--no-progress", help="progress bar over the cells on stderr (default: when it is a terminal)"
    ),
    frame_interval: Optional[str] = typer.Option(
        None, "--frame-interval", help="time between the pages of a TIFF stack (s, or with a unit: '10 ms')"
    ),
    first_frame_time: Optional[str] = typer.Option(
        None, "--first-frame-time", help="time of a stack's first page since the onset of the flow (default 0)"
    ),
    frame_times: Optional[str] = typer.Option(
        None, "--frame-times", metavar="T0,T1,...", help="time of every page of a TIFF stack since the onset"
    ),
    transient: bool = typer.Option(
        False,
        "--transient/--steady",
        help="the frames are one cell's transient after the flow (or, with a field scene, the field) starts "
        "at t = 0 (a time column is needed): fit them jointly (needs --strain-rate, or a scene's [physical] "
        "units); default: each frame is a steady shape, fitted on its own",
    ),
):
    """Fit the stiffness (Ca_f, so E_s = mu e a / Ca_f; optionally C) of every cell of the inputs
    (contour files, a cell per frame; images or masks; folders of them) to observed steady
    side-view contours in extensional flow, as one batch (one compile for all cells).

    Levenberg-Marquardt on the normal distances of the observed meridian to the simulated
    steady shape (exact derivatives by the implicit function theorem). Writes OUT/STEM_fit.json
    (every cell's status, result with standard errors, correlation, warnings and units),
    OUT/STEM_fit.csv (one row per cell, units in the column names) and OUT/STEM_fit.png (observed
    against fitted contours; the fitted shape from a plain forward simulation); STEM is the file's
    stem for one file, `batch` for several inputs or a folder. Existing ones are refused unless
    --overwrite or --resume. A cell that cannot be read or fitted gets its status in the table
    and the others go on. Exit code 0 if all cells converged, 3 if any did not converge or
    failed (results still written), 2 for bad input of the command itself.

    With --workers K (a local Dask cluster) or --scheduler ADDRESS the cells are fitted in chunks
    of --batch-size on the cluster's workers; results are written as chunks finish, and
    --resume continues an interrupted batch.

    With --transient the frames of the file are one cell's transient after the onset of the flow
    (their times since the onset in the time column) and are fitted together
    (`inverse.series.fit_series`: forward-mode derivative through the trajectory); a transient
    also determines C much better than one steady shape. --bending-modulus is held physically there
    too, --sigma-edge may be left out (estimated from the residuals), and a scene file's transient
    may be in flow or in a field.

    With a scene file, --free young_modulus,bending_modulus fits the bending modulus as well (in J
    in the results; marked not determined where the data do not determine it). A contour whose
    outline has a waist (cells touching) is refused as an image's is.

    Without --sigma-edge the edge noise is estimated from each fit's residuals (and the summary
    says so); a given one that disagrees with them by more than a factor 3 is warned about. The
    standard errors take the residual correlation along the contour into account where it is
    needed (--correlated-noise/--no-correlated-noise to force it either way). C held fixed (the
    default, --C 1) is score-tested: a fixed C that the data contradict is named in a warning.
    Each result lists what the data determine (the Fisher information's eigen-directions) and
    marks a fitted C they do not determine as not determined instead of reporting it.

    Example: capjax fit examples/observed_contour_sphere_Ca0.02_C1.csv --sigma-edge 0.02
    --viscosity 1e-3 --strain-rate 100 --out fit_out
    """
    import time

    scene_file, sc = None, None
    if inputs and inputs[0].suffix.lower() == ".toml":
        scene_file, inputs = inputs[0], inputs[1:]
        if not inputs:
            fail(f"{scene_file}: give the observations after the scene file (capjax fit SCENE.toml OBS...)")
        given = [
            name
            for name, value, default in (
                ("--rest", rest, Rest.sphere),
                ("--viscosity", viscosity, None),
                ("--strain-rate", strain_rate, None),
                ("--viscosity-ratio", viscosity_ratio, 1.0),
                ("--kappa-b", kappa_b, 0.0),
                ("--bending-modulus", bending_modulus, None),
                ("--C", c, 1.0),
                ("--start", start, None),
            )
            if value != default and value != []
        ]
        if given:
            fail(f"{given[0]}: the scene file {scene_file} gives the forward model; edit the scene instead")
        sc = _fit_scene(scene_file)
    if sc is not None:
        from . import scenes
        from .held import BENDING_NAME

        try:
            capillary, viscosity, strain_rate, kappa_scene = scenes.forcing(sc)
            free_names = scenes.free_names("young_modulus" if free is None else free, capillary)
            free_bending = BENDING_NAME in free_names
            if free_bending:
                scenes.check_free_bending(sc, strain_rate)
        except ValueError as e:
            fail(f"{scene_file}: {e}" if not str(e).startswith("--") else str(e))
        starts = None  # the scene's E_s and C (`scenes.scene_fit`)
    else:
        free_names = _parse_free("Ca_f" if free is None else free)
        starts = [{"C": c, **s} for s in _parse_starts(start)] or [{"C": c}]
        free_bending = False
    _positive_or_none("--C", c)
    _positive_or_none("--viscosity", viscosity)
    _positive_or_none("--strain-rate", strain_rate)
    if (viscosity is None) != (strain_rate is None):
        fail("--viscosity and --strain-rate: give both (for E_s and G in uN/m) or neither")
    kappa_J = None if bending_modulus is None else _bending_modulus(bending_modulus)
    if sc is not None:
        kappa_J = None if free_bending else kappa_scene  # fitted (started from it), or held
    if kappa_J is not None and kappa_b > 0:
        fail("--bending-modulus holds kappa_b physically and --kappa-b fixes kappa_b / (a^2 E_s): give one")
    if kappa_J is not None and strain_rate is None:
        fail(
            "--bending-modulus: needs --viscosity and --strain-rate "
            "(they set E_s = mu e a / Ca_f, so kappa_b / (a^2 E_s))"
        )
    if transient and strain_rate is None and sc is not None:
        fail(
            f"--transient: {scene_file} has no time scale t_H = mu a / E_s: give its [physical] table "
            "viscosity_out with strain_rate (flow), or permittivity_out with field_strength (field)"
        )
    if transient and strain_rate is None:
        fail("--transient: needs --strain-rate (1/s): it sets the time scale t_H = Ca_f / e of the transient")
    if overwrite and resume:
        fail("--overwrite replaces the earlier results and --resume continues them: give one of them")
    if batch_size < 1:
        fail(f"--batch-size: must be an integer >= 1, got {batch_size}")
    if max_steps is not None and max_steps < 1:
        fail(f"--max-steps: must be an integer >= 1, got {max_steps}")
    from capjax.distributed import check_workers

    try:
        check_workers(workers, scheduler)
    except ValueError as e:
        fail(str(e))
    files = _inputs(inputs)
    single = len(inputs) == 1 and len(files) == 1 and files[0] == inputs[0]
    if transient and not single:
        fail("--transient: fits the frames of one contour file or TIFF stack; give one file")
    if pixel_size is None and any(f.suffix.lower() in IMAGE_SUFFIXES for f in files):
        fail("--pixel-size: needed for the images (um per pixel, or with a unit such as '65 nm')")
    stamps = _frame_times(frame_interval, first_frame_time, frame_times)
    blur = _edge_blur(edge_blur)
    cells = _read_cells(files, sigma_edge, axis, units, pixel_size, mask, view.value, stamps, blur)
    if transient and any(k.contour is not None and k.contour.time_s is None for k in cells):
        fail(
            f"--transient: the frames of {files[0]} have no time stamps: a contour file needs a time column, "
            "a TIFF stack --frame-interval or --frame-times"
        )
    good = [k for k in cells if k.obs is not None]
    if not good:  # nothing to fit: the command's input is bad
        fail(cells[0].reason)
    if sc is not None:
        from . import scenes

        try:
            fit_of_scene = scenes.scene_fit(sc, n, free_bending=free_bending)
        except ValueError as e:
            fail(f"{scene_file}: {e}" if not str(e).startswith("--") else str(e))
        scene, starts = fit_of_scene.problem, [fit_of_scene.start]
        if transient and sc.kinematic_factor_used() != 1.0:
            # the transient's clock is t_H = mu a / E_s (`inverse.series`): another k_f rescales it
            fail(
                f"--transient: {scene_file} sets flow.kinematic_factor = {sc.kinematic_factor_used():g}; a transient "
                "fit runs in t_H = mu a / E_s (kinematic_factor = 1)"
            )
    else:
        # a held bending modulus: the scene carries bending, its kappa_b-hat set per trial (`inverse.held`)
        scene = _flow_scene(rest, 16 if n is None else n, viscosity_ratio, 1.0 if kappa_J is not None else kappa_b)
    if max_n is not None and not (scene.n <= max_n <= 256):
        fail(f"--max-n: must be between the fit's N = {scene.n} and 256, got {max_n}")
    stem = files[0].stem if single else BATCH_STEM
    names = [f"{stem}_fit.{ext}" for ext in ("json", "csv", "png")[: 3 if figure else 2]]
    _output_folder(out, names, overwrite or resume)
    t0 = time.perf_counter()
    options = {
        "sigma_edge": sigma_edge,
        "axis": axis,
        "scene": None if scene_file is None else str(scene_file),
        "view": view.value,
        "frame_interval": frame_interval,
        "first_frame_time": first_frame_time,
        "frame_times": frame_times,
        "rest": rest.value,
        "flow": flow.value,
        "n": scene.n,
        "viscosity_Pa_s": viscosity,
        "strain_rate_per_s": strain_rate,
        "viscosity_ratio": viscosity_ratio,
        "kappa_b": kappa_b,
        "bending_modulus_J": kappa_J,
        "free": list(free_names),
        "C": c,
        "starts": starts,
        "transient": transient,
        "scale_by_residuals": scale_by_residuals,
        "correlated_noise": correlated_noise,
        "max_steps": max_steps,
        "edge_blur": edge_blur,
        "max_n": max_n,
    }
    if transient:
        refused = [k for k in cells if k.obs is None]
        if refused:
            fail(refused[0].reason)
        _fit_transient(
            files[0],
            [k.contour for k in good],
            [k.obs for k in good],
            scene,
            strain_rate,
            viscosity,
            free_names,
            starts,
            options,
            out,
            figure,
            t0,
            dict(
                scale_by_residuals=scale_by_residuals,
                correlated_noise=correlated_noise,
                **({} if max_steps is None else {"max_steps": max_steps}),
                **({} if kappa_J is None else {"bending_modulus": kappa_J}),
            ),
        )
    options = {**options, "units": units, "pixel_size": pixel_size, "mask": mask, "check": check}
    _fit_batch(
        files[0] if single else None,
        files,
        cells,
        scene,
        dict(
            starts=starts,
            free=free_names,
            # a fitted bending modulus: E_s, G and kappa_b in physical units from `held.add_physical_bending`
            viscosity=None if free_bending else viscosity,
            strain_rate=None if free_bending else strain_rate,
            scale_by_residuals=scale_by_residuals,
            correlated_noise=correlated_noise,
            **({} if max_steps is None else {"max_steps": max_steps}),
            **({} if kappa_J is None else {"bending_modulus": kappa_J}),
            **({} if max_n is None else {"max_n": max_n}),
        ),
        options,
        out,
        stem,
        (figure, check, resume, progress),
        (workers, scheduler, batch_size),
        t0,
    )


def _fit_batch(single, files, cells, scene, fit_kw, options, out, stem, flags, cluster, t0):
    """The steady fit of every readable cell as one batch (`inverse.batch.fit_many`), its table
    written as chunks finish, the summary line and the exit code."""
    import sys
    import time

    from tqdm import tqdm

    import capjax
    from capjax.distributed import client_for

    from . import batch, report
    from .held import add_physical_bending
    from .misfit import padded_size

    figure, check, resume, progress = flags
    workers, scheduler, batch_size = cluster
    done = _earlier(out, stem, options, resume)
    records: list = [None] * len(cells)  # JSON records, in the cells' order
    for i, k in enumerate(cells):
        if k.key in done:
            records[i] = done[k.key]
        elif k.obs is None:
            records[i] = report.refused_record(str(k.file), k.frame, k.reason)
    todo = [i for i, k in enumerate(cells) if records[i] is None]
    if done:
        kept = sum(k.key in done for k in cells)
        typer.echo(f"resume: {kept} of {len(cells)} cells already in {out / f'{stem}_fit.json'}")
    pad = max(padded_size(k.obs.n_points) for k in cells if k.obs is not None)  # of all cells: one compile
    figure_cells = []
    title = f"{single.name if single else f'{len(cells)} cells'}\nfit of {', '.join(fit_kw['free'])}"
    title += f" ({options['rest']}, N = {options['n']})"
    show = sys.stderr.isatty() if progress is None else progress
    bar = tqdm(total=len(todo), file=sys.stderr, disable=not show, unit="cell", desc="fit")
    state = {"since_write": 0, "fitted": 0}

    def payload():
        statuses = [r["status"] for r in records if r is not None]
        p = {
            "capjax_version": capjax.__version__,
            "command": "fit",
            **({"contour_file": str(single)} if single else {"inputs": [str(f) for f in files]}),
            "options": options,
            "n_cells": len(cells),
            "n_done": len(statuses),
            "all_converged": len(statuses) == len(cells) and all(s == "converged" for s in statuses),
            "counts": {s.value: statuses.count(s.value) for s in batch.CellStatus},
            "wall_s": time.perf_counter() - t0,
            "cells": [r for r in records if r is not None],
        }
        return p

    def write():
        report.write_json(out / f"{stem}_fit.json", payload())
        report.write_csv(out / f"{stem}_fit.csv", [r["table_row"] for r in records if r is not None])
        state["since_write"] = 0

    units = options["viscosity_Pa_s"], options["strain_rate_per_s"]

    def on_result(cell):
        i = todo[cell.index]
        k = cells[i]
        cell.frame = k.frame
        if cell.result is not None:  # E_s, G and kappa_b (J) of a fitted bending modulus (`inverse.held`)
            add_physical_bending(cell.result, *units)
        records[i] = report.batch_record(str(k.file), k.obs, cell)
        if cell.result is not None and len(figure_cells) < 16:
            figure_cells.append((k.contour, k.obs, cell.result, cell.check))
        label = f"{k.file.name}" + (f" frame {k.frame}" if k.frame is not None else "")
        state["fitted"] += 1
        line = f"[{len(cells) - len(todo) + state['fitted']}/{len(cells)}] {label}: "
        line += cell.summary().replace("\n", "\n  ")
        if show:
            tqdm.write(line, file=sys.stdout)  # above the bar
        else:
            typer.echo(line)
        bar.update(1)
        state["since_write"] += 1
        if state["since_write"] >= batch_size:
            write()

    try:
        with client_for(*((workers, scheduler) if todo else (None, None))) as client:
            batch.fit_many(
                [cells[i].obs for i in todo],
                scene,
                client=client,
                batch_size=batch_size,
                check=check,
                pad_to=pad,
                on_result=on_result,
                **fit_kw,
            )
    except KeyboardInterrupt:
        bar.close()
        write()
        typer.echo(
            f"interrupted; the cells so far are in {out / f'{stem}_fit.json'} (continue with --resume)", err=True
        )
        raise typer.Exit(EXIT_INTERRUPTED) from None
    except ValueError as e:  # the cluster (client_for), or the batch's own arguments
        bar.close()
        fail(str(e))
    bar.close()
    write()
    if figure and figure_cells:
        typer.echo(f"wrote {report.fit_figure(out / f'{stem}_fit.png', figure_cells, title=title)}")
    for ext in ("json", "csv"):
        typer.echo(f"wrote {out / f'{stem}_fit.{ext}'}")
    statuses = [r["status"] for r in records]
    typer.echo(batch.summary_line(statuses))
    raise typer.Exit(EXIT_OK if all(s == "converged" for s in statuses) else EXIT_NUMERICAL)


def _write_fit(out: Path, stem: str, payload: dict, rows: list, cells, title: str):
    """Write `STEM_fit.json`, `STEM_fit.csv` and, given `cells()` (the figure's cells), `STEM_fit.png`."""
    from . import report

    paths = [report.write_json(out / f"{stem}_fit.json", payload), report.write_csv(out / f"{stem}_fit.csv", rows)]
    if cells is not None:
        paths.append(report.fit_figure(out / f"{stem}_fit.png", cells(), title=title))
    for p in paths:
        typer.echo(f"wrote {p}")


def _fit_transient(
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
    noise_kw,
):
    """`capjax fit --transient`: one joint fit of all frames; JSON, CSV (a row per frame) and figure.
    `noise_kw`: the noise options, LM steps and held bending modulus as `series.fit_series` takes them
    (the noise options' None: where needed, as the steady fit; without --sigma-edge the edge noise is
    estimated from the residuals and the summary says so)."""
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
                **noise_kw,
            )
    except ValueError as e:
        fail(str(e).replace("forcing_rate", "--strain-rate"))
    kappa_J = noise_kw.get("bending_modulus")
    if kappa_J is not None and res.success:  # the frames' shapes with the bending held at the fitted radius
        scene = scene.with_physical_bending(kappa_J, viscosity * strain_rate, res.radius_um)
    theta = jnp.asarray([res.values[k] for k in scene.names])
    strain = jnp.asarray(strain_rate * np.asarray(times, float))
    r, y, ok = eqx.filter_jit(series.transient_states)(scene, theta, strain)
    # each frame's simulated shape at its time, in the place of a forward check (`report.csv_row` reports
    # its D where the transient reached the frame: `report.CHECK_REACHED`)
    shapes = [
        types.SimpleNamespace(
            r=np.asarray(r[k]),
            y=np.asarray(y[k]),
            deformation=float(capjax.deformation(r[k], y[k])),
            status="frame_reached",
        )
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
    n: Optional[int] = typer.Option(None, "--n", help=_N_HELP + "; default 16, or the --scene's [shape] n"),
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
    strain_rate_range: Optional[str] = typer.Option(
        None,
        "--strain-rate-range",
        help="LO:HI[:COUNT] in 1/s: robust design over strain rates uniform on [LO, HI] (COUNT Gauss-Legendre "
        "nodes, default 4) for --target-mean-deformation, by L-BFGS (optax)",
    ),
    target_mean_deformation: Optional[float] = typer.Option(
        None, "--target-mean-deformation", help="robust design: the mean steady D over --strain-rate-range"
    ),
    lysis_tension: Optional[float] = typer.Option(
        None,
        "--lysis-tension",
        help="robust design: tension limit in mN/m (RBC lysis ~10) that the maximum tension may exceed only "
        "with probability --exceed-probability; needs --viscosity and --radius-um",
    ),
    exceed_probability: Optional[float] = typer.Option(
        None,
        "--exceed-probability",
        help="robust design: the largest probability over the range of exceeding --lysis-tension (default 0.05)",
    ),
    field_strength_range: Optional[str] = typer.Option(
        None,
        "--field-strength-range",
        help="LO:HI[:COUNT] in V/m: robust design over field strengths uniform on [LO, HI] (COUNT Gauss-Legendre "
        "nodes, default 4) of the field scene --scene, for --target-mean-deformation",
    ),
    scene_file: Optional[Path] = typer.Option(
        None,
        "--scene",
        help="robust design: the scene file of the forward model (a field scene for --field-strength-range, a "
        "flow scene for --strain-rate-range); its [physical] table gives the units (radius, viscosity_out or "
        "permittivity_out)",
    ),
):
    """Choose the stiffness E_s (via Ca_f = mu e a / E_s; optionally C) by gradient so that a capsule
    in extensional flow reaches a target steady deformation, or keeps its maximum membrane
    tension below a limit (the smallest such E_s).

    With --strain-rate-range LO:HI[:COUNT] the design is robust: the mean D over strain rates uniform
    on the range is --target-mean-deformation, and the maximum tension exceeds --lysis-tension with
    probability at most --exceed-probability (inverse.robust_design: Gauss-Legendre quadrature,
    L-BFGS); forward checks at the lowest, middle and highest nodes. --field-strength-range LO:HI[:COUNT]
    (V/m) does the same over field strengths for the field scene --scene SCENE.toml (e.g. an RBC in the
    paper's AC field; Ca_e grows as E0^2).

    Levenberg-Marquardt on log Ca_f with the exact derivative of the steady state; then a
    forward check (a plain simulation at the design, no Newton polish) reports its D and
    tension against the target. Writes OUT/design.json (values nondimensional and, given
    --viscosity, --strain-rate and --radius-um, in uN/m and mN/m); an existing one is refused
    unless --overwrite. Exit code 3 if the design did not converge or the forward check found
    no steady state.

    Example: capjax design --target-deformation 0.1 --viscosity 1e-3 --strain-rate 100
    --radius-um 4 --out design_out
    """
    robust = (strain_rate_range, target_mean_deformation, lysis_tension, exceed_probability)
    if strain_rate_range is not None and field_strength_range is not None:
        fail(
            "--strain-rate-range, --field-strength-range: the operating conditions are strain rates (flow) or "
            "field strengths (field): give one of them"
        )
    if field_strength_range is not None or scene_file is not None:
        _design_robust_scene(
            field_strength_range,
            *robust,
            scene_file,
            dict(
                target_deformation=target_deformation,
                max_tension_mN_per_m=max_tension_mN_per_m,
                strain_rate=strain_rate,
                viscosity=viscosity,
                radius_um=radius_um,
                rest=rest if rest != Rest.sphere else None,
                viscosity_ratio=viscosity_ratio if viscosity_ratio != 1.0 else None,
                kappa_b=kappa_b or None,
            ),
            out=out,
            n=n,
            free=free,
            c=c,
            start=start,
            check=check,
            overwrite=overwrite,
        )
    n = 16 if n is None else n
    if any(v is not None for v in robust):
        _design_robust(
            *robust,
            dict(
                target_deformation=target_deformation,
                max_tension_mN_per_m=max_tension_mN_per_m,
                strain_rate=strain_rate,
                viscosity=viscosity,
                radius_um=radius_um,
            ),
            out=out,
            rest=rest,
            n=n,
            viscosity_ratio=viscosity_ratio,
            kappa_b=kappa_b,
            free=free,
            c=c,
            start=start,
            check=check,
            overwrite=overwrite,
        )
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


def _strain_rate_range(text: str, option: str = "--strain-rate-range", unit: str = "1/s") -> tuple[float, float, int]:
    """LO:HI[:COUNT] of --strain-rate-range or --field-strength-range (0 < LO < HI finite, in `unit`;
    COUNT an integer in 2..32, default 4)."""
    parts = text.split(":")
    try:
        lo, hi = float(parts[0]), float(parts[1])
        count = int(parts[2]) if len(parts) == 3 else 4
        if len(parts) not in (2, 3):
            raise ValueError
    except (ValueError, IndexError):
        fail(f"{option}: expected LO:HI or LO:HI:COUNT ({unit}; COUNT an integer), got {text!r}")
    if not (0 < lo < float("inf") and 0 < hi < float("inf")) or lo >= hi:
        fail(f"{option}: needs 0 < LO < HI (finite, {unit}), got LO = {lo:g}, HI = {hi:g}")
    if not 2 <= count <= 32:
        fail(f"{option}: COUNT is the number of quadrature nodes, an integer in [2, 32], got {count}")
    return lo, hi, count


def _design_robust(
    strain_rate_range, target_mean_deformation, lysis_tension, exceed_probability, single: dict, **kw
) -> None:
    """`capjax design --strain-rate-range ...`: the robust design (`inverse.robust_design`); exits."""
    if strain_rate_range is None:
        fail(
            "--target-mean-deformation, --lysis-tension, --exceed-probability: options of the robust design; "
            "give the operating range --strain-rate-range LO:HI[:COUNT]"
        )
    if single["target_deformation"] is not None or single["max_tension_mN_per_m"] is not None:
        fail(
            "--strain-rate-range: the robust design takes --target-mean-deformation (and --lysis-tension); "
            "--target-deformation and --max-tension-mN-per-m are the single-condition design"
        )
    if single["strain_rate"] is not None:
        fail("--strain-rate: give one strain rate (single-condition design) or --strain-rate-range, not both")
    lo, hi, count = _strain_rate_range(strain_rate_range)
    p = _robust_objective_options("--strain-rate-range", target_mean_deformation, lysis_tension, exceed_probability)
    mu = _positive_or_none("--viscosity", single["viscosity"])
    a = _positive_or_none("--radius-um", single["radius_um"])
    if (mu is None) != (a is None):
        fail("--viscosity, --radius-um: give both (physical units) or neither")
    if lysis_tension is not None and mu is None:
        fail("--lysis-tension: needs --viscosity (Pa s) and --radius-um (um): the tension scale mu e a of the flow")
    free_names = _parse_free(kw["free"])
    starts = _parse_starts([kw["start"]] if kw["start"] else None)
    _positive_or_none("--C", kw["c"])
    import numpy as np

    from . import robust_design as rd
    from .conditions import FlowConditions

    scene = _flow_scene(kw["rest"], kw["n"], kw["viscosity_ratio"], kw["kappa_b"])
    dist = rd.UniformRange(lo, hi, count)
    cond = None
    if mu is not None and a is not None:  # both or neither (checked); the reference rate: the nodes' geometric mean
        v, w = dist.nodes()
        cond = FlowConditions(mu, float(np.exp(np.sum(w * np.log(v)))), a)
    st = {"C": kw["c"], **(starts[0] if starts else {})}
    options = {
        "strain_rate_range": [lo, hi, count],
        "target_mean_deformation": target_mean_deformation,
        "lysis_tension_mN_per_m": lysis_tension,
        "exceed_probability": p,
        "rest": kw["rest"].value,
        "n": kw["n"],
        "viscosity_Pa_s": mu,
        "radius_um": a,
        "viscosity_ratio": kw["viscosity_ratio"],
        "kappa_b": kw["kappa_b"],
        "free": list(free_names),
        "C": kw["c"],
        "start": st,
    }
    _run_robust(scene, dist, (target_mean_deformation, lysis_tension, p), free_names, st, cond, kw, options)


def _robust_objective_options(option: str, target_mean_deformation, lysis_tension, exceed_probability) -> float:
    """Check the robust objective's options of the range `option`; the exceedance probability (default 0.05)."""
    if target_mean_deformation is None:
        fail(f"{option}: needs --target-mean-deformation D (the mean steady deformation over the range)")
    if exceed_probability is not None and lysis_tension is None:
        fail("--exceed-probability: needs --lysis-tension T (mN/m), the limit it is the probability of exceeding")
    p = 0.05 if exceed_probability is None else exceed_probability
    if not 0 < p < 1:
        fail(f"--exceed-probability: must be in the open interval (0, 1), got {p!r}")
    if lysis_tension is not None and not 0 < lysis_tension < float("inf"):
        fail(f"--lysis-tension: must be a positive number (mN/m), got {lysis_tension!r}")
    return p


def _run_robust(scene, dist, objective_options, free_names, st, cond, kw, options) -> None:
    """Check (exit 2 naming the option), run `robust_design.design_robust`, write OUT/design.json; exits."""
    import capjax

    from . import robust_design as rd

    target_mean_deformation, lysis_tension, p = objective_options
    try:
        objective = rd.RobustObjective(
            target_mean_deformation, None if lysis_tension is None else lysis_tension * 1e-3, p
        )
        rd.check_robust_input(scene, dist, objective, free=free_names, conditions=cond, options=rd.RobustOptions())
    except ValueError as e:
        msg = str(e)
        for field, option in (("target_mean_deformation: ", "--target-mean-deformation: "), ("free: ", "--free: ")):
            msg = msg.replace(field, option) if msg.startswith(field) else msg
        fail(msg)
    out = kw["out"]
    _output_folder(out, ["design.json"], kw["overwrite"])
    res = rd.design_robust(scene, dist, objective, free=free_names, start=st, conditions=cond, check=kw["check"])
    payload = {
        "capjax_version": capjax.__version__,
        "command": "design",
        "robust": True,
        "options": options,
        **res.to_dict(),
    }
    from .report import write_json

    path = write_json(out / "design.json", payload)
    typer.echo(res.summary())
    typer.echo(f"wrote {path}")
    good = res.success and all(fc["status"] == "steady_state" for fc in res.forward_checks)
    raise typer.Exit(EXIT_OK if good else EXIT_NUMERICAL)


def _design_robust_scene(
    field_strength_range,
    strain_rate_range,
    target_mean_deformation,
    lysis_tension,
    exceed_probability,
    scene_file,
    given: dict,
    **kw,
) -> None:
    """`capjax design --scene SCENE.toml --field-strength-range ...` (or `--strain-rate-range` with a flow
    scene): the robust design of the scene's forward model over the range; exits."""
    if scene_file is None:
        fail(
            "--field-strength-range: needs --scene FIELD.toml, the field scene (fluids, membrane, rest shape) "
            "whose field strength ranges over it"
        )
    option = "--field-strength-range" if field_strength_range is not None else "--strain-rate-range"
    if field_strength_range is None and strain_rate_range is None:
        fail("--scene: the scene form of the robust design; give --field-strength-range or --strain-rate-range")
    if given["target_deformation"] is not None or given["max_tension_mN_per_m"] is not None:
        fail(
            f"{option}: the robust design takes --target-mean-deformation (and --lysis-tension); "
            "--target-deformation and --max-tension-mN-per-m are the single-condition design"
        )
    for name, key in (
        ("--strain-rate", "strain_rate"),
        ("--viscosity", "viscosity"),
        ("--radius-um", "radius_um"),
        ("--rest", "rest"),
        ("--viscosity-ratio", "viscosity_ratio"),
        ("--kappa-b", "kappa_b"),
    ):
        if given[key] is not None:
            fail(f"{name}: the scene file {scene_file} gives the forward model and its units; edit the scene instead")
    if field_strength_range is not None:
        lo, hi, count = _strain_rate_range(field_strength_range, "--field-strength-range", "V/m")
    else:
        lo, hi, count = _strain_rate_range(strain_rate_range)
    p = _robust_objective_options(option, target_mean_deformation, lysis_tension, exceed_probability)
    free_names = _parse_free(kw["free"].replace("Ca_e", "Ca_f"))
    starts = _parse_starts([kw["start"].replace("Ca_e", "Ca_f")] if kw["start"] else None)
    _positive_or_none("--C", kw["c"])
    if kw["n"] is not None and (kw["n"] < 8 or kw["n"] > 128 or kw["n"] % 2):
        fail(f"--n: the number of intervals N must be even, 8..128, got {kw['n']}")
    sc = _fit_scene(scene_file)
    import numpy as np

    from . import robust_design as rd
    from . import scenes
    from .conditions import FieldConditions, FlowConditions

    field = sc.electric is not None
    if field != (field_strength_range is not None):
        what = "a field scene" if field else "a flow scene"
        fail(f"{option}: {scene_file} is {what}; give {'--field-strength-range' if field else '--strain-rate-range'}")
    try:
        scenes.forcing(sc)  # the scene's tables the design cannot take, named
        phys = {} if sc.physical is None else dict(sc.physical.si)
        if "bending_modulus" in phys:
            raise ValueError(
                "physical.bending_modulus: the robust design holds kappa_b / (a^2 E_s) fixed while E_s is "
                "designed, not kappa_b; give membrane.kappa_b instead"
            )
    except ValueError as e:
        fail(f"{scene_file}: {e}")
    cap = "Ca_e" if field else "Ca_f"
    free_names = tuple(cap if k == "Ca_f" else k for k in free_names)
    st = {"C": kw["c"], **{(cap if k == "Ca_f" else k): v for k, v in (starts[0] if starts else {}).items()}}
    dist = rd.UniformRange(lo, hi, count)
    v, w = dist.nodes()
    reference = float(np.exp(np.sum(w * np.log(v))))  # the nodes' geometric mean
    a = None if "radius" not in phys else phys["radius"] * 1e6
    cond = None
    if field and a is not None and "permittivity_out" in phys:
        cond = FieldConditions(phys["permittivity_out"], reference, a)
    elif not field and a is not None and "viscosity_out" in phys:
        cond = FlowConditions(phys["viscosity_out"], reference, a)
    if lysis_tension is not None and cond is None:
        fail(
            f"--lysis-tension: {scene_file} needs [physical] radius and "
            f"{'permittivity_out' if field else 'viscosity_out'}: the tension scale of the forcing"
        )
    try:  # last: building a field problem takes seconds
        problem = scenes.scene_fit(sc, kw["n"]).problem
    except ValueError as e:
        fail(f"{scene_file}: {e}")
    options = {
        "scene": str(scene_file),
        ("field_strength_range" if field else "strain_rate_range"): [lo, hi, count],
        "target_mean_deformation": target_mean_deformation,
        "lysis_tension_mN_per_m": lysis_tension,
        "exceed_probability": p,
        "n": problem.n,
        "free": list(free_names),
        "C": kw["c"],
        "start": st,
    }
    _run_robust(problem, dist, (target_mean_deformation, lysis_tension, p), free_names, st, cond, kw, options)


# last: `capjax.cli` loads this module (its entry point) at its own import, so it must find
# `register` and the commands already defined whichever of the two is imported first
from capjax.cli import EXIT_INTERRUPTED, EXIT_NUMERICAL, EXIT_OK, fail  # noqa: E402
