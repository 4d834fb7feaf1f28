"""The shipped side-view image examples of a red blood cell (`examples/make_rbc_examples.py`).

Default: each image loads as one cell's outline at its stated pixel size, of the size its truth
gives: the equivalent radius of the silhouette's solid of revolution, computed here from the truth's
meridian nodes (stored in the JSON) by a trapezoid rule independent of `inverse`. No fit, no compile.

Slow: the README's commands fit the AC-field and the extensional examples; E_s must lie within 3
standard errors of the truth."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from inverse import observe, views

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ["rbc_ac_side_view", "rbc_extensional_side_view"]
sys.path.insert(0, str(ROOT / "examples"))


def _meta(name: str) -> dict:
    return json.loads((ROOT / "examples" / "images" / f"{name}.json").read_text())


def _silhouette_radius(meta: dict) -> float:
    """(3 V / 4 pi)^(1/3) in µm of the solid |eta| <= R(xi) whose outline the camera sees."""
    import make_rbc_examples as M

    nodes = meta["meridian_nodes"]
    r, y = M.trig_meridian(nodes["r"], nodes["y"])
    xi, big = M.silhouette_halfwidth(r, y)
    volume = math.pi * np.trapezoid(big**2, xi)
    return (3.0 * volume / (4.0 * math.pi)) ** (1.0 / 3.0) * meta["truth"]["radius_um"]


@pytest.mark.parametrize("name", EXAMPLES)
def test_example_image_is_one_cell_of_its_size(name):
    meta = _meta(name)
    png = ROOT / "examples" / "images" / meta["image"]
    assert png.stat().st_size < 200_000  # small enough to ship
    img = observe.read_image(png)
    assert list(img.shape) == meta["image_shape"]
    px = meta["camera"]["pixel_size_um"]
    assert px == 0.1
    contour = observe.contour_from_image(img, px, view=views.Silhouette())  # one cell, not touching, inside
    obs = observe.meridian_from_contour(contour, None, axis=meta["fit_command"].split("--axis ")[1].split()[0])
    # the outline's own equivalent radius is the silhouette solid's: measured 2e-5 (extensional) and
    # 4e-4 (AC: the PSF rounds the corners where the flat caps over the dimples meet the rim, an inward
    # shift of about s^2 kappa / 2 with s = 1.5 px); 2e-3 is 0.1 px on a 50 px radius
    assert obs.radius_um == pytest.approx(_silhouette_radius(meta), rel=2e-3)
    # and the deformation's sign is the physics': flattened along the field, stretched along the flow
    assert (obs.deformation() < 0) == ("ac" in name)


def _fit_readme_command(name: str, out: Path) -> tuple[float, float, float]:
    """Run the example's README command (`fit_command` of its JSON) into `out`: (E_s, its relative
    standard error, the true E_s)."""
    meta = _meta(name)
    cmd = meta["fit_command"].split()
    cmd[cmd.index("--out") + 1] = str(out)
    exe = shutil.which("capjax") or str(Path(sys.executable).parent / "capjax")  # the installed command
    proc = subprocess.run(
        [exe, *cmd[1:]],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=3000,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    row = json.loads((out / f"{name}_fit.json").read_text())["cells"][0]["table_row"]
    return row["E_s_uN_per_m"], row["E_s_rel_stderr"], meta["truth"]["young_modulus_uN_per_m"]


@pytest.mark.slow
def test_readme_command_fits_the_ac_field_example(tmp_path):
    """`capjax fit examples/images/rbc_ac_C10_physical.toml examples/images/rbc_ac_side_view.png --pixel-size 0.1
    --axis minor --out ...` (the README's line): E_s within 3 standard errors of the truth (simulated
    at N = 48, rendered independently; the fit starts at the scene's N = 32 and refines to 48, where its
    discretisation would move it by 1.6 se, with the command's defaults: noise from the residuals, the
    correlated-residual factor). Measured: 4.994 uN/m +/- 0.051 % against 5.0 (-2.3 se; the image
    re-rendered on 2026-12-18 with 128 x 128 sub-pixels about the edge; -2.9 se before); 7.0 min wall
    from a cold cache on 2 cores at load 4.5-7, of which the N = 48 fit 14 s. Before the refit on the
    finer N started from the coarse fit's steady state it failed there ("no steady state": the
    trajectory from rest at N = 48). The margin is thin for a reason: the AC case at this camera is
    biased by -0.10 % (median -1.9 se over 8 draws, benchmarks/reports/rbc_fit_study.md; not the blur
    model, the same with kappa s^2 / 2 and with K * kappa)."""
    es, se, truth = _fit_readme_command("rbc_ac_side_view", tmp_path / "out")
    assert abs(math.log(es / truth)) < 3.0 * se, (es, se, truth)


@pytest.mark.slow
def test_readme_command_fits_the_extensional_example(tmp_path):
    """The extensional example's README command: E_s 7.9994 uN/m +/- 0.039 % against 8.0 (-0.2 se;
    the image re-rendered on 2026-12-18 with 128 x 128 sub-pixels about the edge). Without the
    edge-blur model (`inverse.views`) it was 8.021 (+0.26 % = +6 se) at N = 32 and 48 alike: the 50 %
    edge of the 0.15 um PSF image lies kappa s^2 / 2 inside the true one, 23 nm at the cell's sharp
    poles, more than the tiny statistical error of a 1 % noise image allows. 1.0 min wall at load 3
    (warm cache), of which the forward check 11 s (222 steps to its steady state); it took 14 min and
    ran out of steps while it simulated the scene's placeholder bending (1000 x the held one)."""
    es, se, truth = _fit_readme_command("rbc_extensional_side_view", tmp_path / "out")
    assert abs(math.log(es / truth)) < 3.0 * se, (es, se, truth)
