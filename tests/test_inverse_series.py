"""inverse/series.py: fits to a time series of shapes (the transient after the onset).

Bad input is refused before anything compiles (fast). The gradient of the time-series loss
against central differences in flow, DC and AC fields, and a recovery from synthetic frames,
compile the forward-mode trajectory and are marked slow."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import central_gradient

import capjax
import inverse
from capjax.electrostatics.applied import ElectricField
from capjax.electrostatics.charging import MembraneElectrics
from inverse import observe as O
from inverse import series as S
from inverse import uncertainty


def _frames(r, y, angle=10.0, noise=0.02, points=120):
    out = []
    for k in range(r.shape[0]):
        x, yy = O.synthetic_contour(
            np.asarray(r[k]), np.asarray(y[k]), points, radius_um=4.0, angle_deg=angle, noise_um=noise, seed=k
        )
        out.append(O.meridian_from_contour(O.contour_from_arrays(x, yy, "um"), 0.02, axis=angle))
    return out


@pytest.fixture(scope="module")
def round_frames():
    x, y = O.synthetic_contour(*capjax.legendre_p2(16, 0.1), 80)
    return [O.meridian_from_contour(O.contour_from_arrays(x, y, "um"), 0.02, axis=0.0)] * 2


@pytest.mark.parametrize(
    "times, rate, match",
    [
        ([1e-3, 1e-3], 100.0, "strictly increasing"),
        ([0.0, 1e-3], 100.0, "> 0 s"),
        ([1e-3, float("nan")], 100.0, "finite"),
        ([1e-3], 100.0, "one time per frame"),
        ([1e-3, 2e-3], 0.0, "forcing_rate: must be finite and > 0"),
        (None, 100.0, "frames have no time"),
    ],
)
def test_bad_time_series_input_is_refused_before_any_compile(round_frames, times, rate, match):
    scene = inverse.ExtensionalFlowScene.create("sphere", 12)
    with pytest.raises(ValueError, match=match):
        S.fit_series(round_frames, scene, rate, times_s=times)


def test_a_scene_with_a_charge_state_is_refused(round_frames):
    ef = ElectricField(0.2, MembraneElectrics(10.0, 50.0, 1.0, 0.0), periodic=False)
    scene = inverse.FieldScene.create(ef, rest="sphere", n=12)
    with pytest.raises(ValueError, match="without a membrane charge state"):
        S.fit_series(round_frames, scene, 100.0, times_s=[1e-3, 2e-3])


def test_frames_of_different_sizes_are_padded_with_zero_weight(round_frames):
    x, y = O.synthetic_contour(*capjax.legendre_p2(16, 0.1), 300)
    big = O.meridian_from_contour(O.contour_from_arrays(x, y, "um"), 0.02, axis=0.0)
    fr = S.Frames.of([round_frames[0], big], [1e-3, 2e-3], 100.0)
    assert fr.points.r.shape[0] == 2 and fr.points.r.shape[1] >= big.n_points
    assert fr.counts == (round_frames[0].n_points, big.n_points)
    assert float(jnp.sum(fr.points.weights[0] > 0)) == round_frames[0].n_points
    np.testing.assert_allclose(np.asarray(fr.strain), [0.1, 0.2])


@pytest.mark.slow
@pytest.mark.parametrize("field", ["flow", "dc", "ac"])
def test_gradient_of_the_time_series_loss_matches_central_differences(field):
    # Loss: the sum of squared residuals of three frames (T = 0.3, 0.6, 1.2 Ca t_H-equivalents of
    # the forcing's time) against frames simulated at 1.1 Ca, C = 2; sphere at N = 12. Forward mode
    # through the trajectory (rtol 1e-10) against central differences of the whole solve
    # (h = 1e-4 in log theta: truncation ~1e-8, solver noise ~rtol/h = 1e-6 relative). Assert 1e-4.
    if field == "flow":
        scene, ca = inverse.ExtensionalFlowScene.create("sphere", 12), 0.02
    elif field == "dc":
        ef = ElectricField(0.2, MembraneElectrics(10.0, 50.0, 1.0, 0.0), periodic=True)
        scene, ca = inverse.FieldScene.create(ef, rest="sphere", n=12), 0.2
    else:
        ef = ElectricField(1.0, MembraneElectrics(1.054, 282.0, 0.6, 6.75e-7), omega=2.5 / 282.0, periodic=True)
        scene, ca = inverse.FieldScene.create(ef, rest="sphere", n=12), 1.0
    strain = jnp.asarray([0.3, 0.6, 1.2]) * ca * 10
    solver = dict(rtol=1e-10, atol=1e-12)
    r, y, ok = eqx.filter_jit(lambda th, sc: S.transient_states(sc, th, strain, **solver))(
        jnp.asarray([1.1 * ca, 2.0]), scene
    )
    assert bool(ok)
    assert abs(float(capjax.deformation(r[0], y[0]))) > 0.005  # the first frame is already deformed
    fr = S.Frames.of(_frames(r, y, noise=0.0), np.asarray(strain) / 100.0, 100.0)

    def loss(q, sc, fr):
        return jnp.sum(S.series_residuals(sc, fr, jnp.exp(q), **solver)[0] ** 2)

    p = jnp.log(jnp.asarray([ca, 1.0]))
    g = np.asarray(eqx.filter_jit(lambda p, sc, fr: jax.jacfwd(loss)(p, sc, fr))(p, scene, fr))
    fd = central_gradient(eqx.filter_jit(loss), p, scene, fr, h=1e-4)
    assert np.abs(g - fd).max() < 1e-4 * np.abs(g).max(), (field, g, fd)


@pytest.mark.slow
def test_recovers_E_s_and_C_from_a_synthetic_transient():
    # Truth at N = 16: Ca_f = 0.02, C = 1, frames at t = 2, 5, 10, 20 t_H after the onset (D = 0.056
    # to 0.212), e = 100/s, 120 edge points with 0.02 µm noise each; fitted at N = 12.
    # Measured: C fixed, Ca_f = 0.020031 +/- 0.35 %; both free, Ca_f = 0.019803 +/- 0.8 %,
    # C = 1.157 +/- 9.7 % (one steady shape of the same noise gives se(C) = 32 %: the transient
    # carries the information on C that the steady shape lacks). Tolerance: 3 standard errors + 0.5 %
    # (the N = 12 vs 16 bias and LM's tolerance).
    ca, c, e = 0.02, 1.0, 100.0
    strain = ca * jnp.asarray([2.0, 5.0, 10.0, 20.0])
    r, y, ok = eqx.filter_jit(S.transient_states)(
        inverse.ExtensionalFlowScene.create("sphere", 16), jnp.asarray([ca, c]), strain
    )
    assert bool(ok)
    frames = _frames(r, y)
    scene = inverse.ExtensionalFlowScene.create("sphere", 12)
    fixed = S.fit_series(frames, scene, e, times_s=np.asarray(strain) / e, free=("Ca_f",), viscosity=1e-3)
    assert fixed.success, fixed.summary()
    se = fixed.rel_stderr["Ca_f"]
    assert abs(fixed.values["Ca_f"] / ca - 1) < 3 * se + 5e-3
    assert fixed.physical["E_s"]["value"] == pytest.approx(20.0, rel=3 * se + 5e-3)  # mu e a / Ca_f in uN/m
    assert 0.5 < fixed.reduced_chi2 < 1.5
    both = S.fit_series(frames, scene, e, times_s=np.asarray(strain) / e, viscosity=1e-3)
    assert both.success, both.summary()
    for k, truth in (("Ca_f", ca), ("C", c)):
        assert abs(np.log(both.values[k] / truth)) < 3 * both.rel_stderr[k] + 5e-3, both.summary()
    assert both.rel_stderr["C"] < uncertainty.C_REL_ERROR_LIMIT  # identifiable from the transient
