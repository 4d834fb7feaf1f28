"""Image and mask input of inverse/: sub-pixel outlines, the synthetic rasteriser, bad input.

Fast (no simulation, no fit) except the one slow-marked fit from an image at the end."""

import math
import warnings

import numpy as np
import pytest

from inverse import observe as O
from inverse import synthetic as S


def _disc(radius_px, centre, n, supersample=16):
    t = np.linspace(0.0, 2.0 * np.pi, 4096, endpoint=False)
    return S.area_fraction(centre[0] + radius_px * np.cos(t), centre[1] + radius_px * np.sin(t), (n, n), supersample)


def _ellipse_nodes(b=0.9, n=16):
    """Spheroid meridian r = b sin(theta), y = c cos(theta) of unit volume (a = 1); exact at any n."""
    th = np.pi * np.arange(n + 1) / n
    c = 1.0 / b**2
    return b * np.sin(th), c * np.cos(th), (c - b) / (c + b)


# --------------------------------------------------------------------------------------------
# sub-pixel accuracy


@pytest.mark.parametrize("radius", [11.8, 40.2])
def test_anti_aliased_disc_outline_is_sub_pixel_accurate(radius):
    # Exact area-fraction image of a disc off the pixel grid. Marching squares interpolates the
    # fraction linearly between pixel centres; for a box-filtered straight edge the fraction is a
    # ramp one pixel wide, so a single crossing errs by at most 1/8 px (measured 0.09 px), and the
    # error alternates in sign with the edge's sub-pixel phase, which runs through all values
    # around a disc: the mean radius is right to O(1/R) (measured -0.008 px at R = 11.8,
    # -0.0035 px at 40.2). Bounds: mean radius within 0.05 px (the brief's target), every point
    # within 0.125 px, centre within 0.02 px.
    n = int(2 * radius + 10)
    cx, cy = n / 2 + 0.27, n / 2 - 0.31
    c = O.contour_from_image(_disc(radius, (cx, cy), n), 1.0)
    rr = np.hypot(c.x_um - cx, c.y_um - cy)
    assert abs(rr.mean() - radius) < 0.05
    assert np.max(np.abs(rr - radius)) < 0.125
    _, centre, _ = O.polygon_moments(c.x_um, c.y_um)
    assert np.max(np.abs(centre - [cx, cy])) < 0.02


def test_dark_cell_on_bright_background_and_pixel_size_scaling():
    n = 60
    img = 1.0 - 0.6 * _disc(15.0, (30.3, 29.6), n)
    c = O.contour_from_image(img, "0.25 um")  # a string with units works too
    rr = np.hypot(c.x_um / 0.25 - 30.3, c.y_um / 0.25 - 29.6)
    assert abs(rr.mean() - 15.0) < 0.05


def test_binary_mask_outline_has_the_pixel_sets_size():
    # On a binary mask the 0.5 line runs through the midpoints between inside and outside pixel
    # centres: pointwise up to 1/2 px off (the staircase), but the enclosed area is that of the
    # pixel set to O(perimeter x 1/8 px^2): equivalent radius within 0.1 px (measured -0.04 px).
    n, R = 40, 11.8
    cx, cy = 20.27, 19.69
    yy, xx = np.mgrid[0:n, 0:n]
    mask = np.hypot(xx - cx, yy - cy) < R
    c = O.contour_from_mask(mask, 1.0)
    area, _, _ = O.polygon_moments(c.x_um, c.y_um)
    assert abs(math.sqrt(area / np.pi) - R) < 0.1
    assert np.max(np.abs(np.hypot(c.x_um - cx, c.y_um - cy) - R)) < 0.75


def test_ellipse_outline_gives_its_area_and_axis():
    # A tilted ellipse (semi-axes 24 and 14 px at 30 deg), anti-aliased: the exact polygon
    # moments of the outline give the area to 0.3 % and the major axis to 0.1 deg.
    n = 70
    t = np.linspace(0.0, 2.0 * np.pi, 4096, endpoint=False)
    th = math.radians(30.0)
    ex, ey = 24.0 * np.cos(t), 14.0 * np.sin(t)
    x = 35.2 + ex * math.cos(th) - ey * math.sin(th)
    y = 34.7 + ex * math.sin(th) + ey * math.cos(th)
    c = O.contour_from_image(S.area_fraction(x, y, (n, n)), 1.0)
    area, _, mom = O.polygon_moments(c.x_um, c.y_um)
    assert abs(area / (np.pi * 24 * 14) - 1) < 3e-3
    w, v = np.linalg.eigh(mom)
    ang = math.degrees(math.atan2(v[1, 1], v[0, 1])) % 180.0
    assert abs(ang - 30.0) < 0.1


def test_largest_object_is_chosen_and_others_are_reported():
    n = 80
    img = _disc(15.0, (30.2, 40.1), n) + _disc(5.0, (65.3, 15.2), n)
    with pytest.warns(UserWarning, match="1 smaller object"):
        c = O.contour_from_image(img, 1.0)
    _, centre, _ = O.polygon_moments(c.x_um, c.y_um)
    assert np.max(np.abs(centre - [30.2, 40.1])) < 0.05


def test_two_cells_of_similar_size_are_refused():
    # a second object of at least half the largest one's area is a second cell, not debris
    n = 80
    img = _disc(15.0, (22.2, 40.1), n) + _disc(12.0, (58.3, 40.2), n)
    with pytest.raises(ValueError, match=r"image: found 2 objects of similar size \(\d+, \d+ px\^2\); one cell"):
        O.contour_from_image(img, 1.0)
    with pytest.raises(ValueError, match="mask: found 2 objects of similar size"):
        O.contour_from_mask(img > 0.5, 1.0)


# --------------------------------------------------------------------------------------------
# the rasteriser


def test_rasteriser_area_fraction_is_exact_for_a_polygon():
    # a square of side 10.3 px at a sub-pixel offset: the sub-row midpoint rule is exact in y for
    # straight horizontal edges away from sub-row boundaries, and the x coverage is exact
    x = np.array([5.17, 15.47, 15.47, 5.17])
    y = np.array([4.11, 4.11, 14.41, 14.41])
    fr = S.area_fraction(x, y, (20, 20), supersample=64)
    assert abs(fr.sum() - 10.3**2) < 0.2
    assert np.all((fr >= 0) & (fr <= 1 + 1e-12))


def test_rasteriser_round_trip_without_noise():
    # spheroid meridian -> image at 0.1 and 0.34 um/px -> outline -> meridian: the radius to
    # 0.1 %, the axis angle to 0.1 deg, D to 2e-3 (0.34 um/px: a is only 12 px)
    r, y, d_true = _ellipse_nodes()
    for px in (0.1, 0.34):
        im = S.synthetic_image(
            r, y, 4.0, px, angle_deg=20.0, offset_um=(0.13, -0.07), edge_jitter_px=0.0, pixel_noise=0.0
        )
        c = O.contour_from_image(im.image, px)
        assert np.sqrt(np.mean(S.outline_distance_px(c, im.truth_um, px) ** 2)) < 0.06
        obs = O.meridian_from_contour(c, px, axis="major")
        assert abs(obs.radius_um / 4.0 - 1) < 1e-3
        assert abs((obs.axis_angle_deg - 20.0 + 90.0) % 180.0 - 90.0) < 0.1
        assert abs(obs.deformation() - d_true) < 2e-3


def test_pixel_noise_edge_estimate_matches_the_measured_edge_noise():
    # first-order propagation of white pixel noise through marching squares (0.1 um/px, 1 px PSF); the
    # edge model's outline (the default, `edge_locator`) fits all the pixels across the edge, not two:
    # measured 0.52 of marching squares' noise
    r, y, _ = _ellipse_nodes()
    d2, d2_model, pred = [], [], []
    for seed in range(3):
        im = S.synthetic_image(r, y, 4.0, 0.1, edge_jitter_px=0.0, pixel_noise=0.05, seed=seed)
        for blur, d in ((0, d2), ("auto", d2_model)):
            c = O.contour_from_image(im.image, 0.1, edge_blur=blur)
            d.append(np.mean(S.outline_distance_px(c, im.truth_um, 0.1) ** 2))
        pred.append(im.pixel_noise_edge_px)
    assert abs(math.sqrt(np.mean(d2)) / np.mean(pred) - 1) < 0.2
    assert math.sqrt(np.mean(d2_model)) < 0.7 * np.mean(pred)


def test_jitter_calibration_gives_the_requested_edge_noise():
    r, y, _ = _ellipse_nodes()
    j, e0 = S.calibrate_jitter(r, y, 4.0, 0.34, 0.5, draws=3, blur_um=0.1, pixel_noise=0.02)
    assert e0 < 0.06 and j > 0.5  # the rasterisation averages part of the jitter away
    rms = []
    for seed in range(4):
        im = S.synthetic_image(r, y, 4.0, 0.34, edge_jitter_px=j, blur_um=0.1, pixel_noise=0.02, seed=100 + seed)
        c = O.contour_from_image(im.image, 0.34, edge_blur=0)  # as calibrated: marching squares
        rms.append(np.mean(S.outline_distance_px(c, im.truth_um, 0.34) ** 2))
    assert abs(math.sqrt(np.mean(rms)) - 0.5) < 0.1


# --------------------------------------------------------------------------------------------
# files


def test_read_image_npy_and_png(tmp_path):
    import matplotlib.image as mpimg

    img = _disc(12.0, (20.3, 19.8), 40)
    np.save(tmp_path / "cell.npy", img)
    mpimg.imsave(tmp_path / "cell.png", img, cmap="gray", vmin=0.0, vmax=1.0)
    np.savez(tmp_path / "cells.npz", mask=img > 0.5, other=img)
    for name, tol in (("cell.npy", 0.05), ("cell.png", 0.05)):
        a = O.read_image(tmp_path / name)
        assert a.shape == (40, 40)
        c = O.contour_from_image(a, 1.0)
        assert abs(np.hypot(c.x_um - 20.3, c.y_um - 19.8).mean() - 12.0) < tol, name
    m = O.read_image(tmp_path / "cells.npz")
    assert O.contour_from_mask(m, 1.0).n_points > 16
    obs = O.observation_from_image(tmp_path / "cell.npy", 0.1, 0.01, axis=0.0)
    assert abs(obs.radius_um - 1.2) < 0.01


# --------------------------------------------------------------------------------------------
# bad input


def test_bad_pixel_sizes_name_the_field_and_range():
    img = _disc(10.0, (15.0, 15.0), 30)
    for bad in (0.0, -0.1, math.nan, math.inf, "abc", None):
        with pytest.raises(ValueError, match="pixel_size") as e:
            O.contour_from_image(img, bad)
        if isinstance(bad, float):
            assert "> 0" in str(e.value) or "positive" in str(e.value)
        with pytest.raises(ValueError, match="pixel_size"):
            O.contour_from_mask(img > 0.5, bad)


def test_empty_full_and_uniform_inputs_are_refused():
    with pytest.raises(ValueError, match="mask: empty"):
        O.contour_from_mask(np.zeros((20, 20), bool), 0.1)
    with pytest.raises(ValueError, match="empty"):
        O.contour_from_mask(np.ones((20, 20), bool), 0.1)
    with pytest.raises(ValueError, match="image: empty"):
        O.contour_from_image(np.full((20, 20), 0.3), 0.1)
    img = _disc(6.0, (10.0, 10.0), 20)
    with pytest.raises(ValueError, match="level: .* outside"):
        O.contour_from_image(img, 0.1, level=2.0)
    with pytest.raises(ValueError, match="level: must be finite"):
        O.contour_from_image(img, 0.1, level=math.nan)
    with pytest.raises(ValueError, match="foreground"):
        O.contour_from_image(img, 0.1, foreground="grey")
    with pytest.raises(ValueError, match="smooth_px"):
        O.contour_from_mask(img > 0.5, 0.1, smooth_px=-1.0)


def test_bad_arrays_are_refused():
    with pytest.raises(ValueError, match="image: expected a 2-D array"):
        O.contour_from_image(np.zeros(30), 0.1)
    img = _disc(6.0, (10.0, 10.0), 20)
    img[3, 4] = np.nan
    with pytest.raises(ValueError, match="image: 1 pixel.* NaN"):
        O.contour_from_image(img, 0.1)
    with pytest.raises(ValueError, match="mask: expected a 2-D array"):
        O.contour_from_mask(np.ones((2, 3, 5)), 0.1)


def test_objects_cut_by_the_border_are_refused():
    n = 40
    yy, xx = np.mgrid[0:n, 0:n]
    # one cell cut by the left border, nothing closed
    with pytest.raises(ValueError, match="touches the image border"):
        O.contour_from_mask(np.hypot(xx + 3.0, yy - 20.0) < 10, 0.1)
    # two border-cut components (left and right), nothing closed
    m = (np.hypot(xx + 3.0, yy - 20.0) < 10) | (np.hypot(xx - 42.0, yy - 20.0) < 10)
    with pytest.raises(ValueError, match="2 border-cut component"):
        O.contour_from_mask(m, 0.1)
    # a small closed blob beside a larger cell cut by the border: the cell is probably the cut one
    m = (np.hypot(xx + 3.0, yy - 20.0) < 14) | (np.hypot(xx - 30.0, yy - 20.0) < 4)
    with pytest.raises(ValueError, match="larger .* than the largest closed outline"):
        O.contour_from_mask(m, 0.1)


def test_a_tiny_object_is_too_short():
    m = np.zeros((20, 20), bool)
    m[9:11, 9:11] = True
    with pytest.raises(ValueError, match="too short"):
        O.contour_from_mask(m, 0.1)


def test_read_image_refuses_missing_and_ambiguous_files(tmp_path):
    with pytest.raises(ValueError, match="no such image file"):
        O.read_image(tmp_path / "nope.png")
    np.savez(tmp_path / "two.npz", a=np.zeros((5, 5)), b=np.ones((5, 5)))
    with pytest.raises(ValueError, match="name the one to read"):
        O.read_image(tmp_path / "two.npz")


def test_read_image_refuses_unreadable_files_naming_them(tmp_path):
    (tmp_path / "empty.npy").write_bytes(b"")
    (tmp_path / "junk.npz").write_bytes(b"junk")
    (tmp_path / "folder.png").mkdir()
    np.save(tmp_path / "objects.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    for name in ("empty.npy", "junk.npz", "objects.npy", "folder.png"):
        with pytest.raises(ValueError, match=f"{name}: could not read the image"):
            O.read_image(tmp_path / name)
    np.save(tmp_path / "words.npy", np.array([["a", "b", "c"]] * 3))
    with pytest.raises(ValueError, match="words.npy: expected real intensities .* got an array of <U1"):
        O.read_image(tmp_path / "words.npy")


def test_complex_and_oversized_arrays_are_refused():
    with pytest.raises(ValueError, match="image: expected real intensities"):
        O.contour_from_image(np.ones((5, 5)) * 1j, 0.1)
    huge = np.broadcast_to(np.zeros(1, bool), (8193, 8193))  # no memory: the size is checked first
    with pytest.raises(ValueError, match=r"mask: 8193 x 8193 pixels; at most 67108864 \(8192 x 8192\)"):
        O.contour_from_mask(huge, 0.1)


# --------------------------------------------------------------------------------------------
# a fit from an image (slow: one steady solve for the truth, one compiled fit)


@pytest.mark.slow
def test_fit_from_a_synthetic_image_recovers_ca_f():
    import jax.numpy as jnp

    import inverse
    from inverse import fit as F

    truth = inverse.steady_state(inverse.ExtensionalFlowScene.create("sphere", 16), jnp.asarray([0.02, 1.0]))
    assert bool(truth.ok)
    im = S.synthetic_image(
        np.asarray(truth.r), np.asarray(truth.y), 4.0, 0.1, angle_deg=20.0, edge_jitter_px=1.2, pixel_noise=0.02, seed=5
    )  # ~0.5 px edge noise at 0.1 um/px
    obs = O.observation_from_image(im.image, 0.1, 0.05, axis=20.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = F.fit(obs, inverse.ExtensionalFlowScene.create("sphere", 12), free=("Ca_f",), starts=[{"C": 1.0}])
    assert res.success
    se = res.rel_stderr["Ca_f"]
    assert abs(math.log(res.values["Ca_f"] / 0.02)) < 4 * se + 2e-3, res.summary()
