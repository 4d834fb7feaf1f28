"""Many cells as one batch: `inverse.fit_many` and `capjax fit OBS...` (issue 14).

All tests share one scene (N = 12 sphere, C fixed: what `capjax fit --n 12` builds) and one
padding size (256 points, set by the densest cell), so the whole file compiles the
Levenberg–Marquardt solve once (with the steady state of its warm start); the cells are
noisy side views of steady shapes found with that same compiled steady solve. Compilation
dominates (1-3 minutes on two shared cores); each fit after it takes about a second.

What is checked, against what:
* the batch against a serial `inverse.fit.fit` of each cell at the same padding: the same
  compiled function on the same arrays, so the estimates agree exactly (asserted to 1e-12
  relative, the must-hold of the issue; measured: 0);
* one compile for the batch: `capjax.run.CompileCounter` counts no XLA compile after the first
  cell, although the cells' own padding buckets (64 and 256 points) differ;
* isolation: a refused contour and an unreadable image in a folder get their own rows and
  status, the other cells are fitted, exit code 3;
* `--resume` fits only the cells missing from an interrupted table and gives the same table;
* (slow) Dask on a LocalCluster of 2 workers gives the in-process numbers to 1e-12.
"""

import csv
import json
import math
import warnings
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np
import pytest
from typer.testing import CliRunner

import inverse
from capjax import cli
from capjax.run import CompileCounter
from inverse import batch, misfit
from inverse import observe as O
from inverse.derivative import steady_jit

N = 12
PAD = 256  # the densest cell's bucket (misfit.padded_size of ~150 points); all cells are padded to it
FREE = ("Ca_f",)  # C fixed at its start, 1 (one steady shape hardly determines it), as `capjax fit`
REL = 1e-12  # the must-hold; the same compiled arithmetic gives 0 (see the module doc)
runner = CliRunner()


@pytest.fixture(scope="module")
def scene():
    # exactly what `capjax fit --n 12` builds, so the CLI tests reuse the compiled solve
    return inverse.ExtensionalFlowScene.create("sphere", n=N, viscosity_ratio=1.0, bending=None)


@pytest.fixture(scope="module")
def contours(scene):
    """Four side views (µm): Ca_f = 0.02 and 0.012, C = 1, 0.02 µm edge noise; the last one dense
    (300 points: about 150 meridian points, bucket 256), the others 100-120 points (bucket 64)."""
    out = []
    for k, (ca, m) in enumerate(((0.02, 100), (0.012, 120), (0.02, 110), (0.012, 300))):
        st = steady_jit(scene, jnp.asarray([ca, 1.0]))
        assert bool(st.ok)
        out.append(O.synthetic_contour(st.r, st.y, m, radius_um=4.0, angle_deg=10.0 * k, noise_um=0.02, seed=k))
    return out


@pytest.fixture(scope="module")
def cells(contours):
    return [O.meridian_from_contour(O.contour_from_arrays(x, y, "um"), 0.02) for x, y in contours]


@pytest.fixture(scope="module")
def batch_run(scene, cells):
    """The batch, with the XLA compiles counted as each cell finishes."""
    marks = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with CompileCounter() as cc:
            res = inverse.fit_many(cells, scene, free=FREE, on_result=lambda c: marks.append(cc.count))
    return res, marks


def test_cells_span_two_padding_buckets(cells):
    buckets = [misfit.padded_size(o.n_points) for o in cells]
    assert buckets[:3] == [64] * 3 and buckets[3] == PAD


def test_batch_compiles_once_and_equals_the_serial_fit_cell_by_cell(scene, cells, batch_run):
    res, marks = batch_run
    assert [c.status for c in res] == [batch.CellStatus.converged] * len(cells)
    assert [c.index for c in res] == list(range(len(cells)))
    # every compile happened while fitting the first cell: one compiled solve serves the batch
    assert marks[0] > 0 and marks[-1] == marks[0], marks
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with CompileCounter() as cc:
            serial = [inverse.fit.fit(o, scene, free=FREE, pad_to=PAD) for o in cells]
    assert cc.count == 0  # the serial fit at the batch's padding is the same compiled function
    for s, c in zip(serial, res):
        assert c.result is not None and s.n_steps == c.result.n_steps and s.chi2 == c.result.chi2
        for k in s.values:
            assert abs(s.values[k] - c.result.values[k]) <= REL * abs(s.values[k])
        for k in s.rel_stderr:
            assert abs(s.rel_stderr[k] - c.result.rel_stderr[k]) <= REL * abs(s.rel_stderr[k])
    # and the truths are recovered within the noise (independent of the batch machinery)
    for c, ca in zip(res, (0.02, 0.012, 0.02, 0.012)):
        assert c.result is not None
        se = c.result.rel_stderr["Ca_f"]
        assert abs(math.log(c.result.values["Ca_f"] / ca)) < 4 * se + 2e-3


def test_a_cell_that_raises_is_isolated_with_its_status(scene, cells, batch_run, monkeypatch):
    real = inverse.fit.fit

    def flaky(obs, *a, **k):
        if obs is cells[1]:
            raise FloatingPointError("NaN in the steady state\nsecond line")
        if obs is cells[2]:
            raise ValueError("starts: C must be positive")
        return real(obs, *a, **k)

    monkeypatch.setattr(inverse.fit, "fit", flaky)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = inverse.fit_many(cells[:3], scene, free=FREE, pad_to=PAD)
    assert [c.status.value for c in res] == ["converged", "failed", "refused"]
    assert res[1].message == "FloatingPointError: NaN in the steady state second line"
    assert res[2].message == "starts: C must be positive" and res[2].result is None
    assert res[0].result is not None and batch_run[0][0].result is not None
    assert res[0].result.values == batch_run[0][0].result.values
    assert batch.summary_line(res) == "3 cells: 1 converged, 0 not converged, 2 failed (1 of them refused)"

    # a programming error is not a cell's fault: it propagates
    def bug(*a, **k):
        raise TypeError("a bug, not a bad cell")

    monkeypatch.setattr(inverse.fit, "fit", bug)
    with pytest.raises(TypeError):
        inverse.fit_many(cells[:1], scene)


def test_bad_arguments_are_refused_before_any_fit(scene, cells):
    cases: tuple[tuple[dict[str, Any], str], ...] = (
        (dict(batch_size=0), "batch_size: must be an integer >= 1"),
        (dict(pad_to=10), "pad_to: 10 is fewer than the"),
        (dict(frames=[1]), "frames: 1 frame numbers for 2 observations"),
    )
    for kw, match in cases:
        with pytest.raises(ValueError, match=match):
            inverse.fit_many(cells[:2], scene, **kw)
    assert inverse.fit_many([], scene) == []


def _folder(tmp_path, contours) -> Path:
    """A folder of three good contour files (one dense), a refused (open) contour and an unreadable image."""
    d = tmp_path / "cells"
    d.mkdir()
    for k, (x, y) in enumerate(contours[1:], start=1):
        np.savetxt(d / f"cell{k}.csv", np.c_[x, y], fmt="%.17g", delimiter=",", header="units: um")  # exact
    x, y = contours[0]
    np.savetxt(d / "open.csv", np.c_[x[:60], y[:60]], fmt="%.9f", delimiter=",", header="units: um")
    (d / "broken.png").write_bytes(b"not a png")
    return d


ARGS = ("--sigma-edge", 0.02, "--n", N, "--no-figure", "--no-check", "--no-progress")


def _invoke(*args):
    return runner.invoke(cli.app, [str(a) for a in args])


def _table(path: Path) -> list[dict]:
    with open(path) as fh:
        return [{k: v for k, v in row.items() if k not in ("wall_s", "cell_wall_s")} for row in csv.DictReader(fh)]


def test_cli_folder_with_bad_cells_reports_each_and_exits_3_then_resumes(tmp_path, contours, cells, batch_run):
    folder = _folder(tmp_path, contours)
    out = tmp_path / "out"
    args = (*ARGS, "--pixel-size", 0.1)  # for the image (the contour files state their unit)
    res = _invoke("fit", folder, *args, "--out", out)
    assert res.exit_code == cli.EXIT_NUMERICAL, res.output
    assert "5 cells: 3 converged, 0 not converged, 2 failed (2 of them refused)" in res.output
    rows = _table(out / "batch_fit.csv")
    assert [Path(r["source"]).name for r in rows] == ["broken.png", "cell1.csv", "cell2.csv", "cell3.csv", "open.csv"]
    status = {Path(r["source"]).name: (r["status"], r["message"]) for r in rows}
    assert status["broken.png"][0] == "refused" and "could not read the image" in status["broken.png"][1]
    assert status["open.csv"][0] == "refused" and "open curve" in status["open.csv"][1]
    # the good cells: the in-process batch's numbers (same scene, padding and compiled solve)
    for k in (1, 2, 3):
        assert float(rows[k]["Ca_f"]) == batch_run[0][k].result.values["Ca_f"]
        assert rows[k]["status"] == "converged" and float(rows[k]["Ca_f_rel_stderr"]) > 0
    d = json.loads((out / "batch_fit.json").read_text())
    assert d["n_cells"] == 5 and d["counts"]["refused"] == 2 and not d["all_converged"]
    # an earlier table is refused unless --overwrite or --resume
    res = _invoke("fit", folder, *args, "--out", out)
    assert res.exit_code == cli.EXIT_BAD_INPUT and "batch_fit.json exists" in res.output
    # an interrupted batch: only two cells made it into the results; --resume fits the others only
    d["cells"] = [c for c in d["cells"] if Path(c["file"]).name in ("broken.png", "cell2.csv")]
    (out / "batch_fit.json").write_text(json.dumps(d))
    with CompileCounter() as cc:
        res = _invoke("fit", folder, *args, "--out", out, "--resume")
    assert res.exit_code == cli.EXIT_NUMERICAL, res.output
    assert "resume: 2 of 5 cells already in" in res.output
    assert "cell2.csv" not in res.output.split("resume:")[1].split("5 cells:")[0]  # not fitted again
    assert cc.count == 0  # the resumed cells reuse the compiled solve of the first run's padding
    assert _table(out / "batch_fit.csv") == rows
    # resume with other options is refused
    res = _invoke("fit", folder, *args, "--out", out, "--resume", "--C", 2)
    assert res.exit_code == cli.EXIT_BAD_INPUT and "made with other options (C, starts)" in res.output


def test_cli_single_file_keeps_its_names_and_bad_command_input_exits_2(tmp_path, contours):
    x, y = contours[3]
    p = tmp_path / "one.csv"
    np.savetxt(p, np.c_[x, y], fmt="%.9f", delimiter=",", header="units: um")
    out = tmp_path / "out"
    res = _invoke("fit", p, *ARGS, "--out", out)
    assert res.exit_code == cli.EXIT_OK, res.output
    assert (out / "one_fit.json").exists() and (out / "one_fit.csv").exists()
    assert "1 cells: 1 converged, 0 not converged, 0 failed" in res.output
    for args, match in (
        (("--workers", 0), "--workers: the number of worker processes must be an integer in 1..1024"),
        (("--workers", 2, "--scheduler", "tcp://x:1"), "give one of them"),
        (("--batch-size", 0), "--batch-size: must be an integer >= 1"),
        (("--resume", "--overwrite"), "give one of them"),
        (("--transient", "--strain-rate", 100, "--viscosity", 1e-3, p), "--transient: fits the frames of one"),
    ):
        res = _invoke("fit", p, *ARGS, "--out", tmp_path / "o2", *args)
        assert res.exit_code == cli.EXIT_BAD_INPUT, res.output
        assert match in res.output
    empty = tmp_path / "empty"
    empty.mkdir()
    res = _invoke("fit", empty, *ARGS, "--out", tmp_path / "o2")
    assert res.exit_code == cli.EXIT_BAD_INPUT and "a folder without contour files" in res.output
    img = tmp_path / "img"
    img.mkdir()
    (img / "a.png").write_bytes(b"x")
    res = _invoke("fit", img, "--sigma-edge", 0.02, "--out", tmp_path / "o2")
    assert res.exit_code == cli.EXIT_BAD_INPUT and "--pixel-size: needed for the images" in res.output


@pytest.mark.slow
def test_dask_local_cluster_of_two_workers_equals_in_process(scene, cells, batch_run):
    # each worker compiles the solve once (or loads it from the shared persistent cache) for its
    # first chunk and reuses it; chunks of one cell so that both workers take part
    from capjax.distributed import client_for

    with client_for(workers=2) as client, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        got = inverse.fit_many(cells, scene, free=FREE, client=client, batch_size=1)
    ref = batch_run[0]
    assert [c.index for c in got] == list(range(len(cells)))
    for a, b in zip(ref, got):
        assert a.result is not None and b.result is not None
        assert a.status == b.status and a.result.n_steps == b.result.n_steps
        for k in a.result.values:
            assert abs(a.result.values[k] - b.result.values[k]) <= REL * abs(a.result.values[k])


def test_a_cell_keeps_its_final_fits_warnings_only(monkeypatch, scene):
    """`batch._fit_cell` on a stand-in fit: the warnings the fit emitted for models it superseded (a
    coarser N, held bending's earlier rounds: the extensional RBC example's first round, at the rest
    shape's radius, warned of a contradicted C that its final round does not see) are not the cell's;
    its result's are, and so are other categories (a RuntimeWarning of the numerics)."""
    from inverse.result import FitResult

    def stand_in(obs, problem, **kw):
        warnings.warn("the data contradict the fixed C = 1 (an earlier round)", stacklevel=1)
        warnings.warn("overflow in a reduction", RuntimeWarning, stacklevel=1)
        values = {"Ca_f": 0.02, "C": 1.0}
        return FitResult(
            names=("Ca_f", "C"),
            values=values,
            rel_stderr={"Ca_f": 0.01},
            correlation=[[1.0]],
            free=("Ca_f",),
            chi2=1.0,
            n_points=40,
            reduced_chi2=1.0,
            rms_distance_um=0.02,
            success=True,
            message="converged",
            n_steps=3,
            wall_s=1.0,
            n_nodes=N,
            method="implicit",
            start=values,
            warnings=["the final fit's"],
        )

    monkeypatch.setattr(batch._fit, "fit", stand_in)
    job = batch._Job(problem=scene, fit_options={}, pad_to=PAD, check=False)
    x, y = O.synthetic_contour(np.asarray(scene.rest_r), np.asarray(scene.rest_y), 80)
    obs = O.meridian_from_contour(O.contour_from_arrays(x, y, "um"), 0.02)
    cell = batch._fit_cell(job, 0, obs, None)
    assert cell.warnings == ["the final fit's", "overflow in a reduction"]
