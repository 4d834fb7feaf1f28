r"""What `capjax info SCENE` prints: the nondimensional groups a scene uses and where each comes
from, its time scales (in the scene's time unit and in seconds), remarks on its regime, and
the physical inputs and scales. Presentation only; the numbers come from the `Scene` and
its specs.
"""

from __future__ import annotations

import math

from .scene import Scene
from .units import SCALE_UNITS


def groups(scene: Scene) -> list[tuple[str, float, str]]:
    """The nondimensional groups this scene uses: (name, value, origin), origin being
    "given" or the [physical] formula it was derived with."""
    out = []
    phys = scene.physical

    def add(name, value, table, origin=None):
        f = None if phys is None else phys.formula(name)
        out.append((f"{table}.{name}", value, origin or ("given" if f is None else f"= {f}")))

    sh, mb, fl, el = scene.shape, scene.membrane, scene.flow, scene.electric
    if fl.kind == "extensional":
        add("Ca_f", fl.Ca_f, "flow")
    add("viscosity_ratio", fl.viscosity_ratio, "flow")
    if fl.kinematic_factor != 1.0:
        add("kinematic_factor", fl.kinematic_factor, "flow")
    if mb.law == "skalak":
        add("C", mb.C, "membrane")
    if mb.law == "drop":
        add("tension", mb.tension, "membrane")
    elif mb.shear_modulus is not None:
        add("shear_modulus", mb.shear_modulus, "membrane")
    elif mb.young_modulus != 1.0:
        add("young_modulus", mb.young_modulus, "membrane")
    if mb.kappa_b > 0:
        add("kappa_b", mb.kappa_b, "membrane")
        add("c0", mb.c0, "membrane")
    if sh.kind == "legendre_p2":
        add("epsilon", sh.epsilon, "shape")
    if el is not None:
        for f in ("Ca_e", "sigma_r", "eps_r", "Cm", "Gm"):
            add(f, getattr(el, f), "electric")
        if el.omega_unit == "t_e":
            add("omega", el.omega, "electric", None if el.omega else "given (DC)")
        else:
            add("omega", el.omega, "electric", f"given, in 1/({'t_cap' if el.omega_unit == 't_cap' else 'Cm t_e'})")
            out.append(
                (
                    "electric.omega (1/t_e)",
                    el.omega_te(),
                    "= omega / t_cap" if el.omega_unit == "t_cap" else "= omega / Cm",
                )
            )
        if el.t_H is not None:
            add(
                "t_H",
                el.t_H,
                "electric",
                None
                if scene.charge_state
                else (
                    "given (periodic mode: places the time scales only)"
                    if phys is None or phys.formula("t_H") is None
                    else None
                ),
            )
        if scene.charge_state:
            why = (
                ""
                if el.t_H is not None
                else (
                    " (electric.t_H not given: t_H = t_e)" if fl.kinematic_factor == 1.0 else " (flow.kinematic_factor)"
                )
            )
            out.append(("k_f = 1 / t_H", scene.kinematic_factor_used(), "kinematic factor" + why))
    return out


def time_scales(scene: Scene) -> list[tuple[str, float | None, float | None]]:
    """(description, value in the scene's time unit `time_unit` or None where unknown, seconds or None)."""
    unit = scene.time_unit
    t_e_s = None if scene.physical is None else scene.physical.scale("t_e")
    t_h_s = None if scene.physical is None else scene.physical.scale("t_H")
    th_te = scene.t_H_in_te()
    el, fl = scene.electric, scene.flow

    def in_units(value, of):  # a duration `value` in units `of` ("t_e" or "t_H") -> (scene unit, seconds)
        if of == unit:
            v = value
        elif of == "t_e":  # scene in t_H
            v = None if th_te is None else value / th_te
        else:  # of t_H, scene in t_e
            v = value * th_te
        sec_unit = t_e_s if of == "t_e" else t_h_s
        return v, (None if sec_unit is None else value * sec_unit)

    out = []
    tension = "E_s" if scene.membrane.law != "drop" else "the interfacial tension"
    out.append((f"t_H = mu a / {tension}" + (" (time unit)" if unit == "t_H" else ""), *in_units(1.0, "t_H")))
    if el is not None:
        assert el.sigma_r is not None  # required (`ElectricSpec.__post_init__`)
        out.append(("t_e = eps_e eps0 / sigma_e" + (" (time unit)" if unit == "t_e" else ""), *in_units(1.0, "t_e")))
        out.append(("t_cap = Cm (1/2 + 1/sigma_r) t_e (paper 2.3)", *in_units(el.charging_time(), "t_e")))
        out.append(("Cm t_e (the paper's RBC 't_cap')", *in_units(el.Cm, "t_e")))
        out.append(("t_MW = (2 + eps_r)/(2 + sigma_r) t_e", *in_units((2 + el.eps_r) / (2 + el.sigma_r), "t_e")))
        w = el.omega_te()
        if w > 0:
            out.append(("1 / omega", *in_units(1.0 / w, "t_e")))
            out.append(("period 2 pi / omega", *in_units(2 * math.pi / w, "t_e")))
    if fl.kind == "extensional" and fl.Ca_f != 0:
        out.append(("1 / strain rate = t_H / |Ca_f|", *in_units(1.0 / abs(fl.Ca_f), "t_H")))
    if not scene.charge_state and fl.kinematic_factor != 1.0:
        out.append(("t_H / k_f (membrane response)", *in_units(1.0 / fl.kinematic_factor, "t_H")))
    out.append(("run.t_end", *in_units(scene.run.t_end, unit)))
    out.append(("run.save_every", *in_units(scene.run.save_every, unit)))
    return out


def notes(scene: Scene) -> list[str]:
    """Remarks on the scene's regime."""
    out = []
    el = scene.electric
    if el is not None and el.periodic:
        if el.t_H is None:
            out.append(
                "periodic mode assumes the membrane charges much faster than the shape moves "
                "(t_cap << t_H); not checked: give electric.t_H (= t_H / t_e) or physical units"
            )
        else:
            ratio = el.charging_time() / el.t_H
            ok = "holds" if ratio < 1e-2 else "DOES NOT hold: integrate the charge (periodic = false)"
            out.append(f"periodic mode assumes t_cap << t_H: t_cap / t_H = {ratio:.3g}, the assumption {ok}")
    run = scene.run
    if run.save_every > run.t_end * (1 + 1e-12):
        out.append(
            f"run.save_every = {run.save_every:g} is more than run.t_end = {run.t_end:g}: "
            "only the rest shape and the end state are saved"
        )
    t_e_s = None if scene.physical is None else scene.physical.scale("t_e")
    w = 0.0 if el is None else el.omega_te()
    if w > 0 and t_e_s is not None:
        out.append(
            f"AC field: angular frequency omega = {w / t_e_s:.4g} rad/s, "
            f"frequency f = omega / 2 pi = {w / t_e_s / (2 * math.pi):.4g} Hz"
        )
    if scene.charge_state and w > 0:
        out.append(
            "an AC field integrated in time: the solver resolves every period "
            f"(2 pi / omega = {2 * math.pi / w:.4g} t_e); periodic = true averages it"
        )
    return out


def _headline(scene: Scene) -> str:
    field = ""
    el = scene.electric
    if el is not None:
        kind = "DC" if el.omega_te() == 0 else "AC"
        mode = (
            f"{el.charging} charging, periodic state and cycle-averaged traction at each shape"
            if el.periodic and kind == "AC"
            else "steady charge state at each shape"
            if el.periodic
            else f"{el.charging} charging integrated in time"
        )
        field = f", {kind} electric field ({mode})"
    shape = scene.shape.kind + (f" {scene.shape.file}" if scene.shape.kind == "contour" else "")
    return (
        f"scene {scene.name}: {shape} (N = {scene.shape.n}), {scene.membrane.law} membrane, "
        f"{scene.flow.kind} flow{field}"
    )


def report(scene: Scene) -> list[str]:
    """The lines `capjax info` prints: headline, groups, time scales, notes, physical inputs, run."""
    lines = [_headline(scene)]
    if scene.description:
        lines.append(f"  {scene.description}")
    lines.append("nondimensional groups:")
    lines += [f"  {name:24s} {value:<12.6g} {origin}" for name, value, origin in groups(scene)]
    unit = scene.time_unit
    why = (
        "the membrane charge is integrated in time"
        if unit == "t_e"
        else ("hydrodynamic time; the field is quasi-static" if scene.electric is not None else "hydrodynamic time")
    )
    lines.append(f"time scales (time unit {unit}: {why}):")
    for name, value, sec in time_scales(scene):
        v = f"{value:10.4g} {unit}" if value is not None else f"{'?':>10s} {unit}"
        s = "" if sec is None else f"  = {sec:.4g} s"
        lines.append(f"  {name:46s} {v}{s}")
    lines += [f"note: {note}" for note in notes(scene)]
    if scene.physical is not None:
        lines.append("physical inputs:")
        lines += [f"  {k:24s} {v}" for k, v in scene.physical.inputs]

        def scale(k, v):
            u = SCALE_UNITS[k].replace("*", " ")
            return f"{k} = {v:.4g}" + ("" if u == "1" else f" {u}")

        lines.append("scales: " + ", ".join(scale(k, v) for k, v in scene.physical.scales))
    run = scene.run
    lines.append(
        f"run: solver {run.solver}, rtol {run.rtol:g}, atol {run.atol:g}, steady_tol {run.steady_tol:g}, "
        f"max_steps {run.max_steps}"
    )
    return lines


__all__ = ["groups", "notes", "report", "time_scales"]
