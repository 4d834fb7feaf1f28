# ruff: noqa: E501  (the table of cases is one row per case)
"""Hostile-input audit (issue 17): a fixed, named list of bad (and a few valid) inputs, each run in
its own process with a time limit, each outcome classified.

    python benchmarks/hostile_inputs.py [--out benchmarks/reports/hostile_inputs.md] [--jobs 2]
        [--timeout 60] [--python PATH] [--pythonpath DIR] [--only CATEGORY[,CATEGORY]] [-k TEXT] [--list]

A case is a folder of files, the `capjax` command lines to run in it (all but the last set up
the case, e.g. a first run whose result the last must keep) or a Python snippet (the API cases),
the words one of which a clear message names, and whether the input is valid. Each runs in a new
Python (`--python`, with `--pythonpath` first on its path: the audit of another checkout)
through `capjax.cli.main`. Outside the `real` cases the compiled steps of `capjax run` and the
solvers of `fit`/`design` are stubs that stop the process once reached ("reached the solver"),
so nothing compiles; the `real` cases (outputs and resume, numerical edge cases) run small
simulations (N = 8, t_end 0.1) and get twice the time limit.

Outcomes:
- clear: exit 2 and one line `capjax: error: ...`, the last on stderr (before it only warnings),
  naming one of the case's words;
- unclear: exit 2, but the message is not one such line, or names none of the words;
- traceback: a Python traceback, exit 1 or another code;
- hang: past the time limit;
- loss: a result that existed before the last command changed (or the command reached the
  solver with it in its output folder), without --overwrite or --resume;
- wrong: a bad input accepted (exit 0 or 3, or it reached the solver), or a valid one refused;
- ok: a valid input that ran (exit 0 or 3; a named numerical stop is exit 3).

Writes the counts per category and the per-case listing to `--out` (Markdown) and prints them.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import hashlib
import json
import math
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OUTCOMES = ("clear", "unclear", "traceback", "hang", "loss", "wrong", "ok")
OVERRIDES = ("--overwrite", "--resume")

# the child: runs the set-up command lines quietly, records the protected files, then the last one
RUNNER = r"""
import contextlib, hashlib, importlib, io, json, sys
from pathlib import Path

spec = json.loads(sys.argv[1])
SOLVERS = [("capjax.run", "_snapshot"), ("capjax.run", "_integrate_segment"), ("inverse.fit", "multistart"),
           ("inverse.series", "multistart"), ("inverse.design", "_solve")]


class Reached(BaseException):
    pass


def reached(*args, **kwargs):
    raise Reached


def protect():
    digests = {p: hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in spec["protect"] if Path(p).is_file()}
    Path(".protected.json").write_text(json.dumps(digests))


if spec["setup"]:
    exec(compile(spec["setup"], "<setup>", "exec"), {})
if spec["code"]:
    protect()
    import jax

    jax.config.update("jax_enable_x64", True)
    try:
        exec(compile(spec["code"], "<case>", "exec"), {})
    except (ValueError, TypeError) as e:
        print(f"capjax: error: {e}", file=sys.stderr)
        sys.exit(2)
    sys.exit(0)
from capjax.cli import main

for argv in spec["steps"][:-1]:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()) as err:
        code = main(argv)
    if code not in (0, 3):
        print(f"audit: set-up `capjax {' '.join(argv)}` exited {code}: {err.getvalue()[-400:]}", file=sys.stderr)
        sys.exit(90)
protect()
if spec["stub"]:
    for module, name in SOLVERS:
        try:
            setattr(importlib.import_module(module), name, reached)
        except (ImportError, AttributeError):
            pass
try:
    code = main(spec["steps"][-1])
except Reached:
    print("audit: reached the solver", file=sys.stderr)
    code = 91
if code in (0, 3) and spec["readable"]:
    import xarray as xr

    try:
        xr.open_dataset(spec["readable"], engine="h5netcdf").load()
    except Exception as e:
        print(f"audit: {spec['readable']} unreadable after the run: {e}", file=sys.stderr)
        code = 92
sys.exit(code)
"""
SETUP_FAILED, REACHED, UNREADABLE = 90, 91, 92

# a small result file for `plot` (what `capjax run` writes, without the run)
FAKE_RESULT = """
import numpy as np, xarray as xr
th = np.linspace(0, np.pi, 9)
k = 4
def var(a):
    return (("time", "node"), np.asarray(a))
ds = xr.Dataset(
    {"r": var([np.sin(th)] * k), "y": var([(1 + 0.1 * i) * np.cos(th) for i in range(k)]),
     "arc_length": var([th] * k), "tension_s": var([0.1 * i * np.cos(th) for i in range(k)]),
     "tension_phi": var(np.zeros((k, 9))), "tension_mean": var(np.zeros((k, 9))),
     "deformation": ("time", np.linspace(0, 0.1, k)), "area_change_percent": ("time", np.linspace(0, 2, k))},
    coords={"time": np.arange(k, dtype=float)}, attrs={"status": "end_time", "time_unit": "t_H"})
ds.to_netcdf("fake.nc", engine="h5netcdf")
ds[["r", "y", "arc_length", "deformation"]].to_netcdf("thin.nc", engine="h5netcdf")
xr.Dataset({"foo": ("x", np.arange(3.0))}).to_netcdf("other.nc", engine="h5netcdf")
data = open("fake.nc", "rb").read()
open("truncated.nc", "wb").write(data[: len(data) // 2])
"""

# --------------------------------------------------------------------------------------------
# the inputs


DROP = {
    "scene": {"name": '"drop"'},
    "shape": {"kind": '"evans_fung"', "n": "8"},
    "membrane": {"law": '"drop"', "tension": "0.2"},
    "flow": {"Ca_f": "-0.5"},
    "run": {"t_end": "0.1", "save_every": "0.05", "volume_limit": "0.5"},
}


def scene(changes: dict[str, str | None] | None = None, **tables: str) -> str:
    """The drop scene (N = 8, t_end 0.1) as TOML, with `table.key` set to raw TOML (None: removed);
    `tables` adds raw text as tables."""
    d = {t: dict(v) for t, v in DROP.items()}
    for dotted, v in (changes or {}).items():
        t, k = dotted.split(".", 1)
        if v is None:
            d.get(t, {}).pop(k, None)
        else:
            d.setdefault(t, {})[k] = v
    text = "".join(f"[{t}]\n" + "".join(f"{k} = {v}\n" for k, v in keys.items()) + "\n" for t, keys in d.items())
    return text + "".join(f"[{t}]\n{body}\n" for t, body in tables.items())


SKALAK = {"membrane.law": '"skalak"', "membrane.tension": None}


def outline(k: int, a: float = 4.0, b: float = 3.0) -> list[tuple[float, float]]:
    return [(a * math.cos(2 * math.pi * i / k), b * math.sin(2 * math.pi * i / k)) for i in range(k)]


def csv(points, header: str = "x_um,y_um") -> str:
    return header + "\n" + "".join(f"{x!r},{y!r}\n" for x, y in points)


def meridian(k: int) -> str:
    th = [math.pi * i / (k - 1) for i in range(k)]
    return "# r y\n" + "".join(
        f"{0.0 if i in (0, k - 1) else math.sin(t)!r} {math.cos(t)!r}\n" for i, t in enumerate(th)
    )


JUNK = bytes(range(256)) * 8
BASE_FILES = {
    "scene.toml": scene(),
    "observed.csv": csv(outline(64)),
    "junk.bin": JUNK,
    "a_file": "a plain file\n",
    "a_folder/": None,
}
FIT = ("--sigma-edge", "0.02", "--no-figure", "--out", "fit")
RUN = ("--out", "out", "--no-progress", "--no-figure")
FIRST_RUN = ["run", "scene.toml", "--out", "out", "--no-progress", "--no-figure"]
API = "import numpy as np, jax, jax.numpy as jnp, capjax\nr, y = capjax.sphere(8)\nlaw = capjax.Skalak.from_young(1.0, 1.0)\n"


@dataclasses.dataclass(frozen=True)
class Case:
    category: str
    name: str
    steps: tuple[tuple[str, ...], ...] = ()  # capjax command lines; the last is the one judged
    code: str = ""  # or: a Python snippet (ValueError / TypeError: refused)
    files: dict = dataclasses.field(default_factory=dict)  # path -> text or bytes (None: a folder)
    words: tuple[str, ...] = ()  # a clear message names one of them (any case)
    valid: bool = False
    real: bool = False  # runs real simulations (no stubs; twice the time limit)
    protect: tuple[str, ...] = ()  # results the last command must keep (without --overwrite / --resume)
    readable: str = ""  # a result file that must open after a run that ended with exit 0 or 3
    setup: str = ""  # Python run in the folder first (e.g. FAKE_RESULT)


def cli(category, name, *argv, **kw) -> Case:
    return Case(category, name, steps=(tuple(argv),), **kw)


def api(category, name, code, **kw) -> Case:
    return Case(category, name, code=API + code, **kw)


# the categories: scene files, scene values, options, contour files, outputs and resume, Python API, numerical
SF, SV, OP, CF, OR, PY, NU = (
    "scene files",
    "scene values",
    "CLI options",
    "contour and image files",
    "outputs and resume",
    "Python API",
    "numerical edge cases",
)


def bad_scene(name: str, changes=None, words=(), command="run", **tables) -> Case:
    """`capjax run s.toml` (or `info`) on the drop scene with `changes`."""
    args = ("run", "s.toml", *RUN) if command == "run" else ("info", "s.toml")
    return cli(SV, name, *args, files={"s.toml": scene(changes, **tables)}, words=words)


def scene_file(name: str, data, words=("s.toml",), command="run", path="s.toml") -> Case:
    args = ("run", path, *RUN) if command == "run" else ("info", path)
    return cli(SF, name, *args, files={} if data is ... else {path: data}, words=words)


# fmt: off
CASES: list[Case] = [
    # ---- scene files -------------------------------------------------------------------
    scene_file("empty file", ""),
    scene_file("empty file (info)", "", command="info"),
    scene_file("comments only", "# nothing here\n"),
    scene_file("binary junk", JUNK),
    scene_file("not UTF-8 (latin-1 description)", scene({"scene.description": '"é"'}).encode("latin-1")),
    scene_file("NUL byte", scene() + "\0"),
    scene_file("malformed TOML", "[shape\nn = 8\n", words=("s.toml", "toml")),
    scene_file("a table twice", scene() + '[scene]\nname = "x"\n', words=("s.toml", "toml", "scene")),
    scene_file("a folder", None),
    scene_file("missing file", ...),
    cli(SF, "unknown table [shap]", "run", "s.toml", *RUN, files={"s.toml": scene() + "[shap]\nn = 8\n"}, words=("shap",)),
    cli(SF, "unknown key shape.nn", "run", "s.toml", *RUN, files={"s.toml": scene({"shape.nn": "8"})}, words=("nn",)),
    cli(SF, "table as a value (shape = 5)", "run", "s.toml", *RUN, files={"s.toml": "shape = 5\n"}, words=("shape",)),
    cli(SF, "table as a value (scene = 5)", "info", "s.toml", files={"s.toml": "scene = 5\n[shape]\nn = 8\n"}, words=("scene",)),
    cli(SF, "description of 5 MB", "info", "s.toml", files={"s.toml": scene({"scene.description": '"' + "x" * 5_000_000 + '"'})},
        words=("description", "s.toml")),
    cli(SF, "name of 100 kB", "run", "s.toml", *RUN, files={"s.toml": scene({"scene.name": '"' + "x" * 100_000 + '"'})},
        words=("name",)),
    cli(SF, "name with a slash", "run", "s.toml", *RUN, files={"s.toml": scene({"scene.name": '"a/b"'})}, words=("name",)),
    cli(SF, "empty name", "run", "s.toml", *RUN, files={"s.toml": scene({"scene.name": '""'})}, words=("name",)),
    cli(SF, "file stem with spaces, no name", "run", "my scene.toml", *RUN, files={"my scene.toml": scene({"scene.name": None})},
        words=("name", "my scene")),
    cli(SF, "contour file missing (info)", "info", "s.toml",
        files={"s.toml": scene({"shape.kind": '"contour"', "shape.file": '"cell.txt"', **SKALAK})}, words=("cell.txt",)),
    cli(SF, "contour file missing (run)", "run", "s.toml", *RUN,
        files={"s.toml": scene({"shape.kind": '"contour"', "shape.file": '"cell.txt"', **SKALAK})}, words=("cell.txt",)),
    cli(SF, "contour file is a folder", "info", "s.toml",
        files={"s.toml": scene({"shape.kind": '"contour"', "shape.file": '"a_folder"', **SKALAK})}, words=("a_folder",)),
    cli(SF, "valid scene (info)", "info", "scene.toml", valid=True),
    # ---- scene values ------------------------------------------------------------------
    bad_scene("shape.n = 7 (odd)", {"shape.n": "7"}, ("shape.n",)),
    bad_scene("shape.n = 10^30", {"shape.n": "1" + "0" * 30}, ("shape.n",)),
    bad_scene('shape.kind = "cube"', {"shape.kind": '"cube"'}, ("shape.kind",)),
    bad_scene("legendre_p2 epsilon = 5", {"shape.kind": '"legendre_p2"', "shape.epsilon": "5.0"}, ("epsilon",)),
    bad_scene("epsilon = nan, unused (evans_fung)", {"shape.epsilon": "nan"}, ("epsilon",)),
    bad_scene("membrane.C = nan", {**SKALAK, "membrane.C": "nan"}, ("membrane.C",)),
    bad_scene("membrane.kappa_b = -1e-3", {"membrane.kappa_b": "-1e-3"}, ("kappa_b",)),
    bad_scene('membrane.law = "rubber"', {"membrane.law": '"rubber"'}, ("membrane.law",)),
    bad_scene("flow.Ca_f = inf", {"flow.Ca_f": "inf"}, ("Ca_f",)),
    bad_scene("flow.Ca_f = 10^400 (integer)", {"flow.Ca_f": "1" + "0" * 400}, ("Ca_f",)),
    bad_scene("flow.Ca_f = a date", {"flow.Ca_f": "1979-05-27"}, ("Ca_f",)),
    bad_scene("flow.viscosity_ratio = 0", {"flow.viscosity_ratio": "0.0"}, ("viscosity_ratio",)),
    bad_scene("run.max_steps = 0", {"run.max_steps": "0"}, ("max_steps",)),
    bad_scene("run.max_steps = 10^30", {"run.max_steps": "1" + "0" * 30}, ("max_steps",)),
    bad_scene("run.t_end = nan", {"run.t_end": "nan"}, ("t_end",)),
    bad_scene("run.t_end = 1e300", {"run.t_end": "1e300"}, ("t_end", "save", "snapshots")),
    bad_scene("run.save_every = 1e-9 (t_end 100)", {"run.t_end": "100.0", "run.save_every": "1e-9"},
              ("save_every", "snapshots")),
    bad_scene("run.save_every = 1e-6 (t_end 100, 10^8 saves)", {"run.t_end": "100.0", "run.save_every": "1e-6"},
              ("save_every", "snapshots")),
    cli(SV, "run.save_every > run.t_end (end state only)", "run", "s.toml", *RUN, files={"s.toml": scene({"run.save_every": "200.0"})},
        valid=True),
    bad_scene('run.solver = "rk4"', {"run.solver": '"rk4"'}, ("solver",)),
    bad_scene('run.solver = "euler" without dt', {"run.solver": '"euler"'}, ("dt",)),
    bad_scene("run.dt = -1", {"run.dt": "-1.0"}, ("run.dt",)),
    bad_scene("run.volume_limit = 2", {"run.volume_limit": "2.0"}, ("volume_limit",)),
    bad_scene('physical.radius = "5" (no unit)', physical='radius = "5"', words=("radius",)),
    bad_scene('physical.radius = "-5 um"', physical='radius = "-5 um"', words=("radius",)),
    bad_scene('physical.radius = "nan um"', physical='radius = "nan um"', words=("radius",)),
    bad_scene("strain rate without viscosity", {**SKALAK, "flow.Ca_f": None}, ("viscosity",),
              physical='radius = "4 um"\nyoung_modulus = "6 uN/m"\nstrain_rate = "10 1/s"'),
    bad_scene("Ca_f given and derived", SKALAK, ("Ca_f",),
              physical='radius = "4 um"\nyoung_modulus = "6 uN/m"\nstrain_rate = "10 1/s"\nviscosity_out = "1 mPa*s"'),
    bad_scene("[electric] without Ca_e", None, ("Ca_e",), electric="sigma_r = 10.0\nCm = 50.0"),
    bad_scene('electric.omega_unit = "hz"', None, ("omega_unit",),
              electric='Ca_e = 0.3\nsigma_r = 10.0\nCm = 50.0\nomega_unit = "hz"'),
    # ---- command-line options ---------------------------------------------------------
    cli(OP, "run --n 7", "run", "scene.toml", *RUN, "--n", "7", words=("--n", "shape.n")),
    cli(OP, "run --n x", "run", "scene.toml", *RUN, "--n", "x", words=("--n",)),
    cli(OP, "run --n 100000", "run", "scene.toml", *RUN, "--n", "100000", words=("--n", "shape.n")),
    cli(OP, "run --bogus", "run", "scene.toml", "--bogus", words=("--bogus",)),
    cli(OP, "run without a scene", "run", words=("scene",)),
    cli(OP, "info with an extra argument", "info", "scene.toml", "extra", words=("extra",)),
    cli(OP, "no command", "--no-such-thing", words=("--no-such-thing",)),
    cli(OP, "--debug on a bad scene", "--debug", "run", "s.toml", *RUN, files={"s.toml": scene({"shape.n": "7"})},
        words=("shape.n",)),
    cli(OP, "fit without --sigma-edge", "fit", "observed.csv", words=("--sigma-edge",)),
    cli(OP, "fit --sigma-edge -1", "fit", "observed.csv", *FIT, "--sigma-edge", "-1", words=("sigma",)),
    cli(OP, "fit --sigma-edge '20 s'", "fit", "observed.csv", *FIT, "--sigma-edge", "20 s", words=("sigma",)),
    cli(OP, "fit --units s (not a length)", "fit", "c.csv", *FIT, "--units", "s", files={"c.csv": csv(outline(64), "x,y")},
        words=("units",)),
    cli(OP, "fit --axis up", "fit", "observed.csv", *FIT, "--axis", "up", words=("axis",)),
    cli(OP, "fit --free E_s", "fit", "observed.csv", *FIT, "--free", "E_s", words=("--free",)),
    cli(OP, "fit --start Ca_f=-1", "fit", "observed.csv", *FIT, "--start", "Ca_f=-1", words=("--start",)),
    cli(OP, "fit --n 7", "fit", "observed.csv", *FIT, "--n", "7", words=("--n",)),
    cli(OP, "fit --kappa-b -1", "fit", "observed.csv", *FIT, "--kappa-b", "-1", words=("kappa-b",)),
    cli(OP, "fit --transient without --strain-rate", "fit", "observed.csv", *FIT, "--transient", words=("--strain-rate",)),
    cli(OP, "fit --viscosity without --strain-rate", "fit", "observed.csv", *FIT, "--viscosity", "1e-3",
        words=("--strain-rate",)),
    cli(OP, "fit, valid (stubbed)", "fit", "observed.csv", *FIT, valid=True),
    cli(OP, "design without a target", "design", words=("target", "tension")),
    cli(OP, "design --target-deformation 2", "design", "--target-deformation", "2", words=("--target-deformation",)),
    cli(OP, "design --target-deformation nan", "design", "--target-deformation", "nan", words=("--target-deformation",)),
    cli(OP, "design --max-tension without physical", "design", "--max-tension-mN-per-m", "10", words=("--viscosity",)),
    cli(OP, "design --radius-um -4", "design", "--target-deformation", "0.1", "--viscosity", "1e-3", "--strain-rate", "100",
        "--radius-um", "-4", words=("--radius-um",)),
    cli(OP, "design --rest cube", "design", "--target-deformation", "0.1", "--rest", "cube", words=("--rest",)),
    cli(OP, "design, valid (stubbed)", "design", "--target-deformation", "0.1", "--out", "d", valid=True),
    cli(OP, "plot --times a,b", "plot", "fake.nc", "--times", "a,b", setup=FAKE_RESULT, words=("--times",)),
    cli(OP, "plot --times 1e9 (after the end)", "plot", "fake.nc", "--times", "1e9", setup=FAKE_RESULT, words=("--times",)),
    cli(OP, "plot, valid", "plot", "fake.nc", "--out", "fig.png", setup=FAKE_RESULT, valid=True),
    # ---- contour and image files -------------------------------------------------------
    cli(CF, "fit: missing file", "fit", "none.csv", *FIT, words=("none.csv",)),
    cli(CF, "fit: a folder", "fit", "a_folder", *FIT, words=("a_folder",)),
    cli(CF, "fit: empty file", "fit", "c.csv", *FIT, files={"c.csv": ""}, words=("c.csv",)),
    cli(CF, "fit: binary junk", "fit", "junk.bin", *FIT, words=("junk.bin",)),
    cli(CF, "fit: not UTF-8", "fit", "c.csv", *FIT, files={"c.csv": ("# é\n" + csv(outline(64))).encode("latin-1")},
        words=("c.csv",)),
    cli(CF, "fit: one column", "fit", "c.csv", *FIT, "--units", "um", files={"c.csv": "".join(f"{x}\n" for x, _ in outline(64))},
        words=("column",)),
    cli(CF, "fit: a NaN row", "fit", "c.csv", *FIT, files={"c.csv": csv(outline(64)[:30] + [(math.nan, 1.0)] + outline(64)[30:])},
        words=("nan", "finite")),
    cli(CF, "fit: 10 points", "fit", "c.csv", *FIT, files={"c.csv": csv(outline(10))}, words=("points",)),
    cli(CF, "fit: a repeated point", "fit", "c.csv", *FIT, files={"c.csv": csv(outline(64)[:20] + outline(64)[19:])},
        words=("duplicate", "repeated", "coincide")),
    cli(CF, "fit: figure eight", "fit", "c.csv", *FIT,
        files={"c.csv": csv([(4 * math.sin(t), 3 * math.sin(t) * math.cos(t)) for t in (2 * math.pi * (i + 0.5) / 64 for i in range(64))])},
        words=("intersect", "cross")),
    cli(CF, "fit: open curve", "fit", "c.csv", *FIT, files={"c.csv": csv(outline(64)[:44])}, words=("open", "gap")),
    cli(CF, "fit: two cells in one frame", "fit", "c.csv", *FIT,
        files={"c.csv": csv(outline(64) + [(x + 20, y) for x, y in outline(64)])}, words=("outlines", "cells")),
    cli(CF, "fit: no units", "fit", "c.csv", *FIT, files={"c.csv": csv(outline(64), "x,y")}, words=("unit",)),
    cli(CF, "fit: pixels without a pixel size", "fit", "c.csv", *FIT, files={"c.csv": csv(outline(64), "x_px,y_px")},
        words=("pixel",)),
    cli(CF, "fit: --pixel-size 0.1 (um, as the help says)", "fit", "c.csv", *FIT, "--pixel-size", "0.1",
        files={"c.csv": csv([(10 * x, 10 * y) for x, y in outline(64)], "x_px,y_px")}, valid=True),
    cli(CF, "fit: a round cell (21 points)", "fit", "c.csv", *FIT, files={"c.csv": csv(outline(21, 2.0, 2.0))}, valid=True),
    cli(CF, "fit: 20 000 points", "fit", "c.csv", *FIT, files={"c.csv": csv(outline(20_000))}, valid=True),
    cli(CF, "fit: 200 000 points", "fit", "c.csv", *FIT, files={"c.csv": csv(outline(200_000))}, valid=True),
    cli(CF, "scene contour: NaN", "info", "s.toml", files={"cell.txt": meridian(16).replace("1.0\n", "nan\n", 1),
        "s.toml": scene({"shape.kind": '"contour"', "shape.file": '"cell.txt"', **SKALAK})}, words=("cell.txt", "contour")),
    cli(CF, "scene contour: south to north", "info", "s.toml",
        files={"cell.txt": "\n".join(reversed(meridian(16).splitlines()[1:])),
               "s.toml": scene({"shape.kind": '"contour"', "shape.file": '"cell.txt"', **SKALAK})},
        words=("cell.txt", "contour")),
    cli(CF, "scene contour: empty file", "info", "s.toml", files={"cell.txt": "",
        "s.toml": scene({"shape.kind": '"contour"', "shape.file": '"cell.txt"', **SKALAK})}, words=("cell.txt", "contour")),
    cli(CF, "scene contour: 20 000 points (info)", "info", "s.toml", files={"cell.txt": meridian(20_000),
        "s.toml": scene({"shape.kind": '"contour"', "shape.file": '"cell.txt"', **SKALAK})}, valid=True),
    api(CF, "read_image: missing file", "from inverse.observe import read_image\nread_image('none.png')", words=("none.png",)),
    api(CF, "read_image: junk .png", "from inverse.observe import read_image\nread_image('junk.png')",
        files={"junk.png": JUNK}, words=("junk.png",)),
    api(CF, "contour_from_mask: empty mask", "from inverse.observe import contour_from_mask\n"
        "contour_from_mask(np.zeros((20, 20), bool), 0.1)", words=("empty", "mask")),
    api(CF, "contour_from_mask: pixel size -1", "from inverse.observe import contour_from_mask\n"
        "m = np.zeros((40, 40), bool); m[10:30, 12:28] = True\ncontour_from_mask(m, -1)", words=("pixel",)),
    api(CF, "contour_from_mask: a cell and a speck (largest kept)", "from inverse.observe import contour_from_mask\n"
        "m = np.zeros((60, 60), bool); m[5:25, 5:25] = True; m[40:43, 40:43] = True\ncontour_from_mask(m, 0.1)",
        valid=True),
    api(CF, "contour_from_mask: two cells of similar size", "from inverse.observe import contour_from_mask\n"
        "m = np.zeros((60, 60), bool); m[5:25, 5:25] = True; m[35:55, 30:58] = True\ncontour_from_mask(m, 0.1)",
        words=("objects", "cells", "one cell")),
    # ---- outputs and resume ------------------------------------------------------------
    Case(OR, "run over a finished result, no flag", steps=(tuple(FIRST_RUN), tuple(FIRST_RUN)), real=True,
         protect=("out/drop.nc",), words=("--overwrite", "--resume")),
    Case(OR, "run --overwrite over a finished result", steps=(tuple(FIRST_RUN), (*FIRST_RUN, "--overwrite")), real=True,
         valid=True, readable="out/drop.nc"),
    Case(OR, "run --resume to a later t_end", steps=(tuple(FIRST_RUN), ("run", "later.toml", *RUN, "--resume")),
         files={"later.toml": scene({"run.t_end": "0.15"})}, real=True, valid=True, readable="out/drop.nc"),
    Case(OR, "run --resume --overwrite", steps=(tuple(FIRST_RUN), (*FIRST_RUN, "--resume", "--overwrite")), real=True,
         words=("--overwrite", "--resume")),
    Case(OR, "run --resume with a changed scene", steps=(tuple(FIRST_RUN), ("run", "c.toml", *RUN, "--resume")),
         files={"c.toml": scene({**SKALAK, "membrane.C": "2.0"})}, real=True, protect=("out/drop.nc",),
         words=("differ",)),
    Case(OR, "run max_steps = 0 over a finished result", steps=(tuple(FIRST_RUN), ("run", "m.toml", *RUN)),
         files={"m.toml": scene({"run.max_steps": "0"})}, real=True, protect=("out/drop.nc",), words=("max_steps",)),
    cli(OR, "run --resume, no result", "run", "scene.toml", *RUN, "--resume", words=("drop.nc",)),
    cli(OR, "run --resume on junk", "run", "scene.toml", *RUN, "--resume", files={"out/drop.nc": JUNK}, words=("drop.nc",)),
    cli(OR, "run --resume on a NetCDF that is not a result", "run", "scene.toml", *RUN, "--resume",
        setup=FAKE_RESULT + "import shutil, os\nos.makedirs('out')\nshutil.copy('other.nc', 'out/drop.nc')\n",
        words=("drop.nc",)),
    cli(OR, "run over junk in the result's place, no flag", "run", "scene.toml", *RUN, files={"out/drop.nc": JUNK},
        protect=("out/drop.nc",), words=("drop.nc",)),
    cli(OR, "run --out an existing file", "run", "scene.toml", "--out", "a_file", "--no-progress", words=("a_file",)),
    cli(OR, "run --out under a file", "run", "scene.toml", "--out", "a_file/sub", "--no-progress", words=("a_file",)),
    cli(OR, "run --out unwritable (/proc)", "run", "scene.toml", "--out", "/proc/capjax-audit", "--no-progress",
        words=("/proc",)),
    cli(OR, "plot: junk .nc", "plot", "junk.nc", files={"junk.nc": JUNK}, words=("junk.nc",)),
    cli(OR, "plot: truncated .nc", "plot", "truncated.nc", setup=FAKE_RESULT, words=("truncated.nc",)),
    cli(OR, "plot: a NetCDF that is not a result", "plot", "other.nc", setup=FAKE_RESULT, words=("other.nc",)),
    cli(OR, "plot: no tension variables (plots what is there)", "plot", "thin.nc", setup=FAKE_RESULT, valid=True),
    cli(OR, "plot: missing file", "plot", "none.nc", words=("none.nc",)),
    cli(OR, "plot --out into a missing folder", "plot", "fake.nc", "--out", "no/such/f.png", setup=FAKE_RESULT,
        words=("no/such",)),
    cli(OR, "plot --out .xyz", "plot", "fake.nc", "--out", "f.xyz", setup=FAKE_RESULT, words=("xyz",)),
    cli(OR, "fit --out an existing file", "fit", "observed.csv", "--sigma-edge", "0.02", "--out", "a_file", words=("a_file",)),
    cli(OR, "fit over earlier results, no flag", "fit", "observed.csv", *FIT,
        files={"fit/observed_fit.json": "{}", "fit/observed_fit.csv": "x\n"}, protect=("fit/observed_fit.json",),
        words=("observed_fit", "--overwrite")),
    cli(OR, "design over an earlier design.json, no flag", "design", "--target-deformation", "0.1", "--out", "d",
        files={"d/design.json": "{}"}, protect=("d/design.json",), words=("design.json", "--overwrite")),
    # ---- Python API --------------------------------------------------------------------
    api(PY, "create: 2-D arrays", "capjax.CapsuleModel.create(np.stack([r, r]), np.stack([y, y]), law)", words=("rest_r", "1-d")),
    api(PY, "create: n = 3", "th = np.linspace(0, np.pi, 4)\ncapjax.CapsuleModel.create(np.sin(th), np.cos(th), law)",
        words=("even", "8")),
    api(PY, "create: odd n = 9", "th = np.linspace(0, np.pi, 10)\ncapjax.CapsuleModel.create(np.sin(th), np.cos(th), law)",
        words=("even",)),
    api(PY, "create: NaN in r", "r = r.copy(); r[3] = np.nan\ncapjax.CapsuleModel.create(r, y, law)", words=("nan", "finite")),
    api(PY, "create: negative r", "r = r.copy(); r[3] = -0.5\ncapjax.CapsuleModel.create(r, y, law)", words=("r", ">= 0")),
    api(PY, "create: pole off the axis", "r = r.copy(); r[0] = 0.1\ncapjax.CapsuleModel.create(r, y, law)", words=("axis", "pole")),
    api(PY, "create: r and y of different lengths", "capjax.CapsuleModel.create(r, y[:-1], law)", words=("rest_y", "length", "shape of")),
    api(PY, "create: viscosity_ratio = 0", "capjax.CapsuleModel.create(r, y, law, viscosity_ratio=0.0)", words=("viscosity",)),
    api(PY, "Extensional(nan)", "capjax.Extensional(float('nan'))", words=("ca_f", "rate")),
    api(PY, "Extensional(jnp.nan)", "capjax.Extensional(jnp.asarray(jnp.nan))", words=("ca_f", "rate")),
    api(PY, "Extensional('fast')", "capjax.Extensional('fast')", words=("ca_f", "rate")),
    api(PY, "Skalak(shear_modulus=-1)", "capjax.Skalak(shear_modulus=-1.0, dilatation=1.0)", words=("shear",)),
    api(PY, "Skalak.from_young(1, nan)", "capjax.Skalak.from_young(1.0, float('nan'))", words=("dilatation", "c")),
    api(PY, "NeoHookean(shear_modulus=0)", "capjax.NeoHookean(shear_modulus=0.0)", words=("shear",)),
    api(PY, "ConstantTension(nan)", "capjax.ConstantTension(tension=float('nan'))", words=("tension",)),
    api(PY, "Bending(-1)", "capjax.Bending(-1.0)", words=("kappa_b",)),
    api(PY, "MembraneElectrics(sigma_r = -1)", "from capjax.electrostatics.charging import MembraneElectrics\n"
        "MembraneElectrics(conductivity_ratio=-1.0, capacitance=50.0)", words=("sigma_r", "conductivity")),
    api(PY, "ElectricField(Ca_e = nan)", "from capjax.electrostatics.charging import MembraneElectrics\n"
        "from capjax.electrostatics.applied import ElectricField\n"
        "ElectricField(capillary=float('nan'), membrane=MembraneElectrics(1.0, 50.0))", words=("ca_e", "capillary")),
    api(PY, "sphere(7)", "capjax.sphere(7)", words=("even", "n")),
    api(PY, "legendre_p2(8, 5)", "capjax.legendre_p2(8, 5.0)", words=("epsilon",)),
    api(PY, "from_contour south to north", "capjax.from_contour(r[::-1], y[::-1], 8)", words=("north", "order")),
    api(PY, "SolveOptions(max_steps=0)", "capjax.SolveOptions(max_steps=0)", words=("max_steps",)),
    api(PY, "create: valid sphere", "capjax.CapsuleModel.create(r, y, law, capjax.Extensional(0.1))", valid=True),
    api(PY, "modules built under jit and vmap", "jax.jit(lambda c: capjax.Extensional(c).rate)(0.1)\n"
        "jax.vmap(lambda g: capjax.Skalak(shear_modulus=g, dilatation=1.0).shear_modulus)(jnp.ones(3))", valid=True),
    # ---- numerical edge cases (real small runs) ----------------------------------------
    Case(NU, "Ca_f = 10: a named stop", steps=(("run", "s.toml", *RUN),), files={"s.toml": scene({"flow.Ca_f": "10.0",
         "run.t_end": "5.0", "run.save_every": "0.5", "run.max_steps": "2000"})}, real=True, valid=True, readable="out/drop.nc"),
    Case(NU, "max_steps = 1: a named stop", steps=(("run", "s.toml", *RUN),), files={"s.toml": scene({"run.max_steps": "1"})},
         real=True, valid=True, readable="out/drop.nc"),
    Case(NU, "volume_limit = 1e-12: volume_lost", steps=(("run", "s.toml", *RUN),),
         files={"s.toml": scene({"run.volume_limit": "1e-12"})}, real=True, valid=True, readable="out/drop.nc"),
    Case(NU, "t_end = 1e-9", steps=(("run", "s.toml", *RUN),), files={"s.toml": scene({"run.t_end": "1e-9",
         "run.save_every": "1e-9"})}, real=True, valid=True, readable="out/drop.nc"),
    Case(NU, "simulate with Extensional(nan) rate as an array", code=API + "m = capjax.CapsuleModel.create(r, y, law, "
         "capjax.Extensional(jnp.asarray(np.nan)))\ncapjax.simulate(m, 1.0, options=capjax.SolveOptions(max_steps=100000))",
         real=True, words=("ca_f", "rate")),
]
# fmt: on


# --------------------------------------------------------------------------------------------
# running and judging


def _digest(folder: Path, paths) -> dict[str, str]:
    return {p: hashlib.sha256((folder / p).read_bytes()).hexdigest() for p in paths if (folder / p).is_file()}


def _clear(err: str, words) -> bool:
    lines = [line for line in err.splitlines() if line.strip()]
    if not lines or not lines[-1].startswith("capjax: error: "):
        return False
    if any(not line.startswith(("warning: ", "capjax: warning: ")) for line in lines[:-1]):
        return False
    message = lines[-1].lower()
    return len(message) <= 500 and (not words or any(w.lower() in message for w in words))


def judge(case: Case, code: int | None, out: str, err: str, folder: Path) -> str:
    """The outcome of a case that ended with exit `code` (None: past its time limit)."""
    if code is None:
        return "hang"
    if code == SETUP_FAILED:
        return "setup failed"
    last = case.steps[-1] if case.steps else ()
    if not any(a.split("=")[0] in OVERRIDES for a in last):
        marker = folder / ".protected.json"
        before = json.loads(marker.read_text()) if marker.is_file() else {}
        if _digest(folder, before) != before or (code == REACHED and before):
            return "loss"
    if "Traceback" in out + err or code not in (0, 2, 3, REACHED, UNREADABLE, 130):
        return "traceback"
    if code == 2:
        return "wrong" if case.valid else ("clear" if _clear(err, case.words) else "unclear")
    return "ok" if case.valid and code != UNREADABLE else "wrong"


@dataclasses.dataclass
class Result:
    case: Case
    outcome: str
    code: int | None
    seconds: float
    message: str


def run_case(case: Case, python: str, pythonpath: str | None, timeout: float) -> Result:
    limit = timeout * (2 if case.real else 1)
    with tempfile.TemporaryDirectory(prefix="capjax-audit-") as tmp:
        folder = Path(tmp)
        for name, data in (BASE_FILES | case.files).items():
            path = folder / name
            if data is None:
                path.mkdir(parents=True, exist_ok=True)
                continue
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data if isinstance(data, bytes) else data.encode())
        spec = {
            "steps": [list(s) for s in case.steps],
            "code": case.code,
            "setup": case.setup,
            "stub": not case.real,
            "protect": list(case.protect),
            "readable": case.readable,
        }
        env = os.environ | {"PYTHONDONTWRITEBYTECODE": "1", "MPLBACKEND": "Agg", "JAX_PLATFORMS": "cpu"}
        if pythonpath:
            env["PYTHONPATH"] = os.pathsep.join([pythonpath, *filter(None, [os.environ.get("PYTHONPATH")])])
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            [python, "-c", RUNNER, json.dumps(spec)],
            cwd=folder,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            errors="replace",
            start_new_session=True,
        )
        try:
            out, err = proc.communicate(timeout=limit)
            code = proc.returncode
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, err = proc.communicate()
            code = None
        seconds = time.perf_counter() - t0
        outcome = judge(case, code, out, err, folder)
    lines = [line for line in err.splitlines() if line.strip()]
    tb = next((line for line in reversed(lines) if "Error" in line or "Exception" in line), "")
    last = lines[-1] if lines else (out.strip().splitlines() or [""])[-1]
    message = tb if outcome == "traceback" and tb else last
    return Result(case, outcome, code, seconds, message[:220])


def table(results: list[Result]) -> list[str]:
    cats = list(dict.fromkeys(r.case.category for r in results))
    head = "| category | inputs | " + " | ".join(OUTCOMES) + " |"
    rows = [head, "|" + "---|" * (len(OUTCOMES) + 2)]
    for cat in [*cats, "all"]:
        rs = [r for r in results if cat in ("all", r.case.category)]
        counts = [sum(r.outcome == o for r in rs) for o in OUTCOMES]
        name = f"**{cat}**" if cat == "all" else cat
        rows.append(f"| {name} | {len(rs)} | " + " | ".join(str(c) for c in counts) + " |")
    other = [r for r in results if r.outcome not in OUTCOMES]
    if other:
        rows.append(f"\n{len(other)} case(s) could not be judged (their set-up failed): see the listing.")
    return rows


def listing(results: list[Result]) -> list[str]:
    rows = ["| category | case | outcome | exit | s | message (last line of stderr) |", "|---|---|---|---|---|---|"]
    for r in results:
        msg = r.message.replace("|", "\\|")
        code = "-" if r.code is None else r.code
        rows.append(f"| {r.case.category} | {r.case.name} | {r.outcome} | {code} | {r.seconds:.1f} | {msg} |")
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        description=(__doc__ or "").split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--out", type=Path, default=Path("benchmarks/reports/hostile_inputs.md"), help="Markdown report")
    p.add_argument("--python", default=sys.executable, help="the Python that runs the cases (default: this one)")
    p.add_argument("--pythonpath", default=None, help="a checkout to audit, put first on the cases' path")
    p.add_argument("--jobs", type=int, default=2, help="cases run at once")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds per case (twice that for real runs)")
    p.add_argument("--only", default=None, help="comma-separated categories (or a word of one, e.g. 'API')")
    p.add_argument("-k", dest="name", default=None, help="only the cases whose name contains this")
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    args = p.parse_args(argv)
    cases = CASES
    if args.only:
        wanted = [w.strip().lower() for w in args.only.split(",")]
        cases = [c for c in cases if any(w in c.category.lower() for w in wanted)]
    if args.name:
        cases = [c for c in cases if args.name.lower() in c.name.lower()]
    if args.list:
        for c in cases:
            print(f"{c.category:25s} {c.name}")
        print(f"{len(cases)} cases")
        return 0
    if not cases:
        p.error("no case matches --only / -k")
    t0 = time.perf_counter()
    results: list[Result] = []
    with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futures = [pool.submit(run_case, c, args.python, args.pythonpath, args.timeout) for c in cases]
        for f in concurrent.futures.as_completed(futures):
            r = f.result()
            results.append(r)
            print(
                f"[{len(results)}/{len(cases)}] {r.outcome:9s} {r.seconds:5.1f} s  {r.case.category}: {r.case.name}",
                flush=True,
            )
    results.sort(key=lambda r: cases.index(r.case))
    wall = time.perf_counter() - t0
    code = args.pythonpath or str(Path(__file__).resolve().parent.parent)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    header = [
        "# Hostile-input audit",
        "",
        f"{time.strftime('%Y-%m-%d %H:%M')}, {platform.node()} ({os.cpu_count()} cores, load {load:.1f}); "
        f"code: `{code}`; Python `{args.python}`; {len(cases)} cases, --jobs {args.jobs}, "
        f"--timeout {args.timeout:g} s; wall {wall:.0f} s. Written by `benchmarks/hostile_inputs.py` "
        "(the outcomes are defined in its docstring).",
        "",
    ]
    text = "\n".join([*header, *table(results), "", "## Cases", "", *listing(results), ""])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print("\n".join(["", *table(results)]))
    print(f"\nwrote {args.out} ({wall:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
