"""A physically held bending modulus (`inverse.held`, `AbstractFitProblem.with_physical_bending`).

kappa_b-hat = kappa_b / (a^2 E_s) with E_s = tau a / Ca is beta Ca, beta = kappa_b / (tau a^3): the
model at any trial Ca carries the same physical kappa_b, so a fit's E_s cannot depend on the E_s a
user assumed to convert kappa_b (the slow test fits from two starts a factor 4 apart)."""

import types

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import capjax
import inverse
from inverse import fit as F
from inverse import observe as O

KAPPA_J = 2e-19  # a red cell's bending modulus (Evans & Skalak 1980: 1.8-2e-19 J)
MU, RATE, A_UM = 1e-3, 100.0, 4.0  # water, 100/s, a 4 µm cell: tau = 0.1 Pa


def test_held_bending_follows_the_capillary_number():
    scene = inverse.ExtensionalFlowScene.create("sphere", 12, bending=capjax.Bending(1.0))
    held = scene.with_physical_bending(KAPPA_J, MU * RATE, A_UM)
    beta = KAPPA_J / (MU * RATE * (A_UM * 1e-6) ** 3)  # 0.03125
    for ca in (0.01, 0.04):
        m = held.model(jnp.asarray([ca, 1.0]))
        # kappa_b-hat a^2 E_s = kappa_b whatever Ca: E_s = tau a / Ca
        e_s = MU * RATE * A_UM * 1e-6 / ca
        assert float(m.bending.rigidity) * (A_UM * 1e-6) ** 2 * e_s == pytest.approx(KAPPA_J, rel=1e-12)
        assert float(m.bending.rigidity) == pytest.approx(beta * ca, rel=1e-12)
    assert float(scene.model(jnp.asarray([0.04, 1.0])).bending.rigidity) == 1.0  # not held: fixed kappa-hat


@pytest.mark.parametrize(
    "args, match",
    [
        ((KAPPA_J, 0.0, A_UM), "stress: must be finite and > 0"),
        ((-1.0, 0.1, A_UM), "bending_modulus: must be finite and > 0"),
        ((KAPPA_J, 0.1, float("nan")), "radius_um: must be finite and > 0"),
    ],
)
def test_bad_held_bending_is_refused(args, match):
    scene = inverse.ExtensionalFlowScene.create("sphere", 12, bending=capjax.Bending(1.0))
    with pytest.raises(ValueError, match=match):
        scene.with_physical_bending(*args)


@pytest.mark.parametrize(
    "radii, checks", [((4.9, 4.95, 4.9501), [True, False, False]), ((4.5, 4.6, 4.60004), [True, True, False])]
)
def test_held_rounds_check_the_resolution_only_where_the_radius_moved(radii, checks):
    """`held._rounds` on a stand-in fit: the rounds after one that checked the fit's resolution skip
    the check while the radius (so kappa-hat) stays within `RECHECK_RADIUS` of the checked round's; a
    larger move is checked again; the check's note is kept in the result."""
    from inverse import held as H

    scene = inverse.ExtensionalFlowScene.create("sphere", 12, bending=capjax.Bending(1.0))
    kws = []

    def run(problem, kw):
        kws.append(dict(kw))
        check = kw.get("check_resolution", True)
        notes = [f"resolution checked at N = 16 (round {len(kws)})"] if check else []
        return types.SimpleNamespace(
            success=True, radius_um=radii[len(kws) - 1], values={"Ca_f": 0.02, "C": 1.0}, notes=notes, n_nodes=12
        )

    res = H._rounds(run, scene, KAPPA_J, MU * RATE, 5.0, 1.0, {})
    assert [kw.get("check_resolution", True) for kw in kws] == checks
    last_checked = max(i for i, c in enumerate(checks) if c) + 1
    assert any(n.startswith(f"resolution checked at N = 16 (round {last_checked})") for n in res.notes), res.notes


def test_held_bending_needs_a_scene_with_bending():
    with pytest.raises(ValueError, match="the scene has no bending"):
        inverse.ExtensionalFlowScene.create("sphere", 12).with_physical_bending(KAPPA_J, 0.1, A_UM)


@pytest.mark.slow
def test_fit_with_held_bending_does_not_depend_on_the_assumed_modulus():
    """Truth: Ca_f = 0.02 (E_s = 20 uN/m) with kappa_b = 2e-19 J (kappa-hat = beta Ca_f = 6.25e-4),
    N = 16, 140 noisy contour points. Fitted at N = 12 from Ca_f = 0.01 and 0.04 (E_s assumed 40 and
    10 uN/m): both give the truth's E_s within 3 standard errors and each other's within twice the LM
    tolerance (rtol 1e-4 on the log-parameters; measured 1.0e-5, the se being 0.35 %)."""
    truth = inverse.ExtensionalFlowScene.create("sphere", 16, bending=capjax.Bending(1.0))
    truth = truth.with_physical_bending(KAPPA_J, MU * RATE, A_UM)
    st = eqx.filter_jit(lambda th, sc: inverse.steady_state(sc, th))(jnp.asarray([0.02, 1.0]), truth)
    assert bool(st.ok)
    x, y = O.synthetic_contour(np.asarray(st.r), np.asarray(st.y), 140, radius_um=A_UM, noise_um=0.02, seed=3)
    obs = O.meridian_from_contour(O.contour_from_arrays(x, y, "um"), 0.02)
    scene = inverse.ExtensionalFlowScene.create("sphere", 12, bending=capjax.Bending(1.0))
    fits = [
        F.fit(
            obs,
            scene,
            free=("Ca_f",),
            starts=[{"Ca_f": ca, "C": 1.0}],
            bending_modulus=KAPPA_J,
            viscosity=MU,
            strain_rate=RATE,
        )
        for ca in (0.01, 0.04)
    ]
    es = [f.physical["E_s"]["value"] for f in fits]
    se = fits[0].physical["E_s"]["rel_stderr"]
    assert all(f.success for f in fits)
    assert abs(es[0] / es[1] - 1.0) < 2e-4
    assert abs(es[0] / 20.0 - 1.0) < 3 * se
    assert any("bending modulus held at 2e-19 J" in n for n in fits[0].notes)
    # what a forward check of the estimate simulates (`inverse.batch`): the held kappa-hat = beta Ca_f,
    # not the scene's placeholder 1.0 (a forward check with it ran 14 min and reached D 0.027 of 0.47)
    ca = fits[0].values["Ca_f"]
    held = fits[0].problem
    assert held is not None and fits[0].steady is not None
    beta = KAPPA_J / (MU * RATE * (fits[0].radius_um * 1e-6) ** 3)
    rigidity = float(held.model(jnp.asarray([ca, 1.0])).bending.rigidity)
    assert rigidity == pytest.approx(beta * ca, rel=1e-3)  # the radius of the last round: RADIUS_TOL
