"""Figures like the paper's, from a result dataset (matplotlib `Figure` objects, no pyplot state).

- `shape_figure`: meridians at chosen times mirrored about the axis (the paper's
  line styles: solid black, dashed red, dash-dotted green, ... for later times);
- `summary_figure`: shapes, D and area change against time, the tensions T_s,
  T_phi, T_m along the arc length at chosen times, the pressure inside and
  outside along the arc length where the dataset has it, and the transmembrane
  potential V_m along the arc length in an electric scene (its amplitude |V_m| in
  an AC periodic state; the paper's fig:vm, fig:vmrbc b); a panel whose variables
  the result lacks is left out.

Both save atomically (`save`); `check_path` says, before anything is drawn, whether a path can
be written.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backend_bases import FigureCanvasBase
from matplotlib.figure import Figure  # no pyplot: the caller's backend (e.g. Jupyter inline) is left alone

from . import check_writable

# what a figure needs from a result, and what each optional row of the summary needs
SHAPES = ("r", "y")
HISTORY = ("deformation",)
TENSIONS = ("arc_length", "tension_s", "tension_phi", "tension_mean")
PRESSURES = ("arc_length", "pressure_in", "pressure_out")
POTENTIAL = ("arc_length", "transmembrane_potential")
MAX_TIMES = 12  # shapes in one figure (the paper's line styles repeat after 8)

# the paper's sequence for t = 0, then later times, then the steady state
PAPER_STYLES = [
    ("-", "k"),
    ("--", "r"),
    ("-.", "forestgreen"),
    ((0, (4, 1.5, 1, 1.5, 1, 1.5)), "m"),
    ((0, (6, 2, 1, 2)), "b"),
    (":", "C1"),
    ("-", "C5"),
    ("--", "C9"),
]


def has(ds, names) -> bool:
    """Whether the result has every variable of `names`."""
    return all(v in ds for v in names)


def check_path(path, what: str = "--out") -> None:
    """A `ValueError` naming `what` unless a figure can be saved as `path`: an extension matplotlib
    writes, in an existing folder where files can be made (checked before drawing)."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{what}: {path} is a folder; give a file name")
    formats = FigureCanvasBase.get_supported_filetypes()
    if path.suffix[1:].lower() not in formats:
        raise ValueError(
            f"{what}: {path}: unknown figure format {path.suffix or '(no extension)'}; "
            f"one of {', '.join('.' + k for k in sorted(formats))}"
        )
    if not path.parent.is_dir():
        raise ValueError(f"{what}: {path}: no folder {path.parent}")
    check_writable(path.parent, what)


def save(fig: Figure, path, dpi: int) -> None:
    """`fig.savefig` atomically (a temporary file, renamed over `path`): a failed save leaves the old figure."""
    path = Path(path)
    fmt = path.suffix[1:].lower() or matplotlib.rcParams["savefig.format"]
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}.{fmt}")
    try:
        fig.savefig(tmp, dpi=dpi, format=fmt)
        os.replace(tmp, path)
    except OSError as e:
        raise OSError(e.errno, f"cannot write the figure ({e.strerror or e})", str(path)) from e
    finally:
        if tmp.exists():
            tmp.unlink()


def time_indices(ds, times=None, k: int = 5, skip_rest: bool = False) -> list[int]:
    """Indices of the snapshots nearest to `times`, or `k` spread over the record (first and last included)."""
    t = ds["time"].values
    if times is not None and len(times):
        return sorted({int(np.argmin(np.abs(t - float(x)))) for x in times})
    lo = 1 if skip_rest and t.size > 1 else 0
    return sorted({int(i) for i in np.linspace(lo, t.size - 1, min(k, t.size - lo)).round()})


def _label(ds, i) -> str:
    t = float(ds["time"].values[i])
    last = i == ds.sizes["time"] - 1 and ds.attrs.get("status") == "steady_state"
    return f"t = {t:.3g}" + (" (steady)" if last else "")


def plot_shapes(ax, ds, idx) -> None:
    for j, i in enumerate(idx):
        ls, c = PAPER_STYLES[j % len(PAPER_STYLES)]
        r, y = ds["r"].values[i], ds["y"].values[i]
        ax.plot(y, r, linestyle=ls, color=c, label=_label(ds, i))
        ax.plot(y, -r, linestyle=ls, color=c)
    ax.axhline(0.0, color="0.8", lw=0.6, zorder=0)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("y / a  (axis of symmetry)")
    ax.set_ylabel("r / a")
    ax.legend(fontsize=7, loc="best")
    ax.set_title("shapes")


def plot_tensions(ax, ds, i) -> None:
    s = ds["arc_length"].values[i]
    ax.plot(s, ds["tension_s"].values[i], "--r", label="$T_s$")
    ax.plot(s, ds["tension_phi"].values[i], "-.b", label=r"$T_\phi$")
    ax.plot(s, ds["tension_mean"].values[i], "-k", label="$T_m$")
    ax.axhline(0.0, color="0.8", lw=0.6, zorder=0)
    ax.set_xlabel("arc length s / a")
    ax.set_ylabel("tension / $E_s$")
    ax.set_title(f"tensions, {_label(ds, i)}", fontsize=9)
    ax.legend(fontsize=7)


def plot_pressure(ax, ds, i) -> None:
    s = ds["arc_length"].values[i]
    ax.plot(s, ds["pressure_in"].values[i], "-k", label="$p_{in}$")
    ax.plot(s, ds["pressure_out"].values[i], "--r", label="$p_{out}$")
    ax.set_xlabel("arc length s / a")
    ax.set_ylabel("pressure / ($E_s$/a)")
    ax.set_title(f"pressure, {_label(ds, i)}", fontsize=9)
    ax.legend(fontsize=7)


def _scene(ds) -> dict:
    """The nondimensional scene stored with a result ({} if absent or unreadable)."""
    try:
        return json.loads(ds.attrs.get("scene", "{}")).get("nondimensional", {}) or {}
    except (TypeError, ValueError, AttributeError):
        return {}


def time_unit(ds) -> str:
    """The result's time unit: t_e for an electric scene whose membrane charge is integrated, else t_H."""
    sc = _scene(ds)
    return "t_e" if sc.get("Ca_e") is not None and not sc.get("periodic", False) else "t_H"


def plot_potential(ax, ds, i) -> None:
    """V_m / (E_0 a) along the arc length (the amplitude |V_m| in an AC periodic state)."""
    s = ds["arc_length"].values[i]
    periodic = bool(_scene(ds).get("periodic", False))
    ax.plot(s, ds["transmembrane_potential"].values[i], "-k", label="$|V_m|$" if periodic else "$V_m$")
    ax.axhline(0.0, color="0.8", lw=0.6, zorder=0)
    ax.set_xlabel("arc length s / a")
    ax.set_ylabel(("amplitude " if periodic else "") + "$V_m$ / ($E_0$ a)")
    ax.set_title(f"transmembrane potential, {_label(ds, i)}", fontsize=9)
    ax.legend(fontsize=7)


def plot_history(ax, ds) -> None:
    """D against time, and the area change where the result has it."""
    t = ds["time"].values
    ax.plot(t, ds["deformation"].values, "-k", label="D")
    ax.set_xlabel(f"t / ${time_unit(ds)}$")
    ax.set_ylabel("D")
    lines = list(ax.get_lines())
    if "area_change_percent" in ds:
        ax2 = ax.twinx()
        ax2.plot(t, ds["area_change_percent"].values, "--", color="C1", label="area change")
        ax2.set_ylabel("area change (%)", color="C1")
        lines += ax2.get_lines()
    ax.set_title(f"deformation ({ds.attrs.get('status', '')})", fontsize=9)
    ax.legend(lines, [ln.get_label() for ln in lines], fontsize=7, loc="best")


def shape_figure(ds, path, times=None, title: str = "") -> None:
    """The shapes at `times` (default: five spread over the run), mirrored about the axis."""
    fig = Figure(figsize=(6, 4.5))
    ax = fig.subplots()
    plot_shapes(ax, ds, time_indices(ds, times))
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save(fig, path, dpi=130)


# the summary's rows below the shapes: a panel per chosen time, where the result has the variables
_ROWS = ((plot_tensions, TENSIONS), (plot_pressure, PRESSURES), (plot_potential, POTENTIAL))


def summary_figure(ds, path, times=None, title: str = "") -> None:
    """Shapes and D(t) on top; tensions, pressures and V_m along the arc length, those the result has, at
    up to three of `times` (default: spread over the run, the rest shape left out) below."""
    idx = time_indices(ds, times, k=3, skip_rest=True)[:3] if times is None else time_indices(ds, times)[:4]
    panels = [(plot, names) for plot, names in _ROWS if has(ds, names)]
    rows = 1 + len(panels)
    cols = max(2, len(idx)) if panels else 2
    fig = Figure(figsize=(4.2 * cols, 3.6 * rows))
    grid = fig.add_gridspec(rows, cols)
    split = cols // 2 + (cols % 2) if has(ds, HISTORY) else cols
    plot_shapes(fig.add_subplot(grid[0, :split]), ds, time_indices(ds, times))
    if has(ds, HISTORY):
        plot_history(fig.add_subplot(grid[0, split:]), ds)
    for row, (plot, _) in enumerate(panels, start=1):
        for j, i in enumerate(idx):
            plot(fig.add_subplot(grid[row, j]), ds, i)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    save(fig, path, dpi=110)


def plot_result(ds, path, title: str = "") -> None:
    """Former name of `summary_figure`."""
    summary_figure(ds, path, title=title)
