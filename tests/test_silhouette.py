"""The silhouette observation model (`inverse.silhouette`, `inverse.views`) against an independent
rasterisation of a biconcave body of revolution, and its derivative against central differences
on both sides of the switch from pole to rim.

The reference body is Evans & Fung's (1972) discocyte written here from its published formula,
half-thickness h(rho) = 1/2 sqrt(1 - rho^2) (c0 + c2 rho^2 + c4 rho^4) with rim radius 1, and its
side view is rendered by projecting a 3-D point set (depth samples w along the line of sight:
inside where sqrt(x^2 + w^2) < 1 and |z| < h), supersampled 8 x 8 per pixel into a grey-level
coverage image: nothing of capjax's own geometry or synthetic images is used.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from capjax.geometry import shapes
from capjax.geometry.meridian import geometry, volume
from inverse import misfit, observe, silhouette, synthetic, views
from inverse.curve import meridian_coefficients

C0, C2, C4 = 0.207161, 2.002558, -1.122762  # Evans & Fung 1972, Table 1 (rim radius 1)
PX, SS = 0.02, 8  # pixel (rim radii) and supersampling of the rendering


def _thickness(rho):
    rho = np.clip(rho, 0.0, 1.0)
    return 0.5 * np.sqrt(1.0 - rho**2) * (C0 + C2 * rho**2 + C4 * rho**4)


def _equivalent_radius():
    q = np.linspace(0.0, 1.0, 200001)
    vol = np.trapezoid(2.0 * np.pi * q * 2.0 * _thickness(q), q)
    return (3.0 * vol / (4.0 * np.pi)) ** (1.0 / 3.0)


@pytest.fixture(scope="module")
def rendered():
    """(side view, mid-plane section) coverage images of the discocyte, rim radius 1, pixel PX."""
    sub = (np.arange(SS) + 0.5) / SS - 0.5
    x = ((np.arange(-65, 66)[:, None] + sub).ravel()) * PX
    z = ((np.arange(-30, 31)[:, None] + sub).ravel()) * PX
    w = np.linspace(-1.0, 1.0, 2001)  # depth along the line of sight
    rho = np.hypot(x[:, None], w[None, :])
    reach = np.where(rho < 1.0, _thickness(rho), -1.0).max(axis=1)  # projection of the 3-D body
    side = (np.abs(z)[:, None] < reach[None, :]).reshape(61, SS, 131, SS).mean(axis=(1, 3))
    cut = np.where(np.abs(x) < 1.0, _thickness(np.abs(x)), -1.0)
    section = (np.abs(z)[:, None] < cut[None, :]).reshape(61, SS, 131, SS).mean(axis=(1, 3))
    return side, section


def test_projected_areas_of_the_discocyte(rendered):
    """The edge-on silhouette encloses 2.35 a^2, the section 1.71 a^2 (the issue's numbers): model
    outline (area 2 int R dy) against the rendered coverage. Tolerance 3e-3: an edge parallel to
    the pixel rows (the caps) is located to 1/(2 SS) px per column, 0.2 % of the area here."""
    side, section = rendered
    a = _equivalent_radius()
    r, y = shapes.evans_fung(32)
    b, c = meridian_coefficients(jnp.asarray(r), jnp.asarray(y))
    rs, ys = silhouette.outline(b, c, 4000)
    model = 2.0 * abs(np.trapezoid(rs, ys))
    rm, ym = views.Section().outline(r, y, 4000)
    assert model == pytest.approx(side.sum() * PX**2 / a**2, rel=3e-3)
    assert 2.0 * abs(np.trapezoid(rm, ym)) == pytest.approx(section.sum() * PX**2 / a**2, rel=3e-3)
    assert model == pytest.approx(2.35, abs=0.005)


def test_rendered_side_view_matches_the_silhouette_not_the_section(rendered):
    """The outline extracted from the rendered side view lies on the model's silhouette to a few
    hundredths of a pixel (the iso-line of a coverage image locates a smooth edge to ~1/SS px),
    the true equivalent radius comes back through `radius_ratio` (the observation's own is that of
    the silhouette's solid, 4.6 % larger), and the section model misses by pixels (the dimple)."""
    side, section = rendered
    a = _equivalent_radius()
    r, y = (jnp.asarray(v) for v in shapes.evans_fung(32))

    def rms_px(image, view):
        obs = observe.meridian_from_contour(
            observe.contour_from_image(np.pad(image, 4), PX, 0.5), 0.01 * PX, axis="minor", view=view
        )
        d = np.asarray(misfit.observation_residuals(r, y, obs)) / np.sqrt(obs.weights) * obs.sigma
        return np.sqrt(np.mean(d**2)) * obs.radius_um / PX, obs.radius_um * view.radius_ratio(r, y) / a

    sil_rms, sil_radius = rms_px(side, views.Silhouette())
    sec_rms, sec_radius = rms_px(side, views.Section())
    assert sil_rms < 0.1 and sec_rms > 3.0
    assert sil_radius == pytest.approx(1.0, abs=5e-4) and sec_radius == pytest.approx(1.046, abs=5e-3)
    assert rms_px(section, views.Section())[0] < 0.1  # the section view of a section is right too


def _blend(t, n=24):
    """Sphere -> discocyte, scaled to volume 4 pi / 3 (a simulated shape's)."""
    rs, ys = shapes.sphere(n)
    re, ye = shapes.evans_fung(n)
    r, y = (1 - t) * rs + t * re, (1 - t) * ys + t * ye
    scale = (4.0 * np.pi / 3.0 / float(volume(geometry(jnp.asarray(r), jnp.asarray(y))))) ** (1.0 / 3.0)
    return jnp.asarray(scale * r), jnp.asarray(scale * y)


def _switch():
    """The blend sphere -> discocyte at which the pole turns from convex to dimpled (bisection)."""
    lo, hi = 0.0, 1.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        top, _ = silhouette.extremes(meridian_coefficients(*_blend(mid))[1])
        lo, hi = (lo, mid) if float(top) > 0 else (mid, hi)
    return hi


def test_convex_silhouette_is_the_section():
    """For a convex pole the cap is empty and the two views give the same residuals (to the
    difference of two quadratures of the volume, round-off here)."""
    r, y = _blend(0.1)
    obs = observe.meridian_from_contour(
        observe.contour_from_arrays(*synthetic.synthetic_contour(*_blend(0.2), 300, noise_um=0.01), units="um"),
        0.01,
        axis="minor",
    )
    rho = [
        np.asarray(v.residuals(r, y, obs.r, obs.y, obs.weights, obs.sigma))
        for v in (views.Silhouette(), views.Section())
    ]
    np.testing.assert_allclose(rho[0], rho[1], atol=1e-8 * np.max(np.abs(rho[1])))


@jax.jit
def _misfit_along(s, r, y, dr, dy, points):
    return misfit.misfit(r + s * dr, y + s * dy, points)


_misfit_slope = jax.jit(jax.grad(_misfit_along))


@pytest.mark.parametrize("blur", [0.0, 0.05])
@pytest.mark.parametrize("side", ["convex", "just_dimpled", "discocyte"])
def test_silhouette_misfit_derivative_against_central_differences(side, blur):
    """d misfit / d nodes along a random direction, exact (jax.grad: envelope theorem at the
    closest points and at the extremes of y; with an edge blur (in a), the implicit derivative of
    the closest angle and of the rim's ends, where the blur's offset is taken) against central
    differences at h = 1e-6 and 5e-7, Richardson-extrapolated (truncation O(h^4); the blur's kernel
    along the outline, narrow where the just-dimpled cell's tiny caps meet its rim, gives its misfit a
    large third derivative: plain central differences at 1e-6 are 5e-6 off), round-off ~1e-10 of the
    misfit, on each side of the pole-to-rim switch."""
    t_switch = _switch()
    t = {"convex": t_switch - 0.03, "just_dimpled": t_switch + 0.03, "discocyte": 1.0}[side]
    r, y = _blend(t)
    top, _ = silhouette.extremes(meridian_coefficients(r, y)[1])
    assert (float(top) > 0) == (side != "convex")
    x_um, y_um = synthetic.synthetic_contour(*_blend(0.6), 240, noise_um=0.02, seed=1)
    obs = observe.meridian_from_contour(observe.contour_from_arrays(x_um, y_um, units="um"), 0.02, axis="minor")
    obs = dataclasses.replace(obs, edge_blur_um=blur * obs.radius_um)
    rng = np.random.default_rng(7)
    dr, dy = rng.standard_normal(r.size), rng.standard_normal(y.size)
    dr[0] = dr[-1] = 0.0  # r vanishes at the poles
    args = (r, y, jnp.asarray(dr), jnp.asarray(dy), misfit.ObservedPoints.of(obs))
    exact = float(_misfit_slope(0.0, *args))

    def central(h):
        return (float(_misfit_along(h, *args)) - float(_misfit_along(-h, *args))) / (2 * h)

    h = 1e-6
    central = (4.0 * central(h / 2) - central(h)) / 3.0  # Richardson: the h^2 term cancels
    assert exact == pytest.approx(central, rel=1e-6, abs=1e-8 * float(_misfit_along(0.0, *args)))


def test_silhouette_derivative_is_continuous_through_the_switch():
    """Either side of the switch, a hair apart, the slopes along random directions agree (no kink
    where the dimple forms)."""
    t_switch = _switch()
    x_um, y_um = synthetic.synthetic_contour(*_blend(0.6), 240, noise_um=0.02, seed=1)
    obs = observe.meridian_from_contour(observe.contour_from_arrays(x_um, y_um, units="um"), 0.02, axis="minor")
    points = misfit.ObservedPoints.of(obs)
    rng = np.random.default_rng(3)
    for _ in range(3):
        dr, dy = rng.standard_normal(25), rng.standard_normal(25)
        dr[0] = dr[-1] = 0.0
        minus, plus = (
            float(_misfit_slope(0.0, *_blend(t), jnp.asarray(dr), jnp.asarray(dy), points))
            for t in (t_switch - 1e-4, t_switch + 1e-4)
        )
        assert plus == pytest.approx(minus, rel=2e-2)


def test_views_by_name_and_defaults():
    assert isinstance(views.view_from_name("Silhouette"), views.Silhouette)
    assert isinstance(views.view_from_name("section"), views.Section)
    with pytest.raises(ValueError, match="view: must be one of silhouette, section"):
        views.view_from_name("top")
    x_um, y_um = synthetic.synthetic_contour(*_blend(1.0), 200)
    obs = observe.meridian_from_contour(observe.contour_from_arrays(x_um, y_um, units="um"), 0.01, axis="minor")
    assert isinstance(obs.view, views.Silhouette)
    assert isinstance(misfit.ObservedPoints.of(obs).view, views.Silhouette)
