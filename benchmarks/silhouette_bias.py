"""Bias of the old observation model (the meridian section) on side-view images of a dimpled RBC,
against the silhouette model (issue 15).

    python benchmarks/silhouette_bias.py [--draws 2] [--pixels 0.1,0.34] [--cases rbc_ac] [--at-truth]

`--at-truth` fits nothing: it reports each view's misfit of the truth's noise-free side view at the
truth's own shape, and the cell radius each view gives (seconds; `reports/silhouette_at_truth.md`).

The truth is the steady shape of `benchmarks/inverse_recovery.py`'s case (the paper's RBC in the AC
field, discocyte, C = 10, kappa_b = 1e-3, Ca_e = 0.5, N = 48, cached in
`benchmarks/results/inverse_recovery.json`), which keeps its dimples. Each draw renders its side
view as a camera does (`inverse.synthetic.synthetic_image`, silhouette: the dimples hidden; 0.1 µm
PSF, 2 % pixel noise, the recovery study's calibrated edge jitter; draw -1 is noise-free), extracts
the outline and fits it at N = 32 with C fixed at its truth, once with `view=Section()` (the model
before this issue) and once with `view=Silhouette()`. Reported: the fitted Ca_e and E_s
(= eps E0^2 a / Ca_e with the cell's radius a, which the silhouette view corrects) against the truth,
in % and in standard errors. Results are kept per fit in `benchmarks/results/silhouette_bias.json`
(a rerun resumes); the table goes to `benchmarks/reports/silhouette_bias.md`.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from datetime import date
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "silhouette_bias.json"
DOC = ROOT / "benchmarks" / "reports" / "silhouette_bias.md"
sys.path.insert(0, str(ROOT / "benchmarks"))

import inverse_recovery as rec  # noqa: E402  (the recovery study's cases, truths and image model)


def _load() -> dict:
    return json.loads(RESULTS.read_text()) if RESULTS.exists() else {}


def _save(db: dict) -> None:
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    tmp = RESULTS.with_suffix(f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(db, indent=1))
    os.replace(tmp, RESULTS)


def observe(spec, px, r, y, jitter, draw, n_points, view):
    from inverse import observe as O
    from inverse import synthetic

    rng = np.random.default_rng(1000 * (draw + 1) + 7936)
    noisy = draw >= 0
    im = synthetic.synthetic_image(
        r,
        y,
        spec["radius_um"],
        px,
        angle_deg=spec["angle_deg"],
        offset_um=tuple(rng.uniform(-0.5, 0.5, 2) * px) if noisy else (0.0, 0.0),
        seed=1000 * (draw + 1) + 17,
        **{**rec.IMAGE, "edge_jitter_px": jitter if noisy else 0.0, "pixel_noise": rec.IMAGE["pixel_noise"] * noisy},
    )
    c = O.contour_from_image(im.image, px)
    return O.meridian_from_contour(c, rec.EDGE_NOISE_PX * px, axis=spec["angle_deg"], n_points=n_points, view=view)


def run(cases, pixels, draws, db) -> None:
    from inverse import fit as F
    from inverse import views

    truth_db = rec._load()
    for name in cases:
        spec = rec.case_spec(name)
        r, y = rec.truth_shape(spec, truth_db)
        scene = spec["scene"](spec["n_fit"])
        names = scene.names
        for px in pixels:
            cal = rec.calibration(spec, px, r, y, truth_db)
            for draw in range(-1, draws):
                for view in (views.Section(), views.Silhouette()):
                    key = f"{name}/{px}/{view.name}/{draw}"
                    if key in db:
                        continue
                    obs = observe(spec, px, r, y, cal["edge_jitter_px"], draw, cal["meridian_points"], view)
                    t0 = time.perf_counter()
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        res = F.fit(obs, scene, free=(names[0],), starts=[{names[1]: spec["truth"][names[1]]}])
                    db[key] = {
                        "value": res.values[names[0]],
                        "rel_stderr": res.rel_stderr.get(names[0]),
                        "success": res.success,
                        "reduced_chi2": res.reduced_chi2,
                        "radius_um": res.radius_um,
                        "observed_radius_um": obs.radius_um,
                        "wall_s": time.perf_counter() - t0,
                    }
                    _save(db)
                    print(key, db[key], flush=True)


def at_truth(cases, pixels) -> str:
    """Without fitting: each view's misfit of the truth's own rendered side view (noise-free, draw -1)
    at the truth's shape, and the radius each view gives the cell. The section model misses the outline
    by the hidden dimple and takes the silhouette solid's radius for the cell's."""
    import jax.numpy as jnp

    from inverse import misfit, views

    truth_db = rec._load()
    lines = [
        "| case | px (µm) | view | rms distance at the truth (px) | max (px) | cell radius error |",
        "|---|---|---|---|---|---|",
    ]
    for name in cases:
        spec = rec.case_spec(name)
        r, y = rec.truth_shape(spec, truth_db)
        for px in pixels:
            cal = rec.calibration(spec, px, r, y, truth_db)
            for view in (views.Section(), views.Silhouette()):
                obs = observe(spec, px, r, y, 0.0, -1, cal["meridian_points"], view)
                d = np.asarray(misfit.observation_residuals(jnp.asarray(r), jnp.asarray(y), obs))
                d = d / np.sqrt(np.maximum(obs.weights, 1e-300)) * obs.sigma * obs.radius_um / px
                a = obs.radius_um * view.radius_ratio(r, y) / spec["radius_um"] - 1.0
                lines.append(
                    f"| {name} | {px} | {view.name} | {np.sqrt(np.mean(d**2)):.3f} | {np.max(np.abs(d)):.3f} | "
                    f"{100 * a:+.2f} % |"
                )
    return "\n".join(lines) + "\n"


def report(cases, pixels, db) -> str:
    lines = [
        "# Silhouette against section on side views of a dimpled RBC (issue 15)",
        "",
        f"Written by `benchmarks/silhouette_bias.py` on {date.today()}, {platform.machine()}, "
        f"{os.cpu_count()} cores. Truth: the paper's RBC in the AC field (discocyte, C = 10, "
        "kappa_b = 1e-3, Ca_e = 0.5, N = 48); side views rendered as silhouettes (the dimples hidden), "
        "fit at N = 32 with C fixed at 10. E_s is proportional to a / Ca_e, a the cell's equivalent "
        "radius (the section view takes the outline's own, the silhouette view corrects it); "
        "draw -1 is the noise-free image.",
        "",
        "| case | px (µm) | view | draw | Ca_e error | in se | a error | E_s error | chi2_r | fit s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in cases:
        spec = rec.case_spec(name)
        ca_true, a_true = spec["truth"]["Ca_e"], spec["radius_um"]
        for key in sorted(k for k in db if k.startswith(name + "/")):
            _, px, view, draw = key.split("/")
            if float(px) not in pixels:
                continue
            v = db[key]
            if not v["success"]:
                lines.append(f"| {name} | {px} | {view} | {draw} | failed | | | | | {v['wall_s']:.0f} |")
                continue
            e_ca = v["value"] / ca_true - 1.0
            e_a = v["radius_um"] / a_true - 1.0
            e_es = (1.0 + e_a) / (1.0 + e_ca) - 1.0
            se = v["rel_stderr"] or float("nan")
            lines.append(
                f"| {name} | {px} | {view} | {draw} | {100 * e_ca:+.2f} % | {e_ca / se:+.1f} | {100 * e_a:+.2f} % | "
                f"{100 * e_es:+.2f} % | {v['reduced_chi2']:.2f} | {v['wall_s']:.0f} |"
            )
    return "\n".join(lines) + "\n"


def main() -> None:
    import jax

    jax.config.update("jax_enable_x64", True)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--draws", type=int, default=2)
    ap.add_argument("--pixels", default="0.1,0.34")
    ap.add_argument("--cases", default="rbc_ac")
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--at-truth", action="store_true", help="no fits: each view's misfit and radius at the truth")
    a = ap.parse_args()
    cases, pixels = a.cases.split(","), [float(p) for p in a.pixels.split(",")]
    if a.at_truth:
        text = at_truth(cases, pixels)
        out = DOC.with_name("silhouette_at_truth.md")
        out.write_text(
            "# The two views at the truth of the paper's RBC in the AC field (issue 15)\n\n"
            f"Written by `benchmarks/silhouette_bias.py --at-truth` on {date.today()}, {platform.machine()}. The "
            "truth's noise-free side view (a silhouette, as a camera records it) against the truth's own shape "
            "in each view: what the old (section) model gets wrong before any fit.\n\n" + text
        )
        print(text)
        return
    db = _load()
    if not a.report_only:
        run(cases, pixels, a.draws, db)
    text = report(cases, pixels, db)
    DOC.parent.mkdir(parents=True, exist_ok=True)
    DOC.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
