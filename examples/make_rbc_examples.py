r"""Write the side-view image examples of a red blood cell (issue 15): a camera's view of the paper's
RBC in its AC field and in extensional flow, each with its truth in a JSON file beside it.

    python examples/make_rbc_examples.py [--out examples/images] [--only rbc_ac,rbc_extensional] [--rerender]

The images, their JSON files and the AC example's scene (`rbc_ac_C10_physical.toml`, its bending
modulus held in J) are in examples/images/; the extensional example's scene is
examples/rbc_extensional_physical.toml.

Each truth is the steady shape of the example's scene (`SCENES` below: the scene file a user fits
with, the true Young's modulus, and the resolution) simulated at N_truth = 48, finer than the fit's
N = 32: the steady state at N = 32 (trajectory, then Newton), resampled onto 48 nodes and polished by
Newton there (`inverse.steady_jit`). Everything physical but the modulus is the scene's; the bending
modulus is held in J, so kappa_b-hat = kappa_b / (a^2 E_s) is that of the true E_s.

The image is rendered here, independently of the fit's code (`inverse.synthetic` is not used):

1. **Meridian.** The truth's nodes are interpolated by their own trigonometric series (r odd,
   y even in theta; the 2N-periodic FFT interpolant) at 8001 points from pole to pole.
2. **Silhouette.** A camera sees the body of revolution's projection perpendicular to its axis: at
   axial position xi the set |eta| <= R(xi), R(xi) the largest radius at which the meridian crosses xi
   (a biconcave cell's dimples are hidden behind its rim).
3. **Area coverage.** Each pixel's covered fraction is the mean of 8 x 8 sub-pixel samples of that
   set (the axis at `angle_deg` in the image, the centre off the pixel grid), and of 128 x 128 for the
   pixels about the edge (`edge_supersample`): 8 x 8 samples put an edge that runs along the pixel
   grid, such as the flat caps over a discocyte's dimples seen edge-on, only to the nearest 1/8 px,
   which split the AC case's estimates into two modes (benchmarks/reports/rbc_fit_study_8x8.md).
4. **Optics and camera.** A Gaussian point-spread function of standard deviation `psf_um`, a dark
   cell (`cell`) on a bright background (`background`), white Gaussian pixel noise of `noise`, and
   8-bit quantisation; written as an 8-bit grey PNG.

Pixel (row i, column j) is centred at (x, y) = (j, i) * pixel size, as `inverse.observe` reads it.
The functions (`trig_meridian`, `silhouette_halfwidth`, `render_side_view`, `truth_steady`) are used
by `notebooks/fit_population.py` too.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

# the image model of both examples (0.1 um pixels, a 0.15 um PSF: a 100x oil objective's blur)
CAMERA = dict(
    pixel_size_um=0.1, psf_um=0.15, background=0.8, cell=0.35, noise=0.01, supersample=8, edge_supersample=128
)

SCENES = {
    "rbc_ac": dict(
        scene="examples/images/rbc_ac_C10_physical.toml",
        image="rbc_ac_side_view.png",
        young_modulus_uN_per_m=5.0,  # the truth; the scene's 6.1 uN/m is the fit's start
        n_truth=48,
        n_coarse=32,
        angle_deg=0.0,  # the field (the cell's axis) along the image's x axis, as the electrodes are
        offset_px=(0.31, -0.17),
        seed=15,
        axis="minor",  # the flattened cell's axis is its short one
    ),
    "rbc_extensional": dict(
        scene="examples/rbc_extensional_physical.toml",
        image="rbc_extensional_side_view.png",
        young_modulus_uN_per_m=8.0,
        n_truth=48,
        n_coarse=32,
        angle_deg=0.0,  # the extension axis along x
        offset_px=(-0.23, 0.41),
        seed=16,
        axis="major",
    ),
}


# --------------------------------------------------------------------------------------------
# rendering (numpy only)


def trig_meridian(r_nodes, y_nodes, count: int = 8001) -> tuple[np.ndarray, np.ndarray]:
    r"""The meridian (r, y) at `count` angles theta in [0, pi] from the values at the nodes
    theta_j = pi j / N: r is odd and y even in theta, so both extend to 2N samples of a
    2 pi-periodic function, and their trigonometric interpolant (FFT, the Nyquist term halved) is
    evaluated. Returns r >= 0 and y from the north to the south pole."""
    r, y = np.asarray(r_nodes, float), np.asarray(y_nodes, float)
    n = r.size - 1
    rf = np.concatenate([r, -r[-2:0:-1]])
    yf = np.concatenate([y, y[-2:0:-1]])
    th = np.linspace(0.0, np.pi, count)
    k = np.arange(n + 1)
    w = np.where((k == 0) | (k == n), 1.0, 2.0) / (2 * n)

    def ev(f):
        c = np.fft.rfft(f)
        return (w[None, :] * (c[None, :] * np.exp(1j * np.outer(th, k)))).real.sum(axis=1)

    return np.abs(ev(rf)), ev(yf)


def silhouette_halfwidth(r: np.ndarray, y: np.ndarray, count: int = 4001):
    r"""R(xi) on `count` axial positions: the largest r at which the polyline (r, y) crosses y = xi
    (linear on each segment). Returns (xi, R)."""
    xi = np.linspace(float(np.min(y)), float(np.max(y)), count)
    big = np.zeros(count)
    for i in range(r.size - 1):
        y0, y1, r0, r1 = y[i], y[i + 1], r[i], r[i + 1]
        lo, hi = (y0, y1) if y0 <= y1 else (y1, y0)
        k = np.flatnonzero((xi >= lo) & (xi <= hi))
        if k.size == 0:
            continue
        t = (xi[k] - y0) / (y1 - y0) if y1 != y0 else np.zeros(k.size)
        big[k] = np.maximum(big[k], r0 + t * (r1 - r0))
    return xi, big


def render_side_view(
    r_nodes,
    y_nodes,
    radius_um: float,
    *,
    pixel_size_um: float,
    psf_um: float,
    background: float,
    cell: float,
    noise: float,
    supersample: int = 8,
    edge_supersample: int = 0,
    angle_deg: float = 0.0,
    offset_px=(0.0, 0.0),
    margin_um: float = 2.0,
    seed: int = 0,
) -> np.ndarray:
    """The 8-bit side view (see the module docstring) of the cell whose meridian (units of a) is
    given at the nodes, a = `radius_um`; returns the uint8 image."""
    from scipy.ndimage import binary_dilation, gaussian_filter

    r, y = trig_meridian(r_nodes, y_nodes)
    xi, big = silhouette_halfwidth(r, y)
    px = float(pixel_size_um)
    half = radius_um * max(float(np.max(np.abs(y))), float(np.max(big))) + margin_um
    n = int(math.ceil(2 * half / px)) + 1
    c = ((n - 1) / 2 + offset_px[0], (n - 1) / 2 + offset_px[1])  # centre (column, row)
    th = math.radians(angle_deg)
    ea, ep = np.array([math.cos(th), math.sin(th)]), np.array([-math.sin(th), math.cos(th)])

    def coverage(jj, ii, k):
        """The mean over k x k sub-pixel samples of the silhouette's indicator, for pixels (jj, ii)."""
        sub = (np.arange(k) + 0.5) / k - 0.5
        cover = np.zeros(jj.shape)
        for a in sub:
            for b in sub:
                dx, dy = (jj + a - c[0]) * px / radius_um, (ii + b - c[1]) * px / radius_um
                s, t = dx * ea[0] + dy * ea[1], dx * ep[0] + dy * ep[1]  # along, across the axis
                cover += (s >= xi[0]) & (s <= xi[-1]) & (np.abs(t) <= np.interp(s, xi, big))
        return cover / k**2

    jj, ii = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float))
    cover = coverage(jj, ii, supersample)
    if edge_supersample > supersample:
        # the pixels the edge crosses (and their neighbours) again, finer: k x k samples place a straight
        # edge along the pixel grid (a discocyte's flat top seen edge-on) only to 1/k px
        edge = binary_dilation((cover > 0) & (cover < 1))
        cover[edge] = coverage(jj[edge], ii[edge], edge_supersample)
    blurred = gaussian_filter(cover, psf_um / px, mode="nearest")
    img = background + (cell - background) * blurred
    img = img + noise * np.random.default_rng(seed).standard_normal(img.shape)
    return np.clip(np.round(255.0 * img), 0, 255).astype(np.uint8)


def write_png(path: Path, img: np.ndarray) -> None:
    from PIL import Image

    Image.fromarray(img, mode="L").save(path, optimize=True)


# --------------------------------------------------------------------------------------------
# truths (the forward model, at a finer N than the fit's)


def truth_steady(problem_at, theta, n_truth: int, n_coarse: int):
    """The steady state of `problem_at(n)` (an `inverse` fit problem at n intervals) at `theta`,
    at `n_truth`: Newton from the `n_coarse` steady state resampled onto n_truth + 1 nodes.
    Returns (r, y) at the nodes and the `Steady`."""
    import equinox as eqx
    import jax.numpy as jnp

    import inverse
    from capjax.geometry import spectral
    from inverse import misfit
    from inverse.derivative import steady_jit

    th = jnp.asarray(theta, dtype=jnp.float64)
    coarse = steady_jit(problem_at(n_coarse), th)
    if not bool(coarse.ok):
        raise RuntimeError(f"the N = {n_coarse} steady state was not reached")
    fine = problem_at(n_truth)
    b, a = misfit.meridian_coefficients(coarse.r, coarse.y)
    (r, y), _, _ = misfit.meridian_curve(b, a, jnp.asarray(spectral.nodes(n_truth)))
    r = r.at[0].set(0.0).at[-1].set(0.0)
    warm = inverse.WarmStart(
        state=eqx.tree_at(lambda s: (s.r, s.y), fine.base_model.initial_state(), (r, y)), valid=jnp.asarray(True)
    )
    st = steady_jit(fine, th, warm)
    if not bool(st.ok):
        raise RuntimeError(f"the N = {n_truth} steady state was not reached")
    return np.asarray(st.r), np.asarray(st.y), st


def scene_truth(spec: dict) -> dict:
    """The truth of an example: its problem at the true modulus, the steady shape and its facts."""
    import dataclasses

    import capjax
    import inverse
    from inverse import scenes

    sc = capjax.Scene.from_toml(ROOT / spec["scene"])
    fit_of_scene = scenes.scene_fit(sc)
    capillary = fit_of_scene.capillary
    e_scene = float(dict(sc.physical.si)["young_modulus"])
    e_true = spec["young_modulus_uN_per_m"] * 1e-6
    a = float(dict(sc.physical.si)["radius"])
    ca_true = fit_of_scene.start[capillary] * e_scene / e_true  # Ca = tau a / E_s
    kappa_J = fit_of_scene.bending_modulus
    kappa_hat = None if kappa_J is None else kappa_J / (a**2 * e_true)
    bending = None if kappa_hat is None else capjax.Bending(kappa_hat, sc.membrane.c0)

    def problem_at(n):
        shape_rest = dataclasses.replace(sc.shape, n=n).rest_shape()
        if sc.electric is None:
            return inverse.ExtensionalFlowScene.create(
                shape_rest, n=n, viscosity_ratio=sc.flow.viscosity_ratio, bending=bending
            )
        return inverse.FieldScene.create(
            sc.electric.field(),
            rest=shape_rest,
            n=n,
            viscosity_ratio=sc.flow.viscosity_ratio,
            bending=bending,
            kinematic_factor=sc.kinematic_factor_used(),
        )

    theta = [ca_true, float(sc.membrane.C)]
    t0 = time.perf_counter()
    r, y, st = truth_steady(problem_at, theta, spec["n_truth"], spec["n_coarse"])
    return {
        "r": r,
        "y": y,
        "facts": {
            "scene": spec["scene"],
            "young_modulus_uN_per_m": spec["young_modulus_uN_per_m"],
            "shear_modulus_uN_per_m": spec["young_modulus_uN_per_m"]
            * (1 + sc.membrane.C)
            / (2 * (1 + 2 * sc.membrane.C)),
            "scene_young_modulus_uN_per_m (the fit's start)": e_scene * 1e6,
            capillary: ca_true,
            "C": float(sc.membrane.C),
            "bending_modulus_J": kappa_J,
            "kappa_b_hat": kappa_hat,
            "radius_um": a * 1e6,
            "N_truth": spec["n_truth"],
            "N_coarse": spec["n_coarse"],
            "D": float(capjax.deformation(st.r, st.y)),
            "newton_update": float(st.newton_update),
            "truth_wall_s": time.perf_counter() - t0,
        },
    }


def make(name: str, outdir: Path, rerender: bool = False) -> Path:
    spec = SCENES[name]
    if rerender:  # the truth already written beside the image: render it again, without simulating
        meta = json.loads((outdir / spec["image"]).with_suffix(".json").read_text())
        nodes = meta["meridian_nodes"]
        truth = {"r": np.asarray(nodes["r"]), "y": np.asarray(nodes["y"]), "facts": meta["truth"]}
    else:
        truth = scene_truth(spec)
    img = render_side_view(
        truth["r"],
        truth["y"],
        truth["facts"]["radius_um"],
        angle_deg=spec["angle_deg"],
        offset_px=spec["offset_px"],
        seed=spec["seed"],
        **CAMERA,
    )
    png = outdir / spec["image"]
    write_png(png, img)
    meta = {
        "image": spec["image"],
        "what": f"synthetic side view (silhouette) of {name}, made by examples/make_rbc_examples.py",
        "truth": truth["facts"],
        "camera": {
            **CAMERA,
            "angle_deg": spec["angle_deg"],
            "offset_px": list(spec["offset_px"]),
            "seed": spec["seed"],
        },
        "image_shape": list(img.shape),
        "fit_command": (
            f"capjax fit {spec['scene']} examples/images/{spec['image']} --pixel-size {CAMERA['pixel_size_um']} "
            f"--axis {spec['axis']} --out fit_{name}"
        ),
        "meridian_nodes": {"r": truth["r"].tolist(), "y": truth["y"].tolist()},
    }
    (outdir / spec["image"]).with_suffix(".json").write_text(json.dumps(meta, indent=1))
    return png


def main() -> None:
    import jax

    jax.config.update("jax_enable_x64", True)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(ROOT / "examples" / "images"))
    ap.add_argument("--only", default=",".join(SCENES))
    ap.add_argument("--rerender", action="store_true", help="render the truths in the JSON files again (no simulation)")
    a = ap.parse_args()
    for name in a.only.split(","):
        t0 = time.perf_counter()
        p = make(name, Path(a.out), a.rerender)
        print(f"wrote {p} and {p.with_suffix('.json')} ({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
