"""The edge-blur model of images (`inverse.observe.edge_blur`, `inverse.views.blur_offset`) against
closed forms and an explicit construction.

- The theory: the 50 % radius of a Gaussian-blurred disc is exact from the non-central chi-square
  distribution (|X|^2 / s^2 of a 2-D Gaussian about a point at distance r), and it is R - s^2 / 2R to
  O(s^4 / R^3): the shift kappa s^2 / 2 the model uses.
- The measurement: discs rendered here (8 x 8 supersampled coverage, scipy's Gaussian filter),
  their blur recovered from the image, and the traced outline where the exact theory puts it.
- The model's offset of the observed points: 0 on a sphere (a uniform inward shift is the
  observation's scaling); on a spheroid (section) that of the outline moved by kappa s^2 / 2 point by
  point, and on a discocyte (silhouette with caps) that of its silhouette blurred as an image (the 50 %
  line of scipy's Gaussian filter), each re-scaled and re-centred as an observation is.
"""

import dataclasses

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.ndimage import gaussian_filter
from scipy.optimize import brentq
from scipy.stats import ncx2

from capjax.geometry import shapes
from inverse import observe, views
from inverse.curve import meridian_coefficients, meridian_curve
from inverse.observe import edge_blur

CENTRE = (48.3, 47.8)  # off the pixel grid


def _disc_image(radius_px, blur_px, size=96, supersample=8, noise=0.0, seed=0):
    """A dark disc (0.35) on a bright background (0.8): exact coverage of 8 x 8 sub-pixels, blurred."""
    g = (np.arange(size * supersample) + 0.5) / supersample - 0.5
    x, y = np.meshgrid(g, g)
    inside = ((x - CENTRE[0]) ** 2 + (y - CENTRE[1]) ** 2 <= radius_px**2).astype(float)
    cover = inside.reshape(size, supersample, size, supersample).mean(axis=(1, 3))
    img = 0.8 - 0.45 * (gaussian_filter(cover, blur_px) if blur_px > 0 else cover)
    return img + np.random.default_rng(seed).normal(0.0, noise, img.shape)


def _half_radius(radius, s):
    """The exact radius where a disc blurred by a 2-D Gaussian of s per axis is at 50 %."""
    return brentq(lambda r: ncx2.cdf(radius**2 / s**2, 2, r**2 / s**2) - 0.5, 0.5 * radius, 1.5 * radius)


@pytest.mark.parametrize("radius,s", [(20.0, 1.5), (20.0, 3.0), (5.0, 1.0)])
def test_half_level_of_a_blurred_disc_lies_kappa_s2_over_2_inside(radius, s):
    """Exact (ncx2) against R - s^2 / 2R: the O(s^4 / R^3) remainder is below 2 % of the shift
    for s / R <= 0.2 (measured 1.0 % at s / R = 0.2)."""
    shift = _half_radius(radius, s) - radius
    assert shift == pytest.approx(-(s**2) / (2 * radius), rel=0.02)


@pytest.mark.parametrize("blur_px", [1.0, 1.5, 3.0])
def test_blur_is_measured_from_the_image_and_the_outline_where_theory_puts_it(blur_px):
    """The fitted width is the blur of the sampled image, s^2 = blur^2 + 1/12 px^2 (the pixel's
    box), to 1 %; the traced outline (re-traced half-way between the fitted plateaus) has the exact
    50 % radius of that blur to 0.01 px (marching squares' linear interpolation on a curved edge)."""
    img = _disc_image(20.0, blur_px)
    c = observe.contour_from_image(img, 0.1)
    s = c.edge_blur_um / 0.1
    assert s == pytest.approx(np.hypot(blur_px, np.sqrt(1.0 / 12.0)), rel=0.01)
    radius = np.mean(np.hypot(c.x_um / 0.1 - CENTRE[0], c.y_um / 0.1 - CENTRE[1]))
    assert radius == pytest.approx(_half_radius(20.0, s), abs=0.01)


def test_noise_leaves_the_blur_estimate_within_2_percent():
    """1 % pixel noise (the examples' camera): the width within 2 % (its standard error ~0.5 %)."""
    img = _disc_image(20.0, 1.5, noise=0.01, seed=3)
    profile = edge_blur.edge_blur(img, *_outline_px(img), 0.35, 0.8)
    assert profile.is_step
    assert profile.width_px == pytest.approx(np.hypot(1.5, np.sqrt(1.0 / 12.0)), rel=0.02)


def _outline_px(img):
    c = observe.contour_from_image(img, 1.0, edge_blur=0)
    return c.x_um, c.y_um


def test_edge_blur_given_off_or_refused():
    img = _disc_image(20.0, 1.5)
    assert observe.contour_from_image(img, 0.1, edge_blur=0).edge_blur_um == 0.0
    assert observe.contour_from_image(img, 0.1, edge_blur="150 nm").edge_blur_um == pytest.approx(0.15)
    with pytest.raises(ValueError, match="edge_blur"):
        observe.contour_from_image(img, 0.1, edge_blur=-1.0)
    mask = _disc_image(20.0, 0.0) < 0.575
    assert observe.contour_from_mask(mask, 0.1, smooth_px=2.0).edge_blur_um == pytest.approx(0.2)


def test_a_halo_is_not_taken_for_a_blurred_step():
    """A phase-contrast-like bright ring outside the dark cell: the profile misfit exceeds the
    limit, a warning says so and the blur is not corrected."""
    img = _disc_image(20.0, 1.0)
    yy, xx = np.mgrid[0:96, 0:96]
    rho = np.hypot(xx - CENTRE[0], yy - CENTRE[1])
    img = img + 0.4 * np.exp(-(((rho - 22.5) / 1.2) ** 2))
    with pytest.warns(UserWarning, match="not a blurred step"):
        c = observe.contour_from_image(img, 0.1, foreground="dark")
    assert c.edge_blur_um == 0.0


@eqx.filter_jit
def _distance_and_offset(view, b, a, pr, py, s):
    c = view.closest(b, a, pr, py)
    return c.distance, views.blur_offset(b, a, c, s, *view.arc(a))


def _offset(view, r, y, pr, py, s):
    b, a = meridian_coefficients(*view.in_frame(jnp.asarray(r), jnp.asarray(y)))
    d, off = _distance_and_offset(view, b, a, jnp.asarray(pr), jnp.asarray(py), s)
    return np.asarray(off), np.asarray(d)


def test_blur_offset_vanishes_on_a_sphere():
    """kappa = 1 everywhere: the inward shift s^2/2 is undone by the observation's own scaling."""
    r, y = shapes.sphere(16)
    th = np.linspace(0.0, np.pi, 50)
    for view in (views.Section(), views.Silhouette()):
        off, _ = _offset(view, r, y, np.sin(th), np.cos(th), 0.05)
        np.testing.assert_allclose(off, 0.0, atol=1e-12)


def _normalised(rr, yy):
    """Points of a half outline (north to south, caps included) scaled to unit equivalent radius and
    centred on their solid's centroid, as `observe.meridian_from_contour` treats an observation."""
    vol = -np.pi * np.trapezoid(rr**2, yy)
    yc = -np.pi * np.trapezoid(rr**2 * yy, yy) / vol
    mu = (4.0 * np.pi / 3.0 / vol) ** (1.0 / 3.0)
    return mu * rr, mu * (yy - yc)


def _blurred_spheroid(b, a, s):
    """The spheroid's meridian moved inward by kappa s^2 / 2 point by point, then normalised; the points
    away from the poles."""
    th = np.linspace(0.0, np.pi, 4001)
    (r, y), (dr, dy), (ddr, ddy) = (tuple(np.asarray(v) for v in p) for p in meridian_curve(b, a, jnp.asarray(th)))
    speed = np.hypot(dr, dy)
    kappa = (dy * ddr - dr * ddy) / speed**3
    rb, yb = _normalised(r + 0.5 * s**2 * kappa * dy / speed, y - 0.5 * s**2 * kappa * dr / speed)
    return rb[100:-100], yb[100:-100]


def _blurred_silhouette(b, a, lo, hi, s, h):
    """The 50 % line of the discocyte's silhouette (|x| <= R(y) in the image plane, dimples hidden)
    blurred by a Gaussian of s: an anti-aliased indicator on a grid of spacing h, scipy's Gaussian filter,
    and the 50 % crossing along each normal of the outline (cubic interpolation); then normalised."""
    from scipy.ndimage import map_coordinates

    th = np.linspace(float(lo), float(hi), 4001)
    (r, y), (dr, dy), _ = (tuple(np.asarray(v) for v in p) for p in meridian_curve(b, a, jnp.asarray(th)))
    top, bot = y[0], y[-1]
    half = 1.2 * max(float(r.max()), top, -bot) + 10 * s
    g = np.arange(-half, half + h / 2, h)
    xx, yy = np.meshgrid(g, g)  # columns across the axis, rows along it
    big = np.interp(yy, y[::-1], r[::-1], left=0.0, right=0.0)
    cover = np.clip((big - np.abs(xx)) / h + 0.5, 0, 1) * np.clip((top - yy) / h + 0.5, 0, 1)
    img = gaussian_filter(cover * np.clip((yy - bot) / h + 0.5, 0, 1), s / h)
    # the outline (top cap, arc, bottom cap) and its outward normals
    k = 400
    cap_top, cap_bot = np.linspace(0.0, r[0], k, endpoint=False), np.linspace(r[-1], 0.0, k + 1)[1:]
    speed = np.hypot(dr, dy)
    px = np.concatenate([cap_top, r, cap_bot])
    py = np.concatenate([np.full(k, top), y, np.full(k, bot)])
    nx = np.concatenate([np.zeros(k), -dy / speed, np.zeros(k)])
    ny = np.concatenate([np.ones(k), dr / speed, -np.ones(k)])
    d = np.linspace(-6 * s, 6 * s, 1201)
    cols = (px[:, None] + d * nx[:, None] + half) / h
    rows = (py[:, None] + d * ny[:, None] + half) / h
    v = map_coordinates(img, [rows.ravel(), cols.ravel()], order=3).reshape(cols.shape)
    j = np.argmax(v < 0.5, axis=1)  # the first sample outside the 50 % line
    at = d[j - 1] + (v[np.arange(px.size), j - 1] - 0.5) / (v[np.arange(px.size), j - 1] - v[np.arange(px.size), j]) * (
        d[1] - d[0]
    )
    rb, yb = _normalised(px + at * nx, py + at * ny)
    inner = np.s_[20:-20]  # not at the axis, where the two halves' normals meet
    return rb[inner], yb[inner]


@pytest.mark.parametrize("shape", ["spheroid_section", "discocyte_silhouette"])
def test_blur_offset_against_the_blurred_outline(shape):
    """The offset of the observed points against an independent construction, s = 0.03 a.

    - Spheroid (section, smooth curvature): the meridian moved by kappa s^2 / 2 point by point; their
      difference is O(s^4) (the curvature's variation along the curve), below 2 % of the largest
      offset (measured 0.03 %).
    - Discocyte (silhouette, flat caps over the dimples meeting the rim): the 50 % line of its silhouette
      blurred as an image is, where the curvature jumps from 0 on a cap to the rim's: the model's
      K * kappa offset (`views._blur_kernel`) within 5 % of the largest offset (measured 2.9 %, rms
      0.6 %); the local kappa s^2 / 2 that the model used before, which steps at the corners, is off by
      68 % of it there (rms 7 %)."""
    s = 0.03
    if shape == "spheroid_section":
        view = views.Section()
        th = np.pi * np.arange(33) / 32
        r, y = 0.8 * np.sin(th), np.cos(th) / 0.64  # volume 4 pi / 3
    else:
        view = views.Silhouette()
        r, y = shapes.evans_fung(32)
    b, a = meridian_coefficients(*view.in_frame(jnp.asarray(r), jnp.asarray(y)))
    lo, hi = view.arc(a)
    pr, py = _blurred_spheroid(b, a, s) if shape == "spheroid_section" else _blurred_silhouette(b, a, lo, hi, s, s / 25)
    d, off = (np.asarray(v) for v in _distance_and_offset(view, b, a, jnp.asarray(pr), jnp.asarray(py), s))
    scale = np.max(np.abs(off))
    assert scale > 1e-4  # the test sees the offset
    tol = 0.02 if shape == "spheroid_section" else 0.05
    np.testing.assert_allclose(d, off, atol=tol * scale)


def test_observation_carries_the_blur_to_the_misfit():
    img = _disc_image(20.0, 1.5)
    c = observe.contour_from_image(img, 0.1)
    obs = observe.meridian_from_contour(c, 0.01, axis=0.0)
    assert obs.edge_blur_um == c.edge_blur_um > 0
    from inverse import misfit

    points = misfit.ObservedPoints.of(obs)
    assert float(points.blur) == pytest.approx(c.edge_blur_um / obs.radius_um)
    plain = misfit.ObservedPoints.of(dataclasses.replace(obs, edge_blur_um=0.0))
    assert float(plain.blur) == 0.0


def _camera_disc(radius_px, blur_px, centre, size=64, supersample=16):
    """A dark disc on a bright background as a camera records it: the optical image (the disc on a
    16 x 16 sub-pixel grid, blurred there) averaged over each pixel."""
    g = (np.arange(size * supersample) + 0.5) / supersample - 0.5
    x, y = np.meshgrid(g, g)
    inside = ((x - centre[0]) ** 2 + (y - centre[1]) ** 2 <= radius_px**2).astype(float)
    optical = gaussian_filter(inside, blur_px * supersample)
    return 0.8 - 0.45 * optical.reshape(size, supersample, size, supersample).mean(axis=(1, 3))


@pytest.mark.parametrize("blur_px", [0.4, 0.6])
def test_the_edge_model_removes_pixel_locking(blur_px):
    """A disc of 12 px under a PSF narrower than a pixel, at 4 sub-pixel positions: marching squares
    between two pixels is off by a pattern that follows the pixel grid (rms 0.027-0.029 px at 0.4 px,
    0.016-0.018 px at 0.6 px, measured); the vertices moved to the edge model's fit (`edge_locator`) are
    within 0.005 px rms of a circle (measured 0.0014-0.0027; 0.006 with an 8 x 8 sub-pixel rendering,
    whose staircase it then sees), at most 0.3 of marching squares' error, with the exact 50 % radius
    of the blur (ncx2) to 0.003 px (measured 0.0001-0.0008)."""
    rng = np.random.default_rng(1)
    for _ in range(4):
        centre = tuple(31.5 + rng.uniform(-0.5, 0.5, 2))
        img = _camera_disc(12.0, blur_px, centre)
        devs = []
        for blur in ("auto", 0):
            c = observe.contour_from_image(img, 1.0, edge_blur=blur)
            r = np.hypot(c.x_um - centre[0], c.y_um - centre[1])
            devs.append(np.sqrt(np.mean((r - r.mean()) ** 2)))
            if blur == "auto":
                s = c.edge_blur_um
                assert s == pytest.approx(np.hypot(blur_px, np.sqrt(1.0 / 12.0)), rel=0.01)
                assert r.mean() == pytest.approx(_half_radius(12.0, s), abs=0.003)
        assert devs[0] < 0.005 and devs[0] < 0.3 * devs[1], devs


@pytest.mark.parametrize("radius_px", [3.0, 4.0, 6.0])
def test_the_edge_model_on_a_sharply_curved_edge(radius_px):
    """A red cell's rim or pole at 0.34 um/px has a radius of curvature of 3-4 px: on discs that small
    (0.6 px PSF) the edge model's outline has the exact 50 % radius (ncx2) to 0.002 px (measured
    0.0001-0.001). Its local circle is fitted exactly (`edge_locator._frames`); a quadratic in the
    arc coordinate overestimated the curvature and put the outline 0.005-0.02 px outside (0.24 px
    inside at 3 px)."""
    img = _camera_disc(radius_px, 0.6, (31.3, 31.6))
    c = observe.contour_from_image(img, 1.0)
    r = np.hypot(c.x_um - 31.3, c.y_um - 31.6)
    assert r.mean() == pytest.approx(_half_radius(radius_px, c.edge_blur_um), abs=0.002)


def test_outline_frames_point_outward_with_the_circle_curvature():
    """`edge_locator`'s normals and curvatures on a sampled circle of radius 10, either orientation."""
    from inverse.observe.edge_locator import _frames

    t = np.linspace(0.0, 2.0 * np.pi, 200, endpoint=False)
    for turn in (1.0, -1.0):
        x, y = 20.0 + 10.0 * np.cos(turn * t), 30.0 + 10.0 * np.sin(turn * t)
        nx, ny, kappa = _frames(x, y, 2.5)
        np.testing.assert_allclose(nx * (x - 20.0) / 10.0 + ny * (y - 30.0) / 10.0, 1.0, atol=1e-9)
        np.testing.assert_allclose(kappa, 0.1, rtol=1e-9)  # the local circle is exact on a circle


def test_an_edge_the_model_cannot_place_keeps_marching_squares_outline(monkeypatch):
    """Where the moved outline would cross itself (`refine_outline` returns None: a ragged edge), the
    traced outline and its blur are kept, with a warning."""
    import inverse.observe.images as images

    img = _disc_image(20.0, 1.5)
    plain = observe.contour_from_image(img, 0.1, level=0.575)  # a given level: marching squares only
    monkeypatch.setattr(images, "refine_outline", lambda *a: None)
    with pytest.warns(UserWarning, match="crosses itself"):
        c = observe.contour_from_image(img, 0.1)
    assert c.n_points == plain.n_points
    assert c.edge_blur_um == pytest.approx(0.1 * np.hypot(1.5, np.sqrt(1.0 / 12.0)), rel=0.01)
