"""Image stacks (multi-page TIFF, 8/16-bit) as frames, their time stamps, and the `--view` option of
`capjax fit`: read back page by page, and every bad stack refused with a clear message before any
compile (the fit's solvers are replaced by a function that fails if called)."""

import re

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from capjax import cli
from capjax.geometry import shapes
from inverse import observe, synthetic

runner = CliRunner()


@pytest.fixture(scope="module")
def views():
    """Three side views of a slightly stretched sphere (N = 12), 0.2 µm/px, on one 80 x 80 canvas."""
    r, y = shapes.sphere(12)
    out = []
    for k in range(3):
        s = 1.0 + 0.04 * k
        im = synthetic.synthetic_image(r * s, y / s**2, 4.0, 0.2, seed=k, supersample=4).image
        pad = [((80 - n) // 2, 80 - n - (80 - n) // 2) for n in im.shape]
        out.append(np.pad(np.clip(im, 0.0, 1.0), pad))
    return out


def _stack(path, pages, dtype=np.uint16):
    top = np.iinfo(dtype).max * 0.9
    images = [Image.fromarray((p * top).astype(dtype)) for p in pages]
    images[0].save(path, save_all=True, append_images=images[1:])
    return path


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_tiff_stack_pages_are_frames(tmp_path, views, dtype):
    path = _stack(tmp_path / "stack.tif", views, dtype)
    frames = observe.read_image_frames(path)
    assert len(frames) == 3 and all(f.shape == frames[0].shape and f.dtype == np.float64 for f in frames)
    # each page outlined on its own: the radius (r x s) grows from page to page (the pages are in order)
    widths = [np.ptp(observe.contour_from_image(f, 0.2).y_um) for f in frames]
    assert widths[0] < widths[1] < widths[2]
    Image.fromarray((frames[0] / frames[0].max() * 255).astype(np.uint8)).save(tmp_path / "one.png")
    assert len(observe.read_image_frames(tmp_path / "one.png")) == 1  # any other image: one frame


@pytest.mark.parametrize(
    "extra, match",
    [
        ((), "have no time stamps: .* a TIFF stack --frame-interval or --frame-times"),
        (("--frame-times", "0.02,0.01,0.03"), "--frame-times: must be >= 0 .* strictly increasing"),
        (("--frame-times", "0,10 ms"), "--frame-times: 2 times for a stack of 3 frames"),
        (("--frame-interval", "-5 ms"), "--frame-interval must be > 0"),
        (("--frame-interval", "fast"), "--frame-interval: cannot read 'fast' as a time"),
        (("--frame-interval", "1 ms", "--frame-times", "0,1,2"), "give it or --frame-interval"),
        (("--first-frame-time", "1 ms"), "--first-frame-time: needs --frame-interval"),
    ],
)
def test_bad_stack_time_stamps_are_refused_before_any_compile(tmp_path, views, no_fit_compile, extra, match):
    path = _stack(tmp_path / "stack.tif", views)
    args = [str(path), "--pixel-size", "0.2", "--sigma-edge", "0.01", "--strain-rate", "100", "--viscosity", "1e-3"]
    res = runner.invoke(cli.app, ["fit", *args, "--transient", *extra, "--out", str(tmp_path / "o")])
    assert res.exit_code == 2, res.output
    assert re.search(match, " ".join(res.output.split())), res.output


def test_bad_view_is_refused(tmp_path, views, no_fit_compile):
    path = _stack(tmp_path / "stack.tif", views)
    res = runner.invoke(cli.app, ["fit", str(path), "--pixel-size", "0.2", "--view", "top"])
    assert res.exit_code == 2 and "--view" in res.output
