"""Issue 15's goal study: how well `capjax fit` recovers a red cell's modulus from side-view images,
with the command's defaults, over many draws of the camera's noise.

    python benchmarks/rbc_fit_study.py [--cases rbc_extensional,rbc_ac] [--pixels 0.1,0.34] [--draws 30]
                                       [--edge-blur auto|0] [--tag NAME]

**Truths.** The examples' steady shapes at N = 48 (`examples/images/*.json`, made by
`examples/make_rbc_examples.py` from the scenes a user fits with; the fit runs at the scene's N = 32).

**Images.** Rendered by `examples/make_rbc_examples.py`'s `render_side_view`, independent of the
fit's code: the silhouette of the body of revolution, 8 x 8 sub-pixel coverage (128 x 128 about the
edge), a Gaussian PSF, 1 % white pixel noise, 8-bit. Each draw has its own noise and its own sub-pixel
offset of the cell. The cameras: 0.1 um/px with a 0.15 um PSF (a 100x oil objective) and 0.34 um/px
with a 0.2 um PSF (a 40x air objective).

**Fits.** One `capjax fit SCENE DRAWS/*.png --pixel-size P [--axis minor] --no-check` per case and
camera (the batch: one compile for all draws); nothing else is set (noise from the residuals, the
correlated-residual factor, the edge blur measured from each image). `--edge-blur 0` runs the same
fits without the edge-blur model (`inverse.views`), for comparison.

**Reported** per case and camera: the median bias of ln E_s in standard errors, the coverage of the
95 % intervals (|ln(E/E_true)| <= 1.96 se), the rms error against the mean reported se, the white-noise
Cramér–Rao bound (the Fisher information at the true edge noise, which the first-order pixel-noise
formula `inverse.synthetic.pixel_noise_edge_px` gives from the noise-free image), and the fit time per
cell after compile. Results: benchmarks/results/rbc_fit_study[_TAG].json (a rerun reuses the fits on
disk); table: benchmarks/reports/rbc_fit_study[_TAG].md.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples"))

import make_rbc_examples as rbc  # noqa: E402

CAMERAS = {0.1: dict(psf_um=0.15), 0.34: dict(psf_um=0.2)}
CASES = {
    "rbc_extensional": dict(truth="examples/images/rbc_extensional_side_view.json", axis="major"),
    "rbc_ac": dict(truth="examples/images/rbc_ac_side_view.json", axis="minor"),
}


def _load(path: Path) -> dict:
    return json.loads(path.read_text()) if path.exists() else {}


def render_draws(case: str, px: float, draws: int, folder: Path) -> dict:
    """Write the draws' PNGs (kept if there) and return the truth's facts and the true edge noise."""
    meta = json.loads((ROOT / CASES[case]["truth"]).read_text())
    truth, cam = meta["truth"], dict(rbc.CAMERA)
    cam.update(pixel_size_um=px, **CAMERAS[px])
    nodes = meta["meridian_nodes"]
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng([round(px * 100), len(case)])  # the draws' offsets, the same on every run
    offsets = {}
    for k in range(draws):
        offset = tuple(rng.uniform(-0.5, 0.5, 2))
        offsets[f"draw_{k:03d}.png"] = offset
        png = folder / f"draw_{k:03d}.png"
        if not png.exists():
            img = rbc.render_side_view(
                nodes["r"], nodes["y"], truth["radius_um"], angle_deg=0.0, offset_px=offset, seed=1000 + k, **cam
            )
            rbc.write_png(png, img)
    from inverse.synthetic import pixel_noise_edge_px

    clean = rbc.render_side_view(nodes["r"], nodes["y"], truth["radius_um"], angle_deg=0.0, **{**cam, "noise": 0.0})
    clean = clean.astype(float) / 255.0
    level = 0.5 * (cam["background"] + cam["cell"])
    edge_px = pixel_noise_edge_px(clean, level, cam["noise"])
    return dict(truth=truth, camera=cam, true_edge_noise_um=edge_px * px, offsets=offsets)


def run_fits(case: str, px: float, folder: Path, edge_blur: str) -> tuple[dict, float]:
    out = folder / f"fit_blur_{edge_blur}"
    batch = sorted(out.glob("*_fit.json"))
    if batch:
        return json.loads(batch[0].read_text()), float("nan")
    scene = json.loads((ROOT / CASES[case]["truth"]).read_text())["truth"]["scene"]
    images = sorted(str(p) for p in folder.glob("draw_*.png"))
    cmd = [sys.executable, "-m", "capjax.cli", "fit", str(ROOT / scene), *images]
    cmd += ["--pixel-size", str(px), "--axis", CASES[case]["axis"], "--no-check", "--out", str(out)]
    if edge_blur != "auto":
        cmd += ["--edge-blur", edge_blur]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=False, cwd=ROOT)
    wall = time.perf_counter() - t0
    batch = sorted(out.glob("*_fit.json"))
    if not batch:
        raise RuntimeError(f"{case} {px}: no results in {out}")
    return json.loads(batch[0].read_text()), wall


def summarise(fit: dict, facts: dict) -> dict:
    e_true = facts["truth"]["young_modulus_uN_per_m"]
    rows = []
    for c in fit["cells"]:
        if c.get("status") != "converged" or "physical" not in c:
            rows.append(dict(file=c.get("file"), status=c.get("status"), message=c.get("message")))
            continue
        e = c["physical"]["E_s"]
        noise = c.get("noise") or {}
        sigma_hat = noise.get("sigma_edge_from_residuals_um") or noise.get("sigma_edge_um")
        scale = math.sqrt(noise.get("covariance_scale") or 1.0)
        f = c.get("residual_correlation_factor") or 1.0
        applied = bool(noise.get("correlated_noise_applied"))
        white_se = e["rel_stderr"] / (f if applied else 1.0)
        halves = noise.get("rel_stderr_halves") or {}
        capillary = next(v for k, v in c["parameters"].items() if k.startswith("Ca"))
        rows.append(
            dict(
                file=Path(c["file"]).name,
                status="converged",
                E_s=e["value"],
                se=e["rel_stderr"],
                error=math.log(e["value"] / e_true),
                wall_s=c.get("wall_s"),
                sigma_hat_um=sigma_hat,
                cramer_rao=white_se * facts["true_edge_noise_um"] / sigma_hat if sigma_hat else None,
                scale=scale,
                factor=f,
                se_capillary=capillary["rel_stderr"],
                se_halves=next((v for k, v in halves.items() if k.startswith("Ca")), None),
            )
        )
    ok = [r for r in rows if r["status"] == "converged"]
    err = np.array([r["error"] for r in ok])
    se = np.array([r["se"] for r in ok])
    cr = np.array([r["cramer_rao"] for r in ok if r["cramer_rao"] is not None])
    z = err / se
    sec = np.array([r["se_capillary"] for r in ok])
    seh = np.array([r["se_halves"] for r in ok if r.get("se_halves")])
    zh = err / seh if seh.size == err.size and seh.size else None
    # how much of the draws' scatter the cell's sub-pixel position explains (pixel locking): ln E_s error
    # against two harmonics of the offset across the rows and along them
    phase_r2, phase_left = None, None
    if len(ok) > 10:
        off = np.array([facts["offsets"][r["file"]] for r in ok])
        cols = [np.ones(len(ok))] + [
            f(2 * np.pi * k * off[:, i]) for k in (1, 2) for f in (np.cos, np.sin) for i in (0, 1)
        ]
        a = np.column_stack(cols)
        left = err - a @ np.linalg.lstsq(a, err, rcond=None)[0]
        phase_r2 = float(1.0 - np.sum(left**2) / np.sum((err - err.mean()) ** 2))
        phase_left = float(100 * np.sqrt(np.sum(left**2) / (len(ok) - a.shape[1])))
    return dict(
        phase_r2=phase_r2,
        phase_left_pct=phase_left,
        draws=len(rows),
        converged=len(ok),
        median_bias_se=float(np.median(z)) if ok else None,
        median_bias_pct=float(100 * np.median(err)) if ok else None,
        coverage=float(np.mean(np.abs(z) <= 1.96)) if ok else None,
        rms_pct=float(100 * np.sqrt(np.mean(err**2))) if ok else None,
        mean_se_pct=float(100 * np.mean(se)) if ok else None,
        se_over_rms=float(np.mean(se) / np.sqrt(np.mean(err**2))) if ok else None,
        coverage_capillary_se=float(np.mean(np.abs(err / sec) <= 1.96)) if ok else None,
        se_capillary_over_rms=float(np.mean(sec) / np.sqrt(np.mean(err**2))) if ok else None,
        coverage_halves=float(np.mean(np.abs(zh) <= 1.96)) if zh is not None else None,
        median_bias_halves_se=float(np.median(zh)) if zh is not None else None,
        se_halves_over_rms=float(np.mean(seh) / np.sqrt(np.mean(err**2))) if zh is not None else None,
        cramer_rao_pct=float(100 * np.mean(cr)) if cr.size else None,
        median_fit_s=float(np.median([r["wall_s"] for r in ok if r["wall_s"] is not None])) if ok else None,
        rows=rows,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--pixels", default="0.1,0.34")
    ap.add_argument("--draws", type=int, default=30)
    ap.add_argument("--edge-blur", default="auto")
    ap.add_argument("--tag", default="")
    ap.add_argument("--work", default=str(ROOT / "benchmarks" / "results" / "rbc_fit_study_images"))
    ap.add_argument("--merge", default="", help="tags of earlier runs to merge into this one's table (no fits)")
    args = ap.parse_args()
    stem = "rbc_fit_study" + (f"_{args.tag}" if args.tag else "")
    results_path = ROOT / "benchmarks" / "results" / f"{stem}.json"
    results = _load(results_path)
    if args.merge:  # runs made side by side (one process per case and camera), into one table
        for tag in args.merge.split(","):
            results.update(_load(ROOT / "benchmarks" / "results" / f"rbc_fit_study_{tag}.json"))
        results_path.write_text(json.dumps(results, indent=1))
        report(results, stem)
        return
    for case in args.cases.split(","):
        for px in (float(p) for p in args.pixels.split(",")):
            key = f"{case}@{px}"
            folder = Path(args.work) / f"{case}_{px}"
            load0 = os.getloadavg()[0]
            facts = render_draws(case, px, args.draws, folder)
            fit, wall = run_fits(case, px, folder, args.edge_blur)
            s = summarise(fit, facts)
            s.update(
                camera=facts["camera"],
                true_edge_noise_um=facts["true_edge_noise_um"],
                command_wall_s=wall if math.isfinite(wall) else results.get(key, {}).get("command_wall_s"),
                batch_wall_s=fit.get("wall_s"),
                load=[round(load0, 1), round(os.getloadavg()[0], 1)]
                if math.isfinite(wall)
                else results.get(key, {}).get("load", [None, None]),  # the fits' own, not this rerun's
                edge_blur=args.edge_blur,
            )
            results[key] = s
            results_path.write_text(json.dumps(results, indent=1))
            print(key, {k: v for k, v in s.items() if k != "rows"}, flush=True)
    report(results, stem)


def report(results: dict, stem: str) -> None:
    lines = [
        "# Fitting a red cell's modulus from side-view images: bias, coverage, error bars (issue 15)",
        "",
        f"`python benchmarks/rbc_fit_study.py`, {time.strftime('%Y-%m-%dT%H:%M')}, {platform.machine()} "
        "(2 cores shared; the load average at the start and end of each batch is listed). Module doc: how the "
        "truths, images and fits are made. Errors are of ln E_s; se is the fit's reported relative standard error.",
        "",
        "| case | pixel (um) | PSF (um) | edge blur model | draws (converged) | median bias (se) | median bias (%) "
        "| 95 % coverage | rms error (%) | mean se (%) | se / rms | coverage, Ca's se | se / rms, Ca's se "
        "| se / rms, halves | Cramér–Rao, white (%) | fit s / cell "
        "| batch wall (s) | batch s / cell | load | R² of the sub-pixel position | rms error left (%) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def f(v, spec):
        return "-" if v is None else format(v, spec)

    for key, s in results.items():
        case, px = key.split("@")
        lines.append(
            f"| {case} | {px} | {s['camera']['psf_um']} | {s['edge_blur']} | {s['draws']} ({s['converged']}) | "
            f"{f(s['median_bias_se'], '+.2f')} | {f(s['median_bias_pct'], '+.3f')} | {f(s['coverage'], '.0%')} | "
            f"{f(s['rms_pct'], '.3f')} | {f(s['mean_se_pct'], '.3f')} | {f(s['se_over_rms'], '.2f')} | "
            f"{f(s.get('coverage_capillary_se'), '.0%')} | {f(s.get('se_capillary_over_rms'), '.2f')} | "
            f"{f(s.get('se_halves_over_rms'), '.2f')} | "
            f"{f(s['cramer_rao_pct'], '.3f')} | {f(s['median_fit_s'], '.1f')} | {f(s['batch_wall_s'], '.0f')} | "
            f"{f(s['batch_wall_s'] / s['draws'] if s['batch_wall_s'] else None, '.1f')} | "
            f"{s['load'][0]}-{s['load'][1]} | {f(s.get('phase_r2'), '.2f')} | {f(s.get('phase_left_pct'), '.3f')} |"
        )
    lines += [
        "",
        "Goals (issue 15): median bias below 0.3 se; coverage 90-97 % of >= 30 draws; se within 20 % of the rms "
        "error; <= 10 s per cell after compile for the RBC in the AC field.",
        "",
        "Ca's se: the capillary number's standard error alone, as E_s's was before the radius's variance and "
        "covariance entered it (`Uncertainty.physical`); halves: the standard error of the capillary number that "
        "the two halves' difference implies (`noise.halves_covariance`, the model-free cross-check).",
        "",
        "R² of the sub-pixel position: the fraction of the variance of the ln E_s errors that two harmonics of the "
        "cell's sub-pixel offset (across and along the rows) explain, and the rms error left after it (degrees of "
        "freedom counted): pixel locking of the outline, a per-image error no within-image noise model sees. "
        "Cramér–Rao, white: the Fisher bound at the true edge noise of white pixel noise (first order), without the "
        "correlation along the contour. 'fit s / cell': the median of the cells' last fit times (the fit on the N and "
        "with the bending the cell ended on); 'batch s / cell': the batch's wall time over its cells, with the "
        "compiles, the fits on coarser N, the resolution checks and held bending's rounds (an upper bound of the "
        "time per cell).",
        "",
    ]
    path = ROOT / "benchmarks" / "reports" / f"{stem}.md"
    path.write_text("\n".join(lines))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
