"""Recovery study of the inverse fit from synthetic microscope images (issue 4).

    python benchmarks/inverse_recovery.py [--draws 20] [--cases extensional,rbc_ac] [--pixels 0.1,0.34]
                                          [--modes fixed,free] [--report-only] [--fresh]

For each case the truth is a steady shape simulated at a finer resolution (N_truth) than the
fit uses (N_fit). Each noise draw rasterises it (`inverse.synthetic.synthetic_image`: area
fraction, 0.1 µm Gaussian PSF, 2 % pixel noise, edge jitter calibrated so that the extracted
outline has 0.5 px rms edge noise against the exact one; random sub-pixel centre offset, the
symmetry axis tilted by a known angle), extracts the outline (`observe.contour_from_image`),
builds the meridian (`observe.meridian_from_contour`, sigma_edge = 0.5 px, axis = the known
angle) and fits it (`inverse.fit.fit`) with C fixed at its true value and with C free.

Cases:
- `extensional`: spherical Skalak capsule, C = 1, Ca_f = 0.02 (D = 0.22), a = 4 µm;
  truth N = 24, fit N = 12.
- `rbc_ac`: the paper's RBC in an AC field (`examples/rbc_ac_C10_Ca0.5.toml`: discocyte,
  Skalak C = 10, kappa_b = 1e-3, the paper's electrical table, periodic AC procedure),
  Ca_e = 0.5, a = 5 µm (the table's radius); truth N = 48 (Newton from the N = 32 state), fit N = 32.

Reported: recovered against true values (median, rms relative error), the coverage of the
95 % intervals (fraction of draws with |ln(est/true)| < 1.96 se, the fit's se being that of
ln theta, with its binomial standard error), the same with the covariance rescaled by the
reduced chi2 and by each fit's residual-correlation factor f (`correlated_noise=True`),
E_s = (mu e or eps E0^2) a / Ca (a measured from the image), time per fit.
Results are cached per fit in `benchmarks/results/inverse_recovery.json` (a rerun resumes),
and `benchmarks/reports/inverse_recovery.md` and `benchmarks/figures/inverse_recovery.png` are written.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
import warnings
from datetime import date
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "inverse_recovery.json"
DOC = ROOT / "benchmarks" / "reports" / "inverse_recovery.md"
FIG = ROOT / "benchmarks" / "figures" / "inverse_recovery.png"

EDGE_NOISE_PX = 0.5
IMAGE = dict(blur_um=0.1, pixel_noise=0.02, jitter_spacing_px=1.0)
PIXELS = (0.1, 0.34)
NOTES_HEADING = "## Reading the tables"


def _rbc_scene_file() -> Path:
    return ROOT / "examples" / "rbc_ac_C10_Ca0.5.toml"


def _radius_um(path: Path) -> float:
    import tomllib

    with open(path, "rb") as fh:
        phys = tomllib.load(fh).get("physical", {})
    if "radius" in phys:
        return float(str(phys["radius"]).split()[0])
    with open(ROOT / "examples" / "rbc_ac_physical.toml", "rb") as fh:  # the paper's table in physical units
        return float(str(tomllib.load(fh)["physical"]["radius"]).split()[0])


def case_spec(name: str) -> dict:
    """Truth, resolutions, rest shape and scene factory of a case."""
    import capjax
    import inverse

    if name == "extensional":
        return dict(
            name=name,
            truth={"Ca_f": 0.02, "C": 1.0},
            n_truth=24,
            n_fit=12,
            radius_um=4.0,
            angle_deg=20.0,
            scene=lambda n: inverse.ExtensionalFlowScene.create("sphere", n),
            starts_free=[{"C": 1.0}],
            label="capsule, extensional flow",
        )
    if name == "rbc_ac":
        sc = capjax.Scene.from_toml(_rbc_scene_file())
        ef = sc.electric.field()
        bend = sc.membrane.bending()

        def make(n):
            return inverse.FieldScene.create(
                ef,
                rest="discocyte",
                n=n,
                bending=bend,
                viscosity_ratio=sc.flow.viscosity_ratio,
                kinematic_factor=sc.kinematic_factor_used(),
            )

        # The steady state of this discocyte is resolved at N = 32, not below: its linearisation
        # has a spurious growing mode at N = 24 (+0.010/t_H; -0.0023 at N = 32, measured with
        # `inverse.steady_growth_rate`), and at N = 16 its trajectories stop on a failure
        # event. So the fit runs at N = 32 against a truth at N = 48, which is reached by Newton
        # from the N = 32 steady state resampled onto 48 nodes (continuation in N: a trajectory
        # at N = 48 costs about 10 min here). One meridian size for both pixel sizes.
        ca = float(sc.electric.Ca_e)
        return dict(
            name=name,
            truth={"Ca_e": ca, "C": float(sc.membrane.C)},
            n_truth=48,
            n_fit=32,
            truth_from_n=32,
            radius_um=_radius_um(_rbc_scene_file()),
            angle_deg=-15.0,
            scene=make,
            meridian_points=60,
            starts_free=[{"C": 1.0}, {"C": 10.0}],
            label="RBC, AC field (paper's table)",
        )
    raise ValueError(f"--cases: unknown case {name!r} (extensional, rbc_ac)")


def _load() -> dict:
    if RESULTS.exists():
        return json.loads(RESULTS.read_text())
    return {"truth": {}, "calibration": {}, "fits": {}}


def _save(db: dict) -> None:
    """Write the cache, merged with what another run (another case, in parallel) wrote meanwhile."""
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    if RESULTS.exists():
        disk = json.loads(RESULTS.read_text())
        for part in ("truth", "calibration", "fits", "noise_model"):
            db[part] = {**disk.get(part, {}), **db.get(part, {})}
        db["meta"] = {
            **disk.get("meta", {}),
            **db.get("meta", {}),
            "radius_um": {**disk.get("meta", {}).get("radius_um", {}), **db.get("meta", {}).get("radius_um", {})},
        }
    tmp = RESULTS.with_suffix(f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(db, indent=1))
    os.replace(tmp, RESULTS)


def truth_shape(spec: dict, db: dict) -> tuple[np.ndarray, np.ndarray]:
    import equinox as eqx
    import jax.numpy as jnp

    import capjax
    import inverse
    from capjax.geometry import spectral
    from inverse import misfit
    from inverse.derivative import steady_jit

    key = spec["name"]
    if key not in db["truth"]:
        scene = spec["scene"](spec["n_truth"])
        th = jnp.asarray([spec["truth"][k] for k in scene.names])
        t0 = time.perf_counter()
        warm = None
        if "truth_from_n" in spec:  # continuation in N: Newton from a coarser steady state
            coarse = steady_jit(spec["scene"](spec["truth_from_n"]), th)
            if not bool(coarse.ok):
                raise RuntimeError(f"{key}: the N = {spec['truth_from_n']} steady state was not reached")
            b, a = misfit.meridian_coefficients(coarse.r, coarse.y)
            (r, y), _, _ = misfit.meridian_curve(b, a, jnp.asarray(spectral.nodes(spec["n_truth"])))
            r = r.at[0].set(0.0).at[-1].set(0.0)
            warm = inverse.WarmStart(
                state=eqx.tree_at(lambda s: (s.r, s.y), scene.base_model.initial_state(), (r, y)),
                valid=jnp.asarray(True),
            )
        st = steady_jit(scene, th, warm)
        if not bool(st.ok):
            raise RuntimeError(f"{key}: the truth's steady state was not reached")
        db["truth"][key] = {
            "r": np.asarray(st.r).tolist(),
            "y": np.asarray(st.y).tolist(),
            "n": spec["n_truth"],
            "theta": spec["truth"],
            "D": float(capjax.deformation(st.r, st.y)),
            "rest_D": scene.rest_deformation(),
            "wall_s": time.perf_counter() - t0,
            "by_continuation_from_n": spec.get("truth_from_n"),
            "newton_update": float(st.newton_update),
            "growth_rate": inverse.steady_growth_rate(scene, th, st.state),
        }
        _save(db)
    t = db["truth"][key]
    return np.asarray(t["r"]), np.asarray(t["y"])


def calibration(spec: dict, px: float, r, y, db: dict) -> dict:
    from inverse import synthetic

    key = f"{spec['name']}/{px}"
    if key not in db["calibration"]:
        j, e0 = synthetic.calibrate_jitter(
            r, y, spec["radius_um"], px, EDGE_NOISE_PX, angle_deg=spec["angle_deg"], **IMAGE
        )
        db["calibration"][key] = {"edge_jitter_px": j, "noise_free_error_px": e0}
    if "meridian_points" not in db["calibration"][key]:
        # one meridian size per case and pixel size: the compiled fit is specialised to the
        # observation's size, so a size that changed from draw to draw would recompile every fit
        from inverse import observe

        im = synthetic.synthetic_image(
            r,
            y,
            spec["radius_um"],
            px,
            angle_deg=spec["angle_deg"],
            **{**IMAGE, "pixel_noise": 0.0, "edge_jitter_px": 0.0},
        )
        n_in = observe.contour_from_image(im.image, px, edge_blur=0).n_points
        db["calibration"][key]["meridian_points"] = spec.get("meridian_points", max(observe.MIN_POINTS, n_in // 2))
        _save(db)
    return db["calibration"][key]


def observe_draw(spec: dict, px: float, r, y, jitter: float, seed: int, n_points: int):
    """One synthetic image -> outline -> meridian; returns the observation and the image facts."""
    from inverse import observe, synthetic

    rng = np.random.default_rng(seed + 7919)
    offset = tuple(rng.uniform(-0.5, 0.5, 2) * px)
    im = synthetic.synthetic_image(
        r,
        y,
        spec["radius_um"],
        px,
        angle_deg=spec["angle_deg"],
        offset_um=offset,
        edge_jitter_px=jitter,
        seed=seed,
        **IMAGE,
    )
    c = observe.contour_from_image(im.image, px, edge_blur=0)
    d = synthetic.outline_distance_px(c, im.truth_um, px)
    obs = observe.meridian_from_contour(c, EDGE_NOISE_PX * px, axis=spec["angle_deg"], n_points=n_points)
    return obs, {
        "image_shape": list(im.image.shape),
        "contour_points": c.n_points,
        "meridian_points": obs.n_points,
        "edge_rms_px": float(np.sqrt(np.mean(d**2))),
        "radius_um": obs.radius_um,
        "asymmetry_um": obs.asymmetry_um,
    }


def run_fit(spec: dict, scene, obs, mode: str) -> dict:
    from inverse import fit as F

    names = scene.names
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if mode == "fixed":
            res = F.fit(
                obs, scene, free=(names[0],), starts=[{**spec.get("start", {}), names[1]: spec["truth"][names[1]]}]
            )
        else:
            res = F.fit(obs, scene, starts=spec["starts_free"])
    return {
        "values": res.values,
        "rel_stderr": res.rel_stderr,
        "correlation": res.correlation,
        "reduced_chi2": res.reduced_chi2,
        "chi2": res.chi2,
        "n_points": res.n_points,
        "success": res.success,
        "n_steps": res.n_steps,
        "fit_wall_s": res.wall_s,
        "growth_rate": res.growth_rate,
        "residual_correlation_factor": res.residual_correlation_factor,
        "call_wall_s": time.perf_counter() - t0,
        "warnings": res.warnings,
        "starts_tried": res.starts_tried,
    }


def run(cases, pixels, modes, draws: int, db: dict) -> None:
    for name in cases:
        spec = case_spec(name)
        r, y = truth_shape(spec, db)
        scene = spec["scene"](spec["n_fit"])
        for px in pixels:
            cal = calibration(spec, px, r, y, db)
            for k in range(-1, draws):  # k = -1: the noise-free image (bias floor of rasterisation + resolution)
                seed = 1000 * k + 17
                for mode in modes:
                    key = f"{name}/{px}/{mode}/{k}"
                    if key in db["fits"]:
                        continue
                    if k < 0:
                        from inverse import observe, synthetic

                        im = synthetic.synthetic_image(
                            r,
                            y,
                            spec["radius_um"],
                            px,
                            angle_deg=spec["angle_deg"],
                            **{**IMAGE, "pixel_noise": 0.0, "edge_jitter_px": 0.0},
                        )
                        c = observe.contour_from_image(im.image, px, edge_blur=0)
                        obs = observe.meridian_from_contour(
                            c, EDGE_NOISE_PX * px, axis=spec["angle_deg"], n_points=cal["meridian_points"]
                        )
                        facts = {"noise_free": True, "radius_um": obs.radius_um, "contour_points": c.n_points}
                    else:
                        obs, facts = observe_draw(spec, px, r, y, cal["edge_jitter_px"], seed, cal["meridian_points"])
                    rec = {**facts, **run_fit(spec, scene, obs, mode), "draw": k}
                    db["fits"][key] = rec
                    _save(db)
                    v, se = rec["values"], rec["rel_stderr"]
                    print(
                        f"{key:28s} "
                        + "  ".join(f"{n}={v[n]:.5g}" + (f"±{100 * se[n]:.2g}%" if n in se else "") for n in v)
                        + f"  chi2r={rec['reduced_chi2']:.2f} edge={facts.get('edge_rms_px', 0):.2f}px "
                        f"t={rec['fit_wall_s']:.1f}s",
                        flush=True,
                    )


# --------------------------------------------------------------------------------------------
# noise model: correlation of the residuals along the meridian


def noise_model(db: dict, names=None) -> None:
    """For every cached noisy draw: the observation's residuals against the *true* meridian (no
    fit needed: the draw is regenerated from its seed), their reduced chi2 and correlation factor."""
    import jax.numpy as jnp

    from inverse import misfit
    from inverse.noise import residual_correlation_factor

    db.setdefault("noise_model", {})
    for key in db["fits"]:
        name, px, mode, k = key.split("/")
        k = int(k)
        nk = f"{name}/{px}/{k}"
        if k < 0 or nk in db["noise_model"] or (names and name not in names):
            continue
        spec = case_spec(name)
        t = db["truth"][name]
        cal = db["calibration"][f"{name}/{px}"]
        obs, _ = observe_draw(
            spec,
            float(px),
            np.asarray(t["r"]),
            np.asarray(t["y"]),
            cal["edge_jitter_px"],
            1000 * k + 17,
            cal["meridian_points"],
        )
        rho = np.asarray(misfit.observation_residuals(jnp.asarray(t["r"]), jnp.asarray(t["y"]), obs))
        db["noise_model"][nk] = {
            "chi2_red_truth": float(np.mean(rho**2)),
            "correlation_factor": residual_correlation_factor(rho),
        }


# --------------------------------------------------------------------------------------------
# report


def _binom(p: float, n: int) -> float:
    return math.sqrt(max(p * (1 - p), 0.0) / n) if n else math.nan


def summarise(db: dict) -> list[dict]:
    rows = []
    groups: dict[tuple, list] = {}
    for key, rec in db["fits"].items():
        name, px, mode, k = key.split("/")
        groups.setdefault((name, float(px), mode), []).append((int(k), rec))
    for (name, px, mode), recs in sorted(groups.items()):
        truth = db["truth"][name]["theta"]
        noisy = [r for k, r in recs if k >= 0]
        floor = [r for k, r in recs if k < 0]
        ca_name = next(iter(truth))
        out = {"case": name, "pixel_um": px, "mode": mode, "draws": len(noisy)}
        if floor:
            f = floor[0]
            out["noise_free"] = {p: f["values"][p] / truth[p] - 1 for p in f["rel_stderr"]}
        ok = [r for r in noisy if r["success"] and r["rel_stderr"]]
        out["converged"] = len(ok)
        for p in (ca_name, "C"):
            if not ok or p not in ok[0]["rel_stderr"]:
                continue
            est = np.array([r["values"][p] for r in ok])
            se = np.array([r["rel_stderr"][p] for r in ok])
            red = np.array([r["reduced_chi2"] for r in ok])
            z = np.log(est / truth[p]) / se
            cov = float(np.mean(np.abs(z) < 1.96))
            cov_s = float(np.mean(np.abs(z) / np.sqrt(red) < 1.96))
            # each fit's own residual-correlation factor: the intervals of `fit(..., correlated_noise=True)`
            ff = np.array([r.get("residual_correlation_factor", math.nan) for r in ok])
            fac = float(np.median(ff))
            cov_f = float(np.mean(np.abs(z) / ff < 1.96))
            out[p] = {
                "truth": truth[p],
                "median": float(np.median(est)),
                "rel_bias_median": float(np.median(est) / truth[p] - 1),
                "rel_rms_error": float(np.sqrt(np.mean((est / truth[p] - 1) ** 2))),
                "median_rel_se": float(np.median(se)),
                "std_z": float(np.std(z)),
                "mean_z": float(np.mean(z)),
                "coverage": cov,
                "coverage_se": _binom(cov, len(ok)),
                "coverage_scaled": cov_s,
                "coverage_scaled_se": _binom(cov_s, len(ok)),
                "correlation_factor": float(fac),
                "coverage_corrected": cov_f,
                "coverage_corrected_se": _binom(cov_f, len(ok)),
                "not_identifiable": int(np.sum(se > 0.5)) if p == "C" else None,
            }
        if ok:
            # E_s proportional to a / Ca (a measured from the image): relative error against the truth
            a_t = db_radius(db, name)
            es = np.array([(r["radius_um"] / a_t) * truth[ca_name] / r["values"][ca_name] for r in ok])
            out["E_s"] = {
                "rel_bias_median": float(np.median(es) - 1),
                "rel_rms_error": float(np.sqrt(np.mean((es - 1) ** 2))),
            }
            out["reduced_chi2_median"] = float(np.median([r["reduced_chi2"] for r in ok]))
            out["time_per_fit_s"] = float(np.median([r["fit_wall_s"] for r in noisy]))
            out["edge_rms_px"] = float(np.median([r["edge_rms_px"] for r in noisy]))
            out["meridian_points"] = int(np.median([r["meridian_points"] for r in noisy]))
            if mode == "free":
                out["correlation_median"] = float(np.median([r["correlation"][0][1] for r in ok]))
        rows.append(out)
    return rows


def _max_growth(db: dict) -> dict[str, float]:
    out: dict[str, float] = {}
    for key, rec in db["fits"].items():
        g = rec.get("growth_rate")
        if g is not None and math.isfinite(g):
            name = key.split("/")[0]
            out[name] = max(out.get(name, -math.inf), g)
    return out


def db_radius(db: dict, name: str) -> float:
    return float(db.get("meta", {}).get("radius_um", {}).get(name, {"extensional": 4.0}.get(name, 5.0)))


def tables(rows: list[dict]) -> str:
    lines = [
        "| case | px (µm) | C | draws (conv.) | parameter | truth | median estimate | rms error | median se | "
        "coverage of 95 % CI | with se × √χ²_r | with se × f (`correlated_noise=True`) | noise-free image error "
        "| time per fit |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if not any(k in r for k in ("Ca_f", "Ca_e")):
            nf = ", ".join(f"{k} {100 * v:+.2f} %" for k, v in r.get("noise_free", {}).items())
            lines.append(
                f"| {r['case']} | {r['pixel_um']} | {r['mode']} | {r['draws']} ({r['converged']}) | "
                f"— | | no converged draw | | | | | | {nf} | |"
            )
        for p in [k for k in ("Ca_f", "Ca_e", "C") if k in r]:
            q = r[p]
            nf = r.get("noise_free", {}).get(p)
            lines.append(
                f"| {r['case']} | {r['pixel_um']} | {r['mode']} | {r['draws']} ({r['converged']}) | {p} "
                f"| {q['truth']:g} | "
                f"{q['median']:.4g} ({100 * q['rel_bias_median']:+.1f} %) | {100 * q['rel_rms_error']:.2g} % | "
                f"{100 * q['median_rel_se']:.2g} % | {q['coverage']:.2f} ± {q['coverage_se']:.2f} | "
                f"{q['coverage_scaled']:.2f} ± {q['coverage_scaled_se']:.2f} | "
                f"{q['coverage_corrected']:.2f} ± {q['coverage_corrected_se']:.2f} "
                f"(median f = {q['correlation_factor']:.2f}) | "
                + (f"{100 * nf:+.2f} %" if nf is not None else "")
                + f" | {r.get('time_per_fit_s', math.nan):.1f} s |"
            )
    lines += [
        "",
        "| case | px (µm) | C | E_s median error | E_s rms error | median χ²_r | edge noise (px, rms) | "
        "meridian points | corr(Ca, C) | draws with se(C) > 50 % |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "E_s" not in r:
            continue
        c = r.get("C", {})
        ni = c.get("not_identifiable")
        lines.append(
            f"| {r['case']} | {r['pixel_um']} | {r['mode']} | {100 * r['E_s']['rel_bias_median']:+.2f} % | "
            f"{100 * r['E_s']['rel_rms_error']:.2g} % | {r['reduced_chi2_median']:.2f} | {r['edge_rms_px']:.2f} | "
            f"{r['meridian_points']} | "
            + (f"{r['correlation_median']:+.3f}" if "correlation_median" in r else "")
            + " | "
            + ("" if ni is None else f"{ni} / {r['converged']}")
            + " |"
        )
    return "\n".join(lines)


def figure(db: dict, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from inverse import observe, synthetic

    cases = sorted({r["case"] for r in rows})
    fig, axes = plt.subplots(len(cases), 3, figsize=(13, 3.8 * len(cases)), squeeze=False)
    for i, name in enumerate(cases):
        spec = case_spec(name)
        t = db["truth"][name]
        r, y = np.asarray(t["r"]), np.asarray(t["y"])
        px = max(PIXELS)
        cal = db["calibration"].get(f"{name}/{px}")
        ax = axes[i, 0]
        if cal:
            im = synthetic.synthetic_image(
                r,
                y,
                spec["radius_um"],
                px,
                angle_deg=spec["angle_deg"],
                edge_jitter_px=cal["edge_jitter_px"],
                seed=17,
                **IMAGE,
            )
            c = observe.contour_from_image(im.image, px, edge_blur=0)
            ext = [-0.5 * px, (im.image.shape[1] - 0.5) * px, -0.5 * px, (im.image.shape[0] - 0.5) * px]
            ax.imshow(im.image, origin="lower", cmap="gray", extent=ext)
            ax.plot(*im.truth_um, "c-", lw=0.8, label="exact outline")
            ax.plot(c.x_um, c.y_um, "r.", ms=2, label="extracted")
            ax.set_title(f"{spec['label']}: {px} µm/px, {EDGE_NOISE_PX} px edge noise", fontsize=9)
            ax.legend(fontsize=7, loc="upper right")
            ax.set_xlabel("x (µm)")
        ca = next(iter(spec["truth"]))
        for j, p in enumerate((ca, "C")):
            ax = axes[i, j + 1]
            for pxv, mk in zip(PIXELS, ("o", "s")):
                for mode, col in (("fixed", "C0"), ("free", "C3")):
                    recs = [
                        (k, v)
                        for k, v in db["fits"].items()
                        if k.startswith(f"{name}/{pxv}/{mode}/") and int(k.split("/")[-1]) >= 0 and v["success"]
                    ]
                    if not recs or p not in recs[0][1]["rel_stderr"]:
                        continue
                    est = np.array([v["values"][p] for _, v in recs]) / spec["truth"][p]
                    se = np.array([v["rel_stderr"][p] for _, v in recs])
                    xs = np.arange(len(est)) + (0.0 if mode == "fixed" else 0.3) + (0 if pxv == PIXELS[0] else 0.15)
                    ax.errorbar(
                        xs,
                        est,
                        yerr=1.96 * se * est,
                        fmt=mk,
                        color=col,
                        ms=3,
                        lw=0.7,
                        alpha=0.8,
                        label=f"{pxv} µm/px, C {mode}",
                    )
            ax.axhline(1.0, color="k", lw=0.8)
            ax.set_yscale("log" if p == "C" else "linear")
            if p != "C":
                ax.set_ylim(0.75, 1.3)  # the C-free intervals run far off (they are listed in the tables)
            if not ax.get_legend_handles_labels()[0]:
                ax.text(0.5, 0.5, "not fitted (C fixed only)", transform=ax.transAxes, ha="center")
                continue
            ax.set_title(f"{p} / truth, nominal 95 % intervals per draw", fontsize=9)
            ax.set_xlabel("noise draw")
            ax.legend(fontsize=7)
    fig.tight_layout()
    FIG.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIG, dpi=110)


def write_doc(db: dict, rows: list[dict]) -> None:
    meta = db.get("meta", {})
    tr = db["truth"]
    cal = db["calibration"]
    lines = [
        "# Recovery of E_s and C from synthetic microscope images",
        "",
        f"Generated by `python benchmarks/inverse_recovery.py` on {meta.get('date', '?')} "
        f"({meta.get('machine', '?')}); results cached in `benchmarks/results/inverse_recovery.json`.",
        "Method, observations and fit: [docs/method/inverse.md](../../docs/method/inverse.md).",
        "",
        "## Set-up",
        "",
        "* Truth: a steady shape simulated at N_truth, fitted at N_fit < N_truth:",
    ]
    for name, t in tr.items():
        spec = case_spec(name)
        th = ", ".join(f"{k} = {v:g}" for k, v in t["theta"].items())
        lines.append(
            f"  * `{name}` ({spec['label']}): {th}, D = {t['D']:.3f} (rest {t['rest_D']:.3f}), "
            f"a = {spec['radius_um']:g} µm, axis at {spec['angle_deg']:g}°, N_truth = {t['n']}, "
            f"N_fit = {spec['n_fit']} (truth solve {t['wall_s']:.0f} s incl. compilation)."
        )
    lines += [
        f"* Images (`inverse/synthetic.py`): exact area-fraction rasterisation (scan lines, 16 sub-rows per row), "
        f"Gaussian PSF σ = {IMAGE['blur_um']} µm, white pixel noise {100 * IMAGE['pixel_noise']:.0f} % "
        "of the contrast, "
        f"and a normal edge jitter with independent knots every {IMAGE['jitter_spacing_px']:g} px, its amplitude "
        f"calibrated so that the extracted outline is {EDGE_NOISE_PX} px rms from the exact one "
        "(jitter amplitudes: "
        + ", ".join(f"{k}: {v['edge_jitter_px']:.2f} px" for k, v in cal.items())
        + "; noise-free extraction error: "
        + ", ".join(f"{k}: {v['noise_free_error_px']:.3f} px" for k, v in cal.items())
        + "). Each draw moves the centre by a random sub-pixel offset.",
        f"* Outline: `observe.contour_from_image` (marching squares at the Otsu mid-level), meridian with "
        f"`sigma_edge = {EDGE_NOISE_PX} px` and the known axis angle; fit `inverse.fit.fit` (implicit derivative, LM). "
        "C fixed: only Ca is fitted, C at its true value. C free: both; starts: "
        + "; ".join(f"{n}: {case_spec(n)['starts_free']}" for n in tr)
        + " (Ca from the small-deformation start, also with C fixed; the lowest χ² is kept). Continuation "
        "(default): each trial step is solved by Newton from the last steady state; each fit's steady state is "
        "checked for stability (`growth_rate`, all < 0 here: "
        + ", ".join(f"{n} at most {g:+.2g}/t_H" for n, g in _max_growth(db).items())
        + ").",
        "* Coverage: fraction of the converged draws with |ln(estimate/truth)| < 1.96 se (se of ln θ, from "
        "(JᵀJ)⁻¹), ± its binomial standard error √(p(1−p)/n); 'with se × √χ²_r' rescales each draw's se by its "
        "reduced χ² (`scale_by_residuals=True`); 'with se × f' by the residual-correlation factor "
        "f = √(1 + 2 Σ_k ρ̂_k) of each fit's own residuals at its estimate (`inverse.residual_correlation_factor`; "
        "the intervals that `fit(..., correlated_noise=True)` reports). E_s ∝ a/Ca with a measured from the image "
        "(μe or ε E0² known).",
        "* Noise-free image error: the fit to the image without jitter or pixel noise (rasterisation, PSF and the "
        "N_fit-vs-N_truth difference only): the bias floor.",
        "",
        "## Results",
        "",
        tables(rows),
        "",
        "![recovery](../figures/inverse_recovery.png)",
        "",
    ]
    # the hand-written discussion after NOTES_HEADING survives a regeneration of the tables
    old = DOC.read_text() if DOC.exists() else ""
    if NOTES_HEADING in old:
        lines += [old[old.index(NOTES_HEADING) :].rstrip(), ""]
    DOC.write_text("\n".join(lines))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--cases", default="extensional,rbc_ac")
    ap.add_argument("--pixels", default=",".join(map(str, PIXELS)))
    ap.add_argument("--modes", default="fixed,free")
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--fresh", action="store_true", help="discard the cached fits (keeps nothing)")
    args = ap.parse_args(argv)
    import capjax  # noqa: F401  (float64)

    db = {"truth": {}, "calibration": {}, "fits": {}} if args.fresh else _load()
    cases = [c for c in args.cases.split(",") if c]
    db.setdefault("meta", {})
    db["meta"].update(
        {
            "date": date.today().isoformat(),
            "machine": f"{os.cpu_count()} CPU cores shared with other jobs, "
            f"{platform.processor() or platform.machine()}, "
            f"python {platform.python_version()}, jax {__import__('jax').__version__}",
            "load_average_at_start": os.getloadavg()[0],
        }
    )
    db["meta"].setdefault("radius_um", {})
    for c in cases:
        db["meta"]["radius_um"][c] = case_spec(c)["radius_um"]
    if not args.report_only:
        run(cases, [float(p) for p in args.pixels.split(",")], args.modes.split(","), args.draws, db)
    noise_model(db, cases)
    _save(db)
    rows = summarise(db)
    print(tables(rows))
    write_doc(db, rows)
    figure(db, rows)
    print(f"wrote {DOC}, {FIG}, {RESULTS}")


if __name__ == "__main__":
    main()
