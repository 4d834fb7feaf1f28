"""Two touching cells (one connected blob) are refused before any fit; one cell in any view is not.

The images are tiny numpy renderings made here, independently of `inverse.synthetic`: area coverage
(4 x 4 sub-pixel samples) of closed-form shapes (the Evans-Fung discocyte's edge-on silhouette and
mid-plane section, a prolate spheroid, unions of discs), a Gaussian PSF of 0.5 px and 5 % white
pixel noise. No JAX is compiled. What the thresholds of `inverse.observe.contour` were measured
on (radii 8-25 px, 0-10 % noise, two tilts) is in the comments there."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from inverse import observe, views
from inverse.observe import contour as C

# Evans-Fung (1972) rest shape, half-thickness h(rho) = sqrt(1 - rho^2) (c0 + c2 rho^2 + c4 rho^4) / 2
EF = (0.207, 2.003, -1.123)
RHO = np.linspace(0.0, 1.0, 4001)


def _h(rho):
    rho = np.clip(np.abs(rho), 0.0, 1.0)
    return 0.5 * np.sqrt(1.0 - rho**2) * (EF[0] + EF[1] * rho**2 + EF[2] * rho**4)


H = _h(RHO)
RIM = RHO[np.argmax(H)]  # the rim's crest: inside it the silhouette is the flat cap at max h


def discocyte(silhouette: bool):
    def inside(u, v):  # u across the axis, v along it (units of the rim radius)
        h = np.where(np.abs(u) < RIM, H.max(), _h(u)) if silhouette else _h(u)
        return (np.abs(u) < 1.0) & (np.abs(v) <= h)

    return inside


def prolate(d: float):
    ratio = (1.0 + d) / (1.0 - d)  # L / B of a spheroid of Taylor deformation D
    return lambda u, v: u**2 + (v / ratio) ** 2 <= 1.0


def discs(s: float, r2: float = 1.0):
    """Discs of radii 1 and r2, centres s apart on the u axis."""
    return lambda u, v: (np.hypot(u + s / 2, v) <= 1.0) | (np.hypot(u - s / 2, v) <= r2)


def bridged(s: float, width: float):
    """Two unit discs s > 2 apart joined by a bar of the given width: cells meeting at a thin neck."""
    return lambda u, v: discs(s)(u, v) | ((np.abs(u) < s / 2) & (np.abs(v) < width / 2))


def render(inside, radius_px=15.0, angle_deg=0.0, size=None, blur=0.5, noise=0.05, seed=0):
    """Dark-on-bright coverage image (background 1, cell 0.3) of the shape `inside(u, v)` scaled to
    `radius_px`, rotated by `angle_deg`, centred, blurred and with pixel noise."""
    n = size or int(6 * radius_px) + 12
    sub = (np.arange(4) + 0.5) / 4 - 0.5
    jj, ii = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float))
    th = math.radians(angle_deg)
    cover = np.zeros((n, n))
    for a in sub:
        for b in sub:
            x, y = (jj + a - (n - 1) / 2) / radius_px, (ii + b - (n - 1) / 2) / radius_px
            cover += inside(x * math.cos(th) + y * math.sin(th), -x * math.sin(th) + y * math.cos(th))
    cover /= 16.0
    img = 1.0 - 0.7 * (gaussian_filter(cover, blur) if blur else cover)
    return img + noise * np.random.default_rng(seed).standard_normal(img.shape)


SINGLE = {
    "discocyte silhouette": (discocyte(True), (views.Silhouette(), None)),
    "discocyte section": (discocyte(False), (views.Section(), None)),
    "prolate capsule D = 0.5": (prolate(0.5), (views.Silhouette(), views.Section(), None)),
}


@pytest.mark.parametrize("name", list(SINGLE))
@pytest.mark.parametrize("angle", [0.0, 23.0])
def test_one_cell_passes_in_its_view(name, angle):
    inside, seen_as = SINGLE[name]
    img = render(inside, angle_deg=angle, seed=int(angle))
    for view in seen_as:
        c = observe.contour_from_image(img, 0.1, view=view)
        assert c.n_points > 50
    # a binary mask of it (0.5 px staircase) too
    for view in seen_as:
        observe.contour_from_mask(img < 0.65, 0.1, view=view)


def test_one_cell_passes_the_default_observation():
    """`observation_from_image` takes an image for a silhouette (the default view) and gets its meridian."""
    obs = observe.observation_from_image(render(discocyte(True), angle_deg=10.0), 0.1, 0.01, axis="minor")
    assert obs.n_points >= 16


@pytest.mark.parametrize("s", [1.5, 1.9, 2.0])
def test_touching_equal_cells_refused_as_a_silhouette(s):
    """Two equal discs overlapping (centres 1.5-2 radii apart) in a camera image: the silhouette of one
    cell has no waist. The message names the reason and what to do."""
    img = render(discs(s), angle_deg=17.0)
    with pytest.raises(ValueError, match="cells touching") as err:
        observe.contour_from_image(img, 0.1, view=views.Silhouette())
    assert "crop" in str(err.value) and "pocket" in str(err.value)
    with pytest.raises(ValueError, match="cells touching"):
        observe.observation_from_image(img, 0.1, 0.01)  # the default view of an image: a silhouette


@pytest.mark.parametrize("s, r2, angle", [(1.8, 0.8, 0.0), (1.7, 0.8, 23.0), (1.6, 0.7, 40.0)])
def test_touching_unequal_cells_refused_in_any_view(s, r2, angle):
    """Unequal discs: their pockets are off every symmetry axis, so no view (not a section's dimples
    either) explains them; refused also when the view is not given (`capjax fit`'s image reading)."""
    img = render(discs(s, r2), angle_deg=angle)
    for view in (None, views.Section(), views.Silhouette()):
        with pytest.raises(ValueError, match="touching"):
            observe.contour_from_image(img, 0.1, view=view)
    with pytest.raises(ValueError, match="touching"):
        observe.contour_from_mask(img < 0.65, 0.1)


def test_cells_meeting_at_a_thin_neck_refused_in_any_view():
    """Equal cells joined by a neck 10 % of their diameter: not a section's dimples (their bottoms would
    be 10 % of the thickness apart, measured 0.15 on the smoothed outline, below `MIN_NECK` = 0.2; the
    Evans-Fung section's 0.33 passes, `test_one_cell_passes_in_its_view`)."""
    img = render(bridged(2.2, 0.2), radius_px=15.0)
    with pytest.raises(ValueError, match="neck"):
        observe.contour_from_image(img, 0.1)


def test_convexity_pockets_of_a_notched_square():
    """A unit square with a triangular notch of depth 0.3 and base 0.4 in its top side: one pocket of
    depth 0.3 and area 0.4 * 0.3 / 2 = 0.06 (exact for the polygon), centred at the notch's centroid."""
    x = np.array([0.0, 1.0, 1.0, 0.7, 0.5, 0.3, 0.0])
    y = np.array([0.0, 0.0, 1.0, 1.0, 0.7, 1.0, 1.0])
    pockets = C.convexity_pockets(x, y)
    assert len(pockets) == 1
    p = pockets[0]
    assert p.depth == pytest.approx(0.3, abs=1e-12) and p.area == pytest.approx(0.06, abs=1e-12)
    assert (p.x, p.y) == pytest.approx((0.5, 0.9), abs=1e-12)  # the triangle's centroid
    # a convex polygon has none
    t = np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False)
    assert not [q for q in C.convexity_pockets(np.cos(t), np.sin(t)) if q.depth > 1e-12]


def test_mirror_asymmetry_of_symmetric_and_asymmetric_shapes():
    """An ellipse about its own axis: 0 (up to the 200 x 200 lattice: edge pixels, about 1 % of the area);
    the unit square about the line x = 0.25: its image is [-0.5, 0.5] x [0, 1], the overlap 1/2, so the
    XOR is 1/2 + 1/2 = the square's area."""
    t = np.linspace(0.0, 2.0 * np.pi, 400, endpoint=False)
    x, y = 2.0 * np.cos(t) + 0.3, np.sin(t) - 0.1
    assert C.mirror_asymmetry(x, y, (0.3, -0.1), (1.0, 0.0)) < 0.02
    sx, sy = np.array([0.0, 1.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0, 1.0])
    assert C.mirror_asymmetry(sx, sy, (0.25, 0.0), (0.0, 1.0)) == pytest.approx(1.0, abs=0.02)
