"""Writing fit results of one or many cells: JSON (everything, with units), CSV (one row per
cell, units in the column names, the cell's status) and a figure of observed against fitted
contours (used by `capjax fit`; matplotlib with the Agg backend). Files are written atomically
(a temporary file in the same folder, then renamed), so an interrupted batch leaves the last
complete table, never half of one."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from .result import clean_json

CSV_COLUMNS = (
    "source",
    "frame",
    "time_s",
    "n_points",
    "radius_um",
    "Ca_f",
    "Ca_f_rel_stderr",
    "C",
    "C_rel_stderr",
    "E_s_uN_per_m",
    "E_s_rel_stderr",
    "G_uN_per_m",
    "G_rel_stderr",
    "bending_modulus_J",
    "bending_modulus_rel_stderr",
    "chi2",
    "reduced_chi2",
    "rms_distance_um",
    "sigma_edge_um",
    "sigma_edge_from",
    "edge_blur_um",
    "fisher_condition",
    "not_determined",
    "score_test_p",
    "observed_D",
    "fitted_D_forward",
    "success",
    "lm_steps",
    "wall_s",
    "cell_wall_s",
    "warnings",
    "status",
    "message",
)


# the forward check's statuses with a shape to compare: a steady state, or a transient at its frame's time
CHECK_REACHED = ("steady_state", "frame_reached")


def observation_record(obs, frame=None) -> dict:
    """The observation's geometry, with units (a cell's `observation` entry)."""
    return {
        "source": obs.source,
        "frame": frame,
        "time_s": obs.time_s,
        "radius_um": obs.radius_um,
        "axis_angle_deg": obs.axis_angle_deg,
        "centre_um": list(obs.centre_um),
        "asymmetry_um": obs.asymmetry_um,
        "n_input_points": obs.n_input,
        "sigma_edge_um": obs.sigma_edge_um,
        "sigma_given": getattr(obs, "sigma_given", True),  # False: sigma_edge_um is the nominal start
        "edge_blur_um": getattr(obs, "edge_blur_um", 0.0),  # the edge blur the misfit corrects (0: none)
        "deformation": obs.deformation(),
        "units": {
            "edge_blur_um": "um",
            "radius_um": "um",
            "centre_um": "um",
            "asymmetry_um": "um",
            "sigma_edge_um": "um",
            "axis_angle_deg": "deg",
            "time_s": "s",
        },
    }


def cell_record(obs, result, check=None, frame=None) -> dict:
    """One cell's JSON record: the `FitResult` (values, standard errors, correlation, units,
    warnings), the observation's geometry and, if given, the forward check of the fitted shape."""
    d = result.to_dict()
    d["observation"] = observation_record(obs, frame)
    d["forward_check"] = None if check is None else check.to_dict()
    return d


def batch_record(file: str, obs, cell) -> dict:
    """The JSON record of a cell of a batch (`inverse.batch.CellResult`): its file, frame, status,
    message and warnings, the `cell_record` where the fit ran (else the observation's geometry),
    and its row of the results table (`table_row`, what `--resume` reads back)."""
    status, res = cell.status.value, cell.result
    where = {"file": file, "frame": cell.frame, "status": status, "message": cell.message, "warnings": cell.warnings}
    if res is None:
        row = {**_blank_row(file, cell.frame, status, cell.message), **_observed(obs)}
        return {**where, "observation": observation_record(obs, cell.frame), "table_row": row}
    rec = cell_record(obs, res, cell.check, cell.frame)
    row = csv_row(obs, res, cell.check, cell.frame, status=status, warnings=cell.warnings)
    # `wall_s` is the last fit's own; the cell's, with its refits (finer N, held bending's rounds) and its
    # forward check, is `cell_wall_s`
    row["cell_wall_s"] = cell.wall_s
    rec = {k: v for k, v in rec.items() if k != "warnings"}
    return {**where, **rec, "cell_wall_s": cell.wall_s, "table_row": row}


def refused_record(file: str, frame, reason: str) -> dict:
    """The JSON record of a cell refused before its fit (unreadable file or image, refused contour)."""
    row = _blank_row(file, frame, "refused", reason)
    return {"file": file, "frame": frame, "status": "refused", "message": reason, "warnings": [], "table_row": row}


def _blank_row(source: str, frame, status: str, message: str) -> dict:
    row: dict = dict.fromkeys(CSV_COLUMNS, "")
    row.update(source=source, frame="" if frame is None else frame, status=status, message=message)
    return row


def _observed(obs) -> dict:
    return {
        "time_s": "" if obs.time_s is None else obs.time_s,
        "n_points": obs.n_points,
        "radius_um": obs.radius_um,
        "observed_D": obs.deformation(),
    }


def csv_row(obs, result, check=None, frame=None, *, status: str | None = None, warnings=None) -> dict:
    """A cell's row of the results table (`CSV_COLUMNS`); `status` defaults to converged or
    not_converged (`result.success`), `warnings` to the fit's."""
    v, se, ph = result.values, result.rel_stderr, result.physical
    nd, noise = result.not_determined, result.noise
    given = noise.get("sigma_given", True)

    def phys(k, field):
        q = ph.get(k)
        return "" if q is None else q[field]

    def param(k, d):  # a parameter the data do not determine is not reported (see `not_determined`)
        return "" if k in nd else d.get(k, "")

    return {
        "source": obs.source,
        "frame": "" if frame is None else frame,
        "time_s": "" if obs.time_s is None else obs.time_s,
        "n_points": result.n_points,
        "radius_um": obs.radius_um,
        "Ca_f": param("Ca_f", v),
        "Ca_f_rel_stderr": param("Ca_f", se),
        "C": param("C", v),
        "C_rel_stderr": param("C", se),
        "E_s_uN_per_m": phys("E_s", "value"),
        "E_s_rel_stderr": phys("E_s", "rel_stderr"),
        "G_uN_per_m": phys("G", "value"),
        "G_rel_stderr": phys("G", "rel_stderr"),
        # a fitted bending modulus (`inverse.held.physical_bending`; empty where it was held or not fitted)
        "bending_modulus_J": phys("bending_modulus", "value"),
        "bending_modulus_rel_stderr": phys("bending_modulus", "rel_stderr"),
        "chi2": result.chi2,
        "reduced_chi2": result.reduced_chi2,
        "rms_distance_um": result.rms_distance_um,
        # the edge noise the errors rest on: the given one, or the residuals' estimate
        "sigma_edge_um": noise.get("sigma_edge_um" if given else "sigma_edge_from_residuals_um", ""),
        "sigma_edge_from": ("given" if given else "residuals") if noise else "",
        "edge_blur_um": getattr(obs, "edge_blur_um", 0.0),
        "fisher_condition": result.identifiability.get("fisher_condition_number", ""),
        "not_determined": "; ".join(f"{k}: {why}" for k, why in nd.items()),
        "score_test_p": result.score_test.get("p_value", ""),
        "observed_D": obs.deformation(),
        # a check that ended before its steady state (or before a transient's frame) has no D to compare
        "fitted_D_forward": "" if check is None or check.status not in CHECK_REACHED else check.deformation,
        "success": result.success,
        "lm_steps": result.n_steps,
        "wall_s": result.wall_s,
        "warnings": "; ".join(result.warnings if warnings is None else warnings),
        "status": status or ("converged" if result.success else "not_converged"),
        "message": result.message,
    }


def write_atomic(path, text: str) -> Path:
    """Write `text` to `path` through a temporary file in the same folder and a rename: a reader
    (or an interruption) sees the old file or the new one, never part of one."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_json(path, payload: dict) -> Path:
    return write_atomic(path, json.dumps(clean_json(payload), indent=2) + "\n")


def write_csv(path, rows: list[dict]) -> Path:
    fh = io.StringIO(newline="")
    w = csv.DictWriter(fh, fieldnames=list(CSV_COLUMNS))
    w.writeheader()
    for row in rows:
        w.writerow({k: ("" if isinstance(x, float) and not math.isfinite(x) else x) for k, x in row.items()})
    return write_atomic(path, fh.getvalue())


def contour_in_axis_frame(contour, obs) -> tuple[np.ndarray, np.ndarray]:
    """The raw contour points (µm) in the observation's frame: axial coordinate from the volume
    centroid along the symmetry axis, transverse coordinate across it."""
    th = math.radians(obs.axis_angle_deg)
    dx, dy = contour.x_um - obs.centre_um[0], contour.y_um - obs.centre_um[1]
    return dx * math.cos(th) + dy * math.sin(th), -dx * math.sin(th) + dy * math.cos(th)


def fit_figure(path, cells: list[tuple], title: str = "", max_panels: int = 16) -> Path:
    """Observed against fitted contours: per cell a panel with the raw contour points, the averaged
    observed meridian (both halves) and the fitted steady shape (from the forward check),
    in µm with the symmetry axis horizontal. `cells`: (contour, obs, result, check) tuples."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .synthetic import synthetic_contour

    cells = cells[:max_panels]
    k = max(len(cells), 1)
    ncol = min(k, 4)
    nrow = math.ceil(k / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(max(3.4 * ncol, 5.0), 3.4 * nrow), squeeze=False)
    for ax in axes.flat[len(cells) :]:
        ax.axis("off")
    for ax, (contour, obs, result, check) in zip(axes.flat, cells):
        xi, eta = contour_in_axis_frame(contour, obs)
        ax.plot(xi, eta, ".", ms=3, color="0.45", label="observed edge")
        ro, yo = obs.points_um()
        ax.plot(yo, ro, "-", color="C0", lw=1.0, label="observed meridian")
        ax.plot(yo, -ro, "-", color="C0", lw=1.0)
        if check is not None and check.r is not None:
            # the fitted shape's curve of the observation's view, in the observation's frame
            r_fit, y_fit = obs.view.in_frame(check.r, check.y)
            x, y = synthetic_contour(r_fit, y_fit, 400, radius_um=obs.radius_um, view=obs.view)
            ax.plot(np.append(x, x[0]), np.append(y, y[0]), "--", color="C3", lw=1.3, label="fitted")
        nd = result.not_determined
        lab = ", ".join(f"{n} not determined" if n in nd else f"{n} = {result.values[n]:.4g}" for n in result.free)
        es = result.physical.get("E_s")
        if es is not None:
            lab += f"\nE_s = {es['value']:.3g} {es['units']}"
        frame = "" if obs.time_s is None else f"t = {obs.time_s:g} s: "
        ax.set_title(frame + lab, fontsize=8)
        ax.set_aspect("equal")
        ax.set_xlabel("along the axis (µm)", fontsize=8)
        ax.set_ylabel("across (µm)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes.flat[0].legend(fontsize=7, loc="center")  # inside the contour: no data there
    if title:
        fig.suptitle(title, fontsize=8, wrap=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
