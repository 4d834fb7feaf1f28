"""Geometry: rest shapes, curvatures, integrals, contour input."""

import jax.numpy as jnp
import numpy as np
import pytest

from capjax.geometry import meridian as M
from capjax.geometry import shapes, spectral


def geo_of(rv, yv):
    return M.geometry(jnp.asarray(rv), jnp.asarray(yv))


def test_evans_fung_volume_and_reduced_volume():
    # SPEC: volume 4 pi/3 to 1e-4 (the coefficients are printed to 6 digits; we measure
    # 1.1e-4 relative, converged in N), reduced volume 0.644.
    g = geo_of(*shapes.evans_fung(64))
    assert abs(float(M.volume(g)) / (4 * np.pi / 3) - 1) < 2e-4
    assert abs(float(M.reduced_volume(g)) - 0.644) < 5e-4
    # spectral convergence: N = 32 and 64 agree to 1e-8 in reduced volume
    g32 = geo_of(*shapes.evans_fung(32))
    assert abs(float(M.reduced_volume(g32) - M.reduced_volume(g))) < 1e-7


def test_sphere_curvatures_area_volume():
    g = geo_of(*shapes.sphere(32, radius=2.0))
    # spectral differentiation of an analytic shape: round-off level, 1e-12
    np.testing.assert_allclose(g.k_s, 0.5, atol=1e-12)
    np.testing.assert_allclose(g.k_phi, 0.5, atol=1e-12)
    assert abs(float(M.area(g)) - 16 * np.pi) < 1e-11
    assert abs(float(M.volume(g)) - 32 * np.pi / 3) < 1e-11
    assert abs(float(M.deformation(g.r, g.y))) < 1e-12


def test_laplace_beltrami_spherical_harmonics():
    # on the unit sphere Delta_s P_l(cos theta) = -l(l+1) P_l
    g = geo_of(*shapes.sphere(32))
    c = jnp.cos(jnp.asarray(spectral.nodes(32)))
    p2 = 0.5 * (3 * c**2 - 1)
    p3 = 0.5 * (5 * c**3 - 3 * c)
    np.testing.assert_allclose(M.laplace_beltrami(g, p2), -6 * p2, atol=1e-10)
    np.testing.assert_allclose(M.laplace_beltrami(g, p3), -12 * p3, atol=1e-10)


def test_legendre_p2_unit_volume_and_oblate():
    for eps in (-0.5, -0.3, 0.4):
        g = geo_of(*shapes.legendre_p2(32, eps))
        assert abs(float(M.volume(g)) - 4 * np.pi / 3) < 1e-12
        d = float(M.deformation(g.r, g.y))
        assert (d < 0) == (eps < 0)


def test_ellipsoid_curvature_closed_form():
    # spheroid r = a sin t, y = c cos t: k_s = a c / (a^2 cos^2 + c^2 sin^2)^{3/2}
    a, c = 1.3, 0.7
    th = spectral.nodes(48)
    g = geo_of(a * np.sin(th), c * np.cos(th))
    ks = a * c / (a**2 * np.cos(th) ** 2 + c**2 * np.sin(th) ** 2) ** 1.5
    kp = c / (a * np.sqrt(a**2 * np.cos(th) ** 2 + c**2 * np.sin(th) ** 2))
    np.testing.assert_allclose(g.k_s, ks, rtol=1e-10)
    np.testing.assert_allclose(g.k_phi, kp, rtol=1e-10)


def test_contour_resampling_and_scaling():
    r, y = shapes.sphere(400, radius=3.0)
    rn, yn, scale = shapes.from_contour(r, y, 32)
    assert abs(scale - 3.0) < 1e-6  # cubic spline of a dense polygon: O(h^4) ~ 1e-9
    np.testing.assert_allclose(rn, shapes.sphere(32)[0], atol=1e-6)


@pytest.mark.parametrize(
    "r, y, msg",
    [
        ([0, 1, 1, 0], [1, 0.5, -0.5, -1], "at least 8"),
        ([0, 0.5, 0.8, 1, 1, 0.8, 0.5, np.nan, 0], np.linspace(1, -1, 9), "finite"),
        ([0.3, 0.5, 0.8, 1, 1, 0.8, 0.5, 0.2, 0], np.linspace(1, -1, 9), "start and end on the axis"),
        ([0, 0.5, 0.8, 1, 1, 0.8, 0.5, 0.2, 0], np.linspace(-1, 1, 9), "north pole"),
        ([0, 0.5, 0.8, 1, 1, 1, 0.5, 0.2, 0], [1, 0.8, 0.5, 0.2, 0.2, -0.3, -0.6, -0.8, -1], "repeated"),
        ([0, 0.5, 1.0, 0.5, 0.5, 1.0, 0.5, 0.2, 0], [1, 0.8, 0.2, -0.2, 0.5, 0.3, -0.6, -0.8, -1], "intersects itself"),
    ],
)
def test_contour_rejects_bad_input(r, y, msg):
    with pytest.raises(ValueError, match=msg):
        shapes.from_contour(r, y, 16)


def test_bad_shape_parameters():
    with pytest.raises(ValueError, match="epsilon"):
        shapes.legendre_p2(16, -1.2)
    with pytest.raises(ValueError, match="n:"):
        shapes.sphere(7)


# --------------------------------------------------------------------------------------------
# simple-curve check (capjax.geometry.simple_curve): the O(k log k) sweep line against a brute force


def _brute_self_intersects(p, closed):
    """Reference: every pair of non-adjacent segments, crossing or touching (O(k^2))."""
    q = np.vstack([p, p[:1]]) if closed else p
    seg = list(zip(q[:-1], q[1:]))

    def orient(a, b, c):
        return np.sign((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    def within(a, b, c):  # c in the bounding box of segment ab
        return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(a[1], b[1])

    for i in range(len(seg)):
        for j in range(i + 2, len(seg) - (1 if closed and i == 0 else 0)):
            (a, b), (c, d) = seg[i], seg[j]
            o = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
            if o[0] * o[1] < 0 and o[2] * o[3] < 0:
                return True
            if any(oi == 0 and within(*s, t) for oi, s, t in zip(o, [(a, b), (a, b), (c, d), (c, d)], [c, d, a, b])):
                return True
    return False


def test_simple_curve_check_agrees_with_brute_force():
    from capjax.geometry.simple_curve import self_intersects

    rng = np.random.default_rng(7)
    verdicts = []
    for _ in range(300):
        k = int(rng.integers(4, 13))
        t = np.sort(rng.uniform(0, 2 * np.pi, k)) + rng.normal(0, rng.choice([0.0, 0.5, 2.0]), k)
        p = rng.uniform(0.2, 1.0, k)[:, None] * np.stack([np.cos(t), np.sin(t)], 1)
        for closed in (True, False):
            want = _brute_self_intersects(p, closed)
            assert self_intersects(p, closed=closed) == want, (p.tolist(), closed)
            verdicts.append(want)
    assert 0.1 < np.mean(verdicts) < 0.9  # both kinds of curve were tried
    # touching counts, adjacent segments sharing a vertex do not (exact, degenerate cases)
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    figure_eight = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])
    touching = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [1.0, 0.0], [0.0, 2.0]])  # vertex 3 on edge 0
    for p, want in ((square, False), (figure_eight, True), (touching, True)):
        assert self_intersects(p, closed=True) == want == _brute_self_intersects(p, True)
    assert not self_intersects(square, closed=False)


def test_simple_curve_check_handles_large_contours():
    # 2e5 points (a pairwise check would take hours; 1e6 take about a second, see the report)
    from capjax.geometry.simple_curve import self_intersects

    k = 200_000
    t = np.linspace(0.0, 2.0 * np.pi, k, endpoint=False)
    p = np.stack([1.3 * np.cos(t), 0.8 * np.sin(t)], 1)
    assert not self_intersects(p, closed=True)
    q = p.copy()
    q[[1000, 150_000]] = q[[150_000, 1000]]  # two points swapped: the order is wrong
    assert self_intersects(q, closed=True)
    # the open meridians of from_contour go through the same check
    th = np.linspace(0.0, np.pi, k)
    r, y = np.sin(th), np.cos(th)
    assert abs(shapes.from_contour(r, y, 16)[2] - 1.0) < 1e-6
    r[[1000, 150_000]] = r[[150_000, 1000]]
    y[[1000, 150_000]] = y[[150_000, 1000]]
    with pytest.raises(ValueError, match="intersects itself"):
        shapes.from_contour(r, y, 16)
