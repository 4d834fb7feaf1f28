r"""Fits that hold a physical constant fixed while the modulus is fitted: the bending modulus.

A red cell's bending modulus is known physically ($\kappa_b\approx2\times10^{-19}$ J, e.g. Evans &
Skalak 1980); holding $\hat\kappa_b=\kappa_b/(a^2E_s)$ fixed instead would change $\kappa_b$ with every
trial $E_s$, and the estimate would depend on the $E_s$ the user assumed to convert it. Here
$\hat\kappa_b=\beta\,Ca$ with $\beta=\kappa_b/(\tau a^3)$ (`AbstractFitProblem.with_physical_bending`),
$\tau$ the forcing's stress scale ($\mu e$; in a field, $\varepsilon_e\varepsilon_0E_0^2=\mu\times$ the
fit's `strain_rate`) and $a$ the cell's equivalent radius. For a silhouette $a$ is the observed
radius times the view's ratio at the *fitted* shape (`inverse.views`), which the fit does not know
beforehand: it starts from the ratio of the rest shape and refits, from the estimate, until the
ratio changes by less than `RADIUS_TOL` (each round starts from the last estimate).
"""

from __future__ import annotations

RADIUS_TOL = 1e-4  # relative change of the cell's radius between rounds (kappa-hat moves 3x that)
MAX_ROUNDS = 4


def fit_holding_bending(fit, obs, scene, bending_modulus_J: float, viscosity, strain_rate, **fit_kw):
    """`fit(obs, scene_held, ...)` with the bending modulus (J) held physically (see the module doc);
    the result's `notes` say what was held and how many rounds the radius took."""
    if viscosity is None or strain_rate is None:
        raise ValueError(
            "bending_modulus: a physical bending modulus needs the viscosity and the strain rate "
            "(or, in a field, strain_rate = eps_e eps0 E0^2 / viscosity) to set its stress scale"
        )
    stress = float(viscosity) * float(strain_rate)
    ratio = obs.view.radius_ratio(scene.rest_r, scene.rest_y)
    res, rounds = None, 0
    while rounds < MAX_ROUNDS:
        rounds += 1
        held = scene.with_physical_bending(bending_modulus_J, stress, obs.radius_um * ratio)
        res = fit(obs, held, viscosity=viscosity, strain_rate=strain_rate, **fit_kw)
        if not res.success:
            break
        new = res.radius_um / obs.radius_um
        if abs(new / ratio - 1.0) < RADIUS_TOL:
            break
        ratio = new
        fit_kw = {**fit_kw, "starts": [dict(res.values)]}
    assert res is not None
    ca = res.values[scene.names[0]]
    kappa_hat = float(held.bending_per_capillary) * ca
    res.notes.append(
        f"bending modulus held at {bending_modulus_J:.3g} J: kappa_b / (a^2 E_s) = {kappa_hat:.3g} at the "
        f"estimate (a = {obs.radius_um * ratio:.4g} um, {rounds} round(s) for the radius)"
    )
    return res


__all__ = ["MAX_ROUNDS", "RADIUS_TOL", "fit_holding_bending"]
