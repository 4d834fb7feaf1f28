"""Fuzz suite (issue 17): generated scene files, contour files and command lines must either run
or fail with exit 2 and one line `capjax: error: ...` on stderr -- never a traceback, a hang or a
lost result.

`capjax.cli.main(argv)` runs in-process, in a fresh folder per case. Nothing compiles: the
compiled steps of `capjax run` (`capjax.run._snapshot`, `_integrate_segment`) and the solves of
`fit` and `design` (after their own checks) are replaced by a stub raising `Reached`, so a case
that gets there passed every check made before the solver (valid input), and a case that is
refused is refused before any compile. Each case has a time bound (`signal.alarm`; hypothesis's
deadline is off). A case that gets to the solver while its output folder holds a result, without
`--overwrite` or `--resume`, would replace that result: a failure, as is any change to such a
file. The `slow` variants draw many more examples, and one runs real small simulations (N = 8,
t_end tiny) over a result.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import datetime
import functools
import io
import json
import math
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import traceback
from pathlib import Path

import numpy as np
import pytest
import tomllib
import typer.main
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from capjax import cli
from capjax.integrate.options import AUTO, SOLVERS
from capjax.io import netcdf
from capjax.scene import CHARGING, KNOWN, ElectricSpec, FlowSpec, MembraneSpec, ShapeSpec

EXAMPLES = Path(__file__).parent.parent / "examples"
CASE_SECONDS = 20  # a case refused before the solver takes well under a second
OVERRIDES = ("--overwrite", "--resume")  # the options that may replace or extend a result


def fuzz(max_examples: int):
    """Deterministic hypothesis settings for the fuzz tests (the per-case bound replaces the deadline)."""
    return settings(
        max_examples=max_examples,
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
    )


# --------------------------------------------------------------------------------------------
# running one case


class Reached(BaseException):
    """Raised by the solver stubs: the command passed its checks and would now compile and run."""


class TooSlow(BaseException):
    """Raised by the alarm: the case ran past its time bound."""


def _reached(*args, **kwargs):
    raise Reached


STUBBED = (  # the compiled steps and solvers the stub replaces
    ("capjax.run", "_snapshot"),
    ("capjax.run", "_integrate_segment"),
    ("capjax.integrate.stiffness", "_power_iteration"),  # the stiffness estimate of run.solver = "auto"
    ("inverse.fit", "multistart"),  # the fits' Levenberg-Marquardt runs, after their checks
    ("inverse.series", "multistart"),
    ("inverse.design", "_solve"),  # the designs' solve, after their checks
)


@dataclasses.dataclass
class Outcome:
    argv: list[str]
    code: int | None  # None: reached the solver; -1: ran past its time bound
    out: str
    err: str

    @property
    def error(self) -> str:
        return "\n".join(line for line in self.err.splitlines() if line.startswith("capjax: error:"))

    def __str__(self):
        tail = f"stdout: {self.out[-2000:]}\nstderr: {self.err[-4000:]}"
        return f"capjax {' '.join(self.argv)}\n-> exit {self.code}\n{tail}"


def capjax(*argv, cwd: Path, stub: bool = True, seconds: int = CASE_SECONDS) -> Outcome:
    """Run `capjax ARGV` in-process in the folder `cwd`, with the solvers stubbed (`stub`)."""
    args = [str(a) for a in argv]
    out, err = io.StringIO(), io.StringIO()

    def alarm(signum, frame):
        raise TooSlow

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        with contextlib.ExitStack() as stack:
            stack.enter_context(contextlib.chdir(cwd))
            if stub:
                mp = stack.enter_context(pytest.MonkeyPatch.context())
                for module, name in STUBBED:
                    mp.setattr(f"{module}.{name}", _reached)
            stack.enter_context(contextlib.redirect_stdout(out))
            stack.enter_context(contextlib.redirect_stderr(err))
            code = cli.main(args)
    except Reached:
        code = None
    except TooSlow:
        code = -1
        err.write(f"\n(no answer within {seconds} s)")
    except BaseException:  # an exception out of main() is a traceback for the user
        code = 1
        err.write(traceback.format_exc())
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    return Outcome(args, code, out.getvalue(), err.getvalue())


def assert_clean(o: Outcome, codes=(0, 2)) -> None:
    """No traceback, no hang, an allowed exit code; on exit 2 one `capjax: error:` line, the last on stderr
    (lines before it only warnings)."""
    assert "Traceback" not in o.out + o.err, f"a traceback\n{o}"
    assert o.code is None or o.code in codes, f"exit code {o.code}\n{o}"
    if o.code == 2:
        lines = [line for line in o.err.splitlines() if line.strip()]
        assert lines and lines[-1].startswith("capjax: error: "), f"no `capjax: error:` line last on stderr\n{o}"
        others = [line for line in lines[:-1] if not line.startswith(("warning: ", "capjax: warning: "))]
        assert not others, f"more than the one-line message on stderr\n{o}"


def snapshot(paths) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in paths if p.is_file()}


def assert_kept(before: dict[Path, bytes], o: Outcome) -> None:
    """Every file of `before` is byte-identical, unless the command line has --overwrite or --resume."""
    if any(a.split("=")[0] in OVERRIDES for a in o.argv):
        return
    for p, data in before.items():
        assert p.is_file() and p.read_bytes() == data, f"{p} changed or went\n{o}"


# --------------------------------------------------------------------------------------------
# files: TOML from tables, scenes, results, contours


@dataclasses.dataclass(frozen=True)
class Raw:
    """TOML text written as it is (a construct the writer would not produce)."""

    text: str


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k, ensure_ascii=False)


def _toml_value(v) -> str:
    if isinstance(v, Raw):
        return v.text
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # TOML's basic strings take JSON's escapes
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    return v.isoformat()  # dates and times


def to_toml(tables: dict) -> str:
    """A TOML document of `tables` (a table's value that is not a dict is written as a plain key)."""
    plain = [f"{_toml_key(t)} = {_toml_value(v)}" for t, v in tables.items() if not isinstance(v, dict)]
    blocks = [
        f"[{_toml_key(t)}]\n" + "".join(f"{_toml_key(k)} = {_toml_value(x)}\n" for k, x in v.items())
        for t, v in tables.items()
        if isinstance(v, dict)
    ]
    return "\n".join(plain + blocks)


DROP = {
    "scene": {"name": "drop"},
    "shape": {"kind": "evans_fung", "n": 8},
    "membrane": {"law": "drop", "tension": 0.2},
    "flow": {"Ca_f": -0.5},
    "run": {"t_end": 0.1, "save_every": 0.05, "volume_limit": 0.5},
}
# valid scenes to mutate: the drop above and every shipped example, at N = 8 (a cheap model build)
BASES = {"drop": DROP} | {p.stem: tomllib.loads(p.read_text()) for p in sorted(EXAMPLES.glob("*.toml"))}
for _d in BASES.values():
    _d["shape"] = _d.get("shape", {}) | {"n": 8}


def meridian(k: int, epsilon: float = 0.0) -> np.ndarray:
    """k points (r, y) of a rest meridian from the north to the south pole."""
    th = np.linspace(0.0, np.pi, k)
    rad = 1.0 + epsilon * 0.5 * (3.0 * np.cos(th) ** 2 - 1.0)
    p = np.stack([rad * np.sin(th), rad * np.cos(th)], axis=1)
    p[[0, -1], 0] = 0.0
    return p


def outline(k: int, a: float = 4.0, b: float = 3.0, angle: float = 0.0, phase: float = 0.0) -> np.ndarray:
    """k points (x, y) in um of a closed elliptic side view."""
    t = phase + 2 * np.pi * np.arange(k) / k
    x, y = a * np.cos(t), b * np.sin(t)
    c, s = math.cos(angle), math.sin(angle)
    return np.stack([c * x - s * y, s * x + c * y], axis=1)


def rows(p: np.ndarray, sep: str = ",") -> str:
    return "".join(sep.join(repr(float(v)) for v in row) + "\n" for row in p)


def _result_bytes(variables=("r", "y", "arc_length", "tension_s", "tension_phi", "tension_mean")) -> bytes:
    """A small capjax-like result file (4 times on 9 nodes), as bytes."""
    k, th = 4, np.linspace(0, np.pi, 9)
    cols = {
        "r": np.stack([np.sin(th)] * k),
        "y": np.stack([(1 + 0.1 * i) * np.cos(th) for i in range(k)]),
        "arc_length": np.stack([th] * k),
        "tension_s": np.stack([0.1 * i * np.cos(th) for i in range(k)]),
        "tension_phi": np.zeros((k, th.size)),
        "tension_mean": np.zeros((k, th.size)),
    }
    cols = {v: cols[v] for v in variables} | {"deformation": np.linspace(0, 0.1, k)}
    cols["area_change_percent"] = np.linspace(0, 2, k)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "r.nc"
        netcdf.write(netcdf.from_columns(np.arange(k, dtype=float), cols, {"status": "end_time"}), path)
        return path.read_bytes()


RESULT = _result_bytes()
THIN_RESULT = _result_bytes(("r", "y", "arc_length"))  # no tension variables
JUNK = bytes(range(256)) * 4


def write(path: Path, data: str | bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    return path


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    """A new empty folder per call (the cases of a test share the module's temporary root); the
    first call of each command (imports, the first model builds) is made here, without a time bound."""
    root = tmp_path_factory.mktemp("fuzz")
    folder = root / "warm-up"
    _folder(folder, defaults=False)
    for argv in (
        ["info", "scene.toml"],
        ["run", "scene.toml", "--out", "fresh", "--no-progress"],
        ["plot", "result.nc", "--out", "fresh/result.png"],
        ["fit", "observed.csv", "--sigma-edge", "0.02", "--out", "fresh"],
        ["design", "--target-deformation", "0.1", "--out", "fresh"],
    ):
        capjax(*argv, cwd=folder, seconds=600)
    return lambda: Path(tempfile.mkdtemp(dir=root))


# --------------------------------------------------------------------------------------------
# scene files: a valid scene, with either changes that may be valid or exactly one that is not


@dataclasses.dataclass(frozen=True)
class Case:
    """A generated input file: its bytes (None: a folder of that name; absent: no file), whether it is
    `valid`, `invalid` or `either`, and the words one of which the message must name."""

    name: str
    data: bytes | None
    expect: str
    names: tuple[str, ...] = ()
    label: str = ""
    extra: tuple[tuple[str, bytes | None], ...] = ()  # other files next to it (a contour file)
    absent: bool = False

    def write(self, folder: Path) -> Path:
        for name, data in self.extra:
            if data is None:
                (folder / name).mkdir()
            else:
                write(folder / name, data)
        path = folder / self.name
        if self.data is None and not self.absent:
            path.mkdir()
        elif not self.absent:
            write(path, self.data or b"")
        return path

    def __repr__(self):
        return f"Case({self.label!r}, {self.name!r}, expect={self.expect}, names={self.names}, data={self.data!r:.600})"


NONFINITE = (math.nan, math.inf, -math.inf)
WRONG_TYPE = {
    float: ("0.1", "5 um", "", True, [1.0], {"x": 1}, datetime.date(2024, 1, 1), 10**400),
    int: (8.0, 8.5, "8", True, [8], math.nan, datetime.time(1, 2)),
    str: (1, 1.5, True, ["sphere"], {"a": "b"}, datetime.datetime(2024, 1, 1, 0, 0)),
    bool: (1, 0, "true", 1.0, "yes", [True]),
}
CHOICES = {
    ("shape", "kind"): ShapeSpec.KINDS,
    ("membrane", "law"): MembraneSpec.LAWS,
    ("flow", "kind"): FlowSpec.KINDS,
    ("run", "solver"): (AUTO, *SOLVERS),
    ("electric", "charging"): tuple(CHARGING),
    ("electric", "omega_unit"): ElectricSpec.OMEGA_UNITS,
}
# the time grid from pools: no t_end / save_every ratio between 1e7 and 1e12 (a 1e9-long save grid
# would take gigabytes before any check could refuse it; 1e12 and more fail at once)
POOLS = {
    ("run", "t_end"): (1e-9, 0.05, 1.0, 100.0, 1e4, 1e20, 1e300, 0.0, -1.0),
    ("run", "save_every"): (1e-300, 1e-12, 1e-3, 0.05, 0.5, 5.0, 1e4, 1e300, 0.0, -1.0),
    ("run", "dt"): (1e-300, 1e-3, 0.01, 1e300, 0.0, -1.0),
    ("run", "max_steps"): (1, 10, 20000, 0, -5, 10**9, 10**9 + 1, 2**63, 10**30),
    ("shape", "n"): (8, 12, 0, 6, 7, 9, 257, 258, -8, 2**31, 10**30),
    ("scene", "name"): ("ok_name", "", " ", "a/b", "../up", ".", "..", "a\nb", "x" * 1000, "naïve", "-rf", "a b"),
    ("shape", "file"): ("missing.txt", "", ".", "/", "scene.toml", "cell.txt"),
    ("physical", "duration"): ("130 ms", "0.4 s", "1 ms", "1e20 s", "-1 s", "5 um"),
    ("physical", "save_interval"): ("2.5 ms", "6.5 ms", "1 s", "1e-15 s", "0 s", "5"),
}
PHYSICAL_VALUES = (
    "5 um", "6.1 uN/m", "1.6 mPa*s", "75 1/s", "2e-19 J", "0.1 1/um", "0.74 S/m", "0.035 F/m^2",
    "0.1 S/m^2", "0.444 kV/cm", "1.68 MHz", "1e7 rad/s", "5 mN/m", 70, 42.0, "70",
    "5", "5 s", "-5 um", "0 um", "1e300 um", "1e-300 um", "5 parsec", "", "um", "5 um um", "5um", "5 µm",
    True, [5], "5e-3 mm", "1 ± 2 um",
)  # fmt: skip
FLOAT_KEYS = [(t, k) for t in KNOWN if t != "physical" for k, kind in KNOWN[t].items() if kind is float]
NAMES = st.one_of(
    st.from_regex(r"[a-z][a-z_]{0,15}", fullmatch=True),
    st.text(min_size=1, max_size=20),
    st.sampled_from(["Shape", "SHAPE", "n ", "t-end", "Ca", "ca_f", "shape.n"]),
)


def _either_value(draw, table: str, key: str, kind: type):
    if (table, key) in POOLS:
        return draw(st.sampled_from(POOLS[table, key]))
    if table == "physical":
        return draw(st.sampled_from(PHYSICAL_VALUES))
    if (table, key) in CHOICES:
        return draw(st.one_of(st.sampled_from(CHOICES[table, key]), st.text(max_size=12)))
    if kind is float:
        return draw(st.one_of(st.floats(allow_nan=False, allow_infinity=False), st.integers(-(10**6), 10**6)))
    if kind is bool:
        return draw(st.booleans())
    if kind is int:
        return draw(st.integers(-(10**6), 10**6))
    return draw(st.one_of(st.text(max_size=30), st.just("x" * 200_000)))


def _known_key(draw, tables=tuple(KNOWN)) -> tuple[str, str, type]:
    table = draw(st.sampled_from(tables))
    key = draw(st.sampled_from(sorted(KNOWN[table])))
    return table, key, KNOWN[table][key]


@st.composite
def either_change(draw, d: dict) -> str:
    """Change `d` in a way that may or may not be valid; returns a label."""
    what = draw(st.sampled_from(["set", "set", "set", "delete_key", "delete_table"]))
    if what == "set":
        table, key, kind = _known_key(draw)
        d.setdefault(table, {})[key] = v = _either_value(draw, table, key, kind)
        return f"{table}.{key} = {v!r:.40}"
    if not d:
        return "nothing"
    table = draw(st.sampled_from(sorted(d)))
    if what == "delete_table" or not d[table]:
        del d[table]
        return f"no [{table}]"
    key = draw(st.sampled_from(sorted(d[table])))
    del d[table][key]
    return f"no {table}.{key}"


INVALID = ("nonfinite", "wrong_type", "choice", "unknown_key", "unknown_table", "not_a_table", "range", "physical")


@st.composite
def invalid_change(draw, d: dict, what: str) -> tuple[str, tuple[str, ...]]:
    """Change `d` in one way (of the kind `what`) that must be refused; returns a label and the words
    one of which the message must name."""
    present = [t for t in KNOWN if t in d and t != "physical"]  # a key of a new table may need others
    if what == "nonfinite":
        table, key = draw(st.sampled_from([(t, k) for t, k in FLOAT_KEYS if t in present]))
        v = draw(st.sampled_from(NONFINITE))
    elif what == "wrong_type":
        table, key, kind = _known_key(draw, present)
        v = draw(st.sampled_from(WRONG_TYPE[kind]))
    elif what == "choice":
        table, key = draw(st.sampled_from([tk for tk in sorted(CHOICES) if tk[0] in present]))
        v = draw(st.text(max_size=12).filter(lambda s: s not in CHOICES[table, key]))
    elif what in ("unknown_key", "unknown_table"):
        table = draw(st.sampled_from(sorted(KNOWN))) if what == "unknown_key" else None
        known = KNOWN[table] if table else KNOWN
        name = draw(NAMES.filter(lambda s: s not in known))
        if table is None:
            d[name] = {"x": 1.0}
            return f"[{name}]", (name,)
        d.setdefault(table, {})[name] = 1.0
        return f"{table}.{name}", (name,)
    elif what == "not_a_table":
        table = draw(st.sampled_from(sorted(KNOWN)))
        d[table] = draw(st.sampled_from([5, "shape", [1, 2], Raw("[{n = 8}]")]))
        return f"{table} not a table", (table,)
    elif what == "range":
        table, key, v = draw(
            st.sampled_from(
                [("shape", "n", v) for v in (0, 7, 9, 258, -8, 10**30)]
                + [("run", "max_steps", v) for v in (0, -5, 10**30)]
                + [("run", "t_end", v) for v in (0.0, -1.0)]
                + [("run", "save_every", v) for v in (0.0, -1.0)]
                + [("scene", "name", v) for v in ("", "a/b", "../up", "a\nb")]
            )
        )
    else:
        table, key, _ = _known_key(draw, ("physical",))
        v = draw(st.sampled_from(["nan um", "inf uN/m", "NaN 1/s", "-inf mPa*s", "nan"]))
    d.setdefault(table, {})[key] = v
    return f"{table}.{key} = {v!r:.40}", (key,)


def _broken_file(form: str, text: str, cut: int) -> Case:
    """The drop scene's file broken in the way `form` names."""
    unnamed = text.replace('name = "drop"\n', "").encode()
    return {
        "empty": Case("scene.toml", b"", "invalid", ("scene.toml",)),
        "whitespace": Case("scene.toml", b"  \n\t\n", "invalid", ("scene.toml",)),
        "comments only": Case("scene.toml", b"# a scene\n# nothing else\n", "invalid", ("scene.toml",)),
        "binary junk": Case("scene.toml", JUNK, "invalid"),
        "table twice": Case("scene.toml", (text + '\n[scene]\nname = "x"\n').encode(), "invalid"),
        "latin-1": Case("scene.toml", ("# é\n" + text).encode("latin-1"), "invalid", ("scene.toml",)),
        "truncated": Case("scene.toml", text.encode()[:cut], "either"),
        "byte order mark": Case("scene.toml", ("\ufeff" + text).encode(), "either"),
        "NUL byte": Case("scene.toml", (text + "\0").encode(), "invalid", ("scene.toml",)),
        "3 MB comment": Case("scene.toml", (text + "#" + "x" * 3_000_000 + "\n").encode(), "either"),
        "a folder": Case("scene.toml", None, "invalid", ("scene.toml",)),
        "missing": Case("scene.toml", b"", "invalid", ("scene.toml",), absent=True),
        "spaces in the file name": Case("my scene [1].toml", unnamed, "either"),
    }[form]


BROKEN = ("empty", "whitespace", "comments only", "binary junk", "table twice", "latin-1", "truncated",
          "byte order mark", "NUL byte", "3 MB comment", "a folder", "missing", "spaces in the file name")  # fmt: skip
FORMS = ("valid", "either", *INVALID, *BROKEN)


@st.composite
def scene_files(draw, form: str) -> Case:
    """A scene file: a shipped example at N = 8 (`valid`), with changes that may be valid (`either`) or
    one that is not (a kind of `INVALID`), or the drop scene's file broken (a form of `BROKEN`)."""
    base = draw(st.sampled_from(sorted(BASES)))
    d = copy.deepcopy(BASES[base])
    if form == "valid":
        return Case("scene.toml", to_toml(d).encode(), "valid", label=base)
    if form == "either":
        labels = [draw(either_change(d)) for _ in range(draw(st.integers(1, 3)))]
        return Case("scene.toml", to_toml(d).encode(), "either", label=f"{base}: {'; '.join(labels)}")
    if form in INVALID:
        label, names = draw(invalid_change(d, form))
        return Case("scene.toml", to_toml(d).encode(), "invalid", names, label=f"{base}: {label}")
    text = to_toml(DROP)
    return dataclasses.replace(_broken_file(form, text, draw(st.integers(0, len(text)))), label=form)


def _check_scene(case: Case, folder: Path) -> None:
    """`info` and `run` on a scene file: both refuse it (exit 2, naming the problem) or accept it."""
    path = case.write(folder)
    info = capjax("info", path, cwd=folder)
    assert_clean(info)
    run = capjax("run", path, "--out", folder / "out", "--no-progress", "--no-figure", cwd=folder)
    assert_clean(run)
    assert info.code in (0, 2), info
    if case.expect == "valid":
        assert info.code == 0, f"a valid scene refused\n{info}"
    if case.expect == "invalid":
        assert info.code == 2, f"an invalid scene accepted ({case.label})\n{info}"
        assert any(name in info.error for name in case.names) or not case.names, (
            f"the message names none of {case.names}\n{info}"
        )
    assert (run.code is None) == (info.code == 0), f"`info` and `run` disagree on {case.label}\n{info}\n{run}"


@pytest.mark.parametrize("form", FORMS)
@fuzz(5)
@given(data=st.data())
def test_scene_files_are_run_or_refused_clearly(form, data, cases):
    _check_scene(data.draw(scene_files(form)), cases())


@pytest.mark.slow
@pytest.mark.parametrize("form", FORMS)
@fuzz(40)
@given(data=st.data())
def test_scene_files_are_run_or_refused_clearly_slow(form, data, cases):
    _check_scene(data.draw(scene_files(form)), cases())


# --------------------------------------------------------------------------------------------
# rest-shape contour files (`[shape] kind = "contour"`): (r, y) rows from pole to pole


MERIDIAN_DEFECTS = ("none", "few", "nan", "inf", "reversed", "negative", "off_axis", "crossing", "repeated",
                    "one_column", "three_columns", "commas", "header", "binary", "empty", "missing", "folder",
                    "large")  # fmt: skip


@st.composite
def meridian_files(draw, defect: str) -> Case:
    """A contour scene and its (r, y) file: a valid meridian (`none`), or one with a defect."""
    k = draw(st.integers(8, 200))
    p = meridian(k, draw(st.floats(-0.5, 0.5)))
    expect = {"none": "valid", "three_columns": "valid", "large": "valid", "commas": "either", "header": "either"}
    if defect == "few":
        p = meridian(draw(st.integers(1, 7)))
    elif defect in ("nan", "inf"):
        p[draw(st.integers(0, k - 1)), draw(st.integers(0, 1))] = math.nan if defect == "nan" else math.inf
    elif defect == "reversed":
        p = p[::-1]
    elif defect == "negative":
        p[k // 2, 0] = -0.5
    elif defect == "off_axis":
        p[0, 0] = 0.3
    elif defect == "crossing":
        p[[k // 3, 2 * k // 3]] = p[[2 * k // 3, k // 3]]
    elif defect == "repeated":
        p = np.insert(p, k // 2, p[k // 2], axis=0)
    elif defect == "large":
        p = meridian(20_000)
    if defect == "one_column":
        data = rows(p[:, :1], " ").encode()
    elif defect == "three_columns":
        data = rows(np.column_stack([p, np.ones(len(p))]), " ").encode()
    elif defect == "commas":
        data = rows(p, ",").encode()
    elif defect == "header":
        data = ("r y\n" + rows(p, " ")).encode()
    else:
        data = {"binary": JUNK, "empty": b"", "folder": None}.get(defect, ("# r y\n" + rows(p, " ")).encode())
    scene = to_toml(DROP | {"shape": {"kind": "contour", "n": 8, "file": "cell.txt"}, "membrane": {"law": "skalak"}})
    extra = () if defect == "missing" else (("cell.txt", data),)
    names = ("cell.txt", "shape.file", "contour")
    return Case("scene.toml", scene.encode(), expect.get(defect, "invalid"), names, defect, extra)


@pytest.mark.parametrize("defect", MERIDIAN_DEFECTS)
@fuzz(2)
@given(data=st.data())
def test_contour_rest_shapes_are_run_or_refused_clearly(defect, data, cases):
    _check_scene(data.draw(meridian_files(defect)), cases())


@pytest.mark.slow
@pytest.mark.parametrize("defect", MERIDIAN_DEFECTS)
@fuzz(20)
@given(data=st.data())
def test_contour_rest_shapes_are_run_or_refused_clearly_slow(defect, data, cases):
    _check_scene(data.draw(meridian_files(defect)), cases())


# --------------------------------------------------------------------------------------------
# observed side views for `capjax fit`: closed outlines in um or pixels


OBSERVED_DEFECTS = ("none", "few", "nan", "inf", "duplicate", "figure_eight", "open", "two_outlines", "one_column",
                    "three_columns", "unknown_header", "binary", "empty", "comments_only", "no_units", "zero_extent",
                    "semicolons", "latin1", "bad_pixel_size", "large", "closed_repeat")  # fmt: skip


@st.composite
def observed_files(draw, defect: str) -> tuple[Case, tuple[str, ...]]:
    """An observed contour file, valid (`none`) or with a defect, and the options it needs; (case, options)."""
    k = draw(st.integers(16, 400))
    a, b, angle, phase = (draw(st.floats(lo, hi)) for lo, hi in ((2.0, 6.0), (1.5, 5.0), (0.0, 3.2), (0.0, 6.3)))
    p = outline(k, a, b, angle, phase)
    if draw(st.booleans()):
        p = p[::-1]
    fmt = draw(st.sampled_from(["um_header", "units_comment", "px_header", "frames", "plain"]))
    valid = {"none": "valid", "large": "valid", "closed_repeat": "valid", "semicolons": "either"}
    expect = valid.get(defect, "invalid")
    if defect == "few":
        p = p[: draw(st.integers(1, 15))]
    elif defect in ("nan", "inf"):
        p[draw(st.integers(0, k - 1)), draw(st.integers(0, 1))] = math.nan if defect == "nan" else -math.inf
    elif defect == "duplicate":
        p = np.insert(p, k // 2, p[k // 2], axis=0)
    elif defect == "figure_eight":
        t = 2 * np.pi * (np.arange(k) + 0.5) / k  # no point at the crossing
        p = np.stack([4 * np.sin(t), 3 * np.sin(t) * np.cos(t)], axis=1)
    elif defect == "open":
        p = p[: 3 * k // 4]
    elif defect == "two_outlines":
        p = np.concatenate([p, p + [20.0, 0.0]])
    elif defect == "zero_extent":
        p = np.zeros((k + 1, 2))  # k + 1: the last point repeats the first (closes the curve) and is dropped
    elif defect == "large":
        p = outline(50_000)
    elif defect == "closed_repeat":
        p = np.concatenate([p, p[:1]])
    options: tuple[str, ...] = ()
    scale = 10.0 if fmt == "px_header" else 1.0
    if fmt == "um_header":
        text = "x_um,y_um\n" + rows(p)
    elif fmt == "units_comment":
        text = "# units: um\n" + rows(p)
    elif fmt == "px_header":
        text = "# pixel_size: 0.1 um\nx_px,y_px\n" + rows(p * scale)
    elif fmt == "frames":
        q = np.concatenate([np.column_stack([np.full(len(p), f), p * (1 + 0.01 * f)]) for f in (1, 2)])
        text = "frame,x_um,y_um\n" + rows(q)
    else:
        text, options = rows(p), ("--units", "um")
    if defect in ("one_column", "three_columns", "unknown_header", "binary", "empty", "comments_only", "no_units",
                  "semicolons", "latin1", "bad_pixel_size"):  # fmt: skip
        options = ()  # the file below replaces the format's, with what it states
    if defect == "one_column":
        text = "# units: um\n" + rows(p[:, :1])
    elif defect == "three_columns":
        text = "# units: um\n" + rows(np.column_stack([p, p[:, 0]]))
    elif defect == "unknown_header":
        text = "a,b\n" + rows(p)
    elif defect == "binary":
        text = JUNK
    elif defect == "empty":
        text = ""
    elif defect == "comments_only":
        text = "# units: um\n# nothing measured\n"
    elif defect == "no_units":
        text = rows(p)
    elif defect == "semicolons":
        text = "# units: um\n" + rows(p, ";")
    elif defect == "latin1":
        text = ("# units: µm é\n" + rows(p)).encode("latin-1")
    elif defect == "bad_pixel_size":
        text = f"# pixel_size: {draw(st.sampled_from(['0 um', '-0.1 um', 'nan um', 'big', '0.1 s']))}\nx_px,y_px\n"
        text += rows(p * 10)
    data = text if isinstance(text, bytes) else text.encode()
    return Case("observed.csv", data, expect, WORDS.get(defect, ()), f"{fmt}, {defect}, {len(p)} points"), options


# what the message on an observed contour's defect names (one of, any case)
WORDS = {
    "few": ("points",),
    "nan": ("nan", "finite"),
    "inf": ("inf", "finite"),
    "duplicate": ("duplicate", "repeated", "coincide"),
    "figure_eight": ("intersect", "cross"),
    "open": ("open", "gap", "closed"),
    "two_outlines": ("outlines", "cells", "two "),
    "one_column": ("column",),
    "three_columns": ("column",),
    "unknown_header": ("column",),
    "semicolons": ("column",),
    "empty": ("no data", "empty"),
    "comments_only": ("no data", "empty"),
    "no_units": ("unit",),
    "zero_extent": ("extent", "coincide"),
    "latin1": ("utf-8", "encoding", "observed.csv"),
    "bad_pixel_size": ("pixel",),
}


def _check_observed(case: Case, options: tuple[str, ...], folder: Path) -> None:
    path = case.write(folder)
    fit = capjax("fit", path, "--sigma-edge", "0.02", "--out", folder / "fit", "--no-figure", *options, cwd=folder)
    assert_clean(fit)
    if case.expect == "valid":
        assert fit.code is None, f"a valid contour refused ({case.label})\n{fit}"
    if case.expect == "invalid":
        assert fit.code == 2, f"an invalid contour accepted ({case.label})\n{fit}"
        assert not case.names or any(w in fit.error.lower() for w in case.names), (
            f"the message names none of {case.names} ({case.label})\n{fit}"
        )


@pytest.mark.parametrize("defect", OBSERVED_DEFECTS)
@fuzz(3)
@given(data=st.data())
def test_observed_contours_are_fitted_or_refused_clearly(defect, data, cases):
    case, options = data.draw(observed_files(defect))
    _check_observed(case, options, cases())


@pytest.mark.slow
@pytest.mark.parametrize("defect", OBSERVED_DEFECTS)
@fuzz(20)
@given(data=st.data())
def test_observed_contours_are_fitted_or_refused_clearly_slow(defect, data, cases):
    case, options = data.draw(observed_files(defect))
    _check_observed(case, options, cases())


@pytest.mark.slow
def test_a_contour_of_a_million_points_is_fitted_or_refused_clearly(cases):
    _check_observed(Case("observed.csv", ("x_um,y_um\n" + rows(outline(10**6))).encode(), "valid"), (), cases())


# --------------------------------------------------------------------------------------------
# command lines: random subsets and orders of the real options, with random values, in a folder
# that holds earlier results


def _folder(folder: Path, defaults: bool) -> dict[Path, bytes]:
    """The inputs the command lines name; returns the earlier results (which must survive)."""
    write(folder / "scene.toml", to_toml(DROP))
    write(folder / "broken.toml", to_toml(DROP | {"run": {"max_steps": 0}}))
    write(folder / "junk.toml", JUNK)
    write(folder / "empty.toml", "")
    write(folder / "observed.csv", "x_um,y_um\n" + rows(outline(64)))
    write(folder / "few.csv", "x_um,y_um\n" + rows(outline(5)))
    write(folder / "junk.csv", JUNK)
    write(folder / "result.nc", RESULT)
    write(folder / "thin.nc", THIN_RESULT)
    write(folder / "junk.nc", JUNK)
    write(folder / "empty.nc", b"")
    write(folder / "x.nc", RESULT)
    write(folder / "truncated.nc", RESULT[: len(RESULT) // 2])
    write(folder / "a_file", "not a folder")
    (folder / "a_folder").mkdir()
    earlier = ["result/drop.nc", "result/drop.png", "fit_result/observed_fit.json", "fit_result/observed_fit.csv"]
    earlier += ["fit_result/observed_fit.png", "design_result/design.json"]
    if defaults:  # also in the default output folders
        earlier += ["out/drop.nc", "fit_out/observed_fit.json", "design_out/design.json"]
    for name in earlier:
        write(folder / name, RESULT if name.endswith(".nc") else f"an earlier result: {name}\n")
    return snapshot(folder / name for name in earlier)


POSITIONAL = {
    "run": ("scene.toml", "scene.toml", "broken.toml", "junk.toml", "empty.toml", "missing.toml", "a_folder", "x.nc"),
    "info": ("scene.toml", "broken.toml", "junk.toml", "empty.toml", "missing.toml", "a_folder", "observed.csv"),
    "plot": ("result.nc", "thin.nc", "junk.nc", "empty.nc", "truncated.nc", "missing.nc", "a_folder", "scene.toml"),
    "fit": ("observed.csv", "observed.csv", "few.csv", "junk.csv", "missing.csv", "a_folder", "scene.toml"),
}
OUT = ("result", "fit_result", "design_result", "fresh", "a_file", "a_file/sub", "a_folder", "", "/proc/capjax-fuzz",
       "deep/er/folder", "naïve dir", "result/drop.nc")  # fmt: skip
NUMBERS = ("1", "0.02", "100", "1e-3", "0", "-1", "nan", "inf", "-inf", "1e308", "1e-308", "1e400", "x", "", "0x10")
VALUES = {
    "--out": OUT,
    "--n": ("8", "12", "8", "0", "7", "-8", "258", "3", "1e9", "99999999999999999999", "8.0", "x", ""),
    "--times": ("0,0.05", "1,3", "", ",", "a,b", "nan", "inf", "-1", "1e300", "1;2", "0", "0,,1"),
    "--sigma-edge": ("0.02", "20 nm", "0", "-1", "nan", "inf", "0.02 s", "um", "", "1e400", "0.02 um"),
    "--units": ("um", "nm", "px", "mm", "parsec", "", "s", "UM", "µm"),
    "--pixel-size": ("0.1", "65 nm", "0", "-0.1", "nan", "0.1 s", "", "1e400 um", "0.1 um"),
    "--axis": ("major", "minor", "0", "90", "45.5", "nan", "inf", "up", "", "1e308"),
    "--rest": ("sphere", "discocyte", "cube", ""),
    "--flow": ("extensional", "shear", ""),
    "--free": ("Ca_f", "Ca_f,C", "C", "", ",", "Ca_f,Ca_f", "E_s", "ca_f", "Ca_f,C,C"),
    "--start": ("Ca_f=0.02", "Ca_f=0.02,C=3", "C=1", "Ca_f=-1", "Ca_f=nan", "Ca_f", "=", "x=1", "Ca_f=1e400", ""),
}


@functools.cache
def _options(command: str) -> list[tuple[list[str], type]]:
    """The options of `capjax COMMAND` (or of `capjax` itself, command ""), as (names, type)."""
    group = typer.main.get_command(cli.app)
    params = group.params if not command else group.commands[command].params  # pyright: ignore[reportAttributeAccessIssue]
    out = []
    for p in params:
        if p.param_type_name != "option":
            continue
        kind = bool if getattr(p, "is_flag", False) else getattr(getattr(p, "type_descriptor", None), "annotation", str)
        out.append((list(p.opts) + list(p.secondary_opts), kind))
    return out


RARELY = st.sampled_from([False] * 9 + [True])
REQUIRED = {"fit": ("--sigma-edge", "0.02"), "design": ("--target-deformation", "0.1")}  # usually given


def _some(draw, items: list, most: int) -> list:
    return draw(st.lists(st.sampled_from(items), max_size=most)) if items else []


COMMANDS = ("run", "info", "plot", "fit", "design")


@st.composite
def command_lines(draw, command: str) -> tuple[list[str], bool]:
    """A `capjax COMMAND ...` line; (argv, whether the default output folders also hold earlier results)."""
    groups: list[list[str]] = [] if draw(RARELY) else [list(REQUIRED.get(command, ()))]
    for names, kind in _some(draw, _options(command), 7):
        name = draw(st.sampled_from(names))
        if kind is bool:
            groups.append([name])
            continue
        long = names[0]
        pool = VALUES.get(long) or (NUMBERS if kind in (int, float) else VALUES["--sigma-edge"] + NUMBERS)
        value = draw(st.sampled_from(pool))
        joined = name.startswith("--") and draw(st.booleans())
        groups.append([f"{name}={value}"] if joined else [name, value])
    if command in POSITIONAL and not draw(RARELY):
        groups.append([draw(st.sampled_from(POSITIONAL[command]))])
    if draw(RARELY):
        groups.append([draw(st.sampled_from(["--bogus", "-x", "extra", "--", "--n", "--help"]))])
    groups = draw(st.permutations(groups))
    front = [[draw(st.sampled_from(names))] for names, _ in _some(draw, _options(""), 1)]
    return [tok for g in front for tok in g] + [command] + [tok for g in groups for tok in g], draw(st.booleans())


def _writes(argv: list[str], folder: Path) -> list[Path]:
    """The result files the command line would write (of those the folder's earlier results can clash with)."""
    command = next(a for a in argv if a in ("run", "info", "plot", "fit", "design"))
    default = {"run": "out", "fit": "fit_out", "design": "design_out"}.get(command)
    if default is None:
        return []
    out = default
    for i, a in enumerate(argv):
        if a in ("--out", "-o") and i + 1 < len(argv):
            out = argv[i + 1]
        elif a.startswith("--out="):
            out = a.split("=", 1)[1]
    target = folder / out
    if command == "run":
        return [target / "drop.nc", target / "drop.png"] if "scene.toml" in argv else []
    if command == "fit":
        return [target / f"observed_fit.{ext}" for ext in ("json", "csv", "png")] if "observed.csv" in argv else []
    return [target / "design.json"]


def _check_command_line(argv: list[str], defaults: bool, folder: Path) -> None:
    before = _folder(folder, defaults)
    o = capjax(*argv, cwd=folder)
    assert_clean(o)
    assert_kept(before, o)
    if o.code is None and not any(a.split("=")[0] in OVERRIDES for a in argv):
        clash = [p for p in _writes(argv, folder) if p in before]
        assert not clash, f"got to the solver with {clash[0]} in place, without --overwrite or --resume\n{o}"


@pytest.mark.parametrize("command", COMMANDS)
@fuzz(30)
@given(data=st.data())
def test_command_lines_run_or_fail_clearly_and_keep_results(command, data, cases):
    argv, defaults = data.draw(command_lines(command))
    _check_command_line(argv, defaults, cases())


@pytest.mark.slow
@pytest.mark.parametrize("command", COMMANDS)
@fuzz(200)
@given(data=st.data())
def test_command_lines_run_or_fail_clearly_and_keep_results_slow(command, data, cases):
    argv, defaults = data.draw(command_lines(command))
    _check_command_line(argv, defaults, cases())


def test_the_installed_command_refuses_a_binary_scene_without_a_traceback(tmp_path):
    """One case through the console script, in its own process."""
    exe = Path(sys.executable).with_name("capjax")  # this environment's console script
    if not exe.exists():
        pytest.skip("capjax entry point not installed")
    p = subprocess.run([exe, "run", str(write(tmp_path / "s.toml", JUNK))], capture_output=True, text=True, timeout=120)
    assert_clean(Outcome(["run", "s.toml"], p.returncode, p.stdout, p.stderr))
    assert p.returncode == 2 and "s.toml" in p.stderr


# --------------------------------------------------------------------------------------------
# real small runs over an earlier result (slow: one compile, N = 8)


@pytest.fixture(scope="module")
def earlier_run(tmp_path_factory):
    """A finished run of the drop scene at N = 8 (t_end 0.1): its folder."""
    folder = tmp_path_factory.mktemp("earlier")
    write(folder / "scene.toml", to_toml(DROP))
    o = capjax("run", "scene.toml", "--out", "out", "--no-progress", cwd=folder, stub=False, seconds=600)
    assert o.code == 0, o
    return folder


@pytest.mark.slow
@fuzz(25)
@given(
    flags=st.lists(
        st.sampled_from(["--overwrite", "--resume", "--no-figure", "--figure", "--n=8", "--n=7", "--progress"]),
        max_size=3,
    ),
    t_end=st.sampled_from([0.05, 0.1, 0.15, 0.0, -1.0]),
)
def test_small_runs_keep_or_continue_an_earlier_result_slow(flags, t_end, earlier_run, cases):
    folder = cases()
    shutil.copytree(earlier_run, folder, dirs_exist_ok=True)
    write(folder / "scene.toml", to_toml(DROP | {"run": DROP["run"] | {"t_end": t_end}}))
    before = snapshot([folder / "out" / "drop.nc", folder / "out" / "drop.png"])
    o = capjax("run", "scene.toml", "--out", "out", *flags, cwd=folder, stub=False, seconds=300)
    assert_clean(o, codes=(0, 2, 3))
    assert_kept(before, o)
    if o.code in (0, 3):
        assert netcdf.load(folder / "out" / "drop.nc").sizes["time"] >= 1
        assert_clean(capjax("plot", "out/drop.nc", cwd=folder, stub=False))
